//! The laws an operand is drawn from, and each sample's generator: xoshiro256++ started from
//! the Philox block of the sample's index under the run's key, so a sample's draws depend on
//! the seed and its index alone.

use rand_core::{RngCore, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::philox;
use crate::api::Error;

/// Sample `index`'s generator under `key`.
pub fn generator(key: [u64; 2], index: u64) -> Xoshiro256PlusPlus {
    let w = philox::block([index, 0, 0, 0], key);
    let mut seed = [0u8; 32];
    for (c, x) in seed.chunks_exact_mut(8).zip(w) {
        c.copy_from_slice(&x.to_le_bytes());
    }
    Xoshiro256PlusPlus::from_seed(seed)
}

/// A uniform double in `[0, 1)`: the top 53 bits.
#[inline]
pub fn uniform(g: &mut impl RngCore) -> f64 {
    (g.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// The law of one operand's entries (`len` of them per sample).
#[derive(Clone, Debug)]
pub enum Law {
    /// Not drawn: one value shared by every sample.
    Fixed(Vec<f64>),
    /// `mean + scale · z` entry by entry, `z` standard normal (ziggurat).
    Normal { mean: Vec<f64>, scale: Vec<f64> },
    /// `mean + L z`: `L` (row-major `d × d`) a square root of the covariance.
    NormalCov { mean: Vec<f64>, root: Vec<f64> },
    /// `low + (high − low) u`, `u` uniform in `[0, 1)`.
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

    /// Draw one sample's entries into `out` (`len()` of them).
    #[inline]
    pub fn draw(&self, g: &mut Xoshiro256PlusPlus, out: &mut [f64]) {
        match self {
            Law::Fixed(x) => out.copy_from_slice(x),
            Law::Normal { mean, scale } => {
                for j in 0..out.len() {
                    let z: f64 = StandardNormal.sample(g);
                    out[j] = mean[j] + scale[j] * z;
                }
            }
            Law::NormalCov { mean, root } => {
                let d = mean.len();
                let mut z = [0.0f64; 64];
                let z = if d <= 64 {
                    &mut z[..d]
                } else {
                    return self.draw_wide(g, out);
                };
                for zj in z.iter_mut() {
                    *zj = StandardNormal.sample(g);
                }
                for i in 0..d {
                    let mut s = mean[i];
                    for j in 0..d {
                        s += root[i * d + j] * z[j];
                    }
                    out[i] = s;
                }
            }
            Law::Uniform { low, high } => {
                for j in 0..out.len() {
                    out[j] = low[j] + (high[j] - low[j]) * uniform(g);
                }
            }
            Law::LogUniform { a, b } => {
                for j in 0..out.len() {
                    out[j] = (a[j] + (b[j] - a[j]) * uniform(g)).exp();
                }
            }
            Law::Direction { .. } => unit(g, out),
            Law::Pair { first, second, .. } => {
                let mut d = [0.0f64; 16];
                let d = &mut d[..first.len().min(16)];
                unit(g, d);
                out.fill(0.0);
                for (j, &dj) in d.iter().enumerate() {
                    out[first[j]] = -dj;
                    out[second[j]] = dj;
                }
            }
        }
    }

    fn draw_wide(&self, g: &mut Xoshiro256PlusPlus, out: &mut [f64]) {
        if let Law::NormalCov { mean, root } = self {
            let d = mean.len();
            let z: Vec<f64> = (0..d).map(|_| StandardNormal.sample(g)).collect();
            for i in 0..d {
                out[i] = mean[i] + (0..d).map(|j| root[i * d + j] * z[j]).sum::<f64>();
            }
        }
    }
}

/// A uniform point of the unit sphere (a zero normal vector, of probability 0, drawn again).
#[inline]
fn unit(g: &mut Xoshiro256PlusPlus, out: &mut [f64]) {
    loop {
        let mut r2 = 0.0;
        for x in out.iter_mut() {
            *x = StandardNormal.sample(g);
            r2 += *x * *x;
        }
        if r2 > 0.0 {
            let inv = 1.0 / r2.sqrt();
            for x in out.iter_mut() {
                *x *= inv;
            }
            return;
        }
    }
}
