//! The per-impact reflection, batch-major ([`crate::simd::lanes`]): per-impact `M` (dense SPD, or
//! point masses with two bilateral rows or more), `G`, `n`, `v`, solved `L` impacts at a
//! time.
//!
//! Each lane runs exactly the scalar operations of the per-impact path, in the same order:
//! [`Loaded::load`] (every operand scaled by a power of two), [`Reflect::geometry`] (the
//! symmetry check of `lower_columns` and the bordered Cholesky with the same even/odd chains
//! per entry, or for point masses their positivity and square roots; the scaled columns and
//! their norms, the Powell–Reid row order — a permutation of its own per lane, applied
//! while copying —, Householder QR, the rank checks, `q`, `L⁻ᵀ`, `L`, `c`, the condition
//! estimate), [`Reflect::apply`] and `driver::row::Row::finish`'s scaling back: an impact gets
//! the same bits in a block as alone. Branches are per-lane selects. A lane the block
//! cannot finish in the same arithmetic — a scaling that is not one exact multiply, a norm
//! that would take `norm2`'s scaled fallback (or its zero shortcut inside the QR), an
//! ill-conditioned impact `Method::Auto` solves again in twice the precision — is marked
//! [`HANDBACK`] for the per-impact path.
//!
//! [`Loaded::load`]: crate::scalar::loaded::Loaded::load
//! [`Reflect::geometry`]: crate::scalar::reflect::Reflect::geometry
//! [`Reflect::apply`]: crate::scalar::reflect::Reflect::apply

use crate::api::Status;
use crate::api::{Batch, Operand};
use crate::kernels::formulas::{energy_error, jump, load, reflection_size};
use crate::kernels::{BlockResults, Chunk};
use crate::scalar::real::{needs_escalation, rank_tol, Real};
use crate::simd::dots::{dot, dot2, dot3};
use crate::simd::isa::vectorize;
use crate::simd::lanes::{
    all_finite, count_ge, count_gt, div, eq, in_range, lanes, madd, max_of, msub, mul, select,
    sqrt, sub, with_dim, Dim, Flags, IntoMask, Lanes, Mask, HANDBACK,
};
use crate::simd::scaling::{max_abs, scale_in, scale_into, scan, Scaled};

/// Entry indices among a column's `m·L` from the lanes' places `p` (counts, exact in `T`,
/// `0 ≤ p < m`): `p·L + l`. With AVX-512, as whole vectors.
#[inline(always)]
fn places<T: Real, const L: usize>(p: [T; L], m: usize) -> [u32; L] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::any::TypeId;
        use std::arch::x86_64::*;
        let mut o = [0u32; L];
        if TypeId::of::<T>() == TypeId::of::<f64>() && L == 8 {
            // SAFETY: `T` is `f64` and `L` is 8: `p` is one vector, `o` eight `u32`.
            unsafe {
                let c = _mm512_cvttpd_epi32(_mm512_loadu_pd(p.as_ptr().cast()));
                let c = _mm256_min_epi32(
                    _mm256_max_epi32(c, _mm256_setzero_si256()),
                    _mm256_set1_epi32(m as i32 - 1),
                );
                let iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
                let idx = _mm256_add_epi32(_mm256_slli_epi32::<3>(c), iota);
                _mm256_storeu_si256(o.as_mut_ptr().cast(), idx);
            }
            return o;
        }
        if TypeId::of::<T>() == TypeId::of::<f32>() && L == 16 {
            // SAFETY: as above, `f32` and 16, `o` sixteen `u32`.
            unsafe {
                let c = _mm512_cvttps_epi32(_mm512_loadu_ps(p.as_ptr().cast()));
                let c = _mm512_min_epi32(
                    _mm512_max_epi32(c, _mm512_setzero_si512()),
                    _mm512_set1_epi32(m as i32 - 1),
                );
                let iota = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
                let idx = _mm512_add_epi32(_mm512_slli_epi32::<4>(c), iota);
                _mm512_storeu_si512(o.as_mut_ptr().cast(), idx);
            }
            return o;
        }
    }
    lanes!(l => ((p[l].to_f64() as usize).min(m - 1) * L + l) as u32)
}

/// `h`'s column `jc` = `a`'s with entry `i` of lane `l` moved to `pos[i][l]`, for every
/// column, by vector scatters (AVX-512); `false` where there are none, for the scalar moves.
#[inline(always)]
fn scatter_rows<T: Real, const L: usize>(
    a: &[[T; L]],
    h: &mut [[T; L]],
    pos: &[[u32; L]],
    m: usize,
    k: usize,
) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::any::TypeId;
        use std::arch::x86_64::*;
        let (a, h) = (&a[..(k + 1) * m], &mut h[..(k + 1) * m]);
        if TypeId::of::<T>() == TypeId::of::<f64>() && L == 8 {
            for (a, h) in a.chunks_exact(m).zip(h.chunks_exact_mut(m)) {
                let base = h.as_flattened_mut().as_mut_ptr();
                for (x, p) in a.iter().zip(&pos[..m]) {
                    // SAFETY: `T` is `f64` and `L` is 8; every index is `p·8 + l` with
                    // `p < m` (`places`): inside the column's `m·8` entries.
                    unsafe {
                        let idx = _mm256_loadu_si256(p.as_ptr().cast());
                        let v = _mm512_loadu_pd(x.as_ptr().cast());
                        _mm512_i32scatter_pd::<8>(base.cast(), idx, v);
                    }
                }
            }
            return true;
        }
        if TypeId::of::<T>() == TypeId::of::<f32>() && L == 16 {
            for (a, h) in a.chunks_exact(m).zip(h.chunks_exact_mut(m)) {
                let base = h.as_flattened_mut().as_mut_ptr();
                for (x, p) in a.iter().zip(&pos[..m]) {
                    // SAFETY: as above, `f32` and 16.
                    unsafe {
                        let idx = _mm512_loadu_si512(p.as_ptr().cast());
                        let v = _mm512_loadu_ps(x.as_ptr().cast());
                        _mm512_i32scatter_ps::<4>(base.cast(), idx, v);
                    }
                }
            }
            return true;
        }
    }
    let _ = (a, h, pos, m, k);
    false
}

