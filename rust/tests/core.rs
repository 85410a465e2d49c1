#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]
//! Integration tests of the numerical core (`cargo test --no-default-features`): the public
//! `carom::solve` / `carom::impact_map` against an independent dense formula (nalgebra
//! inverses), every status code, shared vs per-impact operands, threads and chunking,
//! the extended precision and the comparison methods.
//!
//! Compiled into the library's own test binary (`rust/lib.rs`), its files modules by concern:
//! a test crate apart would compile and optimise the core's kernels a second time.

mod common;

mod broadcast;
mod contracts;
mod dense;
mod driver;
mod errors;
mod events;
mod formula;
mod levels;
mod paper;
mod points;
mod statuses;
