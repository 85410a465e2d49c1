//! The batch-major kernels: blocks of `L` impacts solved side by side, each lane running the
//! scalar reflection's operations in the same order (the same bits as one impact alone).
//! Point masses with no or one bilateral row (`points`), per-impact dense masses or more
//! rows (`dense`), and operands shared by the whole batch (`broadcast`).

pub mod broadcast;
pub(crate) mod dense;
pub(crate) mod points;