/// Rows `r..r + R` (`R` ≤ 4) of column `j` of the factor less the finished columns' share,
/// as `linalg::reduce_rows`: `(c − Σ_even L_jp L_rp) − Σ_odd L_jp L_rp`. The rows' chains
/// are named, not indexed, so that they stay in registers (independent chains: the
/// additions' latency overlaps).
#[inline(always)]
fn reduce_rows<T: Real, const L: usize, const R: usize>(
    f: &mut [[T; L]],
    ld: usize,
    j: usize,
    r: usize,
) {
    let z = [T::ZERO; L];
    let c = j * ld;
    let at = |t: usize| if t < R { f[c + r + t] } else { z };
    let (mut e0, mut e1, mut e2, mut e3) = (at(0), at(1), at(2), at(3));
    let (mut o0, mut o1, mut o2, mut o3) = (z, z, z, z);
    let mut p = 0;
    while p + 1 < j {
        let (x, y) = (p * ld, (p + 1) * ld);
        let (a, b) = (f[x + j], f[y + j]);
        e0 = msub(e0, a, f[x + r]);
        o0 = madd(o0, b, f[y + r]);
        if R > 1 {
            e1 = msub(e1, a, f[x + r + 1]);
            o1 = madd(o1, b, f[y + r + 1]);
        }
        if R > 2 {
            e2 = msub(e2, a, f[x + r + 2]);
            o2 = madd(o2, b, f[y + r + 2]);
        }
        if R > 3 {
            e3 = msub(e3, a, f[x + r + 3]);
            o3 = madd(o3, b, f[y + r + 3]);
        }
        p += 2;
    }
    if p < j {
        let x = p * ld;
        let a = f[x + j];
        e0 = msub(e0, a, f[x + r]);
        if R > 1 {
            e1 = msub(e1, a, f[x + r + 1]);
        }
        if R > 2 {
            e2 = msub(e2, a, f[x + r + 2]);
        }
        if R > 3 {
            e3 = msub(e3, a, f[x + r + 3]);
        }
    }
    f[c + r] = sub(e0, o0);
    if R > 1 {
        f[c + r + 1] = sub(e1, o1);
    }
    if R > 2 {
        f[c + r + 2] = sub(e2, o2);
    }
    if R > 3 {
        f[c + r + 3] = sub(e3, o3);
    }
}

/// Rows `r..r + R` (`R` ≤ 4, `r > j`) of columns `j` and `j + 1` at once, over the finished
/// columns `p < j` (each entry of row `j` and `j + 1` serves `R` rows, each entry of the rows
/// both columns: half the loads of two passes). Column `j`'s rows are finished as
/// [`reduce_rows`]; column `j + 1`'s chains are left, the even one in place and the odd
/// one in `odd`, for [`finish_next`] to add the term of column `j` (the same terms in the
/// same order per entry: `p` even into the even chain, odd into the odd one).
#[inline(always)]
fn reduce_pair<T: Real, const L: usize, const R: usize>(
    f: &mut [[T; L]],
    odd: &mut [[T; L]],
    ld: usize,
    j: usize,
    r: usize,
) {
    let z = [T::ZERO; L];
    let (c0, c1) = (j * ld + r, (j + 1) * ld + r);
    macro_rules! rows {
        ($($e:ident $o:ident $g:ident $h:ident $t:literal)*) => {{
            $(let mut $e = if $t < R { f[c0 + $t] } else { z };
            let mut $o = z;
            let mut $g = if $t < R { f[c1 + $t] } else { z };
            let mut $h = z;)*
            let mut p = 0;
            while p + 1 < j {
                let (x, y) = (p * ld + r, (p + 1) * ld + r);
                let (a0, b0) = (f[p * ld + j], f[(p + 1) * ld + j]);
                let (a1, b1) = (f[p * ld + j + 1], f[(p + 1) * ld + j + 1]);
                $(if $t < R {
                    let (u, w) = (f[x + $t], f[y + $t]);
                    $e = msub($e, a0, u);
                    $o = madd($o, b0, w);
                    $g = msub($g, a1, u);
                    $h = madd($h, b1, w);
                })*
                p += 2;
            }
            if p < j {
                let x = p * ld + r;
                let (a0, a1) = (f[p * ld + j], f[p * ld + j + 1]);
                $(if $t < R {
                    let u = f[x + $t];
                    $e = msub($e, a0, u);
                    $g = msub($g, a1, u);
                })*
            }
            $(if $t < R {
                f[c0 + $t] = sub($e, $o);
                f[c1 + $t] = $g;
                odd[r + $t] = $h;
            })*
        }};
    }
    rows!(e0 o0 g0 h0 0 e1 o1 g1 h1 1 e2 o2 g2 h2 2 e3 o3 g3 h3 3);
}

/// Column `j + 1`'s rows `j + 1..` after [`reduce_pair`], once column `j` is finished: its
/// term into the even chain (`j` even) or the odd one, then `even − odd`.
#[inline(always)]
fn finish_next<T: Real, const L: usize>(f: &mut [[T; L]], odd: &[[T; L]], ld: usize, j: usize) {
    let (done, rest) = f.split_at_mut((j + 1) * ld);
    let colj = &done[j * ld..];
    let a = colj[j + 1];
    let even = j.is_multiple_of(2);
    for i in j + 1..ld {
        let x = colj[i];
        let (e, o) = if even {
            (msub(rest[i], a, x), odd[i])
        } else {
            (rest[i], madd(odd[i], a, x))
        };
        rest[i] = sub(e, o);
    }
}

