//! The random words of a run, one sample per lane: SplitMix64 (Steele, Lea and Flood,
//! "Fast splittable pseudorandom number generators", OOPSLA 2014) read at any position — word
//! `j` of sample `i` is the generator's word `i · stride + j` from a start set by the key — so
//! a sample's draws depend on the key and its index alone, the samples of a run never share
//! a word, and any chunking of the run draws the same bits. Uniforms and normals (Box–Muller)
//! are made from the words with the lanes' elementary functions.

use crate::simd::elementary::{cos_sin_2pi, ln};
use crate::simd::pack::{Bits, Pack};

/// SplitMix64's increment, the golden ratio's odd word.
const GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// SplitMix64's output function (Stafford's mix 13): a bijection of the 64-bit words.
#[inline(always)]
fn mix<const L: usize>(z: Bits<L>) -> Bits<L> {
    let z = (z ^ (z >> 30)).wrapping_mul(Bits::splat(0xbf58_476d_1ce4_e5b9));
    let z = (z ^ (z >> 27)).wrapping_mul(Bits::splat(0x94d0_49bb_1331_11eb));
    z ^ (z >> 31)
}

/// The words of `L` samples, one per lane.
pub struct Stream<const L: usize> {
    state: Bits<L>,
    key: Bits<L>,
}

impl<const L: usize> Stream<L> {
    /// The words of samples `index` (one per lane) of a run keyed by `key`, each sample
    /// `stride` words long.
    #[inline(always)]
    pub fn new(key: [u64; 2], index: [u64; L], stride: u64) -> Self {
        let at = Bits(index).wrapping_mul(Bits::splat(stride.wrapping_mul(GAMMA)));
        Stream {
            state: Bits::splat(key[0]).wrapping_add(at),
            key: Bits::splat(key[1]),
        }
    }

    /// The next word of each lane's sample.
    #[inline(always)]
    pub fn word(&mut self) -> Bits<L> {
        self.state = self.state.wrapping_add(Bits::splat(GAMMA));
        mix(self.state) ^ self.key
    }

    /// Uniform on `{0, 1, …, 2⁵² − 1} · 2⁻⁵²` (the word's top 52 bits).
    #[inline(always)]
    pub fn uniform(&mut self) -> Pack<L> {
        let one = Bits::splat(1f64.to_bits());
        ((self.word() >> 12) | one).to_float() - Pack::splat(1.0)
    }

    /// Two independent standard normals (Box–Muller, two words): `√(−2 ln u₁)` times the
    /// cosine and sine of `2π u₂`, `u₁` uniform on `(k + ½) · 2⁻⁵²` (never 0 or 1, so the
    /// radius is finite and positive: the normals reach 8.57 standard deviations).
    #[inline(always)]
    pub fn normals(&mut self) -> (Pack<L>, Pack<L>) {
        let u1 = self.uniform() + Pack::splat(f64::EPSILON / 2.0);
        let u2 = self.uniform();
        let r = (Pack::splat(-2.0) * ln(u1)).sqrt();
        let (c, s) = cos_sin_2pi(u2);
        (r * c, r * s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SplitMix64 as its authors wrote it, one word at a time.
    fn splitmix(state: &mut u64) -> u64 {
        *state = state.wrapping_add(GAMMA);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    #[test]
    fn a_sample_reads_splitmix_at_its_own_place() {
        let key = [0x0123_4567_89ab_cdef, 0xfedc_ba98_7654_3210];
        let stride = 5;
        let mut s = Stream::<2>::new(key, [0, 3], stride);
        let mut g = key[0];
        let words: Vec<u64> = (0..4 * stride).map(|_| splitmix(&mut g) ^ key[1]).collect();
        for j in 0..stride as usize {
            let w = s.word();
            assert_eq!(w.0, [words[j], words[3 * stride as usize + j]]);
        }
    }

    #[test]
    fn uniforms_and_normals_are_in_their_ranges() {
        let mut s = Stream::<4>::new([7, 9], [0, 1, 2, 3], 1 << 20);
        let (mut sum, mut sq, mut n) = (0.0, 0.0, 0.0);
        for _ in 0..50_000 {
            let u = s.uniform();
            assert!(u.0.iter().all(|&x| (0.0..1.0).contains(&x)));
            let (a, b) = s.normals();
            for z in a.0.iter().chain(&b.0) {
                assert!(z.is_finite() && z.abs() < 8.6);
                sum += z;
                sq += z * z;
                n += 1.0;
            }
        }
        // 4·10⁵ normals: the mean within 5 standard errors of 0, the variance of 1.
        assert!((sum / n).abs() < 5.0 / n.sqrt(), "mean {}", sum / n);
        assert!(
            (sq / n - 1.0).abs() < 5.0 * (2.0 / n).sqrt(),
            "variance {}",
            sq / n
        );
    }
}
