//! Batch-major arithmetic's primitives: `L` impacts side by side, every quantity held as
//! `[T; L]` (impact `l` in lane `l`), so that each step of a formula becomes a few vector
//! instructions over `L` impacts instead of a scalar chain per impact, and branches become
//! per-lane selects: the operations (`vop!`), comparisons and masks (`vcmp!`, `Mask`), the
//! per-lane status codes (`Flags`) and the scratch columns (`Lanes`). Each is the
//! lane-by-lane twin of a scalar one in [`crate::scalar::real`], with the same operations in
//! the same order: the same bits per lane.

use std::marker::PhantomData;

use crate::api::Status;
use crate::scalar::real::Real;
use crate::simd::isa::lanes_level;
use crate::simd::level::Level;
use crate::simd::wide::wide;

/// The status code of a lane handed back to the per-impact path.
pub const HANDBACK: u8 = u8::MAX;

/// The number of coordinates: known to the compiler ([`Fixed`]) for the common small
/// systems, so that every loop over the coordinates unrolls and the accumulators stay in
/// registers; or not ([`Any`]).
pub trait Dim: Copy {
    fn m(self) -> usize;
}

#[derive(Clone, Copy)]
pub struct Fixed<const M: usize>;

impl<const M: usize> Dim for Fixed<M> {
    #[inline(always)]
    fn m(self) -> usize {
        M
    }
}

#[derive(Clone, Copy)]
pub struct Any(pub usize);

impl Dim for Any {
    #[inline(always)]
    fn m(self) -> usize {
        self.0
    }
}

/// `with_dim!(T, L; m, d => body)`: `body` with `d` a [`Fixed`] dimension for `m ≤ 12`, else
/// [`Any`]; [`Any`] for every `m` where `L` lanes of `T` do not unroll
/// ([`crate::simd::isa::unrolls`]: the fixed dimensions are not even compiled there).
macro_rules! with_dim {
    ($t:ty, $l:expr; $m:expr, $d:ident => $e:expr) => {
        if const { $crate::simd::isa::unrolls::<$t, $l>() } {
            with_dim!(@ $m, $d, $e, 1 2 3 4 5 6 7 8 9 10 11 12)
        } else {
            let $d = $crate::simd::lanes::Any($m);
            $e
        }
    };
    (@ $m:expr, $d:ident, $e:expr, $($n:literal)*) => {
        match $m {
            $($n => {
                let $d = $crate::simd::lanes::Fixed::<$n>;
                $e
            })*
            m => {
                let $d = $crate::simd::lanes::Any(m);
                $e
            }
        }
    };
}
pub(crate) use with_dim;

/// `len` vectors of lanes, each on a 64-byte line when it fills one: no load or store of a
/// whole vector is split across two lines (in a block kernel's scratch space, every entry is
/// stored and loaded back a few times per block).
pub(crate) struct Lanes<T, const L: usize> {
    buf: Vec<[T; L]>,
    /// Bytes from `buf`'s start to the first line.
    skip: usize,
    len: usize,
}

impl<T: Real, const L: usize> Lanes<T, L> {
    pub fn new(len: usize) -> Self {
        // Room for a start on a line, up to 63 bytes further: a whole number of `T`s, as both
        // the allocation and a line are aligned for `T`.
        let buf = vec![[T::ZERO; L]; len + 64usize.div_ceil(std::mem::size_of::<[T; L]>())];
        let skip = buf.as_ptr().cast::<u8>().align_offset(64);
        Self { buf, skip, len }
    }
}

impl<T, const L: usize> std::ops::Deref for Lanes<T, L> {
    type Target = [[T; L]];
    #[inline(always)]
    fn deref(&self) -> &[[T; L]] {
        // SAFETY: `skip` (a multiple of `T`'s alignment, < 64) plus `len` vectors lies
        // within `buf`, which `new` made large enough; `[T; L]` has `T`'s alignment.
        unsafe {
            std::slice::from_raw_parts(
                self.buf.as_ptr().cast::<u8>().add(self.skip).cast(),
                self.len,
            )
        }
    }
}

impl<T, const L: usize> std::ops::DerefMut for Lanes<T, L> {
    #[inline(always)]
    fn deref_mut(&mut self) -> &mut [[T; L]] {
        // SAFETY: as in `deref`, borrowed mutably through `buf`.
        unsafe {
            std::slice::from_raw_parts_mut(
                self.buf.as_mut_ptr().cast::<u8>().add(self.skip).cast(),
                self.len,
            )
        }
    }
}