/// What [`DenseBlock::load`] found per lane: the operands' scalings, whether every entry is
/// finite and every scaling one exact multiply.
struct Loads<T, const L: usize> {
    sv: Scaled<T, L>,
    /// `n`'s exponent, then (after [`DenseBlock::columns`]) with `A`'s last column's.
    sn: [i32; L],
    sm: Scaled<T, L>,
    finite: [bool; L],
    exact: [bool; L],
}

/// [`DenseBlock::geometry`]'s results per lane.
struct Geometry<T, const L: usize> {
    dependent: [bool; L],
    degenerate: [bool; L],
    /// `r²`, `r` the last diagonal entry of the QR (`‖ñ‖²` when `k = 0`).
    r2: [T; L],
    cond: [T; L],
    /// Lanes the QR hands back (a norm off the plain path).
    handback: Mask<L>,
}

/// [`DenseBlock::apply`]'s results per lane, in the loaded units.
struct Jump<T, const L: usize> {
    mu: [T; L],
    energy_error: [T; L],
    inadmissible: [bool; L],
    /// `n·v`, its sign the separating test.
    nv: [T; L],
}

/// The statuses decided before [`DenseBlock::finish`]: not SPD, handed back, and whether
/// `Method::Auto` escalates.
struct Checks<const L: usize> {
    bad: [bool; L],
    handback: Mask<L>,
    auto: bool,
}

/// One block's per-impact results (lane `l`), in the loaded units.
struct DenseResults<T, const L: usize> {
    mu: [T; L],
    energy_error: [T; L],
    cond: [T; L],
    status: [u8; L],
}

/// Scratch space for one block of `L` impacts (entry `t` of lane `l` at `[t][l]`).
/// Allocated once per worker.
pub(crate) struct DenseBlock<T, const L: usize> {
    m: usize,
    k: usize,
    /// A dense `M` (else point masses, `M = diag(mass)`).
    dense: bool,
    /// `v` as given, and scaled.
    vin: Lanes<T, L>,
    v: Lanes<T, L>,
    n: Lanes<T, L>,
    /// `m·m` entries (dense) or `m` masses.
    mass: Lanes<T, L>,
    g: Lanes<T, L>,
    /// The factor (dense: column `j` at `f[j·ld..]`; point masses: `sqrt(mass)`) and the
    /// reciprocals of its diagonal.
    f: Lanes<T, L>,
    dinv: Lanes<T, L>,
    /// The odd chains of a column factored a step ahead (see `reduce_pair`).
    odd: Lanes<T, L>,
    /// `A = L⁻¹[Gᵀ | n]` (k + 1 columns of m), and ordered (then the Householder vectors).
    a: Lanes<T, L>,
    h: Lanes<T, L>,
    /// Row sizes and each row's place in the order.
    key: Lanes<T, L>,
    pos: Vec<[u32; L]>,
    cn: Lanes<T, L>,
    beta: Lanes<T, L>,
    rdiag: Lanes<T, L>,
    w: Lanes<T, L>,
    dir: Lanes<T, L>,
    mdir: Lanes<T, L>,
    c: Lanes<T, L>,
    lam: Lanes<T, L>,
    dv: Lanes<T, L>,
    vp: Lanes<T, L>,
    sg: Vec<[i32; L]>,
    e: [T; L],
    /// `max_j A_jj / d_j` over the pivots so far (`linalg::cholesky`'s condition estimate).
    mass_cond: [T; L],
}

impl<T: Real, const L: usize> DenseBlock<T, L> {
    /// Scratch for `m` coordinates, `k` bilateral rows, and dense masses or point masses
    /// (then `k ≥ 2`: with fewer rows the per-impact path takes `Reflect::point_geometry`,
    /// whose arithmetic this kernel does not repeat).
    pub fn new(m: usize, k: usize, dense: bool) -> Self {
        debug_assert!(dense || k >= 2);
        let ld = m + k + 1;
        let z = |len: usize| Lanes::new(len);
        Self {
            m,
            k,
            dense,
            vin: z(m),
            v: z(m),
            n: z(m),
            mass: z(if dense { m * m } else { m }),
            g: z(k * m),
            f: z(if dense { m * ld } else { m }),
            dinv: z(m),
            odd: z(ld),
            a: z((k + 1) * m),
            h: z((k + 1) * m),
            key: z(m),
            pos: vec![[0; L]; m],
            cn: z(k + 1),
            beta: z(k + 1),
            rdiag: z(k + 1),
            w: z(m),
            dir: z(m),
            mdir: z(m),
            c: z(k),
            lam: z(k),
            dv: z(m),
            vp: z(m),
            sg: vec![[0; L]; k],
            e: [T::ZERO; L],
            mass_cond: [T::ONE; L],
        }
    }

    /// Solve impacts `ch.start + j ..` `+ L` of the batch and write them to the chunk, but
    /// for those whose status (returned, `Status` as `u8`) is [`HANDBACK`]. `auto`: hand
    /// back the impacts that `Method::Auto` solves again in twice the precision.
    pub fn run(
        &mut self,
        batch: &Batch<'_, T>,
        v: &Operand<'_, T>,
        ch: &mut Chunk<'_, T>,
        j: usize,
        admissible_tol: T,
        auto: bool,
    ) -> [u8; L] {
        with_dim!(T, L; self.m, d => self.run_in(d, batch, v, ch, j, admissible_tol, auto))
    }

