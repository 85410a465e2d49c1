//! The broadcast path: `M`, `G` and `n` shared by the whole batch (NumPy broadcasting), only
//! `v` (and perhaps `e`) per impact. The geometry is factored once; each impact is then the
//! rank-one update of [`Reflect::apply`] — the same arithmetic as for an impact with its own
//! `M`, `G`, `n`, so sharing changes the time, not the bits.

use crate::api::{Operand, Status};
use crate::kernels::formulas::{energy_error, load, reflection_size};
use crate::kernels::{BlockResults, Chunk};
use crate::scalar::loaded::{Applied, Loaded, Scaling};
use crate::scalar::real::{needs_escalation, Real};
use crate::scalar::reflect::Reflect;
use crate::simd::dots::{by_fours, dot, dot2, dot3};
use crate::simd::isa::vectorize;
use crate::simd::lanes::{
    abs, add, all_finite, div, eq, gt, lanes, madd, mul, neg, sqrt, sub, with_dim, Dim, Flags,
    IntoMask, Lanes, Mask, HANDBACK,
};
use crate::simd::scaling::scale_into;

/// The shared geometry, in the loaded (scaled) units of `M`, `G`, `n`.
pub struct Shared<C> {
    x: Loaded<C>,
    refl: Reflect<C>,
    /// `Err`: every impact gets this status (unless its own `v` is not finite).
    geometry: Result<(), Status>,
}

impl<C: Real> Shared<C> {
    /// Factor the shared operands once.
    pub fn new<S: Real>(
        m: usize,
        k: usize,
        dense: bool,
        mass: &[S],
        g: Option<&[S]>,
        n: &[S],
    ) -> Self {
        let mut x = Loaded::<C>::new(m, k, dense);
        let zero = vec![S::ZERO; m];
        let mut refl = Reflect::new(m, k);
        let geometry = x
            .load(&zero, n, mass, g, S::ONE)
            .and_then(|()| refl.geometry(&mut x));
        Self { x, refl, geometry }
    }

    /// Solve one impact: `local` receives the scaled `v` and, on `Ok`, the results in
    /// `local.out`; returns the status and the exponents to scale back with.
    #[inline]
    pub fn solve<S: Real>(&self, v: &[S], e: S, tol: C, local: &mut Loaded<C>) -> Status {
        // The per-impact path's precedence: not finite, lost digits (of `v` or the shared
        // operands), then the geometry's statuses.
        match (
            local.load_v(v).and(Scaling::of_restitution(e)),
            self.geometry,
        ) {
            (Scaling::NotFinite, _) | (_, Err(Status::NonFinite)) => return Status::NonFinite,
            (Scaling::Inexact, _) => return Status::Underflow,
            (_, Err(s)) => return s,
            (Scaling::Exact, Ok(())) => {}
        }
        local.e = C::from_f64(e.to_f64());
        local.sn = self.x.sn;
        local.sm = self.x.sm;
        local.sg.copy_from_slice(&self.x.sg);
        let mut out = std::mem::replace(&mut local.out, Applied::new(0, 0));
        let status = self
            .refl
            .apply::<S>(&self.x.view(), &local.v, local.e, tol, &mut out);
        local.out = out;
        status
    }
}

/// The broadcast path batch-major ([`crate::simd::lanes`]): `L` velocities against the shared
/// geometry at a time. Each lane runs exactly the scalar operations of [`Shared::solve`]
/// (the power-of-two load of `v`, [`Reflect::apply`]) and of the scaling back
/// (`driver::row::Row::finish`), so an impact gets the same bits in a block as alone. A lane
/// whose scaling needs more than one exact multiply (`|exponent| ≥ MAX_EXP`: velocities
/// near the ends of the range) is marked [`HANDBACK`] for the per-impact path.
pub(crate) struct BroadcastBlock<T, const L: usize> {
    /// `v` as given, and scaled by `2^sv` per lane.
    vin: Lanes<T, L>,
    v: Lanes<T, L>,
    /// `Lᵀv` (dense `M`).
    u: Lanes<T, L>,
    lam: Lanes<T, L>,
    dv: Lanes<T, L>,
    vp: Lanes<T, L>,
}