/// `[expr; L]` over the lane index `l` (with `L` in scope).
macro_rules! lanes {
    ($l:ident => $e:expr) => {{
        let mut o = [Default::default(); L];
        for $l in 0..L {
            o[$l] = $e;
        }
        o
    }};
}
pub(crate) use lanes;

/// `vop!(name(a, b, ..) = |W| vector expr, per-lane expr)`: a lane-by-lane operation on
/// whole vectors. Where `L` lanes of `T` fill one register (AVX-512 or AVX2, [`wide`]) it is
/// written in that register's operations, `W` its vector type: then LLVM's loop vectorizer
/// leaves the loops around it alone (it had vectorized them across the entries, each lane
/// an interleaved stream of shuffles, instead of one instruction per entry). The same
/// correctly rounded operations either way (no contraction into fused multiply-adds): the
/// same bits.
macro_rules! vop {
    ($(#[$doc:meta])* $name:ident($($a:ident),*) = |$w:ident| $wide:expr, $any:expr) => {
        $(#[$doc])*
        #[inline(always)]
        pub(crate) fn $name<T: Real, const L: usize>($($a: [T; L]),*) -> [T; L] {
            wide!(T, L; $w => {
                let mut o = [T::ZERO; L];
                // SAFETY: `$w` holds `L` lanes of `T` (`wide!`): each array is one vector;
                // the kernels run this at its level (`vectorize`).
                unsafe {
                    $(let $a = $w::load($a.as_ptr().cast());)*
                    let r: $w = $wide;
                    r.store(o.as_mut_ptr().cast());
                }
                return o;
            });
            $any
        }
    };
}

vop!(
    /// `a·b` lane by lane.
    mul(a, b) = |W| W::mul(a, b), lanes!(l => a[l] * b[l])
);
vop!(
    /// `a − b` lane by lane.
    sub(a, b) = |W| W::sub(a, b), lanes!(l => a[l] - b[l])
);
vop!(
    /// `a + b` lane by lane.
    add(a, b) = |W| W::add(a, b), lanes!(l => a[l] + b[l])
);
vop!(
    /// `−a` lane by lane (the sign flipped: exact, `−0` for `0`).
    neg(a) = |W| W::neg(a),
    lanes!(l => -a[l])
);
vop!(
    /// The rounding error `a·b − p` of `p = a·b`, exactly ([`Real::two_prod`]'s: one fused
    /// multiply-subtract, which every AVX2 and AVX-512 machine has).
    prod_err(a, b, p) = |W| W::fmsub(a, b, p),
    {
        let _ = p; // recomputed: `Real::two_prod` takes the factors alone
        lanes!(l => T::two_prod(a[l], b[l]).1)
    }
);
vop!(
    /// `a − b·c` lane by lane (a product, then a difference).
    msub(a, b, c) = |W| W::sub(a, W::mul(b, c)),
    lanes!(l => a[l] - b[l] * c[l])
);
vop!(
    /// `a + b·c` lane by lane (a product, then a sum).
    madd(a, b, c) = |W| W::add(a, W::mul(b, c)),
    lanes!(l => a[l] + b[l] * c[l])
);
vop!(
    /// The larger of `m` and `|x|` lane by lane, NaN passed over (`if |x| > m`).
    max_of(m, x) = |W| {
        let a = W::abs(x);
        W::blend(W::cmp::<_CMP_GT_OQ>(a, m), a, m)
    },
    lanes!(l => {
        let a = x[l].abs();
        if a > m[l] { a } else { m[l] }
    })
);

vop!(
    /// The smaller of `m` and `|x|` lane by lane, zeros and NaN passed over (`|x|` taken as
    /// 1 if it is 0; `if |x| < m`).
    min_nonzero(m, x) = |W| {
        let a = W::abs(x);
        let b = W::blend(W::cmp::<_CMP_EQ_OQ>(a, W::splat(0.0)), W::splat(1.0), a);
        W::blend(W::cmp::<_CMP_LT_OQ>(b, m), b, m)
    },
    lanes!(l => {
        let a = x[l].abs();
        let b = if a == T::ZERO { T::ONE } else { a };
        if b < m[l] { b } else { m[l] }
    })
);
vop!(
    /// `|x|` lane by lane.
    abs(x) = |W| W::abs(x), lanes!(l => x[l].abs())
);
vop!(
    /// `c + 1` in the lanes where `t ≥ key`, else `c`.
    count_ge(c, t, key) = |W| W::add_where(W::cmp::<_CMP_GE_OQ>(t, key), c, W::splat(1.0)),
    lanes!(l => if t[l] >= key[l] { c[l] + T::ONE } else { c[l] })
);
vop!(
    /// `c + 1` in the lanes where `t > key`, else `c`.
    count_gt(c, t, key) = |W| W::add_where(W::cmp::<_CMP_GT_OQ>(t, key), c, W::splat(1.0)),
    lanes!(l => if t[l] > key[l] { c[l] + T::ONE } else { c[l] })
);
vop!(
    /// `a / b` lane by lane (LLVM leaves lane-wise divisions scalar otherwise: one `vdivsd`
    /// per lane, several times slower).
    div(a, b) = |W| W::div(a, b), lanes!(l => a[l] / b[l])
);
vop!(
    /// `√a` lane by lane (as [`div`]).
    sqrt(a) = |W| W::sqrt(a), lanes!(l => a[l].sqrt())
);

/// Which lanes a condition holds in: bit `l` for lane `l` (`L ≤ 64`). With AVX-512 it is
/// the compare's own mask register; logic on it is integer logic, never a per-lane branch.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) struct Mask<const L: usize>(pub u64);

impl<const L: usize> Mask<L> {
    const FULL: u64 = if L >= 64 { u64::MAX } else { (1u64 << L) - 1 };

    /// Whether the condition holds in every lane.
    #[inline(always)]
    pub fn all(self) -> bool {
        self.0 & Self::FULL == Self::FULL
    }

    /// Whether the condition holds in some lane.
    #[inline(always)]
    pub fn any(self) -> bool {
        self.0 & Self::FULL != 0
    }

    /// Whether it holds in lane `l`.
    #[inline(always)]
    pub fn get(self, l: usize) -> bool {
        self.0 >> l & 1 == 1
    }

    /// The lanes as booleans.
    #[inline(always)]
    pub fn bools(self) -> [bool; L] {
        lanes!(l => self.get(l))
    }
}

impl<const L: usize> std::ops::BitOr for Mask<L> {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        Self(self.0 | o.0)
    }
}

impl<const L: usize> std::ops::BitAnd for Mask<L> {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        Self(self.0 & o.0)
    }
}

