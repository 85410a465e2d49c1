//! The moves between a batch's rows and a block's lanes: `L` rows of `m` entries (one
//! impact each; in, each row contiguous, anywhere; out, one after another as the caller's
//! C-ordered arrays hold them) into `m` columns of `L` lanes, and back.
//!
//! These are pure moves of bits. Where the lanes fill one register — AVX-512's (8 × 64-bit
//! or 16 × 32-bit entries) or AVX2's (4 × 64-bit or 8 × 32-bit) — the rows are loaded as
//! vectors and transposed in registers, a square of entries at a time: 2 to 4 shuffles per
//! register instead of one insert or extract per entry. Elsewhere an entry-by-entry loop.
//! Out to results far beyond the caches, AVX-512's transposed rows can be packed into whole
//! 64-byte lines and streamed with non-temporal stores ([`lanes_to_lines`]).

use std::marker::PhantomData;

use crate::api::Operand;

/// `L` rows read in place: row `l` is `len` entries at `first + l·stride` (`stride ≥ len`),
/// each borrowed for `'a`, the memory between them not (see [`Operand`]).
#[derive(Clone, Copy)]
pub struct Rows<'a, T, const L: usize> {
    first: *const T,
    len: usize,
    stride: usize,
    _rows: PhantomData<&'a [T]>,
}

impl<'a, T, const L: usize> Rows<'a, T, L> {
    /// # Safety
    /// For every `l < L`, the `len` entries at `first + l·stride` are valid as a `&'a [T]`.
    #[inline(always)]
    pub unsafe fn from_raw_parts(first: *const T, len: usize, stride: usize) -> Self {
        Self {
            first,
            len,
            stride,
            _rows: PhantomData,
        }
    }
    /// Row `l`.
    #[inline(always)]
    pub fn row(&self, l: usize) -> &'a [T] {
        assert!(l < L);
        // SAFETY: row `l < L` is valid for `'a` (`from_raw_parts`).
        unsafe { std::slice::from_raw_parts(self.first.add(l * self.stride), self.len) }
    }
}

impl<'a, T> Operand<'a, T> {
    /// The rows of impacts `start..start + L`, in place; `None` if shared.
    #[inline(always)]
    pub(crate) fn span<const L: usize>(&self, start: usize) -> Option<Rows<'a, T, L>> {
        if self.is_shared() {
            return None;
        }
        assert!(
            start + L <= self.rows(),
            "rows {start}.. of an operand of {}",
            self.rows()
        );
        // SAFETY: rows `start..start + L` exist (checked), each `len` entries borrowed for
        // `'a` (`Operand::from_raw_parts`).
        Some(unsafe {
            Rows::from_raw_parts(
                self.as_ptr().add(start * self.stride()),
                self.len(),
                self.stride(),
            )
        })
    }
}

/// `dst[t][l] = rows[l][t]` for `t < m`, `l < L`: the first `m` entries of each row.
#[inline(always)]
pub fn rows_to_lanes<T: Copy, const L: usize>(m: usize, rows: Rows<'_, T, L>, dst: &mut [[T; L]]) {
    assert!(m <= rows.len);
    // Both cases inline, the common one with the stride a constant: a call that takes `dst`
    // would keep a kernel's columns in memory (on the stack, `points::OnStack`, the compiler
    // keeps them in registers only if it sees every access).
    if rows.stride == m {
        // SAFETY: `rows` vouches for its `L` rows of `len ≥ m` entries.
        unsafe { moves(m, rows.first, m, &mut dst[..m]) };
    } else {
        // SAFETY: as above.
        unsafe { moves(m, rows.first, rows.stride, &mut dst[..m]) };
    }

    /// # Safety
    /// Row `l < L` is `m` readable entries at `src + l·stride`.
    #[inline(always)]
    unsafe fn moves<T: Copy, const L: usize>(
        m: usize,
        src: *const T,
        stride: usize,
        dst: &mut [[T; L]],
    ) {
        #[cfg(target_arch = "x86_64")]
        if let Some(w) = Reg::of::<T, L>() {
            // SAFETY: as above, `dst` holds `m·L` entries of `T`, whose size is the width
            // `w` handles.
            unsafe { w.rows_to_lanes(m, src.cast(), stride, dst.as_mut_ptr().cast()) };
            return;
        }
        // SAFETY: as above.
        unsafe { portable::rows_to_lanes(m, src, stride, dst) };
    }
}

/// `dst[l·m + t] = src[t][l]` for `t < m`, `l < L`: the lanes out to `L` rows of `m`.
#[inline(always)]
pub fn lanes_to_rows<T: Copy, const L: usize>(m: usize, src: &[[T; L]], dst: &mut [T]) {
    let (src, dst) = (&src[..m], &mut dst[..L * m]);
    #[cfg(target_arch = "x86_64")]
    if let Some(w) = Reg::of::<T, L>() {
        // SAFETY: as in `rows_to_lanes`.
        unsafe { w.lanes_to_rows(m, src.as_ptr().cast(), dst.as_mut_ptr().cast()) };
        return;
    }
    portable::lanes_to_rows(m, src, dst);
}

