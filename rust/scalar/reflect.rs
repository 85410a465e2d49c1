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

use crate::api::Status;
use crate::scalar::linalg::{
    cholesky, inv_diag, lower_columns, max_abs, mul_lower, norm2, solve_lower_t,
};
use crate::scalar::loaded::{Applied, Loaded, View};
use crate::scalar::real::{dot, dot2, rank_tol, Real};

/// Per-worker scratch space for the reflection kernel.
#[derive(Clone, Debug)]
pub struct Reflect<C> {
    m: usize,
    k: usize,
    /// `L` (dense: lower, column by column, see [`cholesky`]) or `sqrt(mass)` (diagonal),
    /// and the reciprocals of its diagonal. Column `i` of `L` is row `i` of `Lᵀ`, so
    /// `|Lᵀv|²` also runs over contiguous memory. Dense, the columns are `ld = m + k + 1`
    /// long: below `L` they hold the factorisation's solve of the border `[G; nᵀ]`, i.e.
    /// `A = L⁻¹[Gᵀ | n]` transposed.
    l: Vec<C>,
    ld: usize,
    dinv: Vec<C>,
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
    /// Scratch.
    w: Vec<C>,
    /// `q` in the original coordinate order.
    pub q: Vec<C>,
    /// `r = R[k,k]` (signed) after [`Reflect::geometry`].
    pub r: C,
    /// What every impact with this `M`, `G`, `n` has in common (after `geometry`): the jump
    /// direction `W n`, `M W n`, `nᵀWn`, `(GM⁻¹Gᵀ)⁻¹GM⁻¹n` (λ = −μ c), `‖ñ‖/|r|`, and the
    /// condition estimate.
    dir: Vec<C>,
    mdir: Vec<C>,
    c: Vec<C>,
    r2: C,
    kappa: C,
    cond: C,
    /// The condition estimate of a dense `M` scaled to unit diagonal ([`cholesky`]'s).
    mass_cond: C,
}

/// What [`Reflect::apply`] reads of the geometry, for the batch-major twin of `apply`
/// (`broadcast::BroadcastBlock`): `L` by columns (dense; column `i` at `l[i·ld..]`), `‖L⁻¹G_jᵀ‖`, `c`,
/// `W n`, `M W n`, `nᵀWn` and the condition estimate.
pub(crate) struct Geometry<'a, C> {
    pub l: &'a [C],
    pub ld: usize,
    pub cn: &'a [C],
    pub c: &'a [C],
    pub dir: &'a [C],
    pub mdir: &'a [C],
    pub r2: C,
    pub cond: C,
}

/// How to size and aim the reflection, from `a1 = q·u` (keeps `|u⁺| = |u|` exactly),
/// `a2 = (n·v)/r` (keeps `n·v⁺ = −e n·v` exactly; the accurate one when grazing, since `n·v`
/// is computed compensated) and `uu = |u|²`. They differ only by rounding amplified by the
/// conditioning (`q` is accurate to ~eps·cond). Returns `(a, γ, β)`: the jump is
/// `Δu = −(1+e) a q′` with `q′ = γ q + β u`.
///
/// Nearer head-on (`a1² ≥ |u − a1 q|²`) the size `a1` has the smaller relative error:
/// `(a1, 1, 0)`. Nearer grazing, `a2` does, and `q` is turned in the plane of `q` and `u` to
/// `q′` with `|q′| = 1` and `q′·u = a2`, so that energy and `n·v⁺` are both exact and the
/// turn is no larger than the error already in `q` (relative to the tangential speed).
///
/// Both branches are computed and one selected (no early return), so that the lane-by-lane
/// callers stay in step (`lanes::reflection_size` is its twin with whole-vector divisions
/// and square roots, pinned to it by the same-bits tests).
#[inline(always)]
pub fn reflection_size<C: Real>(a1: C, a2: C, uu: C) -> (C, C, C) {
    let tt = uu - a1 * a1; // |u − a1 q|², accurate in the grazing branch
    let head = (a1 * a1 >= tt) | !(tt > C::ZERO) | (a1 == a2);
    let g2 = C::ONE + (a1 - a2) * (a1 + a2) / tt;
    let gamma = if g2 > C::ZERO { g2.sqrt() } else { C::ZERO };
    let beta = (a2 - gamma * a1) / uu;
    if head {
        (a1, C::ONE, C::ZERO)
    } else {
        (a2, gamma, beta)
    }
}

