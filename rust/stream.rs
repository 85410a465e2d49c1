//! Writing a large batch's results around the caches. A worker solves its chunk a group of
//! [`GROUP`] impacts at a time into buffers of its own (which stay in L1), then copies each
//! group to its place with non-temporal stores: the destination's cache lines are written
//! without being read first. On the broadcast path, whose traffic is mostly its outputs,
//! those reads (the read-for-ownership of every output line) were near half of it. Small
//! batches, whose results the caller will read back from the caches, are written directly.

use crate::batch::Chunk;

/// Impacts per staged group: a multiple of every block's lane count.
const GROUP: usize = 128;

/// Batches whose outputs take fewer bytes than this are written directly.
pub(crate) const MIN_BYTES: usize = 16 << 20;

/// A worker's staging buffers: one group's outputs.
pub(crate) struct Staging<S> {
    m: usize,
    k: usize,
    on: bool,
    v: Vec<S>,
    dv: Vec<S>,
    mu: Vec<S>,
    lam: Vec<S>,
    status: Vec<u8>,
    energy_error: Vec<S>,
    cond: Vec<S>,
}

impl<S: Copy + Default> Staging<S> {
    /// For impacts of `m` coordinates and `k` bilateral rows; `on`: stage and stream (else
    /// [`Staging::run`] writes directly, and nothing is allocated).
    pub fn new(m: usize, k: usize, on: bool) -> Self {
        let buf = |w: usize| vec![S::default(); if on { GROUP * w } else { 0 }];
        Self {
            m,
            k,
            on,
            v: buf(m),
            dv: buf(m),
            mu: buf(1),
            lam: buf(k),
            status: vec![0; if on { GROUP } else { 0 }],
            energy_error: buf(1),
            cond: buf(1),
        }
    }

    /// Run `f` over `ch`: a group at a time into the staging buffers, each group then
    /// streamed to its place in `ch` (or, not `on`, over `ch` itself).
    pub fn run(&mut self, ch: Chunk<'_, S>, mut f: impl FnMut(Chunk<'_, S>)) {
        if !self.on {
            return f(ch);
        }
        let (m, k) = (self.m, self.k);
        let mut off = 0;
        while off < ch.len {
            let g = GROUP.min(ch.len - off);
            // An output not asked for is empty in `ch`, and in the staged chunk.
            fn part<'a, T>(buf: &'a mut [T], asked: &[T], len: usize) -> &'a mut [T] {
                if asked.is_empty() {
                    &mut []
                } else {
                    &mut buf[..len]
                }
            }
            f(Chunk {
                start: ch.start + off,
                len: g,
                v: &mut self.v[..g * m],
                dv: part(&mut self.dv, ch.dv, g * m),
                mu: &mut self.mu[..g],
                lam: part(&mut self.lam, ch.lam, g * k),
                status: &mut self.status[..g],
                energy_error: part(&mut self.energy_error, ch.energy_error, g),
                cond: part(&mut self.cond, ch.cond, g),
            });
            put(ch.v, &self.v, off, g, m);
            put(ch.dv, &self.dv, off, g, m);
            put(ch.mu, &self.mu, off, g, 1);
            put(ch.lam, &self.lam, off, g, k);
            put(ch.status, &self.status, off, g, 1);
            put(ch.energy_error, &self.energy_error, off, g, 1);
            put(ch.cond, &self.cond, off, g, 1);
            off += g;
        }
        fence();
    }
}

/// Group `off..off + g` (of `w` entries each) of an output from its staging buffer, unless
/// the output was not asked for.
fn put<T: Copy>(dst: &mut [T], src: &[T], off: usize, g: usize, w: usize) {
    if !dst.is_empty() {
        stream(&mut dst[off * w..(off + g) * w], &src[..g * w]);
    }
}

/// `dst ← src` with non-temporal stores for the whole 64-byte lines of `dst` (ordinary
/// copies for the partial lines at its ends). Followed, before the results are handed
/// over, by a [`fence`].
fn stream<T: Copy>(dst: &mut [T], src: &[T]) {
    assert_eq!(dst.len(), src.len());
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        let bytes = std::mem::size_of_val(src);
        let (d, s) = (dst.as_mut_ptr().cast::<u8>(), src.as_ptr().cast::<u8>());
        let head = d.align_offset(64).min(bytes);
        let body = head + (bytes - head) / 64 * 64;
        // SAFETY: `d` and `s` are valid for `bytes` bytes and do not overlap (a `&mut` and
        // a `&` slice); every stream store is to a 64-byte aligned address inside `dst`,
        // every load from inside `src` (unaligned loads).
        unsafe {
            std::ptr::copy_nonoverlapping(s, d, head);
            let mut i = head;
            while i < body {
                #[cfg(target_feature = "avx512f")]
                _mm512_stream_si512(d.add(i).cast(), _mm512_loadu_si512(s.add(i).cast()));
                #[cfg(not(target_feature = "avx512f"))]
                for q in 0..4 {
                    let x = _mm_loadu_si128(s.add(i + 16 * q).cast());
                    _mm_stream_si128(d.add(i + 16 * q).cast(), x);
                }
                i += 64;
            }
            std::ptr::copy_nonoverlapping(s.add(body), d.add(body), bytes - body);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    dst.copy_from_slice(src);
}

/// Order the non-temporal stores before whatever follows (the hand-over of the chunk).
fn fence() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a store fence has no preconditions.
    unsafe {
        std::arch::x86_64::_mm_sfence()
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streamed_copies_are_copies_at_every_alignment_and_length() {
        let src: Vec<f64> = (0..600).map(|i| i as f64 * 1.5 - 7.0).collect();
        for off in 0..9 {
            for len in [0, 1, 7, 8, 9, 63, 64, 65, 200, 591] {
                let mut dst = vec![f64::NAN; 600 + 16];
                stream(&mut dst[off..off + len], &src[..len]);
                fence();
                assert_eq!(
                    &dst[off..off + len],
                    &src[..len],
                    "offset {off}, length {len}"
                );
                assert!(dst[..off]
                    .iter()
                    .chain(&dst[off + len..])
                    .all(|x| x.is_nan()));
            }
        }
        let bytes: Vec<u8> = (0..300).map(|i| i as u8).collect();
        for off in 0..70 {
            let mut dst = vec![0xAAu8; 400];
            stream(&mut dst[off..off + 300], &bytes);
            assert_eq!(&dst[off..off + 300], &bytes[..]);
        }
    }
}