    /// [`DenseBlock::run`] with the number of coordinates known to the compiler when small:
    /// the per-impact path's steps, each in every lane.
    #[inline(never)]
    #[allow(clippy::too_many_arguments)]
    fn run_in<D: Dim>(
        &mut self,
        d: D,
        batch: &Batch<'_, T>,
        v: &Operand<'_, T>,
        ch: &mut Chunk<'_, T>,
        j: usize,
        admissible_tol: T,
        auto: bool,
    ) -> [u8; L] {
        vectorize::<T, L, _>(
            #[inline(always)]
            || {
                let m = d.m();
                let start = ch.start + j;
                let mut loaded = self.load(m, batch, v, start);
                let bad = if self.dense {
                    self.cholesky(m, &loaded.sm, batch, v, start)
                } else {
                    self.diagonal_factor(m)
                };
                let columns = self.columns(m, &mut loaded.sn);
                let geometry = self.geometry(m);
                let jump = self.apply(m, admissible_tol, &geometry);
                let checks = Checks {
                    bad,
                    handback: columns | geometry.handback,
                    auto,
                };
                self.finish(m, &loaded, &geometry, &jump, &checks, ch, j)
            },
        )
    }

    /// `Loaded::load`: each operand of the block's impacts into the lanes, scaled by its
    /// power of two (a dense `M`'s scaling is applied as it is copied into the factor).
    #[inline(always)]
    fn load(
        &mut self,
        m: usize,
        batch: &Batch<'_, T>,
        v: &Operand<'_, T>,
        start: usize,
    ) -> Loads<T, L> {
        let k = self.k;
        let mut e = [[T::ZERO; L]; 1];
        load(1, &batch.restitution, start, &mut e);
        self.e = e[0];
        load(m, v, start, &mut self.vin);
        load(m, &batch.normal, start, &mut self.n);
        let masses = if self.dense { m * m } else { m };
        load(masses, batch.mass.operand(), start, &mut self.mass);
        if let Some(g) = &batch.bilateral {
            load(k * m, g, start, &mut self.g);
        }
        let sv = scale_into(&self.vin, &mut self.v);
        let sn0 = scale_in(&mut self.n);
        // Dense, the masses' scaling is applied as they are copied into the factor.
        let sm = if self.dense {
            scan(&self.mass)
        } else {
            scale_in(&mut self.mass)
        };
        let mut finite: [bool; L] =
            lanes!(l => self.e[l].is_finite() & sv.finite[l] & sn0.finite[l] & sm.finite[l]);
        let mut exact: [bool; L] = lanes!(l => sv.exact[l] & sn0.exact[l] & sm.exact[l]);
        for t in 0..k {
            let s = scale_in(&mut self.g[t * m..(t + 1) * m]);
            self.sg[t] = s.e;
            for l in 0..L {
                finite[l] &= s.finite[l];
                exact[l] &= s.exact[l];
            }
        }
        Loads {
            sv,
            sn: sn0.e,
            sm,
            finite,
            exact,
        }
    }

    /// `Reflect::columns`: `A` by columns, each scaled by its power of two (and `G_j`, `n`
    /// with it, `sn` and `sg` counting it), and their norms. Returns the lanes whose scaling
    /// or norm leaves the plain path (handed back).
    #[inline(always)]
    fn columns(&mut self, m: usize, sn: &mut [i32; L]) -> Mask<L> {
        let (k, ld) = (self.k, m + self.k + 1);
        let mut handback = Mask(0);
        for jc in 0..=k {
            if self.dense {
                for i in 0..m {
                    self.a[jc * m + i] = self.f[i * ld + m + jc];
                }
            } else {
                let b = if jc < k {
                    &self.g[jc * m..(jc + 1) * m]
                } else {
                    &self.n[..m]
                };
                for i in 0..m {
                    self.a[jc * m + i] = mul(b[i], self.dinv[i]);
                }
            }
            let col = &mut self.a[jc * m..(jc + 1) * m];
            let mx = max_abs(col);
            let s: [i32; L] = lanes!(l => if mx[l] > T::ZERO { -mx[l].exponent() } else { 0 });
            let fac: [T; L] = lanes!(l => T::pow2(s[l].clamp(-T::MAX_EXP, T::MAX_EXP)));
            handback = handback | lanes!(l => s[l].abs() >= T::MAX_EXP).mask();
            for x in col.iter_mut() {
                *x = mul(*x, fac);
            }
            let src = if jc < k {
                &mut self.g[jc * m..(jc + 1) * m]
            } else {
                &mut self.n[..m]
            };
            for x in src.iter_mut() {
                *x = mul(*x, fac);
            }
            if jc < k {
                for l in 0..L {
                    self.sg[jc][l] += s[l];
                }
            } else {
                for l in 0..L {
                    sn[l] += s[l];
                }
            }
            // `norm2`: the plain sum of squares in range (or an all-zero column, 0).
            let ss: [T; L] = dot(m, &*col, &*col);
            let (plain, zero) = (in_range(ss), [T::ZERO; L]);
            self.cn[jc] = select(plain, sqrt(ss), zero);
            handback = handback | (!plain & !eq(ss, zero));
        }

        handback
    }