/// The energy error `(T⁺ − T − ΔT_e)/T` of [`Reflect::apply`], times `uu` (the caller
/// divides: lane-by-lane callers as one vector division), from its scalars: `acc =
/// Σ (v⁺ + v)ᵢ (γ M W n)ᵢ`, the jump `μ, γ, β` (scaled by r²), `a1_r`, `uu = vᵀMv`,
/// restitution `e` and `n·v`. When the reflection was turned (`β ≠ 0`), `(v⁺ + v)ᵀ M v =
/// 2 vᵀMv + Δvᵀ M v` is added from the scalars at hand (a select: lane-by-lane callers stay
/// in step).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn energy_change<C: Real>(
    acc: C,
    mu: C,
    gamma: C,
    beta_r: C,
    a1_r: C,
    uu: C,
    e: C,
    nv: C,
) -> C {
    let dt = -mu * acc;
    let vmv = uu + uu - mu * (gamma * a1_r + beta_r * uu);
    let turned = dt - mu * beta_r * vmv;
    let dt = if beta_r != C::ZERO { turned } else { dt };
    dt + (C::ONE - e) * mu * nv
}

/// Quantities within these bounds cannot have overflowed or lost digits to underflow.
#[inline(always)]
pub(crate) fn in_range<C: Real>(x: C) -> bool {
    let a = x.abs();
    (a > C::ONE.ldexp(-C::MAX_EXP / 2)) & (a < C::ONE.ldexp(C::MAX_EXP / 2))
}

/// One impact of point masses without bilateral rows, for a caller that makes its impacts
/// one at a time (the event loop): [`Reflect::point_geometry`] then [`Reflect::apply`] for
/// such an impact, step for step — the same bits — without the scratch space or the energy
/// measure. `inv_mass` holds `1/mᵢ` (as `point_masses_free` computes them, masses positive);
/// every entry in the safe range, `e` finite; `nv` is `dot2(n, v)`, which the caller has
/// at hand. The jump goes into `dv` (length m) and `μ` is returned; `None` where that path hands the impact to the general one (`nᵀWn` out of
/// range). The caller checks the results are finite (else the batch path flags Overflow).
#[inline(always)]
pub fn point_free_jump<C: Real>(
    n: &[C],
    inv_mass: &[C],
    nv: C,
    e: C,
    dv: &mut [C],
) -> Option<Result<C, Status>> {
    let m = n.len();
    let dir = &mut dv[..m];
    for i in 0..m {
        dir[i] = n[i] * inv_mass[i];
    }
    let r2 = dot(n, dir);
    if !in_range(r2) {
        return None;
    }
    if !(nv < C::ZERO) {
        return Some(Err(Status::Separating));
    }
    let mu = (C::ONE + e) * nv / r2;
    for d in dir.iter_mut() {
        *d *= -mu;
    }
    Some(Ok(mu))
}

impl<C: Real> Reflect<C> {
    pub fn new(m: usize, k: usize) -> Self {
        Self {
            m,
            k,
            l: vec![C::ZERO; (m + k + 1) * m],
            ld: m + k + 1,
            dinv: vec![C::ZERO; m],
            a: vec![C::ZERO; (k + 1) * m],
            cn: vec![C::ZERO; k + 1],
            beta: vec![C::ZERO; k + 1],
            rdiag: vec![C::ZERO; k + 1],
            perm: (0..m).collect(),
            rowkey: vec![C::ZERO; m],
            w: vec![C::ZERO; m],
            q: vec![C::ZERO; m],
            r: C::ZERO,
            dir: vec![C::ZERO; m],
            mdir: vec![C::ZERO; m],
            c: vec![C::ZERO; k],
            r2: C::ZERO,
            kappa: C::ONE,
            cond: C::ONE,
            mass_cond: C::ONE,
        }
    }