impl<T: Real, const L: usize> BroadcastBlock<T, L> {
    pub fn new(m: usize, k: usize) -> Self {
        Self {
            vin: Lanes::new(m),
            v: Lanes::new(m),
            u: Lanes::new(m),
            lam: Lanes::new(k),
            dv: Lanes::new(m),
            vp: Lanes::new(m),
        }
    }
}

impl<T: Real> Shared<T> {
    /// Whether [`Shared::run`] applies: the geometry is sound, and (`auto`) no impact will
    /// need solving again in twice the precision (the condition estimate is shared).
    pub(crate) fn blocks(&self, auto: bool) -> bool {
        self.geometry.is_ok() && !(auto && self.escalates())
    }

    /// Whether `Method::Auto` solves this geometry's impacts again in twice the precision
    /// ([`needs_escalation`] on the shared condition estimate).
    pub(crate) fn escalates(&self) -> bool {
        self.geometry.is_ok() && needs_escalation(self.refl.shared().cond)
    }

    /// Solve the chunk's whole blocks of `L` impacts, from its first, and write them to the
    /// chunk, but for the impacts the blocks hand back ([`HANDBACK`]), which `one(ch, j)`
    /// solves; returns where the blocks end (the chunk's tail, of fewer than `L` impacts, is
    /// the caller's). One call per chunk: the dispatch on `m` and the calls into the level's
    /// code are not paid per block.
    pub(crate) fn run_chunk<const L: usize>(
        &self,
        block: &mut BroadcastBlock<T, L>,
        v: &Operand<'_, T>,
        restitution: &Operand<'_, T>,
        ch: &mut Chunk<'_, T>,
        tol: T,
        one: &mut impl FnMut(&mut Chunk<'_, T>, usize),
    ) -> usize {
        with_dim!(T, L; self.x.m, d => self.run_chunk_in(d, block, v, restitution, ch, tol, one))
    }

    #[inline(never)]
    #[allow(clippy::too_many_arguments)]
    fn run_chunk_in<D: Dim, const L: usize>(
        &self,
        d: D,
        b: &mut BroadcastBlock<T, L>,
        v: &Operand<'_, T>,
        restitution: &Operand<'_, T>,
        ch: &mut Chunk<'_, T>,
        tol: T,
        one: &mut impl FnMut(&mut Chunk<'_, T>, usize),
    ) -> usize {
        vectorize::<T, L, _>(
            #[inline(always)]
            || {
                let mut j = 0;
                while j + L <= ch.len {
                    let status = self.block(d, b, v, restitution, ch, j, tol);
                    for (l, &s) in status.iter().enumerate() {
                        if s == HANDBACK {
                            one(ch, j + l);
                        }
                    }
                    j += L;
                }
                j
            },
        )
    }

    /// Solve impacts `ch.start + j ..` `+ L` and write them to the chunk, but for those
    /// whose status (returned, `Status` as `u8`) is [`HANDBACK`].
    #[inline(always)]
    #[allow(clippy::too_many_arguments, clippy::eq_op)]
    fn block<D: Dim, const L: usize>(
        &self,
        d: D,
        b: &mut BroadcastBlock<T, L>,
        v: &Operand<'_, T>,
        restitution: &Operand<'_, T>,
        ch: &mut Chunk<'_, T>,
        j: usize,
        tol: T,
    ) -> [u8; L] {
        let (m, k) = (d.m(), self.x.k);
        let x = &self.x;
        let geo = self.refl.shared();
        let start = ch.start + j;
        ch.write_ahead(j, L, m, k);
        // `Loaded::load_v`: v scaled so that its largest entry is in [1, 2).
        let e: [T; L] = lanes!(l => restitution.row(start + l)[0]);
        load(m, v, start, &mut b.vin);
        let scaled = scale_into(&b.vin[..m], &mut b.v[..m]);
        let sv = scaled.e;
        let finite = scaled.finite.mask() & eq(sub(e, e), [T::ZERO; L]);
        let vs = &b.v[..m];
        // `Reflect::admissible`: 2T = |Lᵀv|² (or vᵀMv), |G_j v| against ‖L⁻¹G_jᵀ‖ ‖Lᵀv‖.
        let uu: [T; L] = if x.dense {
            // `Lᵀv` first, then the sum of its squares in order: the sum's accumulator
            // stays in a register (inside the loop of dots it went through memory).
            let u = &mut b.u[..m];
            for (i, ui) in u.iter_mut().enumerate() {
                let col = &geo.l[i * geo.ld + i..i * geo.ld + m];
                *ui = dot(m - i, col, &vs[i..]);
            }
            u.iter().fold([T::ZERO; L], |s, &ui| madd(s, ui, ui))
        } else {
            dot3(m, &x.mass[..m], vs, vs)
        };
        let mut inadmissible = Mask(0);
        let mut cgv = [T::ZERO; L];
        if k > 0 {
            let unorm = sqrt(uu);
            for t in 0..k {
                let gv: [T; L] = dot(m, &x.g[t * m..(t + 1) * m], vs);
                inadmissible = inadmissible | gt(abs(gv), mul([tol * geo.cn[t]; L], unorm));
                cgv = madd(cgv, [geo.c[t]; L], gv);
            }
        }
        let nv: [T; L] = dot2(m, &x.n[..m], vs);
        let (dir, mdir) = (&geo.dir[..m], &geo.mdir[..m]);
        let (a_r, gamma, beta_r, a1_r) = if k == 0 {
            (nv, [T::ONE; L], [T::ZERO; L], nv)
        } else {
            let mv: [T; L] = dot(m, mdir, vs);
            let a1_r = add(mv, cgv);
            let uur = mul(uu, [geo.r2; L]);
            let (a, g, b) = reflection_size(&a1_r, &nv, &uur);
            (a, g, mul(b, [geo.r2; L]), a1_r)
        };
        let mu = div(mul(add([T::ONE; L], e), a_r), [geo.r2; L]);
        // `Row::finish`: back to the input's units, each by one exact multiply.
        let lim = T::MAX_EXP;
        let smu: [i32; L] = lanes!(l => x.sn - x.sm - sv[l]);
        let exact: [bool; L] =
            lanes!(l => scaled.exact[l] & (sv[l].abs() < lim) & (smu[l].abs() < lim));
        let down: [T; L] = lanes!(l => T::pow2((-sv[l]).clamp(-lim, lim)));
        let exact = lam_out(&x.sg, x.sm, &geo.c[..k], &mu, &sv, exact, &mut b.lam);
        let mu_out: [T; L] = lanes!(l => mu[l] * T::pow2(smu[l].clamp(-lim, lim)));
        // The first that applies of: not finite, not one exact multiply (handed back),
        // inadmissible, separating; else solved (lowest precedence first).
        let status = Flags::<T, L>::new(Status::Ok)
            .set(!gt([T::ZERO; L], nv), Status::Separating as u8)
            .set(inadmissible, Status::Inadmissible as u8)
            .set(!exact.mask(), HANDBACK)
            .set(!finite, Status::NonFinite as u8)
            .0;
        // The jump (`Reflect::apply` in the loaded units, then `Row::finish`) for every
        // lane: `Δv_s = −μ (γ W n + β v_s)`, out `Δv = 2^-sv Δv_s` and `v⁺ = v + Δv`, with
        // `Σ (v_s⁺ + v_s)ᵢ (γ M W n)ᵢ` (accumulator `i mod 4`) for the energy.
        let (vin, dv, vp) = (&b.vin[..m], &mut b.dv[..m], &mut b.vp[..m]);
        // The two forms of the jump compiled apart (one test per block, not per entry).
        let acc = if k > 0 {
            jump::<T, D, L, true>(d, vin, vs, dir, mdir, &mu, &gamma, &beta_r, &down, dv, vp)
        } else {
            jump::<T, D, L, false>(d, vin, vs, dir, mdir, &mu, &gamma, &beta_r, &down, dv, vp)
        };
        let mut en = energy_error(acc, mu, gamma, beta_r, a1_r, uu, e, nv);
        let (mut mu_out, mut cond) = (mu_out, [geo.cond; L]);
        // A solved lane with a result beyond the largest finite number is flagged
        // `Overflow` (`Row::finish`'s test; `v⁺` finite implies `Δv` finite).
        let fits = all_finite(vp) & all_finite(&b.lam[..k]) & all_finite(&[mu_out, en]);
        let solved = Flags::<T, L>::of(status).is(Status::Ok as u8);
        let status = Flags::<T, L>::of(status)
            .set(solved & !fits, Status::Overflow as u8)
            .0;
        // Flagged lanes (rare): `v` unchanged, everything else zero.
        let zero = T::ZERO;
        let ok = Flags::<T, L>::of(status).is(Status::Ok as u8);
        for l in 0..L {
            if !ok.all() && !ok.get(l) {
                for i in 0..m {
                    (vp[i][l], dv[i][l]) = (vin[i][l], zero);
                }
                for lam in b.lam.iter_mut() {
                    lam[l] = zero;
                }
                (mu_out[l], en[l], cond[l]) = (zero, zero, zero);
            }
        }
        let out = BlockResults {
            v: vp,
            dv,
            lam: &b.lam[..k],
            mu: &mu_out,
            status: &status,
            energy_error: &en,
            cond: &cond,
        };
        ch.store_block(j, m, &out, false);
        status
    }
}

/// The jump of [`BroadcastBlock`]: `Δv_s = −μ (γ W n + β v_s)` (no `β v_s` without bilateral rows:
/// `ROWS` false), out `Δv = 2^-sv Δv_s` into `dv` and
/// `v⁺ = v + Δv` into `vp`; returns `Σ (v_s⁺ + v_s)ᵢ (γ M W n)ᵢ` (accumulator `i mod 4`).
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn jump<T: Real, D: Dim, const L: usize, const ROWS: bool>(
    d: D,
    vin: &[[T; L]],
    vs: &[[T; L]],
    dir: &[T],
    mdir: &[T],
    mu: &[T; L],
    gamma: &[T; L],
    beta_r: &[T; L],
    down: &[T; L],
    dv: &mut [[T; L]],
    vp: &mut [[T; L]],
) -> [T; L] {
    vectorize::<T, L, _>(
        #[inline(always)]
        || {
            let m = d.m();
            let (vin, vs, dir, mdir) = (&vin[..m], &vs[..m], &dir[..m], &mdir[..m]);
            let (dv, vp) = (&mut dv[..m], &mut vp[..m]);
            let minus_mu = neg(*mu);
            by_fours!(m, |s, i| {
                let gw = mul(*gamma, [dir[i]; L]);
                let d = mul(minus_mu, if ROWS { madd(gw, *beta_r, vs[i]) } else { gw });
                let p = add(vs[i], d);
                *s = madd(*s, add(p, vs[i]), mul(*gamma, [mdir[i]; L]));
                let dvo = mul(d, *down);
                dv[i] = dvo;
                vp[i] = add(vin[i], dvo);
            })
        },
    )
}

/// `λ_t = (−μ c_t) 2^(sg_t − sm − sv)` (`Row::finish`'s scaling back) into `lam`; returns
/// `exact` and-ed with whether each exponent is below `MAX_EXP` (one exact multiply).
/// Not inlined: alone, LLVM vectorises its integer exponent arithmetic across the lanes.
#[inline(never)]
fn lam_out<T: Real, const L: usize>(
    sg: &[i32],
    sm: i32,
    c: &[T],
    mu: &[T; L],
    sv: &[i32; L],
    mut exact: [bool; L],
    lam: &mut [[T; L]],
) -> [bool; L] {
    vectorize::<T, L, _>(
        #[inline(always)]
        || {
            let lim = T::MAX_EXP;
            for ((lam, &sg), &c) in lam.iter_mut().zip(sg).zip(c) {
                for l in 0..L {
                    let s = sg - sm - sv[l];
                    exact[l] &= s.abs() < lim;
                    lam[l] = (-mu[l] * c) * T::pow2(s.clamp(-lim, lim));
                }
            }
            exact
        },
    )
}
