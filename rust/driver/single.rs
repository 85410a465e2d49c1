//! One impact at a time, for a caller that makes its impacts one after another (the event
//! loop, `crate::events`): the batch's own per-impact arithmetic — the particle path's
//! straight solve, the general path, `Method::Auto`'s escalation — so an impact gets the
//! same bits as it would in a batch of `solve`.

use crate::api::{Batch, Mass, Operand, Status};
use crate::scalar::loaded::Loaded;
use crate::scalar::real::Real;
use crate::scalar::reflect::Reflect;

use super::escalation::Escalation;
use super::paths::{one, Point};
use super::row::Row;
use super::Storage;

/// Scratch space for one impact at a time, of a fixed shape (`m`, `k`, kind of mass).
pub struct Single<S: Storage> {
    m: usize,
    k: usize,
    dense: bool,
    tol: S,
    solver: Solver<S>,
}

enum Solver<S: Storage> {
    /// Point masses: the particle path's per-impact solve.
    Points(Box<Point<S>>),
    /// A dense mass matrix: the general path.
    Dense(Box<General<S>>),
}

struct General<S: Storage> {
    x: Loaded<S>,
    kernel: Reflect<S>,
    row: Row<S>,
    escalation: Escalation<S::Extended>,
}

/// One impact's results, borrowed from the scratch space until the next impact.
#[derive(Clone, Copy, Debug)]
pub struct Solved<'a, S> {
    /// `Δv = −μ W n`, computed directly (zero for a flagged impact); `v⁺ = v + Δv`.
    pub dv: &'a [S],
    pub mu: S,
    pub status: Status,
}

impl<S: Storage> Single<S> {
    /// For impacts of `m` coordinates and `k` bilateral rows, with a dense mass matrix or
    /// point masses; `Method::Auto` at the default admissibility tolerance.
    pub fn new(m: usize, k: usize, dense: bool) -> Self {
        let solver = if dense {
            Solver::Dense(Box::new(General {
                x: Loaded::new(m, k, true),
                kernel: Reflect::new(m, k),
                row: Row::new(m, k),
                escalation: Escalation::new(true),
            }))
        } else {
            Solver::Points(Box::new(Point::new(m, k, true)))
        };
        Self {
            m,
            k,
            dense,
            tol: <S as Real>::from_f64(<S as Real>::EPSILON.to_f64().sqrt()),
            solver,
        }
    }

    /// Solve one impact: velocity `v`, normal `n` (both `m`), masses (`m`, or `m·m` for a
    /// dense matrix), bilateral rows `g` (`k·m`, row-major; empty for none), restitution `e`.
    pub fn solve(&mut self, v: &[S], n: &[S], mass: &[S], g: &[S], e: S) -> Solved<'_, S> {
        debug_assert_eq!(v.len(), self.m);
        debug_assert_eq!(n.len(), self.m);
        debug_assert_eq!(g.len(), self.k * self.m);
        let e = [e];
        let mass = Operand::shared(mass);
        let batch = Batch {
            m: self.m,
            k: self.k,
            mass: if self.dense {
                Mass::Dense(mass)
            } else {
                Mass::Diagonal(mass)
            },
            bilateral: (self.k > 0).then(|| Operand::shared(g)),
            normal: Operand::shared(n),
            restitution: Operand::shared(&e),
        };
        let vo = Operand::shared(v);
        let row = match &mut self.solver {
            Solver::Points(p) => {
                p.solve(&batch, &vo, 0, self.tol);
                p.row()
            }
            Solver::Dense(w) => {
                one(
                    &batch,
                    &vo,
                    0,
                    &mut w.x,
                    &mut w.kernel,
                    &mut w.row,
                    self.tol,
                );
                w.escalation
                    .redo(&batch, &vo, 0, &mut w.row, self.tol.to_f64());
                &w.row
            }
        };
        Solved {
            dv: &row.dv,
            mu: row.mu,
            status: row.status,
        }
    }
}
