//! One impact at a time, in scalar arithmetic: the number types (`f32`, `f64`,
//! double-double), the small dense routines, an impact loaded and scaled by powers of two,
//! the paper's geometry (the reflection kernel, §5) and the comparison methods (Schur, KKT)
//! with the status checks they share. The batch-major kernels are lane-by-lane twins of this
//! code.

pub mod checks;
pub mod dd;
pub mod kkt;
pub mod linalg;
pub mod local;
pub mod real;
pub mod reflect;
pub mod schur;