    /// The rest of `Reflect::geometry`: the rank checks, `W n` (as `dir`, `mdir`), `c` and
    /// the condition estimate, by Householder QR of the ordered rows (or `W = M⁻¹` when
    /// `k = 0`).
    #[inline(always)]
    fn geometry(&mut self, m: usize) -> Geometry<T, L> {
        let (k, ld) = (self.k, m + self.k + 1);
        let tol = rank_tol::<T>();
        let mut handback = Mask(0);
        let mut dependent = [false; L];
        let degenerate: [bool; L];
        let r2: [T; L];
        let cond: [T; L];
        let metric_cond = if self.dense {
            self.metric_condition()
        } else {
            [T::ONE; L]
        };
        if k == 0 {
            // W = M⁻¹: the jump along L⁻ᵀñ, M W n = n.
            let r = self.cn[0];
            degenerate = lanes!(l => !(r[l] > T::ZERO));
            r2 = dot(m, &self.a[..m], &self.a[..m]);
            // `dir` by the solve of `L⁻ᵀ ñ` out of place; `mdir` is `n` (read from there).
            self.metric_solve_t(m, ld, false);
            cond = metric_cond;
        } else {
            self.order_rows(m);
            handback = handback | self.householder_qr(m);
            for t in 0..k {
                let (rd, c) = (self.rdiag[t], self.cn[t]);
                for l in 0..L {
                    dependent[l] |= !(rd[l].abs() > tol * c[l]);
                }
            }
            let r = self.rdiag[k];
            let ck = self.cn[k];
            degenerate = lanes!(l => !(r[l].abs() > tol * ck[l]));
            self.build_q(m);
            // W n = L⁻ᵀ(r q), M W n = L (r q), c = R11⁻¹ R12.
            for wi in self.w.iter_mut() {
                *wi = mul(r, *wi);
            }
            self.metric_solve_t(m, ld, true);
            if self.dense {
                mul_lower(&self.f, ld, m, &self.w, &mut self.mdir);
            } else {
                for i in 0..m {
                    self.mdir[i] = mul(self.f[i], self.w[i]);
                }
            }
            for i in (0..k).rev() {
                let mut s = self.h[k * m + i];
                for t in i + 1..k {
                    let (x, y) = (self.h[t * m + i], self.c[t]);
                    for l in 0..L {
                        s[l] -= x[l] * y[l];
                    }
                }
                self.c[i] = div(s, self.rdiag[i]);
            }
            r2 = lanes!(l => r[l] * r[l]);
            let absr: [T; L] = lanes!(l => r[l].abs());
            let q = div(ck, absr);
            let mut est: [T; L] = lanes!(l => q[l] * metric_cond[l]);
            let mut rows_cond = [T::ONE; L];
            for t in 0..k {
                let a: [T; L] = lanes!(l => self.rdiag[t][l].abs());
                let q = div(self.cn[t], a);
                rows_cond = lanes!(l => rows_cond[l].max(q[l]));
            }
            for l in 0..L {
                est[l] *= rows_cond[l];
            }
            cond = est;
        }

        Geometry {
            dependent,
            degenerate,
            r2,
            cond,
            handback,
        }
    }

    /// `Reflect::apply`: the admissibility test, `μ`, the jump into `dv`, `vp`, `λ` (loaded
    /// units) and the energy error.
    #[inline(always)]
    fn apply(&mut self, m: usize, admissible_tol: T, geometry: &Geometry<T, L>) -> Jump<T, L> {
        let (k, ld) = (self.k, m + self.k + 1);
        let r2 = geometry.r2;
        let mdir = if k == 0 {
            &self.n[..m]
        } else {
            &self.mdir[..m]
        };
        let (vs, dir) = (&self.v[..m], &self.dir[..m]);
        // 2T = vᵀMv = |Lᵀv|² (`Reflect::admissible`).
        let uu = if self.dense {
            let mut uu = [T::ZERO; L];
            for i in 0..m {
                let ui: [T; L] = dot(m - i, &self.f[i * ld + i..], &vs[i..]);
                for l in 0..L {
                    uu[l] += ui[l] * ui[l];
                }
            }
            uu
        } else {
            dot3(m, &self.mass[..m], vs, vs)
        };
        let mut inadmissible = [false; L];
        let mut cgv = [T::ZERO; L];
        if k > 0 {
            let unorm = sqrt(uu);
            for t in 0..k {
                let gv: [T; L] = dot(m, &self.g[t * m..(t + 1) * m], vs);
                let (cn, c) = (self.cn[t], self.c[t]);
                for l in 0..L {
                    inadmissible[l] |= gv[l].abs() > admissible_tol * cn[l] * unorm[l];
                    cgv[l] += c[l] * gv[l];
                }
            }
        }
        let nv: [T; L] = dot2(m, &self.n[..m], vs);
        let (a_r, gamma, beta_r, a1_r) = if k == 0 {
            (nv, [T::ONE; L], [T::ZERO; L], nv)
        } else {
            let mv: [T; L] = dot(m, mdir, vs);
            let a1_r: [T; L] = lanes!(l => mv[l] + cgv[l]);
            let uur: [T; L] = lanes!(l => uu[l] * r2[l]);
            let (a, g, b) = reflection_size(&a1_r, &nv, &uur);
            (a, g, lanes!(l => b[l] * r2[l]), a1_r)
        };
        let mu = div(lanes!(l => (T::ONE + self.e[l]) * a_r[l]), r2);
        // The two forms of the jump inlined apart (one test per block, not per entry).
        let (dv, vp) = (&mut self.dv[..m], &mut self.vp[..m]);
        let acc = if k > 0 {
            jump(vs, dir, mdir, &mu, &gamma, Some(&beta_r), !Mask(0), dv, vp)
        } else {
            jump(vs, dir, mdir, &mu, &gamma, None, !Mask(0), dv, vp)
        };
        let energy_error = energy_error(acc, mu, gamma, beta_r, a1_r, uu, self.e, nv);
        for t in 0..k {
            let c = self.c[t];
            self.lam[t] = lanes!(l => -mu[l] * c[l]);
        }

        Jump {
            mu,
            energy_error,
            inadmissible,
            nv,
        }
    }

