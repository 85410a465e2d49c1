//! Monte Carlo runs of impacts: the statistics of a chunk of samples, in one pass over the
//! outputs the impact map just wrote. Moments, extrema and histograms of a column merge
//! exactly (counts) or by Chan's formulas (moments) in a fixed order — blocks of a chunk in
//! row order here, chunks in chunk order above — so a run's statistics are the same bits on
//! any number of threads or workers. Impacts drawn in the core (`impacts`, from the `laws`
//! under a counter-based generator, `stream`) are struck and reduced there too.

mod impacts;
mod laws;
mod reduce;
mod stream;

pub use impacts::{struck, Drawn, Fused, Projection, Sampler};
pub use laws::Law;
pub use reduce::{reduce, tally, Column, Moments};