    /// The metric factor `L` of the loaded (scaled) masses, and with it `L⁻¹[Gᵀ | n]` (for
    /// diagonal masses only the positivity check: `sqrt(mass)` is made by
    /// [`Reflect::diagonal_factor`] when needed); `BadMass` if not SPD.
    fn metric(&mut self, x: &View<'_, C>) -> Result<(), Status> {
        let (m, k, ld) = (self.m, self.k, self.ld);
        if x.dense {
            if !lower_columns(x.mass, m, C::EPSILON.sqrt(), &mut self.l, ld) {
                return Err(Status::BadMass);
            }
            // The border [G; nᵀ] below M: the factorisation turns it into A transposed.
            for j in 0..m {
                let border = &mut self.l[j * ld + m..(j + 1) * ld];
                for (c, b) in border[..k].iter_mut().enumerate() {
                    *b = x.g[c * m + j];
                }
                border[k] = x.n[j];
            }
            match cholesky(&mut self.l, m, ld, rank_tol::<C>()) {
                Some(c) => self.mass_cond = c,
                None => return Err(Status::BadMass),
            }
            inv_diag(&self.l, ld, m, &mut self.dinv);
        } else {
            let mut pos = true;
            for &mi in x.mass {
                pos &= mi > C::ZERO;
            }
            if !pos {
                return Err(Status::BadMass);
            }
        }
        Ok(())
    }

    /// `L = diag(sqrt(mass))` and its reciprocals.
    fn diagonal_factor(&mut self, mass: &[C]) {
        for i in 0..self.m {
            self.l[i] = mass[i].sqrt();
            self.dinv[i] = C::ONE / self.l[i];
        }
    }

    /// Point masses with no or one bilateral row: the metric check and the geometry without
    /// square roots or QR, straight on `view` (whose entries must be in a safe range).
    /// `None`: not such a batch, or out of range; use [`Reflect::geometry`] on scaled data.
    #[inline]
    pub fn point_geometry(&mut self, view: &View<'_, C>) -> Option<Result<(), Status>> {
        if view.dense || self.k > 1 {
            return None;
        }
        if let Err(s) = self.metric(view) {
            return Some(Err(s));
        }
        if self.k == 0 {
            self.point_masses_free(view.n, view.mass)
        } else {
            self.point_masses_one_row(view.n, view.mass, view.g)
        }
    }

    /// `y ← L⁻ᵀ y`.
    #[inline]
    fn metric_solve_t(&self, dense: bool, y: &mut [C]) {
        if dense {
            solve_lower_t(&self.l, self.ld, &self.dinv, self.m, y);
        } else {
            for (yi, di) in y.iter_mut().zip(&self.dinv) {
                *yi *= *di;
            }
        }
    }

    /// Metric transform and ordered Householder QR of `[L⁻¹Gᵀ | L⁻¹n]`; leaves `q`, `r`.
    /// The columns are rescaled by powers of two (recorded in `x.sg`, `x.sn`, with `x.g` and
    /// `x.n` rescaled to match) so that their norms cannot overflow.
    pub fn geometry(&mut self, x: &mut Loaded<C>) -> Result<(), Status> {
        let (m, k) = (self.m, self.k);
        if let Some(r) = self.point_geometry(&x.view()) {
            return r;
        }
        self.metric(&x.view())?;
        if !x.dense {
            self.diagonal_factor(&x.mass);
        }
        self.columns(x);
        if k == 0 {
            // No bilateral rows (dense M): W = M⁻¹, the jump is along L⁻ᵀñ, and M W n = n.
            self.r = self.cn[0];
            if !(self.r > C::ZERO) {
                return Err(Status::Degenerate);
            }
            let mut dir = std::mem::take(&mut self.dir);
            dir.copy_from_slice(&self.a[..m]);
            self.metric_solve_t(x.dense, &mut dir);
            self.dir = dir;
            self.mdir.copy_from_slice(&x.n);
            self.r2 = dot(&self.a[..m], &self.a[..m]);
            self.kappa = C::ONE;
            self.cond = self.metric_condition(x.dense);
            return Ok(());
        }
        self.order_rows();
        self.householder_qr();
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
        self.build_q();
        // W n = L⁻ᵀ(r q), M W n = L (r q), nᵀWn = r², and c = R11⁻¹ R12.
        for i in 0..m {
            self.w[i] = self.r * self.q[i];
        }
        self.dir.copy_from_slice(&self.w);
        let mut dir = std::mem::take(&mut self.dir);
        self.metric_solve_t(x.dense, &mut dir);
        self.dir = dir;
        if x.dense {
            mul_lower(&self.l, self.ld, m, &self.w, &mut self.mdir);
        } else {
            for i in 0..m {
                self.mdir[i] = self.l[i] * self.w[i];
            }
        }
        for i in (0..k).rev() {
            let mut s = self.a[k * m + i];
            for j in i + 1..k {
                s -= self.a[j * m + i] * self.c[j];
            }
            self.c[i] = s / self.rdiag[i];
        }
        self.r2 = self.r * self.r;
        self.kappa = self.cn[k] / self.r.abs();
        self.cond = self.condition(x.dense);
        Ok(())
    }