/// As [`lanes_to_rows`], but written with non-temporal stores of whole 64-byte lines (no
/// line read before it is written, none kept in the caches) when the build has AVX-512,
/// `L` fills a vector, `m ≤ L` with each vector of the result meeting at most four rows
/// (`m ≥ 2` for 64-bit entries, `m ≥ 4` for 32-bit) and `dst` starts on a line; else as
/// [`lanes_to_rows`]. The caller ends a run of such stores with [`super::hints::fence`]
/// before anyone else reads `dst`.
#[inline(always)]
pub fn lanes_to_lines<T: Copy, const L: usize>(m: usize, src: &[[T; L]], dst: &mut [T]) {
    let (src, dst) = (&src[..m], &mut dst[..L * m]);
    #[cfg(target_arch = "x86_64")]
    if let Some(w) = Reg::of::<T, L>() {
        if x86::packs_rows(w, m) && (dst.as_ptr() as usize).is_multiple_of(64) {
            // SAFETY: as in `rows_to_lanes`; `dst` on a line; rows of `m` packed.
            unsafe { w.lanes_to_lines(m, src.as_ptr().cast(), dst.as_mut_ptr().cast()) };
            return;
        }
    }
    lanes_to_rows(m, src, dst);
}

/// Whether [`lanes_to_lines`] streams rows of `m` (given a destination on a line).
#[cfg(all(test, target_arch = "x86_64"))]
fn streams<T, const L: usize>(m: usize) -> bool {
    Reg::of::<T, L>().is_some_and(|w| x86::packs_rows(w, m))
}

/// `dst ← x` (one vector of lanes), streamed under the conditions of [`lanes_to_lines`].
#[inline(always)]
pub fn lane_to_line<T: Copy, const L: usize>(x: &[T; L], dst: &mut [T]) {
    let dst = &mut dst[..L];
    #[cfg(target_arch = "x86_64")]
    if let Some(w) = Reg::of::<T, L>().filter(|w| w.is_line()) {
        if (dst.as_ptr() as usize).is_multiple_of(64) {
            // SAFETY: `x` and `dst` hold one vector of entries of the width `w` handles;
            // `dst` on a line.
            unsafe { w.stream(x.as_ptr().cast(), dst.as_mut_ptr().cast()) };
            return;
        }
    }
    dst.copy_from_slice(x);
}

/// The entry-by-entry moves (any target, any lane count).
mod portable {
    /// # Safety
    /// Row `l < L` is `m` readable entries at `src + l·stride`.
    #[inline(always)]
    pub(super) unsafe fn rows_to_lanes<T: Copy, const L: usize>(
        m: usize,
        src: *const T,
        stride: usize,
        dst: &mut [[T; L]],
    ) {
        for (t, d) in dst[..m].iter_mut().enumerate() {
            for l in 0..L {
                // SAFETY: entry `t < m` of row `l < L` (see above).
                d[l] = unsafe { *src.add(l * stride + t) };
            }
        }
    }

    #[inline(always)]
    pub(super) fn lanes_to_rows<T: Copy, const L: usize>(m: usize, src: &[[T; L]], dst: &mut [T]) {
        for (t, s) in src[..m].iter().enumerate() {
            for l in 0..L {
                dst[l * m + t] = s[l];
            }
        }
    }
}

/// A register full of lanes: AVX-512's 8 entries of 64 bits or 16 of 32, AVX2's 4 of 64
/// or 8 of 32.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
enum Reg {
    Z64,
    Z32,
    Y64,
    Y32,
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Reg;
    use std::arch::x86_64::*;

    impl Reg {
        #[inline(always)]
        pub(super) fn of<T, const L: usize>() -> Option<Self> {
            match (std::mem::size_of::<T>(), L) {
                (8, 8) => Some(Reg::Z64),
                (4, 16) => Some(Reg::Z32),
                (8, 4) => Some(Reg::Y64),
                (4, 8) => Some(Reg::Y32),
                _ => None,
            }
        }

        /// Whether the register is a whole 64-byte line (AVX-512).
        #[inline(always)]
        pub(super) fn is_line(self) -> bool {
            matches!(self, Reg::Z64 | Reg::Z32)
        }

        /// `dst` (`m` vectors) from `L` rows of `m` at `src`, `stride` entries apart, `T`
        /// seen as 64- or 32-bit entries.
        ///
        /// # Safety
        /// Row `l < L` readable for `m` entries at `src + l·stride`, `dst` writable for
        /// `m·L`, entries of this width; `L` is the vector's count of entries.
        #[inline(always)]
        pub(super) unsafe fn rows_to_lanes(
            self,
            m: usize,
            src: *const u8,
            stride: usize,
            dst: *mut u8,
        ) {
            // SAFETY: the contract above, for the entries of this width.
            unsafe {
                match self {
                    Reg::Z64 => rows_to_lanes::<__m512d, 8>(m, src.cast(), stride, dst.cast()),
                    Reg::Z32 => rows_to_lanes::<__m512, 16>(m, src.cast(), stride, dst.cast()),
                    Reg::Y64 => rows_to_lanes::<__m256d, 4>(m, src.cast(), stride, dst.cast()),
                    Reg::Y32 => rows_to_lanes::<__m256, 8>(m, src.cast(), stride, dst.cast()),
                }
            }
        }