    /// `Row::finish`: the scaling back (one exact multiply per entry, or handed back), the
    /// statuses in their precedence, and the block stored.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn finish(
        &mut self,
        m: usize,
        loaded: &Loads<T, L>,
        geometry: &Geometry<T, L>,
        jump: &Jump<T, L>,
        checks: &Checks<L>,
        ch: &mut Chunk<'_, T>,
        j: usize,
    ) -> [u8; L] {
        let k = self.k;
        let (sv, sm, sn) = (&loaded.sv, &loaded.sm, &loaded.sn);
        let (finite, exact) = (loaded.finite, loaded.exact);
        let (mu, nv, energy_error) = (jump.mu, jump.nv, jump.energy_error);
        let (dependent, degenerate, inadmissible) =
            (geometry.dependent, geometry.degenerate, jump.inadmissible);
        let cond = geometry.cond;
        let (bad, handback, auto) = (checks.bad, checks.handback, checks.auto);
        let lim = T::MAX_EXP;
        let smu: [i32; L] = lanes!(l => sn[l] - sm.e[l] - sv.e[l]);
        let mut out_exact: [bool; L] = lanes!(l => (sv.e[l].abs() < lim) & (smu[l].abs() < lim));
        for t in 0..k {
            let slam: [i32; L] = lanes!(l => self.sg[t][l] - sm.e[l] - sv.e[l]);
            let fac: [T; L] = lanes!(l => T::pow2(slam[l].clamp(-lim, lim)));
            for l in 0..L {
                out_exact[l] &= slam[l].abs() < lim;
                self.lam[t][l] *= fac[l];
            }
        }
        let fmu: [T; L] = lanes!(l => T::pow2(smu[l].clamp(-lim, lim)));
        let mu_out: [T; L] = lanes!(l => mu[l] * fmu[l]);
        let escalate: [bool; L] = lanes!(l => auto & needs_escalation(cond[l]));
        // The first that applies of: not finite, a scaling not exact (handed back), a bad
        // mass, a norm off the plain path (handed back), dependent, degenerate,
        // inadmissible, separating; then for a solved impact, a scaling back not exact or an
        // escalation (handed back). Lowest precedence first, as whole-vector selects.
        let status = Flags::<T, L>::new(Status::Ok)
            .set(lanes!(l => !out_exact[l] | escalate[l]), HANDBACK)
            .set(lanes!(l => !(nv[l] < T::ZERO)), Status::Separating as u8)
            .set(inadmissible, Status::Inadmissible as u8)
            .set(degenerate, Status::Degenerate as u8)
            .set(dependent, Status::Dependent as u8)
            .set(handback, HANDBACK)
            .set(bad, Status::BadMass as u8)
            .set(lanes!(l => !exact[l]), HANDBACK)
            .set(lanes!(l => !finite[l]), Status::NonFinite as u8)
            .0;
        let down: [T; L] = lanes!(l => T::pow2((-sv.e[l]).clamp(-lim, lim)));
        let res = DenseResults {
            mu: mu_out,
            energy_error,
            cond,
            status,
        };
        self.store(m, &res, &down, ch, j)
    }

    /// `Reflect::metric` for a dense `M`: `lower_columns` (the symmetry check), the border
    /// `[G; nᵀ]` below it, `cholesky`, all in `f`. Returns the lanes whose `M` is not SPD
    /// (or not symmetric). `sm`: the masses' scaling, applied as they are copied.
    #[inline(always)]
    fn cholesky(
        &mut self,
        m: usize,
        sm: &Scaled<T, L>,
        batch: &Batch<'_, T>,
        v: &Operand<'_, T>,
        start: usize,
    ) -> [bool; L] {
        let k = self.k;
        let ld = m + k + 1;
        let tol = rank_tol::<T>();
        // `tol · max_abs(scaled M)`: the largest scaled entry is the largest entry scaled
        // (the multiply is monotone and exact there).
        let fm = sm.f;
        let lim: [T; L] = lanes!(l => T::EPSILON.sqrt() * (sm.mx[l] * fm[l]));
        // Some |x − y| > lim ⇔ the largest (NaN passed over both ways) is.
        let mut worst = [T::ZERO; L];
        for jc in 0..m {
            for i in jc..m {
                let (x, y) = (
                    mul(self.mass[i * m + jc], fm),
                    mul(self.mass[jc * m + i], fm),
                );
                self.f[jc * ld + i] = x;
                worst = max_of(worst, sub(x, y));
            }
            for t in 0..k {
                self.f[jc * ld + m + t] = self.g[t * m + jc];
            }
            self.f[jc * ld + m + k] = self.n[jc];
        }
        let asym: [bool; L] = lanes!(l => worst[l] > lim[l]);
        let mut bad = asym;
        self.mass_cond = [T::ONE; L];
        // Columns two at a time (see `reduce_pair`) when the factor does not fit the first
        // level of cache (it halves the traffic from the second), an odd last one alone.
        let paired = m * ld * std::mem::size_of::<[T; L]>() > 24 << 10;
        // The next block's operands are asked for while this one factors, a part per column
        // (all at once they queue behind each other and stall the loads); not for large `M`,
        // where the arithmetic dominates and the caches' own prefetchers keep up.
        let ahead = m * m * L * std::mem::size_of::<T>() <= 32 << 10;
        let mut jc = 0;
        while jc < m {
            let pair = paired & (jc + 1 < m);
            if ahead {
                // Column `jc` costs about `jc` of `m²/2`: the parts grow with it.
                let (a, b) = (jc * jc, (jc + 1 + pair as usize).pow(2));
                batch.prefetch(v, start + L, L, a, b, m * m);
            }
            let ajj = self.f[jc * ld + jc];
            let anext = if pair {
                self.f[(jc + 1) * ld + jc + 1]
            } else {
                [T::ZERO; L]
            };
            let mut r = jc;
            if pair {
                reduce_rows::<T, L, 1>(&mut self.f, ld, jc, jc);
                r += 1;
                while r + 4 <= ld {
                    reduce_pair::<T, L, 4>(&mut self.f, &mut self.odd, ld, jc, r);
                    r += 4;
                }
                while r < ld {
                    reduce_pair::<T, L, 1>(&mut self.f, &mut self.odd, ld, jc, r);
                    r += 1;
                }
            } else {
                while r + 4 <= ld {
                    reduce_rows::<T, L, 4>(&mut self.f, ld, jc, r);
                    r += 4;
                }
                while r < ld {
                    reduce_rows::<T, L, 1>(&mut self.f, ld, jc, r);
                    r += 1;
                }
            }
            self.pivot(ld, jc, ajj, tol, &mut bad);
            if pair {
                finish_next(&mut self.f, &self.odd, ld, jc);
                self.pivot(ld, jc + 1, anext, tol, &mut bad);
            }
            jc += if pair { 2 } else { 1 };
        }
        bad
    }

    /// `Reflect::metric` and `Reflect::diagonal_factor` for point masses: `f` holds
    /// `sqrt(mass)` (of the loaded, scaled masses), `dinv` its reciprocals. Returns the
    /// lanes with a mass that is not positive.
    #[inline(always)]
    fn diagonal_factor(&mut self, m: usize) -> [bool; L] {
        let mut pos = [true; L];
        for i in 0..m {
            let x = self.mass[i];
            pos = lanes!(l => pos[l] & (x[l] > T::ZERO));
            let r = sqrt(x);
            self.f[i] = r;
            self.dinv[i] = div([T::ONE; L], r);
        }
        lanes!(l => !pos[l])
    }

    /// Column `j` of the factor, reduced: its pivot checked against `ajj` (its diagonal
    /// entry as given) and their ratio kept, its square root taken, the rest scaled by the
    /// reciprocal (`linalg::cholesky`).
    #[inline(always)]
    fn pivot(&mut self, ld: usize, j: usize, ajj: [T; L], tol: T, bad: &mut [bool; L]) {
        let col = &mut self.f[j * ld + j..(j + 1) * ld];
        let d = col[0];
        for l in 0..L {
            bad[l] |= !(d[l] > tol * ajj[l]) | !(ajj[l] > T::ZERO);
        }
        let ratio = div(ajj, d);
        self.mass_cond = lanes!(l => self.mass_cond[l].max(ratio[l]));
        let d = sqrt(d);
        col[0] = d;
        let dinv = div([T::ONE; L], d);
        self.dinv[j] = dinv;
        for c in col[1..].iter_mut() {
            *c = mul(*c, dinv);
        }
    }

    /// `dir ← L⁻ᵀ b` with `b` the last column of `A` (`k = 0`) or `w` (`Reflect::
    /// metric_solve_t`): by the solve out of place, or one product per entry (point masses).
    #[inline(always)]
    fn metric_solve_t(&mut self, m: usize, ld: usize, from_w: bool) {
        let b = if from_w { &self.w[..m] } else { &self.a[..m] };
        if self.dense {
            solve_lower_t_into(&self.f, ld, &self.dinv, m, b, &mut self.dir);
        } else {
            for i in 0..m {
                self.dir[i] = mul(b[i], self.dinv[i]);
            }
        }
    }

    /// `max_i A_ii / d_i` per lane (`Reflect::metric_condition`), kept by [`DenseBlock::pivot`].
    #[inline(always)]
    fn metric_condition(&self) -> [T; L] {
        self.mass_cond
    }

    /// Powell–Reid (`Reflect::order_rows`): each lane's rows of `A` by decreasing size,
    /// copied into `h` in that order; `pos[i]` is row `i`'s place.
    #[inline(always)]
    fn order_rows(&mut self, m: usize) {
        let k = self.k;
        for i in 0..m {
            let mut key = lanes!(l => self.a[i][l].abs());
            for jc in 1..=k {
                let x = self.a[jc * m + i];
                key = lanes!(l => key[l].max(x[l].abs()));
            }
            self.key[i] = key;
        }
        // The counts as floating-point numbers (exact), by whole-vector masked additions.
        for i in 0..m {
            let key = self.key[i];
            let mut before = [T::ZERO; L];
            for t in &self.key[..i] {
                before = count_ge(before, *t, key);
            }
            for t in &self.key[i + 1..m] {
                before = count_gt(before, *t, key);
            }
            // A place is below m (it counts other rows); a lane with NaN sizes may give two
            // rows one place, harmlessly (it is handed back or flagged). Stored as the
            // entry's index among the column's `m·L`.
            self.pos[i] = places(before, m);
        }
        if scatter_rows(&self.a, &mut self.h, &self.pos, m, k) {
            return;
        }
        for jc in 0..=k {
            let a = self.a[jc * m..(jc + 1) * m].as_flattened();
            let h = self.h[jc * m..(jc + 1) * m].as_flattened_mut();
            for (i, p) in self.pos[..m].iter().enumerate() {
                for l in 0..L {
                    h[p[l] as usize] = a[i * L + l];
                }
            }
        }
    }

    /// Householder QR of the ordered `A` in `h` (`Reflect::householder_qr`); the lanes
    /// whose column norm would leave the plain path (or be zero) are returned, to hand back.
    #[inline(always)]
    fn householder_qr(&mut self, m: usize) -> Mask<L> {
        let k = self.k;
        let mut handback = Mask(0);
        for j in 0..=k {
            let (done, rest) = self.h.split_at_mut((j + 1) * m);
            let col = &mut done[j * m..];
            let ss: [T; L] = dot(m - j, &col[j..], &col[j..]);
            handback = handback | !in_range(ss);
            let nx = sqrt(ss);
            let x0 = col[j];
            let alpha: [T; L] = lanes!(l => if x0[l] >= T::ZERO { -nx[l] } else { nx[l] });
            col[j] = lanes!(l => x0[l] - alpha[l]);
            let beta = div([T::ONE; L], lanes!(l => nx[l] * (nx[l] + x0[l].abs())));
            self.beta[j] = beta;
            self.rdiag[j] = alpha;
            let hv = &col[j..m];
            for other in rest.chunks_exact_mut(m).take(k - j) {
                let d: [T; L] = dot(m - j, hv, &other[j..]);
                let s: [T; L] = lanes!(l => beta[l] * d[l]);
                for (o, x) in other[j..m].iter_mut().zip(hv) {
                    *o = msub(*o, s, *x);
                }
            }
        }
        handback
    }

    /// `q = Q e_k` into `w`, built back to front, then returned to each lane's original row
    /// order (`Reflect::build_q`).
    #[inline(always)]
    fn build_q(&mut self, m: usize) {
        let k = self.k;
        for x in self.key.iter_mut() {
            *x = [T::ZERO; L];
        }
        self.key[k] = [T::ONE; L];
        let w = &mut self.key[..m];
        for j in (0..=k).rev() {
            let hv = &self.h[j * m + j..(j + 1) * m];
            let d: [T; L] = dot(m - j, hv, &w[j..]);
            let s: [T; L] = lanes!(l => self.beta[j][l] * d[l]);
            for (x, y) in w[j..].iter_mut().zip(hv) {
                *x = msub(*x, s, *y);
            }
        }
        let w = w.as_flattened();
        for (q, p) in self.w[..m].iter_mut().zip(&self.pos[..m]) {
            for l in 0..L {
                q[l] = w[p[l] as usize];
            }
        }
    }

    /// Write impacts `j..j + L` of the chunk: a solved impact's results scaled back, or a
    /// flagged one (`v` unchanged, everything else zero), as `Row::finish` and
    /// `Row::store`; returns the statuses written. The lanes handed back get values the
    /// per-impact path then writes over.
    #[inline(always)]
    fn store(
        &mut self,
        m: usize,
        res: &DenseResults<T, L>,
        down: &[T; L],
        ch: &mut Chunk<'_, T>,
        j: usize,
    ) -> [u8; L] {
        let k = self.k;
        let zero = T::ZERO;
        let mut ok: [bool; L] = lanes!(l => res.status[l] == Status::Ok as u8);
        for ((vp, dv), v) in self.vp[..m]
            .iter_mut()
            .zip(&mut self.dv[..m])
            .zip(&self.vin[..m])
        {
            for l in 0..L {
                let d = dv[l] * down[l];
                vp[l] = if ok[l] { v[l] + d } else { v[l] };
                dv[l] = if ok[l] { d } else { zero };
            }
        }
        // A solved lane with a result beyond the largest finite number is flagged
        // `Overflow` instead (`Row::finish`'s test; `v⁺` finite implies `Δv` finite).
        let scalars = [res.mu, res.energy_error, res.cond];
        let fits = all_finite(&self.vp[..m]) & all_finite(&self.lam[..k]) & all_finite(&scalars);
        let over = ok.mask() & !fits;
        let mut status = res.status;
        if over.any() {
            status = Flags::<T, L>::of(status)
                .set(over, Status::Overflow as u8)
                .0;
            for l in 0..L {
                if over.get(l) {
                    ok[l] = false;
                    for i in 0..m {
                        (self.vp[i][l], self.dv[i][l]) = (self.vin[i][l], zero);
                    }
                }
            }
        }
        let pick = |x: &[T; L]| lanes!(l => if ok[l] { x[l] } else { zero });
        for x in self.lam[..k].iter_mut() {
            *x = pick(x);
        }
        let out = BlockResults {
            v: &self.vp[..m],
            dv: &self.dv[..m],
            lam: &self.lam[..k],
            mu: &pick(&res.mu),
            status: &status,
            energy_error: &pick(&res.energy_error),
            cond: &pick(&res.cond),
        };
        ch.store_block(j, m, &out, false);
        status
    }
}

