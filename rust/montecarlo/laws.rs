//! The laws an operand is drawn from, `L` samples at a time (one per lane) from their
//! [`Stream`]: each law takes a fixed number of words a sample ([`Law::words`]), so a sample's
//! draws depend on the run's key and its index alone.

use super::stream::Stream;
use crate::api::Error;
use crate::simd::elementary::{cos_sin_2pi, exp};
use crate::simd::pack::Pack;

/// The law of one operand's entries (`len` of them per sample).
#[derive(Clone, Debug)]
pub enum Law {
    /// Not drawn: one value shared by every sample.
    Fixed(Vec<f64>),
    /// `mean + scale · z` entry by entry, `z` standard normal (Box–Muller).
    Normal { mean: Vec<f64>, scale: Vec<f64> },
    /// `mean + L z`: `L` (row-major `d × d`) a square root of the covariance.
    NormalCov { mean: Vec<f64>, root: Vec<f64> },
    /// `low + (high − low) u`, `u` uniform on the 2⁵² points `k · 2⁻⁵²` of `[0, 1)`.
    Uniform { low: Vec<f64>, high: Vec<f64> },
    /// `exp(a + (b − a) u)`: log-uniform on `[e^a, e^b)`.
    LogUniform { a: Vec<f64>, b: Vec<f64> },
    /// Uniform on the unit sphere of `R^m`: a standard normal vector, normalised.
    Direction { m: usize },
    /// `−d` on coordinates `first`, `d` on `second`, 0 elsewhere; `d` uniform on the unit
    /// sphere of `R^first.len()`.
    Pair {
        m: usize,
        first: Vec<usize>,
        second: Vec<usize>,
    },
}