impl<const L: usize> std::ops::Not for Mask<L> {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        Self(!self.0 & Self::FULL)
    }
}

/// `vcmp!(name, predicate, op)`: the lanes where `a op b` (IEEE: false if either is NaN).
macro_rules! vcmp {
    ($(#[$doc:meta])* $name:ident, $pred:ident, $op:tt) => {
        $(#[$doc])*
        #[inline(always)]
        pub(crate) fn $name<T: Real, const L: usize>(a: [T; L], b: [T; L]) -> Mask<L> {
            wide!(T, L; W => {
                // SAFETY: `W` holds `L` lanes of `T`: each array is one vector (as in `vop!`).
                let k = unsafe {
                    W::bits(W::cmp::<$pred>(W::load(a.as_ptr().cast()), W::load(b.as_ptr().cast())))
                };
                return Mask(k);
            });
            let mut k = 0u64;
            for l in 0..L {
                k |= ((a[l] $op b[l]) as u64) << l;
            }
            Mask(k)
        }
    };
}

vcmp!(
    /// The lanes where `a > b`.
    gt, _CMP_GT_OQ, >
);
vcmp!(
    /// The lanes where `a ≥ b`.
    ge, _CMP_GE_OQ, >=
);
vcmp!(
    /// The lanes where `a = b`.
    eq, _CMP_EQ_OQ, ==
);

/// The lanes where `|x|` lies strictly inside `2^±MAX_EXP/2` ([`crate::scalar::reflect::in_range`]
/// lane by lane).
#[inline(always)]
pub(crate) fn in_range<T: Real, const L: usize>(x: [T; L]) -> Mask<L> {
    let a = abs(x);
    let (lo, hi) = (T::ONE.ldexp(-T::MAX_EXP / 2), T::ONE.ldexp(T::MAX_EXP / 2));
    gt(a, [lo; L]) & gt([hi; L], a)
}

/// The lanes where every column's entry is finite ([`crate::scalar::real::all_finite`] lane by
/// lane: `Σ (x − x)` is 0 there, NaN where an entry is infinite or NaN).
#[inline(always)]
pub(crate) fn all_finite<T: Real, const L: usize>(cols: &[[T; L]]) -> Mask<L> {
    let mut s = [T::ZERO; L];
    for &x in cols {
        s = add(s, sub(x, x));
    }
    eq(s, [T::ZERO; L])
}

/// `a` in the lanes of `c`, else `b`.
#[inline(always)]
pub(crate) fn select<T: Real, const L: usize>(c: Mask<L>, a: [T; L], b: [T; L]) -> [T; L] {
    wide!(T, L; W => {
        let mut o = [T::ZERO; L];
        // SAFETY: `W` holds `L` lanes of `T`: each array is one vector (as in `vop!`).
        unsafe {
            let (a, b) = (W::load(a.as_ptr().cast()), W::load(b.as_ptr().cast()));
            W::blend(W::mask(c.0), a, b).store(o.as_mut_ptr().cast());
        }
        return o;
    });
    lanes!(l => if c.get(l) { a[l] } else { b[l] })
}

/// The scaling of [`scan`] from the largest magnitudes `mx` (`≥ 0`, not NaN): the exponents
/// `e = −exponent(mx)` (0 for a zero or infinite `mx`), the factors `2^e` (`e` clamped to
/// `±MAX_EXP`), and the lanes where `|e| < MAX_EXP`. With AVX-512 by `getexp` and `scalef`
/// on whole vectors, which give exactly the integer route's exponents and powers
/// (subnormals included); with AVX2 by that route on whole vectors.
#[inline(always)]
#[allow(clippy::type_complexity)]
pub(crate) fn exponents<T: Real, const L: usize>(mx: [T; L]) -> ([i32; L], [T; L], Mask<L>) {
    let lim = T::MAX_EXP;
    #[cfg(target_arch = "x86_64")]
    {
        use std::any::TypeId;
        use std::arch::x86_64::*;
        let keep = !(eq(mx, [T::ZERO; L]) | eq(mx, [T::from_f64(f64::INFINITY); L]));
        if TypeId::of::<T>() == TypeId::of::<f64>() && L == 8 {
            let (mut e, mut f) = ([0i32; L], [T::ZERO; L]);
            // SAFETY: `T` is `f64` and `L` is 8: each array is one vector, `e` eight `i32`.
            let exact = unsafe {
                let zero = _mm512_setzero_pd();
                let x = _mm512_loadu_pd(mx.as_ptr().cast());
                let ed = _mm512_maskz_sub_pd(keep.0 as u8, zero, _mm512_getexp_pd(x));
                let lm = _mm512_set1_pd(lim as f64);
                let ec = _mm512_min_pd(_mm512_max_pd(ed, _mm512_sub_pd(zero, lm)), lm);
                _mm256_storeu_si256(e.as_mut_ptr().cast(), _mm512_cvtpd_epi32(ed));
                let p = _mm512_scalef_pd(_mm512_set1_pd(1.0), ec);
                _mm512_storeu_pd(f.as_mut_ptr().cast(), p);
                _mm512_cmp_pd_mask::<_CMP_LT_OQ>(_mm512_abs_pd(ed), lm)
            };
            return (e, f, Mask(exact as u64));
        }
        if TypeId::of::<T>() == TypeId::of::<f32>() && L == 16 {
            let (mut e, mut f) = ([0i32; L], [T::ZERO; L]);
            // SAFETY: as above, `f32` and 16, `e` sixteen `i32`.
            let exact = unsafe {
                let zero = _mm512_setzero_ps();
                let x = _mm512_loadu_ps(mx.as_ptr().cast());
                let ed = _mm512_maskz_sub_ps(keep.0 as u16, zero, _mm512_getexp_ps(x));
                let lm = _mm512_set1_ps(lim as f32);
                let ec = _mm512_min_ps(_mm512_max_ps(ed, _mm512_sub_ps(zero, lm)), lm);
                _mm512_storeu_si512(e.as_mut_ptr().cast(), _mm512_cvtps_epi32(ed));
                let p = _mm512_scalef_ps(_mm512_set1_ps(1.0), ec);
                _mm512_storeu_ps(f.as_mut_ptr().cast(), p);
                _mm512_cmp_ps_mask::<_CMP_LT_OQ>(_mm512_abs_ps(ed), lm)
            };
            return (e, f, Mask(exact as u64));
        }
        // AVX2 has neither: the integer route of `Real::exponent` and `Real::pow2` on the
        // bit patterns (a subnormal's exponent from its copy times 2^60), whole vectors.
        if TypeId::of::<T>() == TypeId::of::<f64>() && L == 4 {
            let (mut e, mut f) = ([0i32; L], [T::ZERO; L]);
            // SAFETY: `T` is `f64` and `L` is 4: each array is one vector, `e` four `i32`;
            // AVX2 is this block's level.
            let exact = unsafe {
                let x = _mm256_loadu_pd(mx.as_ptr().cast());
                let e0 = _mm256_srli_epi64::<52>(_mm256_castpd_si256(x));
                let x60 = _mm256_mul_pd(x, _mm256_set1_pd(f64::from_bits((1023 + 60) << 52)));
                let es = _mm256_srli_epi64::<52>(_mm256_castpd_si256(x60));
                let subnormal = _mm256_cmpeq_epi64(e0, _mm256_setzero_si256());
                let fields =
                    _mm256_blendv_epi8(e0, _mm256_sub_epi64(es, _mm256_set1_epi64x(60)), subnormal);
                let ex = _mm256_sub_epi64(_mm256_set1_epi64x(1023), fields);
                // The low halves of the four 64-bit lanes: four `i32`.
                let low = _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6);
                let ex = _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(ex, low));
                let bit = _mm_setr_epi32(1, 2, 4, 8);
                let kept = _mm_cmpeq_epi32(_mm_and_si128(_mm_set1_epi32(keep.0 as i32), bit), bit);
                let ex = _mm_and_si128(ex, kept);
                _mm_storeu_si128(e.as_mut_ptr().cast(), ex);
                let lim = _mm_set1_epi32(lim);
                let ec = _mm_min_epi32(
                    _mm_max_epi32(ex, _mm_sub_epi32(_mm_setzero_si128(), lim)),
                    lim,
                );
                let p = _mm256_add_epi64(_mm256_cvtepi32_epi64(ec), _mm256_set1_epi64x(1023));
                _mm256_storeu_pd(
                    f.as_mut_ptr().cast(),
                    _mm256_castsi256_pd(_mm256_slli_epi64::<52>(p)),
                );
                _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpgt_epi32(lim, _mm_abs_epi32(ex))))
            };
            return (e, f, Mask(exact as u64));
        }
        if TypeId::of::<T>() == TypeId::of::<f32>() && L == 8 {
            let (mut e, mut f) = ([0i32; L], [T::ZERO; L]);
            // SAFETY: as above, `f32` and 8, `e` eight `i32`.
            let exact = unsafe {
                let x = _mm256_loadu_ps(mx.as_ptr().cast());
                let e0 = _mm256_srli_epi32::<23>(_mm256_castps_si256(x));
                let x60 = _mm256_mul_ps(x, _mm256_set1_ps(f32::from_bits((127 + 60) << 23)));
                let es = _mm256_srli_epi32::<23>(_mm256_castps_si256(x60));
                let subnormal = _mm256_cmpeq_epi32(e0, _mm256_setzero_si256());
                let fields =
                    _mm256_blendv_epi8(e0, _mm256_sub_epi32(es, _mm256_set1_epi32(60)), subnormal);
                let ex = _mm256_sub_epi32(_mm256_set1_epi32(127), fields);
                let kept = _mm256_castps_si256(crate::simd::wide::mask_ps(keep.0));
                let ex = _mm256_and_si256(ex, kept);
                _mm256_storeu_si256(e.as_mut_ptr().cast(), ex);
                let lim = _mm256_set1_epi32(lim);
                let ec = _mm256_min_epi32(
                    _mm256_max_epi32(ex, _mm256_sub_epi32(_mm256_setzero_si256(), lim)),
                    lim,
                );
                let p = _mm256_slli_epi32::<23>(_mm256_add_epi32(ec, _mm256_set1_epi32(127)));
                _mm256_storeu_ps(f.as_mut_ptr().cast(), _mm256_castsi256_ps(p));
                _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpgt_epi32(
                    lim,
                    _mm256_abs_epi32(ex),
                )))
            };
            return (e, f, Mask(exact as u64));
        }
    }
    let e: [i32; L] = lanes!(l => if mx[l] == T::ZERO || !mx[l].is_finite() {
        0
    } else {
        -mx[l].exponent()
    });
    let mut exact = 0u64;
    for (l, e) in e.iter().enumerate() {
        exact |= ((e.abs() < lim) as u64) << l;
    }
    let f: [T; L] = lanes!(l => T::pow2(e[l].clamp(-lim, lim)));
    (e, f, Mask(exact))
}

