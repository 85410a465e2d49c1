//! The metric and admissibility checks of the comparison methods (Schur, KKT), so that every
//! method flags BAD_MASS and INADMISSIBLE by the same rule as the reflection kernel:
//! `|G_j v| > tol · ‖L⁻¹G_jᵀ‖ · ‖Lᵀv‖` (a cosine in the kinetic metric).

use crate::linalg::{cholesky, is_symmetric, mul_lower_t, norm2, solve_lower};
use crate::local::Local;
use crate::real::{dot, Real};
use crate::status::Status;

#[derive(Clone, Debug)]
pub struct Checks<C> {
    l: Vec<C>,
    y: Vec<C>,
    u: Vec<C>,
}

impl<C: Real> Checks<C> {
    pub fn new(m: usize) -> Self {
        Self {
            l: vec![C::ZERO; m * m],
            y: vec![C::ZERO; m],
            u: vec![C::ZERO; m],
        }
    }

    pub fn run(&mut self, x: &Local<C>, admissible_tol: C) -> Result<(), Status> {
        let (m, k) = (x.m, x.k);
        let tol = C::from_f64(64.0) * C::EPSILON;
        if x.dense {
            self.l.copy_from_slice(&x.mass);
            if !is_symmetric(&x.mass, m, C::EPSILON.sqrt()) || !cholesky(&mut self.l, m, tol) {
                return Err(Status::BadMass);
            }
            mul_lower_t(&self.l, m, &x.v, &mut self.u);
        } else {
            for i in 0..m {
                if !(x.mass[i] > C::ZERO) {
                    return Err(Status::BadMass);
                }
                self.u[i] = x.mass[i].sqrt() * x.v[i];
            }
        }
        let unorm = norm2(&self.u);
        for j in 0..k {
            let g = &x.g[j * m..(j + 1) * m];
            self.y.copy_from_slice(g);
            if x.dense {
                solve_lower(&self.l, m, &mut self.y);
            } else {
                for i in 0..m {
                    self.y[i] /= x.mass[i].sqrt();
                }
            }
            if dot(g, &x.v).abs() > admissible_tol * norm2(&self.y) * unorm {
                return Err(Status::Inadmissible);
            }
        }
        Ok(())
    }
}