    /// The columns of `A`, `L⁻¹ G_jᵀ` then `L⁻¹ n`, each rescaled by a power of two (the
    /// same applied to `x.g`, `x.n` and recorded in `x.sg`, `x.sn`), and their norms.
    fn columns(&mut self, x: &mut Loaded<C>) {
        let (m, k) = (self.m, self.k);
        if x.dense {
            let ld = self.ld;
            for (j, col) in self.a.chunks_exact_mut(m).enumerate() {
                for (i, a) in col.iter_mut().enumerate() {
                    *a = self.l[i * ld + m + j];
                }
            }
        } else {
            self.a[..k * m].copy_from_slice(&x.g[..k * m]);
            self.a[k * m..].copy_from_slice(&x.n);
            for col in self.a.chunks_exact_mut(m) {
                for (a, d) in col.iter_mut().zip(&self.dinv) {
                    *a *= *d;
                }
            }
        }
        for j in 0..=k {
            let col = &mut self.a[j * m..(j + 1) * m];
            let mx = max_abs(col);
            if mx > C::ZERO {
                let s = -mx.exponent();
                if s != 0 {
                    crate::scalar::real::scale(col, s);
                    let (src, sc) = if j < k {
                        (&mut x.g[j * m..(j + 1) * m], &mut x.sg[j])
                    } else {
                        (&mut x.n[..], &mut x.sn)
                    };
                    crate::scalar::real::scale(src, s);
                    *sc += s;
                }
            }
            self.cn[j] = norm2(col);
        }
    }

    /// Powell–Reid: the rows of `A` by decreasing size (`perm`), `A` permuted to match.
    fn order_rows(&mut self) {
        let (m, k) = (self.m, self.k);
        // A row's place is the number of rows that go before it (ties keep their order),
        // counted without branches.
        self.rowkey.copy_from_slice(&self.a[..m]);
        for key in self.rowkey.iter_mut() {
            *key = key.abs();
        }
        for j in 1..=k {
            for (key, a) in self.rowkey.iter_mut().zip(&self.a[j * m..(j + 1) * m]) {
                *key = key.max(a.abs());
            }
        }
        {
            for i in 0..m {
                let key = self.rowkey[i];
                let mut before = 0;
                for &t in &self.rowkey[..i] {
                    before += usize::from(t >= key);
                }
                for &t in &self.rowkey[i + 1..] {
                    before += usize::from(t > key);
                }
                self.perm[before] = i;
            }
            for j in 0..=k {
                let col = &mut self.a[j * m..(j + 1) * m];
                for p in 0..m {
                    self.w[p] = col[self.perm[p]];
                }
                col.copy_from_slice(&self.w);
            }
        }
    }

    /// Householder QR of the ordered `A`, column by column: the vectors overwrite `A`,
    /// with `beta` and the diagonal of `R` in `rdiag`.
    fn householder_qr(&mut self) {
        let (m, k) = (self.m, self.k);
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
    }

    /// `q = Q e_k`, built back to front, then returned to the original row order.
    fn build_q(&mut self) {
        let (m, k) = (self.m, self.k);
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
    }

