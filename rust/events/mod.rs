//! Event-driven runs: the paper's §5 picture taken literally — a point in configuration
//! space with the kinetic metric, flying freely (`q + v t + a t²/2`) between impacts and
//! reflected by its one-sided constraints, every impact resolved by carom's impact map
//! (`crate::driver::Single`: the same arithmetic, statuses and accuracy as a batch).
//! Batched over independent systems, each system a loop of events (`run`), the systems on
//! the pool's threads (`batch`). Event times are roots of low-degree polynomials (`roots`),
//! of the constraints' values along a flight (`constraint`).

mod abreast;
mod batch;
mod constraint;
mod log;
mod packed;
mod roots;
mod run;

pub use batch::{simulate, Finals, Options, Outcome, Systems};
pub use constraint::{Constraint, Kind};
pub use log::{Columns, Log, Row};
