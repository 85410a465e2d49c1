//! The SIMD layer: `L` impacts side by side in lanes (`[T; L]`, one impact per lane), the
//! lane-by-lane arithmetic that twins the scalar code, and the moves between a batch's rows
//! and a block's lanes.

pub(crate) mod lanes;
pub(crate) mod transpose;