    /// Point masses, no bilateral rows: `W n = M⁻¹n`, `nᵀWn = Σ nᵢ²/mᵢ`, no square roots.
    /// `None` when the scaled quantities are out of the safe range (then the general
    /// construction, with its column scaling, takes over). `W n` as `nᵢ · (1/mᵢ)`, as in
    /// [`Reflect::point_masses_one_row`]: the batch kernels divide once per particle.
    fn point_masses_free(&mut self, n: &[C], mass: &[C]) -> Option<Result<(), Status>> {
        for i in 0..self.m {
            self.dir[i] = n[i] * (C::ONE / mass[i]);
        }
        let r2 = dot(n, &self.dir);
        if !in_range(r2) {
            return None;
        }
        self.mdir.copy_from_slice(n);
        self.r2 = r2;
        self.kappa = C::ONE;
        self.cond = C::ONE;
        Some(Ok(()))
    }

    /// Point masses, one bilateral row `g`: the normal projected off `g` in the inverse
    /// metric `⟨x, y⟩ = Σ xᵢyᵢ/mᵢ`, twice (classical Gram–Schmidt with reorthogonalisation:
    /// for a single row as good as Householder, `⟨p, g⟩ = 0` to rounding whatever the angle).
    /// One division per coordinate (`1/mᵢ`), the rest products.
    fn point_masses_one_row(&mut self, n: &[C], mass: &[C], g: &[C]) -> Option<Result<(), Status>> {
        let m = self.m;
        let (g, n, mass) = (&g[..m], &n[..m], &mass[..m]);
        let rinv = &mut self.w[..m];
        let (mut gg, mut gn, mut nn) = (C::ZERO, C::ZERO, C::ZERO);
        for i in 0..m {
            let r = C::ONE / mass[i];
            rinv[i] = r;
            let wi = g[i] * r;
            gg += g[i] * wi;
            gn += n[i] * wi;
            nn += n[i] * (n[i] * r);
        }
        if !(in_range(gg) && in_range(nn)) {
            return None;
        }
        let c1 = gn / gg;
        let mut gp = C::ZERO;
        for i in 0..m {
            gp += (n[i] - c1 * g[i]) * (g[i] * rinv[i]);
        }
        let c2 = gp / gg;
        let mut pp = C::ZERO;
        for i in 0..m {
            let pi = (n[i] - c1 * g[i]) - c2 * g[i];
            self.mdir[i] = pi;
            self.dir[i] = pi * rinv[i];
            pp += pi * self.dir[i];
        }
        self.cn[0] = gg.sqrt();
        let tol = rank_tol::<C>();
        if !(pp > tol * tol * nn) {
            return Some(Err(Status::Degenerate));
        }
        if !in_range(pp) {
            return None;
        }
        // M Δv + g λ + n μ = 0 with Δv = −μ M⁻¹(n − (c₁+c₂) g)  ⇒  λ = −μ (c₁ + c₂).
        self.c[0] = c1 + c2;
        self.r2 = pp;
        self.kappa = (nn / pp).sqrt();
        self.cond = self.kappa;
        Some(Ok(()))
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

    /// Conditioning of a dense mass matrix: that of `M` scaled to unit diagonal, `max_i
    /// M_ii / d_i` over the Cholesky pivots `d_i` (a lower estimate, see [`cholesky`]). A
    /// diagonal scaling of `M` changes neither the factorisation's accuracy (van der Sluis)
    /// nor the impact's, so mass ratios alone never count (Stewart 1989): 1 for diagonal
    /// masses, given as `mass` or as a diagonal `mass_matrix`.
    fn metric_condition(&self, dense: bool) -> C {
        if dense {
            self.mass_cond
        } else {
            C::ONE
        }
    }

    /// Condition estimate: `‖ñ‖/|r|` times `max_j ‖B_j‖/|R_jj|` times that of `M`.
    fn condition(&self, dense: bool) -> C {
        let k = self.k;
        if k == 0 {
            return self.metric_condition(dense);
        }
        let mut est = self.cn[k] / self.r.abs() * self.metric_condition(dense);
        let mut rows_cond = C::ONE;
        for j in 0..k {
            rows_cond = rows_cond.max(self.cn[j] / self.rdiag[j].abs());
        }
        est *= rows_cond;
        est
    }

    /// Solve one loaded impact: [`Reflect::geometry`], then [`Reflect::apply`] to `x.v`.
    /// Writes `x.dv`, `x.mu`, `x.lam`, `x.cond`, `x.energy_error` (loaded units); the
    /// energy is measured on the results rounded to the storage type `S`.
    pub fn solve<S: Real>(&mut self, x: &mut Loaded<C>, admissible_tol: C) -> Status {
        if let Err(s) = self.geometry(x) {
            return s;
        }
        let mut out = std::mem::replace(&mut x.out, Applied::new(0, 0));
        let status = self.apply::<S>(&x.view(), &x.v, x.e, admissible_tol, &mut out);
        x.out = out;
        status
    }

    /// The geometry as [`Reflect::apply`] reads it (after [`Reflect::geometry`]).
    pub(crate) fn shared(&self) -> Geometry<'_, C> {
        Geometry {
            l: &self.l,
            ld: self.ld,
            cn: &self.cn[..self.k],
            c: &self.c,
            dir: &self.dir,
            mdir: &self.mdir,
            r2: self.r2,
            cond: self.cond,
        }
    }

