//! Output memory recycled across calls. A batch of millions writes its results to fresh
//! memory, and the operating system zeroes every fresh page before the first write: for
//! the cheap scenes that costs about as much as the solve itself. So the vectors of a
//! batch's results, once their owner lets go of them (the Python arrays, through the
//! bindings), are kept — a bounded number of bytes — and the next batch that needs a
//! vector of about that size takes one back. Its stale contents are harmless: every entry
//! of every output asked for is written for every impact (tested with garbage-filled
//! buffers).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Vectors smaller than this (16 KiB) are cheap to get fresh and are not kept; from about
/// this size on, a batch's page faults can outweigh its solve (docs/performance.md).
pub const MIN_BYTES: usize = 1 << 14;
/// At most this many bytes are kept in all.
pub const MAX_BYTES: usize = 1 << 29;
/// At most this many vectors of one element type are kept (a few batches' outputs).
const MAX_KEPT: usize = 16;

static KEPT_BYTES: AtomicUsize = AtomicUsize::new(0);

/// An element type whose vectors are recycled.
pub trait Pooled: Copy + Default + Send + 'static {
    fn kept() -> &'static Mutex<Vec<Vec<Self>>>;
}

macro_rules! pooled {
    ($($t:ty),*) => {$(
        impl Pooled for $t {
            fn kept() -> &'static Mutex<Vec<Vec<Self>>> {
                static KEPT: Mutex<Vec<Vec<$t>>> = Mutex::new(Vec::new());
                &KEPT
            }
        }
    )*};
}
pooled!(f64, f32, u8, i64);

fn bytes<T>(v: &Vec<T>) -> usize {
    v.capacity() * std::mem::size_of::<T>()
}

/// `len` entries of a vector, from its first 64-byte line boundary on when the vector is
/// large enough to be recycled (so that a batch's results can be written a whole line at a
/// time, with non-temporal stores: see `carom::STREAM_BYTES`), else from its first
/// entry.
#[derive(Clone, Debug)]
pub struct Lines<T> {
    vec: Vec<T>,
    start: usize,
    len: usize,
}

impl<T> Lines<T> {
    /// The entries as a vector of their own: the one behind if they are all of it, else a
    /// copy.
    pub fn into_vec(self) -> Vec<T>
    where
        T: Clone,
    {
        if self.start == 0 && self.len == self.vec.len() {
            self.vec
        } else {
            self.to_vec()
        }
    }
}

impl<T> Default for Lines<T> {
    fn default() -> Self {
        Vec::new().into()
    }
}

impl<T> From<Vec<T>> for Lines<T> {
    fn from(vec: Vec<T>) -> Self {
        let len = vec.len();
        Self { vec, start: 0, len }
    }
}

impl<T> std::ops::Deref for Lines<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.vec[self.start..self.start + self.len]
    }
}

impl<T> std::ops::DerefMut for Lines<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        &mut self.vec[self.start..self.start + self.len]
    }
}

