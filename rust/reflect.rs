//! The paper's geometry (§5) as the solver: in the coordinates `u = Lᵀv` (`M = LLᵀ`) the
//! kinetic energy is `½|u|²`, the impact is a reflection of `u` in the plane orthogonal to
//! the normal projected off the bilateral rows, and "the angle of incidence equals the angle
//! of reflection".
//!
//! Householder QR of `A = [L⁻¹Gᵀ | L⁻¹n]` gives `q` (last column of `Q`) and `r = R[k,k]`:
//! `nᵀWn = r²`, `W n = L⁻ᵀ r q`. The first k columns of `R` are the Cholesky factor of
//! `GM⁻¹Gᵀ` (eq. 2.3) obtained without forming it, so none of its squared condition number
//! is paid. The rows of `A` are ordered by decreasing size first (Powell & Reid), which
//! keeps large mass ratios harmless.

use crate::linalg::{cholesky, is_symmetric, mul_lower_t, norm2, solve_lower, solve_lower_t};
use crate::local::Local;
use crate::real::{dot, dot2, Real};
use crate::status::Status;

/// Per-worker scratch space for the reflection kernel.
#[derive(Clone, Debug)]
pub struct Reflect<C> {
    m: usize,
    k: usize,
    /// `L` (dense, row-major lower) or `sqrt(mass)` (diagonal).
    l: Vec<C>,
    /// `A` column-major, (k+1) columns of m; overwritten by the Householder vectors and R.
    a: Vec<C>,
    /// Column norms of `A` before the factorisation.
    cn: Vec<C>,
    /// Householder scalars and the diagonal of R.
    beta: Vec<C>,
    rdiag: Vec<C>,
    /// Row order (Powell–Reid): position `p` of the factorised matrix holds row `perm[p]`.
    perm: Vec<usize>,
    rowkey: Vec<C>,
    /// `u = Lᵀ v`, and scratch vectors.
    u: Vec<C>,
    w: Vec<C>,
    /// `q` in the original coordinate order.
    pub q: Vec<C>,
    /// `r = R[k,k]` (signed) after [`Reflect::geometry`].
    pub r: C,
}

/// How far the returned result can be trusted is judged from the factorisation itself.
#[inline]
fn rank_tol<C: Real>() -> C {
    C::from_f64(64.0) * C::EPSILON
}

impl<C: Real> Reflect<C> {
    pub fn new(m: usize, k: usize) -> Self {
        Self {
            m,
            k,
            l: vec![C::ZERO; m * m],
            a: vec![C::ZERO; (k + 1) * m],
            cn: vec![C::ZERO; k + 1],
            beta: vec![C::ZERO; k + 1],
            rdiag: vec![C::ZERO; k + 1],
            perm: (0..m).collect(),
            rowkey: vec![C::ZERO; m],
            u: vec![C::ZERO; m],
            w: vec![C::ZERO; m],
            q: vec![C::ZERO; m],
            r: C::ZERO,
        }
    }

    /// The metric factor `L` of the loaded (scaled) masses; `BadMass` if not SPD.
    fn metric(&mut self, x: &Local<C>) -> Result<(), Status> {
        let m = self.m;
        if x.dense {
            if !is_symmetric(&x.mass, m, C::EPSILON.sqrt()) {
                return Err(Status::BadMass);
            }
            self.l.copy_from_slice(&x.mass);
            if !cholesky(&mut self.l, m, rank_tol::<C>()) {
                return Err(Status::BadMass);
            }
        } else {
            for i in 0..m {
                let mi = x.mass[i];
                if !(mi > C::ZERO) {
                    return Err(Status::BadMass);
                }
                self.l[i] = mi.sqrt();
            }
        }
        Ok(())
    }

    /// `y ← L⁻¹ y`.
    #[inline]
    fn metric_solve(&self, dense: bool, y: &mut [C]) {
        if dense {
            solve_lower(&self.l, self.m, y);
        } else {
            for (yi, di) in y.iter_mut().zip(&self.l[..self.m]) {
                *yi /= *di;
            }
        }
    }

    /// `y ← L⁻ᵀ y`.
    #[inline]
    fn metric_solve_t(&self, dense: bool, y: &mut [C]) {
        if dense {
            solve_lower_t(&self.l, self.m, y);
        } else {
            for (yi, di) in y.iter_mut().zip(&self.l[..self.m]) {
                *yi /= *di;
            }
        }
    }

