//! Hints to the memory system: prefetches (for reading, or owned for writing) and the fence
//! that orders non-temporal stores. None changes any result.

use crate::api::{Batch, Operand};

/// Order the non-temporal stores before it ahead of every later store (`sfence`).
#[inline(always)]
pub(crate) fn fence() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE, in every x86-64.
    unsafe {
        std::arch::x86_64::_mm_sfence()
    };
}

/// Ask for every cache line of the `bytes` bytes at `p` to be brought to the second-level
/// cache. A hint: nothing is read, no effect on any result, and any address will do.
#[inline(always)]
pub(crate) fn prefetch(p: *const u8, bytes: usize) {
    #[cfg(target_arch = "x86_64")]
    lines::<{ std::arch::x86_64::_MM_HINT_T1 }>(p, bytes);
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (p, bytes);
}

/// Ask for every cache line of the `bytes` bytes at `p` to be brought to the first-level
/// cache, owned for writing (`prefetchw`): a later store then need not wait for the line.
/// A hint: nothing is read or written, and any address will do.
#[inline(always)]
pub(crate) fn prefetch_write(p: *const u8, bytes: usize) {
    #[cfg(target_arch = "x86_64")]
    lines::<{ std::arch::x86_64::_MM_HINT_ET0 }>(p, bytes);
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (p, bytes);
}

/// One prefetch of kind `HINT` for every cache line of the `bytes` bytes at `p`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn lines<const HINT: i32>(p: *const u8, bytes: usize) {
    let lead = p as usize % 64;
    let mut o = 0;
    while o < lead + bytes {
        // SAFETY: a prefetch never faults, whatever the address.
        unsafe {
            std::arch::x86_64::_mm_prefetch::<HINT>(p.wrapping_sub(lead).wrapping_add(o).cast())
        };
        o += 64;
    }
}

impl<T> Operand<'_, T> {
    /// Ask the caches for the entries `[a, b)` of every `parts` of the rows of impacts
    /// `start..start + count` (those that exist; nothing if shared), the gaps between rows
    /// included. A hint: no effect on any result, and nothing is read.
    #[inline(always)]
    pub(crate) fn prefetch(&self, start: usize, count: usize, a: usize, b: usize, parts: usize) {
        let end = (start + count).min(self.rows());
        if self.is_shared() || end <= start {
            return;
        }
        let total = (end - 1 - start) * self.stride() + self.len();
        let at = |x: usize| total * x / parts;
        let bytes = (at(b) - at(a)) * std::mem::size_of::<T>();
        let p = self.as_ptr().wrapping_add(start * self.stride() + at(a));
        prefetch(p.cast(), bytes);
    }
}

/// The per-impact operands of a batch (velocities included) as streams of rows, set once per
/// call, so that asking for a block of rows ahead ([`Streams::ask`]) is a few prefetches and
/// nothing else (no bounds, no shared operands: a hint needs neither).
pub(crate) struct Streams {
    first: [*const u8; 4],
    /// Bytes from one row to the next.
    row: [usize; 4],
    count: usize,
}

impl Streams {
    /// No streams: [`Streams::ask`] asks for nothing.
    #[inline(always)]
    pub(crate) fn none() -> Self {
        Streams {
            first: [std::ptr::null(); 4],
            row: [0; 4],
            count: 0,
        }
    }

    #[inline(always)]
    pub(crate) fn new<T>(batch: &Batch<'_, T>, v: &Operand<'_, T>) -> Self {
        let mut s = Self::none();
        let ops = [
            Some(batch.mass.operand()),
            batch.bilateral.as_ref(),
            Some(&batch.normal),
            Some(v),
        ];
        for x in ops.into_iter().flatten().filter(|x| !x.is_shared()) {
            s.first[s.count] = x.as_ptr().cast();
            s.row[s.count] = x.stride() * std::mem::size_of::<T>();
            s.count += 1;
        }
        s
    }

    /// Ask the caches for rows `start .. start + rows` of every stream.
    #[inline(always)]
    pub(crate) fn ask(&self, start: usize, rows: usize) {
        for s in 0..self.count {
            prefetch(
                self.first[s].wrapping_add(start * self.row[s]),
                rows * self.row[s],
            );
        }
    }
}

impl<T> Batch<'_, T> {
    /// Ask the caches for entries `[a, b)` of every `parts` of the per-impact operands'
    /// rows of impacts `start..start + count`, velocities `v` included (see
    /// [`Operand::prefetch`]).
    #[inline(always)]
    pub(crate) fn prefetch(
        &self,
        v: &Operand<'_, T>,
        start: usize,
        count: usize,
        a: usize,
        b: usize,
        parts: usize,
    ) {
        self.mass.operand().prefetch(start, count, a, b, parts);
        if let Some(g) = &self.bilateral {
            g.prefetch(start, count, a, b, parts);
        }
        self.normal.prefetch(start, count, a, b, parts);
        v.prefetch(start, count, a, b, parts);
    }
}