/// Per-lane status codes built by precedence, lowest first: each [`Flags::set`] overrides
/// what came before in the lanes where its condition holds (a vector select, where an
/// `if`/`else` chain per lane stays scalar). `T` is the block's type, which with `L` names
/// the instruction set ([`lanes_level`]).
pub(crate) struct Flags<T, const L: usize>(pub [u8; L], PhantomData<T>);

impl<T, const L: usize> Flags<T, L> {
    #[inline(always)]
    pub fn new(s: Status) -> Self {
        Self::of([s as u8; L])
    }

    #[inline(always)]
    pub fn of(codes: [u8; L]) -> Self {
        Self(codes, PhantomData)
    }

    /// `code` in the lanes where `cond` holds: for 4, 8 or 16 lanes one byte blend, under
    /// the mask (AVX-512BW) or under a byte mask made from its bits (SSE4.1, the baseline);
    /// a per-lane `if` stays a scalar chain.
    #[inline(always)]
    pub fn set(self, cond: impl IntoMask<L>, code: u8) -> Self {
        let c = cond.mask();
        #[cfg(all(target_arch = "x86_64", target_feature = "sse4.1"))]
        if L == 4 || L == 8 || L == 16 {
            use std::arch::x86_64::*;
            let mut o = self.0;
            // SAFETY: `o` is `L` bytes, loaded and stored as such (`codes`); AVX-512BW and VL
            // are this block's level where used, SSE4.1 the build's baseline.
            unsafe {
                let old = codes::load(&o);
                let new = _mm_set1_epi8(code as i8);
                let r = if lanes_level::<T, L>() == Level::Avx512 {
                    _mm_mask_blend_epi8(c.0 as u16, old, new)
                } else {
                    // Byte `l` all ones where bit `l` is set: the mask's low byte into
                    // bytes 0..8, its high byte into 8..16, each byte tested for its bit.
                    let half = _mm_setr_epi8(0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1);
                    let bytes = _mm_shuffle_epi8(_mm_set1_epi16(c.0 as u16 as i16), half);
                    let bit =
                        _mm_setr_epi8(1, 2, 4, 8, 16, 32, 64, -128, 1, 2, 4, 8, 16, 32, 64, -128);
                    let k = _mm_and_si128(bytes, bit);
                    _mm_blendv_epi8(old, new, _mm_cmpeq_epi8(k, bit))
                };
                codes::store(&mut o, r);
            }
            return Self::of(o);
        }
        Self::of(lanes!(l => if c.get(l) { code } else { self.0[l] }))
    }