/// `x ← L⁻ᵀ b` lane by lane (`linalg::solve_lower_t`, out of place: its first step reads
/// `b`, so that `b` is not copied into `x` first). `m ≥ 1`.
#[inline(always)]
fn solve_lower_t_into<T: Real, const L: usize>(
    f: &[[T; L]],
    ld: usize,
    dinv: &[[T; L]],
    m: usize,
    b: &[[T; L]],
    x: &mut [[T; L]],
) {
    let p = m - 1;
    let xp = mul(b[p], dinv[p]);
    x[p] = xp;
    for i in 0..p {
        x[i] = msub(b[i], xp, f[i * ld + p]);
    }
    for p in (0..m - 1).rev() {
        let xp = mul(x[p], dinv[p]);
        x[p] = xp;
        for i in 0..p {
            x[i] = msub(x[i], xp, f[i * ld + p]);
        }
    }
}

/// `y ← L x` lane by lane, column by column (`linalg::mul_lower`).
#[inline(always)]
fn mul_lower<T: Real, const L: usize>(
    f: &[[T; L]],
    ld: usize,
    m: usize,
    x: &[[T; L]],
    y: &mut [[T; L]],
) {
    for yi in y[..m].iter_mut() {
        *yi = [T::ZERO; L];
    }
    for p in 0..m {
        let xp = x[p];
        for (yi, c) in y[p..m].iter_mut().zip(&f[p * ld + p..p * ld + m]) {
            *yi = madd(*yi, *c, xp);
        }
    }
}