    /// `Inadmissible` if `|G_j v| > tol · ‖L⁻¹G_jᵀ‖ ‖Lᵀv‖` for a row (the cosine of the
    /// angle between `u` and a row, in the metric); else `(vᵀMv, Σ c_j G_j v)`.
    #[inline]
    pub fn admissible(
        &self,
        x: &View<'_, C>,
        v: &[C],
        admissible_tol: C,
    ) -> Result<(C, C), Status> {
        let (m, k) = (self.m, self.k);
        // 2T = vᵀMv = |Lᵀv|².
        let uu = if x.dense {
            let mut s = C::ZERO;
            for i in 0..m {
                let ui = dot(&self.l[i * self.ld + i..i * self.ld + m], &v[i..]);
                s += ui * ui;
            }
            s
        } else {
            crate::scalar::real::dot3(x.mass, v, v)
        };
        let mut cgv = C::ZERO;
        if k == 0 {
            return Ok((uu, cgv));
        }
        let unorm = uu.sqrt();
        for j in 0..k {
            let gv = dot(&x.g[j * m..(j + 1) * m], v);
            if gv.abs() > admissible_tol * self.cn[j] * unorm {
                return Err(Status::Inadmissible);
            }
            cgv += self.c[j] * gv;
        }
        Ok((uu, cgv))
    }

    /// One impact with pre-impact velocity `v` (loaded units) and restitution `e`, given the
    /// geometry of `x`'s `M`, `G`, `n`. The same arithmetic whether the geometry is the
    /// impact's own or shared by a batch, so an impact gets the same bits either way.
    #[inline]
    pub fn apply<S: Real>(
        &self,
        x: &View<'_, C>,
        v: &[C],
        e: C,
        admissible_tol: C,
        out: &mut Applied<C>,
    ) -> Status {
        let k = self.k;
        let (uu, cgv) = match self.admissible(x, v, admissible_tol) {
            Ok(t) => t,
            Err(s) => return s,
        };
        let m = self.m;
        let nv = dot2(x.n, v);
        if !(nv < C::ZERO) {
            return Status::Separating;
        }
        // Size and aim of the reflection (see `reflection_size`), in v-space: with
        // r² = nᵀWn, q·u = (M W n)·v / r and L⁻ᵀ(γ q + β u) = γ W n / r + β v.
        let (a_r, gamma, beta_r, a1_r) = if k == 0 {
            (nv, C::ONE, C::ZERO, nv)
        } else {
            // (M W n)·v = r q·u misses the part of n·v along the rows, Σ c_j G_j v, which
            // is not zero when v is admissible only to the tolerance: add it back, so that
            // the two sizes differ by rounding alone and v⁺ = P v.
            let a1_r = dot(&self.mdir, v) + cgv;
            let (a, g, b) = reflection_size(a1_r, nv, uu * self.r2);
            (a, g, b * self.r2, a1_r)
        };
        let one_e = C::ONE + e;
        let mu = one_e * a_r / self.r2;
        let round = |t: C| C::from_f64(S::from_f64(t.to_f64()).to_f64());
        // (v⁺ + v)ᵀ M Δv with M Δv = −μ (γ M W n + β M v), on the rounded results.
        let mut acc = [-C::ZERO; 4]; // as in `dot`
        for i in 0..m {
            // Without bilateral rows there is no `β v` term (`+ 0 · v` could change the sign
            // of a zero entry).
            let d = if k == 0 {
                -mu * (gamma * self.dir[i])
            } else {
                -mu * (gamma * self.dir[i] + beta_r * v[i])
            };
            out.dv[i] = d;
            let vp = round(v[i] + d);
            acc[i & 3] += (vp + v[i]) * (gamma * self.mdir[i]);
        }
        let acc = (acc[0] + acc[1]) + (acc[2] + acc[3]);
        for j in 0..k {
            out.lam[j] = -mu * self.c[j];
        }
        out.mu = mu;
        out.energy_error = energy_change(acc, mu, gamma, beta_r, a1_r, uu, e, nv) / uu;
        out.cond = self.cond;
        Status::Ok
    }

