//! carom: impact maps of mechanical systems with one-sided constraints, after V. I. Kirgetov,
//! "On the purely elastic impact of material systems" (PMM 24(5), 1960). The numbers in
//! comments (eq. 2.3, §5) are the paper's.
//!
//! The numerical core is plain Rust (nalgebra for the comparison methods, rayon across the
//! batch) and knows nothing of Python: `cargo test --no-default-features` builds it alone.
//! The bindings in `bindings` (feature `python`, `rust/bindings/`) are the only code that
//! names pyo3.
//!
//! Per impact: mass matrix `M` (diagonal or dense SPD), bilateral Jacobian `G` (k × m), the
//! struck constraint's gradient `n`, pre-impact velocity `v` with `G v = 0`, restitution `e`:
//! `W = M⁻¹ − M⁻¹Gᵀ(GM⁻¹Gᵀ)⁻¹GM⁻¹`, `μ = (1+e)(n·v)/(nᵀWn)`, `Δv = −μ W n`,
//! `λ = −μ (GM⁻¹Gᵀ)⁻¹ G M⁻¹ n`, so that `M Δv + Gᵀλ + n μ = 0` (eqs. 2.2–2.4).

// `!(a < b)` is deliberate throughout: it is true for NaN, which must take the safe branch.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Every unsafe operation in its own `unsafe {}` block, each with a SAFETY comment.
#![deny(unsafe_op_in_unsafe_fn)]
#![warn(clippy::undocumented_unsafe_blocks)]
// Index loops over several arrays at once read like the formulas they implement.
#![allow(clippy::needless_range_loop)]

// The rooms, from the bottom up, each using only those before it: memory, api, scalar,
// simd, kernels, driver, events, montecarlo, bindings. The public surface is the API alone (below).
mod api;
#[cfg(feature = "python")]
mod bindings;
mod driver;
pub mod events;
mod kernels;
mod memory;
pub mod montecarlo;
mod scalar;
mod simd;

// The integration tests, through the public API, in the unit tests' binary: `cargo test`
// compiles the core once, not once for the unit tests and again for a test crate.
#[cfg(test)]
extern crate self as carom;
#[cfg(test)]
#[path = "tests/core.rs"]
mod integration;

pub use api::{
    Batch, Error, Mass, Method, Operand, Options, Outcome, OutcomeMut, Outputs, Precision, Status,
};
pub use driver::{after_fork_in_child, impact_map, solve, solve_into, Storage};
pub use kernels::STREAM_BYTES;
pub use memory::Lines;
pub use simd::level::{Config as SimdConfig, Level as SimdLevel};