impl Law {
    /// Entries per sample.
    pub fn len(&self) -> usize {
        match self {
            Law::Fixed(x) => x.len(),
            Law::Normal { mean, .. } | Law::NormalCov { mean, .. } => mean.len(),
            Law::Uniform { low, .. } => low.len(),
            Law::LogUniform { a, .. } => a.len(),
            Law::Direction { m } | Law::Pair { m, .. } => *m,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn is_fixed(&self) -> bool {
        matches!(self, Law::Fixed(_))
    }

    /// Check the parameters' lengths and values, naming the operand.
    pub fn check(&self, name: &str) -> Result<(), Error> {
        let bad = |why: &str| Err(Error::Value(format!("{name}: {why}")));
        let n = self.len();
        match self {
            Law::Normal { scale, .. } if scale.len() != n => bad("mean and scale differ in length"),
            Law::NormalCov { root, .. } if root.len() != n * n => bad("cov is not d × d"),
            Law::Uniform { high, .. } if high.len() != n => bad("low and high differ in length"),
            Law::LogUniform { b, .. } if b.len() != n => bad("low and high differ in length"),
            Law::Pair {
                m, first, second, ..
            } if first.len() != second.len()
                || first.is_empty()
                || first.len() > 16
                || first.iter().chain(second).any(|&i| i >= *m) =>
            {
                bad("pair indices must be two lists of one length (1 to 16) within the coordinates")
            }
            Law::Direction { m } if *m == 0 => bad("a direction needs m >= 1"),
            _ => Ok(()),
        }
    }

    /// Words of the stream a sample's draw takes (normals come in pairs).
    pub fn words(&self) -> u64 {
        let pairs = |d: usize| 2 * d.div_ceil(2) as u64;
        match self {
            Law::Fixed(_) => 0,
            Law::Normal { mean, .. } | Law::NormalCov { mean, .. } => pairs(mean.len()),
            Law::Uniform { low, .. } => low.len() as u64,
            Law::LogUniform { a, .. } => a.len() as u64,
            Law::Direction { m } => unit_words(*m),
            Law::Pair { first, .. } => unit_words(first.len()),
        }
    }

    /// Draw the entries of `L` samples (`len()` of them, one sample per lane) into `out`.
    #[inline(always)]
    pub fn draw<const L: usize>(&self, g: &mut Stream<L>, out: &mut [Pack<L>]) {
        match self {
            Law::Fixed(x) => {
                for (o, &x) in out.iter_mut().zip(x) {
                    *o = Pack::splat(x);
                }
            }
            Law::Normal { mean, scale } => {
                normals(g, out);
                for j in 0..out.len() {
                    out[j] = Pack::splat(mean[j]) + Pack::splat(scale[j]) * out[j];
                }
            }
            Law::NormalCov { mean, root } => {
                let d = mean.len();
                let (mut small, mut large) = ([Pack::splat(0.0); 16], vec![]);
                let z = if d <= 16 {
                    &mut small[..d]
                } else {
                    large.resize(d, Pack::splat(0.0));
                    &mut large[..]
                };
                normals(g, z);
                for i in 0..d {
                    let mut s = Pack::splat(mean[i]);
                    for j in 0..d {
                        s += Pack::splat(root[i * d + j]) * z[j];
                    }
                    out[i] = s;
                }
            }
            Law::Uniform { low, high } => {
                for j in 0..out.len() {
                    let (lo, hi) = (Pack::splat(low[j]), Pack::splat(high[j]));
                    out[j] = lo + (hi - lo) * g.uniform();
                }
            }
            Law::LogUniform { a, b } => {
                for j in 0..out.len() {
                    let (a, b) = (Pack::splat(a[j]), Pack::splat(b[j]));
                    out[j] = exp(a + (b - a) * g.uniform());
                }
            }
            Law::Direction { .. } => unit(g, out),
            Law::Pair { first, second, .. } => {
                let mut d = [Pack::splat(0.0); 16];
                let d = &mut d[..first.len().min(16)];
                unit(g, d);
                out.fill(Pack::splat(0.0));
                for (j, &dj) in d.iter().enumerate() {
                    out[first[j]] = -dj;
                    out[second[j]] = dj;
                }
            }
        }
    }
}

/// Standard normals into `out`, two from each pair of words (an odd one's partner unused).
#[inline(always)]
fn normals<const L: usize>(g: &mut Stream<L>, out: &mut [Pack<L>]) {
    let mut pairs = out.chunks_exact_mut(2);
    for p in &mut pairs {
        (p[0], p[1]) = g.normals();
    }
    if let [last] = pairs.into_remainder() {
        *last = g.normals().0;
    }
}

/// Words a uniform point of the unit sphere of `R^d` takes ([`unit`]).
fn unit_words(d: usize) -> u64 {
    match d {
        1 | 2 => 1,
        3 => 2,
        _ => 2 * d.div_ceil(2) as u64,
    }
}

/// A uniform point of the unit sphere of `R^d`, `d = out.len()`: on the line a sign (the
/// word's top bit); on the circle the angle `2πu`; on the sphere of `R³` Archimedes' `z = 2u₁ − 1`
/// (exact) with the angle `2πu₂` about it, at radius `√((1 − z)(1 + z))`; above, a standard
/// normal vector normalised (Box–Muller's pairs are never both 0; a single normal is 0 with
/// probability 2⁻⁵¹, and is then taken as 1).
#[inline(always)]
fn unit<const L: usize>(g: &mut Stream<L>, out: &mut [Pack<L>]) {
    let one = Pack::splat(1.0);
    match out {
        [x] => *x = g.uniform().lt(Pack::splat(0.5)).select(-one, one),
        [x, y] => (*x, *y) = cos_sin_2pi(g.uniform()),
        [x, y, z] => {
            let w = Pack::splat(2.0) * g.uniform() - one;
            let r = ((one - w) * (one + w)).sqrt();
            let (c, s) = cos_sin_2pi(g.uniform());
            (*x, *y, *z) = (r * c, r * s, w);
        }
        _ => {
            normals(g, out);
            let mut r2 = Pack::splat(0.0);
            for x in out.iter() {
                r2 += *x * *x;
            }
            let zero = r2.eq(Pack::splat(0.0));
            let inv = one / r2.sqrt();
            for x in out.iter_mut() {
                *x = zero.select(one, *x * inv);
            }
        }
    }
}