    /// The lanes whose code is `code`: for 4, 8 or 16 lanes one byte compare into a mask
    /// (AVX-512BW), or into a byte mask and its sign bits (SSE2, every x86-64); per-lane
    /// compares compile to a scalar chain of `sete`, shifts and `or`s.
    #[inline(always)]
    pub fn is(&self, code: u8) -> Mask<L> {
        #[cfg(target_arch = "x86_64")]
        if L == 4 || L == 8 || L == 16 {
            use std::arch::x86_64::*;
            // SAFETY: `self.0` is `L` bytes, loaded as such (`codes`); AVX-512BW and VL are
            // this block's level where used, SSE2 the baseline.
            let k = unsafe {
                let x = codes::load(&self.0);
                let c = _mm_set1_epi8(code as i8);
                if lanes_level::<T, L>() == Level::Avx512 {
                    _mm_cmpeq_epi8_mask(x, c) as u32
                } else {
                    _mm_movemask_epi8(_mm_cmpeq_epi8(x, c)) as u32
                }
            };
            // The bytes past `L` are zero: a zero `code` would match them.
            return Mask(k as u64 & Mask::<L>::FULL);
        }
        lanes!(l => self.0[l] == code).mask()
    }
}

/// `L` = 4, 8 or 16 status bytes in and out of the low bytes of an SSE register (zeros
/// above).
#[cfg(target_arch = "x86_64")]
mod codes {
    use std::arch::x86_64::*;