        /// `dst` (`L` rows of `m`) from `src` (`m` vectors).
        ///
        /// # Safety
        /// `src` readable for `m·L` entries, `dst` writable for `L·m`, entries of this width.
        #[inline(always)]
        pub(super) unsafe fn lanes_to_rows(self, m: usize, src: *const u8, dst: *mut u8) {
            // SAFETY: the contract above, for the entries of this width.
            unsafe {
                match self {
                    Reg::Z64 => lanes_to_rows::<__m512d, 8>(m, src.cast(), dst.cast()),
                    Reg::Z32 => lanes_to_rows::<__m512, 16>(m, src.cast(), dst.cast()),
                    Reg::Y64 => lanes_to_rows::<__m256d, 4>(m, src.cast(), dst.cast()),
                    Reg::Y32 => lanes_to_rows::<__m256, 8>(m, src.cast(), dst.cast()),
                }
            }
        }
    }

    impl Reg {
        /// `dst` (`L` rows of `m`, on a line) from `src` (`m` vectors), streamed.
        ///
        /// # Safety
        /// As [`Reg::lanes_to_rows`]; `dst` 64-byte aligned; `packs_rows(self, m)`.
        #[inline(always)]
        pub(super) unsafe fn lanes_to_lines(self, m: usize, src: *const u8, dst: *mut u8) {
            // SAFETY: the contract above, for the entries of this width.
            unsafe {
                match self {
                    Reg::Z64 => {
                        lanes_to_lines::<__m512d, 8>(m, src.cast(), dst.cast(), &PACKS64.packs[m])
                    }
                    Reg::Z32 => {
                        lanes_to_lines::<__m512, 16>(m, src.cast(), dst.cast(), &PACKS32.packs[m])
                    }
                    Reg::Y64 | Reg::Y32 => unreachable!("AVX2 rows are not packed into lines"),
                }
            }
        }

        /// One vector (a whole line, `is_line`) from `src` streamed to `dst`.
        ///
        /// # Safety
        /// `src` readable and `dst` (64-byte aligned) writable for one vector's entries.
        #[inline(always)]
        pub(super) unsafe fn stream(self, src: *const u8, dst: *mut u8) {
            // SAFETY: AVX-512F; the pointers as the contract above says.
            unsafe {
                match self {
                    Reg::Z64 => _mm512_stream_pd(dst.cast(), _mm512_loadu_pd(src.cast())),
                    Reg::Z32 => _mm512_stream_ps(dst.cast(), _mm512_loadu_ps(src.cast())),
                    Reg::Y64 | Reg::Y32 => unreachable!("AVX2 vectors are half a line"),
                }
            }
        }
    }

    /// A vector of `N` entries and the moves the transposes need. All unsafe: its level's
    /// features (the kernels' leaves have them), and pointers readable or writable for the
    /// entries named.
    trait Vector<const N: usize>: Copy {
        type Entry;
        fn zero() -> Self;
        /// The first `n` entries at `p`, zeros after.
        unsafe fn load_first(n: usize, p: *const Self::Entry) -> Self;
        unsafe fn load(p: *const Self::Entry) -> Self;
        unsafe fn store(p: *mut Self::Entry, v: Self);
        /// The first `n` entries of `v` to `p`.
        unsafe fn store_first(n: usize, p: *mut Self::Entry, v: Self);
        /// `out[t][l] = r[l][t]`.
        unsafe fn transpose(r: [Self; N]) -> [Self; N];
    }

    /// The permutes and streaming stores that pack transposed rows into lines (AVX-512).
    trait Packed<const N: usize>: Vector<N> {
        /// An entry index of the permutes, as wide as an entry.
        type Index: Copy;
        /// Entry `i` of the result: entry `idx[i] mod N` of `a` if `idx[i] < N`, else of `b`.
        unsafe fn permute2(a: Self, idx: &[Self::Index; N], b: Self) -> Self;
        /// `out` with entry `i` replaced by entry `idx[i]` of `a` where bit `i` of `mask` is set.
        unsafe fn permute_into(out: Self, mask: u32, idx: &[Self::Index; N], a: Self) -> Self;
        /// A non-temporal store to `p`, 64-byte aligned.
        unsafe fn stream(p: *mut Self::Entry, v: Self);
    }

