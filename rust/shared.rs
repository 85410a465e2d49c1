//! The broadcast path: `M`, `G` and `n` shared by the whole batch (NumPy broadcasting), only
//! `v` (and perhaps `e`) per impact. The geometry is factored once; each impact is then the
//! rank-one update of [`Reflect::apply`] — the same arithmetic as for an impact with its own
//! `M`, `G`, `n`, so sharing changes the time, not the bits.

use crate::batch::Chunk;
use crate::lanes::{
    div, dot, dot2, dot3, lanes, load, reflection_size, sqrt, with_dim, Dim, HANDBACK,
};
use crate::local::Local;
use crate::real::Real;
use crate::reflect::{energy_change, Applied, Reflect};
use crate::scene::Operand;
use crate::status::Status;

/// The shared geometry, in the loaded (scaled) units of `M`, `G`, `n`.
pub struct Shared<C> {
    x: Local<C>,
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
        let mut x = Local::<C>::new(m, k, dense);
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
    pub fn solve<S: Real>(&self, v: &[S], e: S, tol: C, local: &mut Local<C>) -> Status {
        if !local.load_v(v) || !e.is_finite() {
            return Status::NonFinite;
        }
        if let Err(s) = self.geometry {
            return s;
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

/// The broadcast path batch-major ([`crate::lanes`]): `L` velocities against the shared
/// geometry at a time. Each lane runs exactly the scalar operations of [`Shared::solve`]
/// (the power-of-two load of `v`, [`Reflect::apply`]) and of the scaling back
/// (`batch::Row::finish`), so an impact gets the same bits in a block as alone. A lane
/// whose scaling needs more than one exact multiply (`|exponent| ≥ MAX_EXP`: velocities
/// near the ends of the range) is marked [`HANDBACK`] for the per-impact path.
pub(crate) struct Block<T, const L: usize> {
    /// `v` as given, and scaled by `2^sv` per lane.
    vin: Vec<[T; L]>,
    v: Vec<[T; L]>,
    lam: Vec<[T; L]>,
    /// Where `Δv` goes when it is not asked for.
    dv: Vec<T>,
}

impl<T: Real, const L: usize> Block<T, L> {
    pub fn new(m: usize, k: usize) -> Self {
        Self {
            vin: vec![[T::ZERO; L]; m],
            v: vec![[T::ZERO; L]; m],
            lam: vec![[T::ZERO; L]; k],
            dv: vec![T::ZERO; m],
        }
    }
}

impl<T: Real> Shared<T> {
    /// Whether [`Shared::run`] applies: the geometry is sound, and (`auto`) no impact will
    /// need solving again in twice the precision (the condition estimate is shared).
    pub(crate) fn blocks(&self, auto: bool) -> bool {
        self.geometry.is_ok() && !(auto && self.refl.shared().cond * T::EPSILON.sqrt() > T::ONE)
    }

    /// Solve impacts `ch.start + j ..` `+ L` and write them to the chunk, but for those
    /// whose status (returned, `Status` as `u8`) is [`HANDBACK`].
    pub(crate) fn run<const L: usize>(
        &self,
        block: &mut Block<T, L>,
        v: &Operand<'_, T>,
        restitution: &Operand<'_, T>,
        ch: &mut Chunk<'_, T>,
        j: usize,
        tol: T,
    ) -> [u8; L] {
        with_dim!(self.x.m, d => self.run_in(d, block, v, restitution, ch, j, tol))
    }

    #[inline(never)]
    #[allow(clippy::too_many_arguments, clippy::eq_op)]
    fn run_in<D: Dim, const L: usize>(
        &self,
        d: D,
        b: &mut Block<T, L>,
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
        // `Local::load_v`: v scaled so that its largest entry is in [1, 2).
        let mut mx = [T::ZERO; L];
        let mut probe = [T::ZERO; L];
        let e: [T; L] = lanes!(l => restitution.row(start + l)[0]);
        load(m, v, start, &mut b.vin);
        for vi in &b.vin[..m] {
            for l in 0..L {
                probe[l] += vi[l] - vi[l];
                mx[l] = mx[l].max(vi[l].abs());
            }
        }
        let finite: [bool; L] = lanes!(l => probe[l] == T::ZERO && e[l].is_finite());
        let sv: [i32; L] = lanes!(l => if mx[l] == T::ZERO || !(probe[l] == T::ZERO) {
            0
        } else {
            -mx[l].exponent()
        });
        let up: [T; L] = lanes!(l => T::pow2(sv[l].clamp(-T::MAX_EXP, T::MAX_EXP)));
        for (vs, vi) in b.v[..m].iter_mut().zip(&b.vin[..m]) {
            for l in 0..L {
                vs[l] = vi[l] * up[l];
            }
        }
        let vs = &b.v[..m];
        // `Reflect::admissible`: 2T = |Lᵀv|² (or vᵀMv), |G_j v| against ‖L⁻¹G_jᵀ‖ ‖Lᵀv‖.
        let uu: [T; L] = if x.dense {
            let mut s = [T::ZERO; L];
            for i in 0..m {
                let col = &geo.l[i * geo.ld + i..i * geo.ld + m];
                let ui: [T; L] = dot(m - i, col, &vs[i..]);
                for l in 0..L {
                    s[l] += ui[l] * ui[l];
                }
            }
            s
        } else {
            dot3(m, &x.mass[..m], vs, vs)
        };
        let mut inadmissible = [false; L];
        let mut cgv = [T::ZERO; L];
        if k > 0 {
            let unorm = sqrt(&uu);
            for t in 0..k {
                let gv: [T; L] = dot(m, &x.g[t * m..(t + 1) * m], vs);
                for l in 0..L {
                    inadmissible[l] |= gv[l].abs() > tol * geo.cn[t] * unorm[l];
                    cgv[l] += geo.c[t] * gv[l];
                }
            }
        }
        let nv: [T; L] = dot2(m, &x.n[..m], vs);
        let (dir, mdir) = (&geo.dir[..m], &geo.mdir[..m]);
        let (a_r, gamma, beta_r, a1_r) = if k == 0 {
            (nv, [T::ONE; L], [T::ZERO; L], nv)
        } else {
            let mv: [T; L] = dot(m, mdir, vs);
            let a1_r: [T; L] = lanes!(l => mv[l] + cgv[l]);
            let uur: [T; L] = lanes!(l => uu[l] * geo.r2);
            let (a, g, b) = reflection_size(&a1_r, &nv, &uur);
            (a, g, lanes!(l => b[l] * geo.r2), a1_r)
        };
        let mu = div(&lanes!(l => (T::ONE + e[l]) * a_r[l]), &[geo.r2; L]);
        // `Row::finish`: back to the input's units, each by one exact multiply.
        let lim = T::MAX_EXP;
        let smu: [i32; L] = lanes!(l => x.sn - x.sm - sv[l]);
        let mut exact: [bool; L] = lanes!(l => sv[l].abs() < lim && smu[l].abs() < lim);
        let down: [T; L] = lanes!(l => T::pow2((-sv[l]).clamp(-lim, lim)));
        for (t, lam) in b.lam.iter_mut().enumerate() {
            for l in 0..L {
                let s = x.sg[t] - x.sm - sv[l];
                exact[l] &= s.abs() < lim;
                lam[l] = (-mu[l] * geo.c[t]) * T::pow2(s.clamp(-lim, lim));
            }
        }
        let mu_out: [T; L] = lanes!(l => mu[l] * T::pow2(smu[l].clamp(-lim, lim)));
        let status: [u8; L] = lanes!(l => if !finite[l] {
            Status::NonFinite as u8
        } else if !exact[l] {
            HANDBACK
        } else if inadmissible[l] {
            Status::Inadmissible as u8
        } else if !(nv[l] < T::ZERO) {
            Status::Separating as u8
        } else {
            Status::Ok as u8
        });
        // The jump itself on each impact's own rows (contiguous), straight into the chunk.
        let zero = T::ZERO;
        let Chunk {
            v: v_out,
            dv: dv_out,
            mu: mu_o,
            lam: lam_o,
            status: status_o,
            energy_error: en_o,
            cond: cond_o,
            ..
        } = ch;
        for l in 0..L {
            let st = status[l];
            if st == HANDBACK {
                continue;
            }
            let r = j + l;
            let row = r * m..(r + 1) * m;
            let vin = &v.row(start + l)[..m];
            let ok = st == Status::Ok as u8;
            status_o[r] = st;
            if !ok {
                v_out[row.clone()].copy_from_slice(vin);
                if !dv_out.is_empty() {
                    dv_out[row].fill(zero);
                }
                if let Some(x) = lam_o.get_mut(r * k..(r + 1) * k) {
                    x.fill(zero);
                }
                mu_o[r] = zero;
                if let Some(x) = en_o.get_mut(r) {
                    *x = zero;
                }
                if let Some(x) = cond_o.get_mut(r) {
                    *x = zero;
                }
                continue;
            }
            let dvrow = if dv_out.is_empty() {
                &mut b.dv[..m]
            } else {
                &mut dv_out[row.clone()]
            };
            let jump = Jump {
                up: up[l],
                mu: mu[l],
                gamma: gamma[l],
                beta_r: beta_r[l],
                down: down[l],
            };
            let acc = jump.row(vin, dir, mdir, &mut v_out[row], dvrow);
            if !lam_o.is_empty() {
                for t in 0..k {
                    lam_o[r * k + t] = b.lam[t][l];
                }
            }
            mu_o[r] = mu_out[l];
            if !en_o.is_empty() {
                en_o[r] =
                    energy_change(acc, mu[l], gamma[l], beta_r[l], a1_r[l], uu[l], e[l], nv[l])
                        / uu[l];
            }
            if !cond_o.is_empty() {
                cond_o[r] = geo.cond;
            }
        }
        status
    }
}

/// One impact's jump (`Reflect::apply` in the loaded units, then `Row::finish`), on its
/// row as given: `v_s = 2^sv v`, `Δv_s = −μ (γ W n + β v_s)`, out `Δv = 2^-sv Δv_s` and
/// `v⁺ = v + Δv`; returns `Σ (v_s⁺ + v_s)ᵢ (γ M W n)ᵢ` (accumulator `i mod 4`, the energy).
struct Jump<T> {
    up: T,
    mu: T,
    gamma: T,
    beta_r: T,
    down: T,
}

impl<T: Real> Jump<T> {
    #[inline(always)]
    fn row(&self, vin: &[T], dir: &[T], mdir: &[T], vout: &mut [T], dvout: &mut [T]) -> T {
        let m = vin.len();
        let (dir, mdir, vout, dvout) = (&dir[..m], &mdir[..m], &mut vout[..m], &mut dvout[..m]);
        let mut acc = [T::ZERO; 4];
        let mut t0 = 0;
        while t0 < m {
            for (q, s) in acc.iter_mut().enumerate() {
                let t = t0 + q;
                if t < m {
                    let vs = vin[t] * self.up;
                    let d = -self.mu * (self.gamma * dir[t] + self.beta_r * vs);
                    let p = vs + d;
                    *s += (p + vs) * (self.gamma * mdir[t]);
                    let dvo = d * self.down;
                    dvout[t] = dvo;
                    vout[t] = vin[t] + dvo;
                }
            }
            t0 += 4;
        }
        (acc[0] + acc[1]) + (acc[2] + acc[3])
    }
}