    /// Metric transform and ordered Householder QR of `[L⁻¹Gᵀ | L⁻¹n]`; leaves `q`, `r`.
    /// The columns are rescaled by powers of two (recorded in `x.sg`, `x.sn`, with `x.g` and
    /// `x.n` rescaled to match) so that their norms cannot overflow.
    pub fn geometry(&mut self, x: &mut Local<C>) -> Result<(), Status> {
        let (m, k) = (self.m, self.k);
        self.metric(x)?;
        // Columns of A: L⁻¹ G_jᵀ, then L⁻¹ n.
        for j in 0..=k {
            let col = &mut self.a[j * m..(j + 1) * m];
            if j < k {
                col.copy_from_slice(&x.g[j * m..(j + 1) * m]);
            } else {
                col.copy_from_slice(&x.n);
            }
        }
        for j in 0..=k {
            let mut col = std::mem::take(&mut self.a);
            self.metric_solve(x.dense, &mut col[j * m..(j + 1) * m]);
            self.a = col;
            let col = &mut self.a[j * m..(j + 1) * m];
            let mut mx = C::ZERO;
            for c in col.iter() {
                mx = mx.max(c.abs());
            }
            if mx > C::ZERO {
                let s = -mx.exponent();
                if s != 0 {
                    for c in col.iter_mut() {
                        *c = c.ldexp(s);
                    }
                    let (src, sc) = if j < k {
                        (&mut x.g[j * m..(j + 1) * m], &mut x.sg[j])
                    } else {
                        (&mut x.n[..], &mut x.sn)
                    };
                    for c in src.iter_mut() {
                        *c = c.ldexp(s);
                    }
                    *sc += s;
                }
            }
            self.cn[j] = norm2(col);
        }
        if k == 0 {
            // No bilateral rows: no QR, the normal itself is the direction of the jump.
            self.r = self.cn[0];
            return if self.r > C::ZERO {
                Ok(())
            } else {
                Err(Status::Degenerate)
            };
        }
        // Powell–Reid: rows by decreasing size.
        for i in 0..m {
            let mut mx = C::ZERO;
            for j in 0..=k {
                mx = mx.max(self.a[j * m + i].abs());
            }
            self.rowkey[i] = mx;
            self.perm[i] = i;
        }
        {
            for i in 1..m {
                let p = self.perm[i];
                let key = self.rowkey[p];
                let mut t = i;
                while t > 0 && self.rowkey[self.perm[t - 1]] < key {
                    self.perm[t] = self.perm[t - 1];
                    t -= 1;
                }
                self.perm[t] = p;
            }
            for j in 0..=k {
                let col = &mut self.a[j * m..(j + 1) * m];
                for p in 0..m {
                    self.w[p] = col[self.perm[p]];
                }
                col.copy_from_slice(&self.w);
            }
        }
        // Householder QR, column by column.
        for j in 0..=k {
            let (done, rest) = self.a.split_at_mut((j + 1) * m);
            let col = &mut done[j * m..];
            let nx = norm2(&col[j..]);
            let x0 = col[j];
            if nx == C::ZERO {
                self.beta[j] = C::ZERO;
                self.rdiag[j] = C::ZERO;
                continue;
            }
            let alpha = if x0 >= C::ZERO { -nx } else { nx };
            col[j] = x0 - alpha;
            let beta = C::ONE / (nx * (nx + x0.abs()));
            self.beta[j] = beta;
            self.rdiag[j] = alpha;
            for l in 0..(k - j) {
                let other = &mut rest[l * m..(l + 1) * m];
                let s = beta * dot(&col[j..], &other[j..]);
                for (o, h) in other[j..].iter_mut().zip(&col[j..]) {
                    *o -= s * *h;
                }
            }
        }
        let tol = rank_tol::<C>();
        for j in 0..k {
            if !(self.rdiag[j].abs() > tol * self.cn[j]) {
                return Err(Status::Dependent);
            }
        }
        self.r = self.rdiag[k];
        if !(self.r.abs() > tol * self.cn[k]) {
            return Err(Status::Degenerate);
        }
        // q = Q e_k, built back to front, then returned to the original row order.
        for w in self.w.iter_mut() {
            *w = C::ZERO;
        }
        self.w[k] = C::ONE;
        for j in (0..=k).rev() {
            self.apply_householder(j);
        }
        for p in 0..m {
            self.q[self.perm[p]] = self.w[p];
        }
        Ok(())
    }

    /// `w ← H_j w`.
    #[inline]
    fn apply_householder(&mut self, j: usize) {
        let m = self.m;
        let h = &self.a[j * m + j..(j + 1) * m];
        let s = self.beta[j] * dot(h, &self.w[j..]);
        for (wi, hi) in self.w[j..].iter_mut().zip(h) {
            *wi -= s * *hi;
        }
    }

    /// Condition estimate: `‖ñ‖/|r|` times `max_j ‖B_j‖/|R_jj|`.
    fn condition(&self) -> C {
        let k = self.k;
        let mut c = self.cn[k] / self.r.abs();
        let mut cg = C::ONE;
        for j in 0..k {
            cg = cg.max(self.cn[j] / self.rdiag[j].abs());
        }
        c *= cg;
        c
    }