    /// The impact map `P = I − (1+e) W n nᵀ / (nᵀWn) = I − (1+e) (L⁻ᵀq) nᵀ / r`, row-major
    /// into `p` (m × m). Scale-free, so the loaded scaling needs no undoing.
    pub fn map(&mut self, x: &mut Loaded<C>, p: &mut [C]) -> Status {
        if let Err(s) = self.geometry(x) {
            return s;
        }
        let m = self.m;
        let f = (C::ONE + x.e) / self.r2;
        for i in 0..m {
            for j in 0..m {
                let id = if i == j { C::ONE } else { C::ZERO };
                p[i * m + j] = id - f * self.dir[i] * x.n[j];
            }
        }
        Status::Ok
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `point_free_jump` gives the bits of `point_geometry` + `apply` (the particle path's
    /// impact) on random point-mass impacts without rows, grazing and separating ones too.
    #[test]
    fn point_free_jump_is_the_particle_paths_impact() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for m in 1..=7 {
            let mut r = Reflect::<f64>::new(m, 0);
            let mut out = Applied::new(m, 0);
            let mut dv = vec![0.0; m];
            for trial in 0..2000 {
                let n: Vec<f64> = (0..m).map(|_| next()).collect();
                let mass: Vec<f64> = (0..m).map(|_| 0.1 + 10.0 * next().abs()).collect();
                let mut v: Vec<f64> = (0..m).map(|_| next()).collect();
                if trial % 7 == 0 {
                    // nearly grazing: v almost orthogonal to n
                    let nn: f64 = n.iter().map(|x| x * x).sum();
                    let nv: f64 = n.iter().zip(&v).map(|(a, b)| a * b).sum();
                    for (vi, ni) in v.iter_mut().zip(&n) {
                        *vi -= (nv / nn) * ni * (1.0 - 1e-12);
                    }
                }
                let e = if trial % 3 == 0 { 1.0 } else { next().abs() };
                let inv: Vec<f64> = mass.iter().map(|&x| 1.0 / x).collect();
                let view = View {
                    n: &n,
                    mass: &mass,
                    g: &[],
                    dense: false,
                };
                let want = match r.point_geometry(&view) {
                    Some(Ok(())) => Some(r.apply::<f64>(&view, &v, e, 1e-8, &mut out)),
                    Some(Err(s)) => Some(s),
                    None => None,
                };
                let got = point_free_jump(&n, &inv, dot2(&n, &v), e, &mut dv);
                match (want, got) {
                    (Some(Status::Ok), Some(Ok(mu))) => {
                        assert_eq!(mu.to_bits(), out.mu.to_bits(), "m = {m}, trial {trial}");
                        for i in 0..m {
                            assert_eq!(dv[i].to_bits(), out.dv[i].to_bits(), "m = {m}, {trial}");
                        }
                    }
                    (Some(s), Some(Err(t))) => assert_eq!(s, t),
                    (None, None) => {}
                    (w, g) => panic!("m = {m}, trial {trial}: {w:?} vs {g:?}"),
                }
            }
        }
    }
}