    impl Vector<8> for __m512d {
        type Entry = f64;
        #[inline(always)]
        fn zero() -> Self {
            // SAFETY: AVX-512F.
            unsafe { _mm512_setzero_pd() }
        }
        #[inline(always)]
        unsafe fn load_first(n: usize, p: *const f64) -> Self {
            // SAFETY: AVX-512F; `p` readable for the `n` entries loaded (the others masked).
            unsafe { _mm512_maskz_loadu_pd(((1u32 << n) - 1) as __mmask8, p) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f64) -> Self {
            // SAFETY: AVX-512F; `p` readable for 8 entries.
            unsafe { _mm512_loadu_pd(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f64, v: Self) {
            // SAFETY: AVX-512F; `p` writable for 8 entries.
            unsafe { _mm512_storeu_pd(p, v) }
        }
        #[inline(always)]
        unsafe fn store_first(n: usize, p: *mut f64, v: Self) {
            // SAFETY: AVX-512F; `p` writable for the `n` entries stored (the others masked).
            unsafe { _mm512_mask_storeu_pd(p, ((1u32 << n) - 1) as __mmask8, v) }
        }
        #[inline(always)]
        unsafe fn transpose(r: [Self; 8]) -> [Self; 8] {
            // SAFETY: AVX-512F.
            unsafe { transpose8(r) }
        }
    }

    impl Packed<8> for __m512d {
        type Index = u64;
        #[inline(always)]
        unsafe fn permute2(a: Self, idx: &[u64; 8], b: Self) -> Self {
            // SAFETY: AVX-512F; `idx` is 64 readable bytes.
            unsafe { _mm512_permutex2var_pd(a, _mm512_loadu_si512(idx.as_ptr().cast()), b) }
        }
        #[inline(always)]
        unsafe fn permute_into(out: Self, mask: u32, idx: &[u64; 8], a: Self) -> Self {
            // SAFETY: AVX-512F; `idx` is 64 readable bytes.
            unsafe {
                let idx = _mm512_loadu_si512(idx.as_ptr().cast());
                _mm512_mask_permutexvar_pd(out, mask as __mmask8, idx, a)
            }
        }
        #[inline(always)]
        unsafe fn stream(p: *mut f64, v: Self) {
            // SAFETY: AVX-512F; `p` writable for 8 entries and on a line.
            unsafe { _mm512_stream_pd(p, v) }
        }
    }

    impl Vector<16> for __m512 {
        type Entry = f32;
        #[inline(always)]
        fn zero() -> Self {
            // SAFETY: AVX-512F.
            unsafe { _mm512_setzero_ps() }
        }
        #[inline(always)]
        unsafe fn load_first(n: usize, p: *const f32) -> Self {
            // SAFETY: AVX-512F; `p` readable for the `n` entries loaded (the others masked).
            unsafe { _mm512_maskz_loadu_ps(((1u32 << n) - 1) as __mmask16, p) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> Self {
            // SAFETY: AVX-512F; `p` readable for 16 entries.
            unsafe { _mm512_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: Self) {
            // SAFETY: AVX-512F; `p` writable for 16 entries.
            unsafe { _mm512_storeu_ps(p, v) }
        }
        #[inline(always)]
        unsafe fn store_first(n: usize, p: *mut f32, v: Self) {
            // SAFETY: AVX-512F; `p` writable for the `n` entries stored (the others masked).
            unsafe { _mm512_mask_storeu_ps(p, ((1u32 << n) - 1) as __mmask16, v) }
        }
        #[inline(always)]
        unsafe fn transpose(r: [Self; 16]) -> [Self; 16] {
            // SAFETY: AVX-512F.
            unsafe { transpose16(r) }
        }
    }

    impl Packed<16> for __m512 {
        type Index = u32;
        #[inline(always)]
        unsafe fn permute2(a: Self, idx: &[u32; 16], b: Self) -> Self {
            // SAFETY: AVX-512F; `idx` is 64 readable bytes.
            unsafe { _mm512_permutex2var_ps(a, _mm512_loadu_si512(idx.as_ptr().cast()), b) }
        }
        #[inline(always)]
        unsafe fn permute_into(out: Self, mask: u32, idx: &[u32; 16], a: Self) -> Self {
            // SAFETY: AVX-512F; `idx` is 64 readable bytes.
            unsafe {
                let idx = _mm512_loadu_si512(idx.as_ptr().cast());
                _mm512_mask_permutexvar_ps(out, mask as __mmask16, idx, a)
            }
        }
        #[inline(always)]
        unsafe fn stream(p: *mut f32, v: Self) {
            // SAFETY: AVX-512F; `p` writable for 16 entries and on a line.
            unsafe { _mm512_stream_ps(p, v) }
        }
    }

    impl Vector<4> for __m256d {
        type Entry = f64;
        #[inline(always)]
        fn zero() -> Self {
            // SAFETY: AVX.
            unsafe { _mm256_setzero_pd() }
        }
        #[inline(always)]
        unsafe fn load_first(n: usize, p: *const f64) -> Self {
            // SAFETY: AVX2; `p` readable for the `n` entries loaded (the others masked, which
            // do not fault).
            unsafe { _mm256_maskload_pd(p, first64(n)) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f64) -> Self {
            // SAFETY: AVX; `p` readable for 4 entries.
            unsafe { _mm256_loadu_pd(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f64, v: Self) {
            // SAFETY: AVX; `p` writable for 4 entries.
            unsafe { _mm256_storeu_pd(p, v) }
        }
        #[inline(always)]
        unsafe fn store_first(n: usize, p: *mut f64, v: Self) {
            // SAFETY: AVX2; `p` writable for the `n` entries stored (the others masked).
            unsafe { _mm256_maskstore_pd(p, first64(n), v) }
        }
        #[inline(always)]
        unsafe fn transpose(r: [Self; 4]) -> [Self; 4] {
            // SAFETY: AVX; register shuffles only. Pairs of rows interleaved, then halves.
            unsafe {
                let t0 = _mm256_unpacklo_pd(r[0], r[1]);
                let t1 = _mm256_unpackhi_pd(r[0], r[1]);
                let t2 = _mm256_unpacklo_pd(r[2], r[3]);
                let t3 = _mm256_unpackhi_pd(r[2], r[3]);
                [
                    _mm256_permute2f128_pd::<0x20>(t0, t2),
                    _mm256_permute2f128_pd::<0x20>(t1, t3),
                    _mm256_permute2f128_pd::<0x31>(t0, t2),
                    _mm256_permute2f128_pd::<0x31>(t1, t3),
                ]
            }
        }
    }

    impl Vector<8> for __m256 {
        type Entry = f32;
        #[inline(always)]
        fn zero() -> Self {
            // SAFETY: AVX.
            unsafe { _mm256_setzero_ps() }
        }
        #[inline(always)]
        unsafe fn load_first(n: usize, p: *const f32) -> Self {
            // SAFETY: AVX2; `p` readable for the `n` entries loaded (the others masked).
            unsafe { _mm256_maskload_ps(p, first32(n)) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> Self {
            // SAFETY: AVX; `p` readable for 8 entries.
            unsafe { _mm256_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: Self) {
            // SAFETY: AVX; `p` writable for 8 entries.
            unsafe { _mm256_storeu_ps(p, v) }
        }
        #[inline(always)]
        unsafe fn store_first(n: usize, p: *mut f32, v: Self) {
            // SAFETY: AVX2; `p` writable for the `n` entries stored (the others masked).
            unsafe { _mm256_maskstore_ps(p, first32(n), v) }
        }
        #[inline(always)]
        unsafe fn transpose(r: [Self; 8]) -> [Self; 8] {
            // SAFETY: AVX; register shuffles only. Pairs of rows interleaved (`t`), then
            // 64-bit pairs of four rows (`u[4q + c]`: column c of rows 4q..4q+4 in the low
            // half, column c + 4 in the high), then halves.
            unsafe {
                let t: [__m256; 8] = array(
                    #[inline(always)]
                    |i| {
                        let (a, b) = (r[2 * (i / 2)], r[2 * (i / 2) + 1]);
                        if i % 2 == 0 {
                            _mm256_unpacklo_ps(a, b)
                        } else {
                            _mm256_unpackhi_ps(a, b)
                        }
                    },
                );
                let u: [__m256; 8] = array(
                    #[inline(always)]
                    |i| {
                        let (q, c) = (i / 4, i % 4);
                        let (a, b) = (t[4 * q + c / 2], t[4 * q + 2 + c / 2]);
                        if c % 2 == 0 {
                            _mm256_shuffle_ps::<0x44>(a, b)
                        } else {
                            _mm256_shuffle_ps::<0xEE>(a, b)
                        }
                    },
                );
                array(
                    #[inline(always)]
                    |c| {
                        if c < 4 {
                            _mm256_permute2f128_ps::<0x20>(u[c], u[4 + c])
                        } else {
                            _mm256_permute2f128_ps::<0x31>(u[c - 4], u[c])
                        }
                    },
                )
            }
        }
    }

    /// `[f(0), …, f(N − 1)]`, every call inlined: `std::array::from_fn` may not be, and
    /// then the intrinsics in `f`, compiled without the level's features, are calls.
    #[inline(always)]
    fn array<V: Copy, const N: usize>(mut f: impl FnMut(usize) -> V) -> [V; N] {
        let mut o = [f(0); N];
        for (i, x) in o.iter_mut().enumerate().skip(1) {
            *x = f(i);
        }
        o
    }

    /// All-ones in the 64-bit entries `i < n` (`n ≤ 4`).
    ///
    /// # Safety
    /// AVX2.
    #[inline(always)]
    unsafe fn first64(n: usize) -> __m256i {
        // SAFETY: AVX2.
        unsafe { _mm256_cmpgt_epi64(_mm256_set1_epi64x(n as i64), _mm256_setr_epi64x(0, 1, 2, 3)) }
    }

    /// All-ones in the 32-bit entries `i < n` (`n ≤ 8`).
    ///
    /// # Safety
    /// AVX2.
    #[inline(always)]
    unsafe fn first32(n: usize) -> __m256i {
        // SAFETY: AVX2.
        unsafe {
            let i = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
            _mm256_cmpgt_epi32(_mm256_set1_epi32(n as i32), i)
        }
    }

    /// `N` rows of `m` at `src` (`stride` entries apart) into `m` vectors at `dst`, `N`
    /// columns at a time. (With `stride = m` the rows are one readable run of `N·m`
    /// entries.)
    ///
    /// # Safety
    /// AVX-512F; row `l < N` readable for `m` entries at `src + l·stride`, `dst` writable
    /// for `m·N` entries.
    #[inline(always)]
    unsafe fn rows_to_lanes<V: Vector<N>, const N: usize>(
        m: usize,
        src: *const V::Entry,
        stride: usize,
        dst: *mut V::Entry,
    ) {
        let mut c0 = 0;
        while c0 < m {
            let w = (m - c0).min(N);
            // Rows one after another (`stride = m`): a whole vector from the row on holds the
            // next row's first entries, read (a plain load, where a masked one takes a shuffle
            // port too) and left in the columns past `m`, unused; but past the last row's end.
            let r: [V; N] = array(
                #[inline(always)]
                |l| {
                    // SAFETY: entries `c0..c0 + w` of row `l` are readable; a whole vector is
                    // read only where it ends inside the rows' one run of `N·m` entries.
                    unsafe {
                        if stride == m && l * m + c0 + N <= N * m {
                            V::load(src.add(l * stride + c0))
                        } else {
                            V::load_first(w, src.add(l * stride + c0))
                        }
                    }
                },
            );
            // SAFETY: AVX-512F.
            let c = unsafe { V::transpose(r) };
            // Every index a constant once the loop is unrolled, so that `c` stays in
            // registers.
            for (t, c) in c.iter().enumerate() {
                if t < w {
                    // SAFETY: vector `c0 + t < m` of `dst` is writable.
                    unsafe { V::store(dst.add((c0 + t) * N), *c) };
                }
            }
            c0 += N;
        }
    }

    /// `m` vectors at `src` out to `N` rows of `m` at `dst`.
    ///
    /// # Safety
    /// AVX-512F; `src` readable for `m·N` entries, `dst` writable for `N·m`.
    #[inline(always)]
    unsafe fn lanes_to_rows<V: Vector<N>, const N: usize>(
        m: usize,
        src: *const V::Entry,
        dst: *mut V::Entry,
    ) {
        let mut c0 = 0;
        while c0 < m {
            let w = (m - c0).min(N);
            let c: [V; N] = array(
                #[inline(always)]
                |t| {
                    if t < w {
                        // SAFETY: vector `c0 + t < m` of `src` is readable.
                        unsafe { V::load(src.add((c0 + t) * N)) }
                    } else {
                        V::zero()
                    }
                },
            );
            // SAFETY: AVX-512F.
            let rows = unsafe { V::transpose(c) };
            for (l, r) in rows.iter().enumerate() {
                // SAFETY: entries `c0..c0 + w` of row `l < N` of `dst` are writable.
                unsafe { V::store_first(w, dst.add(l * m + c0), *r) };
            }
            c0 += N;
        }
    }

    /// How vector `q` of rows of `m` packed `N` entries to a vector is put together from the
    /// rows it meets (see [`lanes_to_lines`]): its entry `i` is entry `(N·q + i) mod m` of
    /// row `(N·q + i) div m`.
    #[derive(Clone, Copy)]
    struct Pack<I: Copy, const N: usize> {
        /// The first row it meets.
        first: usize,
        /// Indices into that row and the next, as `permute2` takes them.
        pair: [I; N],
        /// The third and fourth rows it meets, if it does: the entries they fill (a mask)
        /// and their indices.
        more: [(u32, [I; N]); 2],
    }

    /// The packing of every vector of every row length `m ≤ N` (`packs[m][q]`) and whether
    /// each vector meets at most four rows (`ok[m]`; `lanes_to_lines` takes only those).
    struct Packs<I: Copy, const N: usize, const M1: usize> {
        packs: [[Pack<I, N>; N]; M1],
        ok: [bool; M1],
    }

    macro_rules! packs {
        ($name:ident, $i:ty, $n:literal) => {
            static $name: Packs<$i, $n, { $n + 1 }> = {
                let none = Pack {
                    first: 0,
                    pair: [0; $n],
                    more: [(0, [0; $n]); 2],
                };
                let mut t = Packs {
                    packs: [[none; $n]; $n + 1],
                    ok: [true; $n + 1],
                };
                let mut m = 1;
                while m <= $n {
                    let mut q = 0;
                    while q < m {
                        let f0 = $n * q;
                        let first = f0 / m;
                        if (f0 + $n - 1) / m > first + 3 {
                            t.ok[m] = false;
                        } else {
                            let p = &mut t.packs[m][q];
                            p.first = first;
                            let mut i = 0;
                            while i < $n {
                                let (row, col) = ((f0 + i) / m, ((f0 + i) % m) as $i);
                                if row == first {
                                    p.pair[i] = col;
                                } else if row == first + 1 {
                                    p.pair[i] = $n + col;
                                } else {
                                    let e = row - first - 2;
                                    p.more[e].0 |= 1 << i;
                                    p.more[e].1[i] = col;
                                }
                                i += 1;
                            }
                        }
                        q += 1;
                    }
                    m += 1;
                }
                t.ok[0] = false;
                t
            };
        };
    }
    packs!(PACKS64, u64, 8);
    packs!(PACKS32, u32, 16);

    /// Whether [`Reg::lanes_to_lines`] takes rows of `m`.
    #[inline(always)]
    pub(super) fn packs_rows(w: Reg, m: usize) -> bool {
        match w {
            Reg::Z64 => m <= 8 && PACKS64.ok[m],
            Reg::Z32 => m <= 16 && PACKS32.ok[m],
            Reg::Y64 | Reg::Y32 => false,
        }
    }

    /// `m` vectors at `src` out to `N` rows of `m` at `dst` (on a line; `packs_rows`):
    /// transposed as in [`lanes_to_rows`], then the rows packed into the `m` whole vectors
    /// they fill (`packs`), each streamed.
    ///
    /// # Safety
    /// As [`lanes_to_rows`], and `dst` on a line.
    #[inline(always)]
    unsafe fn lanes_to_lines<V: Packed<N>, const N: usize>(
        m: usize,
        src: *const V::Entry,
        dst: *mut V::Entry,
        packs: &[Pack<V::Index, N>; N],
    ) {
        let c: [V; N] = array(
            #[inline(always)]
            |t| {
                if t < m {
                    // SAFETY: vector `t < m` of `src` is readable.
                    unsafe { V::load(src.add(t * N)) }
                } else {
                    V::zero()
                }
            },
        );
        // SAFETY: AVX-512F.
        let r = unsafe { V::transpose(c) };
        for (q, p) in packs.iter().enumerate().take(m) {
            let (a, b) = (r[p.first], r[(p.first + 1).min(N - 1)]);
            // SAFETY: AVX-512F.
            let mut out = unsafe { V::permute2(a, &p.pair, b) };
            for (e, (mask, idx)) in p.more.iter().enumerate() {
                if *mask != 0 {
                    // SAFETY: AVX-512F.
                    out = unsafe { V::permute_into(out, *mask, idx, r[p.first + 2 + e]) };
                }
            }
            // SAFETY: the `m` vectors of `dst` (`N·m` entries, on a line) are writable.
            unsafe { V::stream(dst.add(N * q), out) };
        }
    }

    /// The 8 × 8 transpose of 64-bit entries: `out[t][l] = r[l][t]`. Pairs of rows
    /// interleaved, then 128-bit pieces, then 256-bit halves.
    ///
    /// # Safety
    /// AVX-512F (the build's target: this module is compiled only then).
    #[inline(always)]
    unsafe fn transpose8(r: [__m512d; 8]) -> [__m512d; 8] {
        // SAFETY: AVX-512F; register shuffles only.
        unsafe {
            // t[2p] = (r[2p][0], r[2p+1][0], r[2p][2], r[2p+1][2], …), t[2p+1] the odd entries.
            let t: [__m512d; 8] = array(
                #[inline(always)]
                |i| {
                    let (a, b) = (r[i & !1], r[i | 1]);
                    if i & 1 == 0 {
                        _mm512_unpacklo_pd(a, b)
                    } else {
                        _mm512_unpackhi_pd(a, b)
                    }
                },
            );
            // From rows 4q..4q+4: u[4q + s] holds entries (s mod 2) + 2·(s div 2) + {0, 4} of
            // those four rows, for s = 0 (entries 0, 4), 1 (2, 6), 2 (1, 5), 3 (3, 7).
            let u: [__m512d; 8] = array(
                #[inline(always)]
                |i| {
                    let (q, s) = (i / 4, i % 4);
                    let (a, b) = (t[4 * q + s / 2], t[4 * q + 2 + s / 2]);
                    if s % 2 == 0 {
                        _mm512_shuffle_f64x2::<0x88>(a, b)
                    } else {
                        _mm512_shuffle_f64x2::<0xDD>(a, b)
                    }
                },
            );
            // Column c = (half c div 4) of u[s] with u[4 + s], s the slot holding entry c.
            array(
                #[inline(always)]
                |c| {
                    let s = [0, 2, 1, 3][c % 4];
                    if c < 4 {
                        _mm512_shuffle_f64x2::<0x88>(u[s], u[4 + s])
                    } else {
                        _mm512_shuffle_f64x2::<0xDD>(u[s], u[4 + s])
                    }
                },
            )
        }
    }

    /// The 16 × 16 transpose of 32-bit entries: `out[t][l] = r[l][t]`.
    ///
    /// # Safety
    /// As [`transpose8`].
    #[inline(always)]
    unsafe fn transpose16(r: [__m512; 16]) -> [__m512; 16] {
        // SAFETY: AVX-512F; register shuffles only.
        unsafe {
            // Pairs of rows: t[2p] = entries {0,1} of each 4-group interleaved, t[2p+1] {2,3}.
            let t: [__m512; 16] = array(
                #[inline(always)]
                |i| {
                    let (a, b) = (r[i & !1], r[i | 1]);
                    if i & 1 == 0 {
                        _mm512_unpacklo_ps(a, b)
                    } else {
                        _mm512_unpackhi_ps(a, b)
                    }
                },
            );
            // Quads of rows 4q..4q+4: u[4q + s] holds entry s of each 4-group of the four rows.
            let u: [__m512; 16] = array(
                #[inline(always)]
                |i| {
                    let (q, s) = (i / 4, i % 4);
                    let (a, b) = (
                        _mm512_castps_pd(t[4 * q + s / 2]),
                        _mm512_castps_pd(t[4 * q + 2 + s / 2]),
                    );
                    _mm512_castpd_ps(if s % 2 == 0 {
                        _mm512_unpacklo_pd(a, b)
                    } else {
                        _mm512_unpackhi_pd(a, b)
                    })
                },
            );
            // Rows 8h..8h+8: x[8h + 2s + e] = 128-bit pieces (e = 0: groups 0, 2; e = 1: 1, 3)
            // of u[8h + s] and u[8h + 4 + s].
            let x: [__m512; 16] = array(
                #[inline(always)]
                |i| {
                    let (h, s, e) = (i / 8, (i % 8) / 2, i % 2);
                    let (a, b) = (u[8 * h + s], u[8 * h + 4 + s]);
                    if e == 0 {
                        _mm512_shuffle_f32x4::<0x88>(a, b)
                    } else {
                        _mm512_shuffle_f32x4::<0xDD>(a, b)
                    }
                },
            );
            // Column c = 4g + s: group g of entry s, from x of rows 0..8 and rows 8..16.
            array(
                #[inline(always)]
                |c| {
                    let (g, s) = (c / 4, c % 4);
                    // x[2s + e] holds groups (e, e + 2) of rows 0..8 as pieces (0, 1) and (2, 3).
                    let e = g % 2;
                    let (a, b) = (x[2 * s + e], x[8 + 2 * s + e]);
                    if g < 2 {
                        _mm512_shuffle_f32x4::<0x88>(a, b)
                    } else {
                        _mm512_shuffle_f32x4::<0xDD>(a, b)
                    }
                },
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::hints::fence;
    use crate::simd::isa::at;

    type In<T, const L: usize> = fn(usize, Rows<'_, T, L>, &mut [[T; L]]);
    type Moves<T, const L: usize> = (In<T, L>, fn(usize, &[[T; L]], &mut [T]));

    fn check<T: Copy + PartialEq + std::fmt::Debug + From<u16>, const L: usize>() {
        let both: [Moves<T, L>; 2] = [
            (rows_to_lanes, lanes_to_rows),
            (
                // SAFETY: `Rows` vouches for its rows.
                |m, r, d| unsafe { portable::rows_to_lanes(m, r.first, r.stride, d) },
                portable::lanes_to_rows,
            ),
        ];
        for (rows_to_lanes, lanes_to_rows) in both {
            check_moves(rows_to_lanes, lanes_to_rows);
        }
    }

    fn check_moves<T: Copy + PartialEq + std::fmt::Debug + From<u16>, const L: usize>(
        rows_to_lanes: In<T, L>,
        lanes_to_rows: fn(usize, &[[T; L]], &mut [T]),
    ) {
        for (m, gap) in (1..=40).flat_map(|m| [(m, 0), (m, 3)]) {
            // Rows `m + gap` apart, the gap's entries not to be read into the lanes.
            let stride = m + gap;
            let all: Vec<T> = (0..L * stride).map(|i| T::from(i as u16)).collect();
            // SAFETY: row `l` is `all[l·stride..(l + 1)·stride]`.
            let rows = unsafe { Rows::<T, L>::from_raw_parts(all.as_ptr(), stride, stride) };
            let src: Vec<T> = (0..L).flat_map(|l| rows.row(l)[..m].to_vec()).collect();
            let mut lanes = vec![[T::from(9999); L]; m + 1];
            rows_to_lanes(m, rows, &mut lanes);
            for t in 0..m {
                for l in 0..L {
                    assert_eq!(lanes[t][l], src[l * m + t], "m {m} t {t} l {l}");
                }
            }
            assert_eq!(
                lanes[m],
                [T::from(9999); L],
                "m {m}: wrote past the columns"
            );
            let mut back = vec![T::from(9999); L * m + 3];
            lanes_to_rows(m, &lanes, &mut back);
            assert_eq!(&back[..L * m], &src[..], "m {m}");
            assert_eq!(
                &back[L * m..],
                &[T::from(9999); 3],
                "m {m}: wrote past the rows"
            );
        }
    }

    /// `lanes_to_lines` writes what `lanes_to_rows` does, at every offset from a line, and
    /// nothing else; and it does stream the row lengths it should.
    fn check_lines<T: Copy + PartialEq + std::fmt::Debug + From<u16>, const L: usize>(
        streamed: std::ops::RangeInclusive<usize>,
    ) {
        for m in 1..=40 {
            let lanes: Vec<[T; L]> = (0..m)
                .map(|t| std::array::from_fn(|l| T::from((t * L + l) as u16)))
                .collect();
            let mut want = vec![T::from(9999); L * m];
            lanes_to_rows(m, &lanes, &mut want);
            let size = std::mem::size_of::<T>();
            for lead in [0, size, 16] {
                let mut back = vec![T::from(9999); L * m + 3 * 64 / size];
                let skip = (back.as_ptr().align_offset(64) * size + lead) / size + 64 / size;
                lanes_to_lines(m, &lanes, &mut back[skip..]);
                fence();
                assert_eq!(&back[skip..skip + L * m], &want[..], "m {m} lead {lead}");
                assert!(
                    back[..skip]
                        .iter()
                        .chain(&back[skip + L * m..])
                        .all(|x| *x == T::from(9999)),
                    "m {m} lead {lead}: wrote outside"
                );
            }
            #[cfg(target_arch = "x86_64")]
            assert_eq!(streams::<T, L>(m), streamed.contains(&m), "m {m}");
            let _ = &streamed;
        }
        let x: [T; L] = std::array::from_fn(|l| T::from(l as u16));
        // Room for a start on a line (up to 63 bytes in) and the vector after it.
        let mut back = vec![T::from(9999); L + 64 / std::mem::size_of::<T>()];
        let skip = back.as_ptr().align_offset(64);
        lane_to_line(&x, &mut back[skip..]);
        fence();
        assert_eq!(&back[skip..skip + L], &x[..]);
    }

    #[test]
    fn lines_are_the_rows() {
        at::<f64, 8>(|| check_lines::<f64, 8>(2..=8));
        at::<f32, 16>(|| check_lines::<f32, 16>(4..=16));
        at::<f64, 4>(|| check_lines::<f64, 4>(0..=0));
        at::<f32, 8>(|| check_lines::<f32, 8>(0..=0));
        at::<u64, 8>(|| check_lines::<u64, 8>(2..=8));
        check_lines::<f64, 2>(0..=0);
    }

    #[test]
    fn rows_and_lanes_round_trip() {
        at::<f64, 8>(check::<f64, 8>);
        at::<f32, 16>(check::<f32, 16>);
        at::<f64, 4>(check::<f64, 4>);
        at::<f32, 8>(check::<f32, 8>);
        at::<u64, 8>(check::<u64, 8>);
        at::<u32, 8>(check::<u32, 8>);
        check::<f64, 2>();
        check::<f32, 4>();
    }
}