impl<'a, T> IntoIterator for &'a Lines<T> {
    type Item = &'a T;
    type IntoIter = std::slice::Iter<'a, T>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl<T: PartialEq> PartialEq for Lines<T> {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

/// Entries of room for a start on a line.
fn pad<T>() -> usize {
    64 / std::mem::size_of::<T>().max(1)
}

/// `len` entries to be overwritten, on a line if large: of a kept vector long enough and
/// at most about twice (stale contents), else of fresh zeroed memory. Never waits for a
/// lock (a contended or poisoned pool just means fresh memory).
pub fn take<T: Pooled>(len: usize) -> Lines<T> {
    if len * std::mem::size_of::<T>() < MIN_BYTES {
        return zeroed(len).into();
    }
    let need = len + pad::<T>();
    let kept = T::kept().try_lock().ok().and_then(|mut kept| {
        let fit = (0..kept.len())
            .filter(|&i| (need..=2 * need).contains(&kept[i].len()))
            .min_by_key(|&i| kept[i].len())?;
        let v = kept.swap_remove(fit);
        KEPT_BYTES.fetch_sub(bytes(&v), Ordering::Relaxed);
        Some(v)
    });
    let vec = kept.unwrap_or_else(|| zeroed(need));
    let start = vec.as_ptr().align_offset(64).min(vec.len() - len);
    Lines { vec, start, len }
}

/// Keep the vector behind `v` for a later [`take`] if it is worth it and there is room
/// (the oldest kept vectors make way); else drop it.
#[cfg_attr(not(feature = "python"), allow(dead_code))] // called by the bindings only
pub fn give<T: Pooled>(v: Lines<T>) {
    let v = v.vec;
    let b = bytes(&v);
    if !(MIN_BYTES..=MAX_BYTES).contains(&b) {
        return;
    }
    let Ok(mut kept) = T::kept().try_lock() else {
        return;
    };
    while !kept.is_empty()
        && (kept.len() >= MAX_KEPT || KEPT_BYTES.load(Ordering::Relaxed) + b > MAX_BYTES)
    {
        let old = kept.remove(0);
        KEPT_BYTES.fetch_sub(bytes(&old), Ordering::Relaxed);
    }
    if KEPT_BYTES.load(Ordering::Relaxed) + b <= MAX_BYTES {
        KEPT_BYTES.fetch_add(b, Ordering::Relaxed);
        kept.push(v);
    }
}

/// Drop every kept vector; returns the bytes released.
#[cfg_attr(not(feature = "python"), allow(dead_code))] // called by the bindings only
pub fn release() -> usize {
    fn one<T: Pooled>() -> usize {
        let mut kept = T::kept().lock().unwrap_or_else(|p| p.into_inner());
        let b: usize = kept.iter().map(bytes).sum();
        kept.clear();
        KEPT_BYTES.fetch_sub(b, Ordering::Relaxed);
        b
    }
    one::<f64>() + one::<f32>() + one::<u8>() + one::<i64>()
}

/// Bytes kept now.
#[cfg(test)]
fn kept_bytes() -> usize {
    KEPT_BYTES.load(Ordering::Relaxed)
}

/// A zeroed vector. A large one comes from fresh pages (calloc does not touch them), so
/// before the first write they are marked for transparent huge pages: a batch of millions
/// otherwise spends more time in page faults than in arithmetic.
pub fn zeroed<T: Clone + Default>(len: usize) -> Vec<T> {
    let v = vec![T::default(); len];
    huge_pages(&v);
    v
}

#[cfg(target_os = "linux")]
fn huge_pages<T>(v: &[T]) {
    const HUGE: usize = 2 << 20;
    const MADV_HUGEPAGE: i32 = 14;
    extern "C" {
        fn madvise(addr: *mut std::ffi::c_void, len: usize, advice: i32) -> i32;
    }
    let bytes = std::mem::size_of_val(v);
    if bytes < 4 * HUGE {
        return;
    }
    let start = v.as_ptr() as usize;
    let aligned = start.div_ceil(HUGE) * HUGE;
    let end = (start + bytes) / HUGE * HUGE;
    if end > aligned {
        // SAFETY: advice only, on whole pages inside the vector's own allocation; failure
        // (e.g. huge pages disabled) changes nothing but speed.
        unsafe {
            madvise(
                aligned as *mut std::ffi::c_void,
                end - aligned,
                MADV_HUGEPAGE,
            );
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn huge_pages<T>(_: &[T]) {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kept_vectors_come_back_for_a_similar_size_only() {
        let n = MIN_BYTES / 8 * 3;
        let mut v: Lines<f32> = take(n);
        assert_eq!(v.len(), n);
        assert_eq!(v.as_ptr() as usize % 64, 0, "on a line");
        v.fill(7.0);
        let ptr = v.as_ptr();
        give(v);
        assert!(kept_bytes() >= n * 4);
        let small: Lines<f32> = take(n / 3); // more than twice too long: not this one
        assert_ne!(small.as_ptr(), ptr);
        let w: Lines<f32> = take(n - 5);
        assert_eq!((w.as_ptr(), w.len(), w[0]), (ptr, n - 5, 7.0));
        give(Lines::from(vec![0u8; 10])); // too small to keep
        give(w);
        assert!(release() >= n * 4);
        let fresh: Lines<f32> = take(n);
        assert!(fresh.iter().all(|&x| x == 0.0));
        assert_eq!(fresh.as_ptr() as usize % 64, 0, "on a line");
        let tiny: Lines<u8> = take(5);
        assert_eq!((tiny.len(), tiny.into_vec().len()), (5, 5));
    }
}