    /// # Safety
    /// `L` is 4, 8 or 16.
    #[inline(always)]
    pub(super) unsafe fn load<const L: usize>(x: &[u8; L]) -> __m128i {
        let p = x.as_ptr();
        // SAFETY: `p` is readable for `L` bytes, the width read.
        unsafe {
            match L {
                4 => _mm_cvtsi32_si128(p.cast::<i32>().read_unaligned()),
                8 => _mm_loadl_epi64(p.cast()),
                _ => _mm_loadu_si128(p.cast()),
            }
        }
    }

    /// # Safety
    /// As [`load`].
    #[inline(always)]
    pub(super) unsafe fn store<const L: usize>(x: &mut [u8; L], r: __m128i) {
        let p = x.as_mut_ptr();
        // SAFETY: `p` is writable for `L` bytes, the width written.
        unsafe {
            match L {
                4 => p.cast::<i32>().write_unaligned(_mm_cvtsi128_si32(r)),
                8 => _mm_storel_epi64(p.cast(), r),
                _ => _mm_storeu_si128(p.cast(), r),
            }
        }
    }
}

/// A condition per lane, for [`Flags::set`]: a [`Mask`], or one boolean per lane.
pub(crate) trait IntoMask<const L: usize> {
    fn mask(self) -> Mask<L>;
}

