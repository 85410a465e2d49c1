//! The SIMD layer: `L` impacts side by side in lanes (`[T; L]`, one impact per lane), the
//! lane-by-lane arithmetic that twins the scalar code, the moves between a batch's rows
//! and a block's lanes, the elementary functions in lanes, and the hints to the memory
//! system (prefetches, fences).

pub(crate) mod dots;
pub(crate) mod elementary;
pub(crate) mod hints;
pub(crate) mod isa;
pub(crate) mod lanes;
pub(crate) mod level;
pub(crate) mod pack;
pub(crate) mod scaling;
pub(crate) mod transpose;
pub(crate) mod wide;
