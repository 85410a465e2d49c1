//! The broadcast path: `M`, `G` and `n` shared by the whole batch (NumPy broadcasting), only
//! `v` (and perhaps `e`) per impact. The geometry is factored once; each impact is then the
//! rank-one update of [`Reflect::apply`] — the same arithmetic as for an impact with its own
//! `M`, `G`, `n`, so sharing changes the time, not the bits.

use crate::local::Local;
use crate::real::Real;
use crate::reflect::{Applied, Reflect};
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
