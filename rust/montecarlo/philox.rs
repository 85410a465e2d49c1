//! Philox4x64-10 (Salmon, Moraes, Dror and Shaw, "Parallel random numbers: as easy as 1, 2,
//! 3", SC'11): a counter-based generator, the block of a 256-bit counter under a 128-bit key —
//! NumPy's `Philox` bit generator, bit for bit (tested against it). A sample's draws are keyed by its
//! index, so where and in which chunk it is drawn changes nothing.

const M0: u64 = 0xD2E7_470E_E14C_6C93;
const M1: u64 = 0xCA5A_8263_9512_1157;
const W0: u64 = 0x9E37_79B9_7F4A_7C15;
const W1: u64 = 0xBB67_AE85_84CA_A73B;

#[inline(always)]
fn mulhilo(a: u64, b: u64) -> (u64, u64) {
    let p = (a as u128) * (b as u128);
    (p as u64, (p >> 64) as u64)
}

/// The block of counter `c` under key `k`.
#[inline]
pub fn block(mut c: [u64; 4], mut k: [u64; 2]) -> [u64; 4] {
    for r in 0..10 {
        if r > 0 {
            k[0] = k[0].wrapping_add(W0);
            k[1] = k[1].wrapping_add(W1);
        }
        let (lo0, hi0) = mulhilo(M0, c[0]);
        let (lo1, hi1) = mulhilo(M1, c[2]);
        c = [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0];
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stream as NumPy's `Philox(key=k, counter=c)` gives it: the counter incremented (with
    /// carry), then its block's four words in order.
    #[derive(Clone, Debug)]
    struct Stream {
        key: [u64; 2],
        ctr: [u64; 4],
        buf: [u64; 4],
        pos: usize,
    }

    impl Stream {
        fn new(key: [u64; 2], ctr: [u64; 4]) -> Self {
            Stream {
                key,
                ctr,
                buf: [0; 4],
                pos: 4,
            }
        }

        #[inline]
        fn next(&mut self) -> u64 {
            if self.pos == 4 {
                for w in self.ctr.iter_mut() {
                    *w = w.wrapping_add(1);
                    if *w != 0 {
                        break;
                    }
                }
                self.buf = block(self.ctr, self.key);
                self.pos = 0;
            }
            self.pos += 1;
            self.buf[self.pos - 1]
        }
    }

    #[test]
    fn matches_numpy_philox() {
        // numpy.random.Philox(key=[0x0123456789abcdef, 0xfedcba9876543210],
        //                     counter=[5, 7, 11, 13]).random_raw(8)
        let mut s = Stream::new([0x0123456789abcdef, 0xfedcba9876543210], [5, 7, 11, 13]);
        let want = [
            0x26cfc2b924644904u64,
            0xe6f506c413f92975,
            0xca9bbad21cec2aa4,
            0x5f3b4b4e235d574c,
            0xe462f64aeb18bf0a,
            0xb4dce220c0c55532,
            0x9b519cd15ad90681,
            0x7f2c67dfef479d74,
        ];
        for w in want {
            assert_eq!(s.next(), w);
        }
        // the carry out of the first word: Philox(key=[0, 0], counter=[2**64 - 1, 0, 0, 0])
        let mut s = Stream::new([0, 0], [u64::MAX, 0, 0, 0]);
        let want = [
            0xe85facf8b3b067d6u64,
            0xfdbc6a61c123b5f8,
            0x349bde9a4b8d60c1,
            0x39212690df8b178a,
        ];
        for w in want {
            assert_eq!(s.next(), w);
        }
    }
}