    /// Solve one loaded impact; writes `x.dv`, `x.mu`, `x.lam`, `x.cond` (scaled units).
    pub fn solve(&mut self, x: &mut Local<C>, admissible_tol: C) -> Status {
        if let Err(s) = self.geometry(x) {
            return s;
        }
        let (m, k) = (self.m, self.k);
        let one_e = C::ONE + x.e;
        if k == 0 {
            let nv = dot2(&x.n, &x.v);
            if !(nv < C::ZERO) {
                return Status::Separating;
            }
            // μ = (1+e)(n·v)/|ñ|², Δv = −μ L⁻ᵀñ: the fewest roundings (the paper's formula);
            // for diagonal masses in the form Σ nᵢ²/mᵢ, Δvᵢ = −μ nᵢ/mᵢ, as the fast path.
            if x.dense {
                let r2 = dot(&self.a[..m], &self.a[..m]);
                x.mu = one_e * nv / r2;
                for i in 0..m {
                    x.dv[i] = -x.mu * self.a[i];
                }
                self.metric_solve_t(true, &mut x.dv);
            } else {
                let mut r2 = C::ZERO;
                for i in 0..m {
                    r2 += x.n[i] * (x.n[i] / x.mass[i]);
                }
                x.mu = one_e * nv / r2;
                for i in 0..m {
                    x.dv[i] = -x.mu * (x.n[i] / x.mass[i]);
                }
            }
            x.cond = C::ONE;
            return Status::Ok;
        }
        // u = Lᵀ v.
        if x.dense {
            mul_lower_t(&self.l, m, &x.v, &mut self.u);
        } else {
            for i in 0..m {
                self.u[i] = self.l[i] * x.v[i];
            }
        }
        let unorm = norm2(&self.u);
        // Admissibility: the cosine of the angle between u and each row, in the metric.
        for j in 0..k {
            let gv = dot(&x.g[j * m..(j + 1) * m], &x.v);
            if gv.abs() > admissible_tol * self.cn[j] * unorm {
                return Status::Inadmissible;
            }
        }
        let nv = dot2(&x.n, &x.v);
        if !(nv < C::ZERO) {
            return Status::Separating;
        }
        let r = self.r;
        // Two ways to size the reflection: a1 = q·u keeps |u⁺| = |u| exactly, a2 = (n·v)/r
        // keeps n·v⁺ = −e n·v and is accurate when n·v is tiny (grazing). Take the one with
        // the smaller error bound: eps·|u| for a1, eps·cond·|a| for a2.
        let a2 = nv / r;
        let kappa = self.cn[k] / r.abs();
        let a = if kappa * a2.abs() <= unorm {
            a2
        } else {
            dot(&self.q, &self.u)
        };
        // Δu = −(1+e) a q;  Δv = L⁻ᵀ Δu.
        for i in 0..m {
            x.dv[i] = -(one_e * a) * self.q[i];
        }
        self.metric_solve_t(x.dense, &mut x.dv);
        x.mu = one_e * a / r;
        // λ = −μ R11⁻¹ R12 (eq. 2.3 through the triangular factor).
        if k > 0 {
            for i in 0..k {
                x.lam[i] = self.a[k * m + i];
            }
            for i in (0..k).rev() {
                let mut s = x.lam[i];
                for j in i + 1..k {
                    s -= self.a[j * m + i] * x.lam[j];
                }
                x.lam[i] = s / self.rdiag[i];
            }
            for l in x.lam.iter_mut() {
                *l = -x.mu * *l;
            }
        }
        x.cond = self.condition();
        Status::Ok
    }

    /// The impact map `P = I − (1+e) W n nᵀ / (nᵀWn) = I − (1+e) (L⁻ᵀq) nᵀ / r`, row-major
    /// into `p` (m × m). Scale-free, so the loaded scaling needs no undoing.
    pub fn map(&mut self, x: &mut Local<C>, p: &mut [C]) -> Status {
        if let Err(s) = self.geometry(x) {
            return s;
        }
        let m = self.m;
        let mut w = std::mem::take(&mut self.w);
        let f = if self.k == 0 {
            w.copy_from_slice(&self.a[..m]);
            (C::ONE + x.e) / dot(&w, &w)
        } else {
            w.copy_from_slice(&self.q);
            (C::ONE + x.e) / self.r
        };
        self.metric_solve_t(x.dense, &mut w);
        for i in 0..m {
            for j in 0..m {
                let id = if i == j { C::ONE } else { C::ZERO };
                p[i * m + j] = id - f * w[i] * x.n[j];
            }
        }
        self.w = w;
        Status::Ok
    }
}