impl<const L: usize> IntoMask<L> for Mask<L> {
    #[inline(always)]
    fn mask(self) -> Mask<L> {
        self
    }
}

impl<const L: usize> IntoMask<L> for [bool; L] {
    #[inline(always)]
    fn mask(self) -> Mask<L> {
        let mut k = 0u64;
        for (l, b) in self.iter().enumerate() {
            k |= (*b as u64) << l;
        }
        Mask(k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::isa::{at, runs};

    /// `div`, `mul` and `sqrt` against the scalar operations on awkward operands: zeros of both
    /// signs, subnormals, the ends of the range, infinities, NaN, negatives, ordinary ones.
    macro_rules! check {
        ($t:ty, $l:literal) => {{
            let mut x: Vec<$t> = vec![0.0, -0.0, 1.0, -1.0, 3.0, 0.1, -7.5, 1e30, 1e-30];
            x.extend([
                <$t>::INFINITY,
                -<$t>::INFINITY,
                <$t>::NAN,
                <$t>::MAX,
                <$t>::MIN_POSITIVE,
            ]);
            x.extend([<$t>::MIN_POSITIVE / 8.0, <$t>::EPSILON, <$t>::from_bits(1)]);
            x.extend([
                <$t>::MIN_POSITIVE * 3.0,
                (2.0 as $t).powi(<$t as Real>::MAX_EXP),
            ]);
            x.extend([
                (2.0 as $t).powi(<$t as Real>::MAX_EXP - 1),
                (2.0 as $t).powi(-<$t as Real>::MAX_EXP),
            ]);
            x.extend([
                1.5 * (2.0 as $t).powi(-<$t as Real>::MAX_EXP - 1),
                (2.0 as $t).powi(1 - <$t as Real>::MAX_EXP),
            ]);
            x.extend((1..40).map(|i| i as $t * 0.37 - 5.0));
            let same = |a: $t, b: $t| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
            for i in 0..x.len() {
                let a: [$t; $l] = std::array::from_fn(|l| x[(i + l) % x.len()]);
                let b: [$t; $l] = std::array::from_fn(|l| x[(i * 7 + 3 * l + 1) % x.len()]);
                let (q, r, p) = (div(a, b), sqrt(a), mul(a, b));
                let (s, d, n, ab) = (add(a, b), sub(a, b), neg(a), abs(a));
                let (e, lo, hi) = (prod_err(a, b, p), min_nonzero(b, a), max_of(b, a));
                let (g, ge_, eq_) = (gt(a, b), ge(a, b), eq(a, b));
                let pick = select(g, a, b);
                for l in 0..$l {
                    assert!(same(q[l], a[l] / b[l]), "{:?} / {:?}", a[l], b[l]);
                    assert!(same(p[l], a[l] * b[l]), "{:?} * {:?}", a[l], b[l]);
                    assert!(same(r[l], a[l].sqrt()), "sqrt {:?}", a[l]);
                    assert!(same(s[l], a[l] + b[l]), "{:?} + {:?}", a[l], b[l]);
                    assert!(same(d[l], a[l] - b[l]), "{:?} - {:?}", a[l], b[l]);
                    assert!(
                        same(n[l], -a[l]) && same(ab[l], a[l].abs()),
                        "-|{:?}|",
                        a[l]
                    );
                    assert!(
                        same(e[l], <$t as Real>::two_prod(a[l], b[l]).1),
                        "{:?} * {:?}",
                        a[l],
                        b[l]
                    );
                    let z = if a[l].abs() == 0.0 { 1.0 } else { a[l].abs() };
                    assert!(
                        same(lo[l], if z < b[l] { z } else { b[l] }),
                        "min {:?}",
                        a[l]
                    );
                    let z = a[l].abs();
                    assert!(
                        same(hi[l], if z > b[l] { z } else { b[l] }),
                        "max {:?}",
                        a[l]
                    );
                    assert_eq!(g.get(l), a[l] > b[l]);
                    assert_eq!(ge_.get(l), a[l] >= b[l]);
                    assert_eq!(eq_.get(l), a[l] == b[l]);
                    assert_eq!((!g).get(l), !(a[l] > b[l]));
                    assert!(same(pick[l], if a[l] > b[l] { a[l] } else { b[l] }));
                }
                let (ex, f, exact) = exponents(a.map(|x| x.abs()));
                for l in 0..$l {
                    let m = a[l].abs();
                    if m.is_nan() {
                        continue;
                    }
                    let want = if m == 0.0 || !m.is_finite() {
                        0
                    } else {
                        -m.exponent()
                    };
                    let lim = <$t as Real>::MAX_EXP;
                    assert_eq!(ex[l], want, "exponent of {:?}", m);
                    assert!(
                        same(f[l], <$t as Real>::pow2(want.clamp(-lim, lim))),
                        "2^e, {:?}",
                        m
                    );
                    assert_eq!(exact.get(l), want.abs() < lim, "exact, {:?}", m);
                }
            }
        }};
    }

    #[test]
    fn vector_operations_give_the_scalar_bits() {
        // Each as compiled at its level, where this CPU runs it.
        at::<f64, 8>(|| check!(f64, 8));
        at::<f32, 16>(|| check!(f32, 16));
        at::<f64, 4>(|| check!(f64, 4));
        at::<f32, 8>(|| check!(f32, 8));
        at::<f64, 2>(|| check!(f64, 2));
        at::<f32, 4>(|| check!(f32, 4));
        at::<f64, 16>(|| check!(f64, 16));
    }

    /// `Flags::is`, `Flags::set` and `Mask::any` against their definitions lane by lane, for
    /// every code that occurs in a block (zero among them: with 8 lanes the byte compare also
    /// sees the 8 bytes past the codes), at every level this CPU runs and lane counts with
    /// and without the byte compare.
    #[test]
    fn flags_name_the_lanes_of_a_code() {
        fn check<T, const L: usize>() {
            if !runs::<T, L>() {
                return;
            }
            let codes = [0u8, 1, 2, 3, 4, 5, HANDBACK];
            let mut s = 1u64;
            let mut draw = || {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
                s >> 33
            };
            for _ in 0..200 {
                let f = Flags::<T, L>::of(std::array::from_fn(|_| {
                    codes[draw() as usize % codes.len()]
                }));
                let cond = Mask::<L>(draw());
                for c in codes {
                    let k = f.is(c);
                    for l in 0..L {
                        assert_eq!(k.get(l), f.0[l] == c, "lane {l} code {c} of {:?}", f.0);
                    }
                    assert_eq!(k.0 >> L, 0, "bits past lane {L}");
                    assert_eq!(k.any(), f.0.contains(&c));
                    let set = Flags::<T, L>::of(f.0).set(cond, c).0;
                    for l in 0..L {
                        assert_eq!(set[l], if cond.get(l) { c } else { f.0[l] });
                    }
                }
            }
        }
        check::<f64, 8>();
        check::<f32, 16>();
        check::<f32, 8>();
        check::<f64, 4>();
        check::<f64, 2>();
        check::<f32, 4>();
        check::<u8, 16>();
    }

    /// Every scratch vector starts on a line and lies within the buffer, for any length and
    /// lane width; entries read back as written.
    #[test]
    fn scratch_vectors_are_on_lines() {
        fn check<const L: usize>() {
            for len in 0..20 {
                let mut x = Lanes::<f64, L>::new(len);
                assert_eq!(x.len(), len);
                let end = x.buf.as_ptr_range().end as usize;
                for (i, v) in x.iter_mut().enumerate() {
                    let p = v.as_ptr() as usize;
                    assert_eq!(p % 64, (i * 8 * L) % 64, "len {len} vector {i}");
                    assert!(p + 8 * L <= end, "len {len} vector {i} past the buffer");
                    *v = [i as f64; L];
                }
                assert!(x.iter().enumerate().all(|(i, v)| *v == [i as f64; L]));
            }
        }
        check::<8>();
        check::<4>();
        check::<16>();
    }
}
