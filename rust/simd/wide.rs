//! One register of lanes as its instruction set's vector type: `__m512d`/`__m512` (AVX-512,
//! 8 × `f64` or 16 × `f32`) and `__m256d`/`__m256` (AVX2 with FMA, 4 × `f64` or 8 × `f32`),
//! each with the operations the lane primitives ([`crate::simd::lanes`]) are written in, so
//! that each primitive is written once for every level ([`wide`]). A compare gives the
//! level's own mask (a mask register with AVX-512, all-ones lanes with AVX2); its bits are
//! the lanes' [`crate::simd::lanes::Mask`].
//!
//! Every method is `unsafe`: it needs its level's target features, which the kernels' leaves
//! have ([`crate::simd::isa::vectorize`]); the methods inline there.

/// `wide!(T, L; W => body)`: `body` with `W` the vector type that holds `L` lanes of `T`
/// exactly, at each level that has one (the body returns from the enclosing function);
/// nothing where there is none, so that the code after it is the per-lane fallback.
macro_rules! wide {
    ($t:ty, $l:expr; $w:ident => $body:block) => {
        #[cfg(target_arch = "x86_64")]
        {
            use std::any::TypeId;
            use std::arch::x86_64::*;
            #[allow(unused_imports)]
            use $crate::simd::wide::Wide as _;
            let (f64_, f32_) = (
                TypeId::of::<$t>() == TypeId::of::<f64>(),
                TypeId::of::<$t>() == TypeId::of::<f32>(),
            );
            if f64_ && $l == 8 {
                type $w = __m512d;
                $body
            }
            if f32_ && $l == 16 {
                type $w = __m512;
                $body
            }
            if f64_ && $l == 4 {
                type $w = __m256d;
                $body
            }
            if f32_ && $l == 8 {
                type $w = __m256;
                $body
            }
        }
    };
}
pub(crate) use wide;

#[cfg(target_arch = "x86_64")]
pub(crate) use x86::{mask_ps, Wide};

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    /// A register of lanes of `E` and the correctly rounded operations on it (no contraction:
    /// a product and a sum are two roundings unless a method says it is fused).
    ///
    /// # Safety
    /// Every method needs the target features of its vector's level, and pointers readable or
    /// writable for one vector's entries.
    pub(crate) trait Wide: Copy {
        type E: Copy;
        /// What a compare gives: one bit per lane (AVX-512) or all-ones lanes (AVX2).
        type M: Copy;
        unsafe fn load(p: *const Self::E) -> Self;
        unsafe fn store(self, p: *mut Self::E);
        /// `x` (exact in `E`: the small integers and powers of two the primitives use) in
        /// every lane.
        unsafe fn splat(x: f64) -> Self;
        unsafe fn add(a: Self, b: Self) -> Self;
        unsafe fn sub(a: Self, b: Self) -> Self;
        unsafe fn mul(a: Self, b: Self) -> Self;
        unsafe fn div(a: Self, b: Self) -> Self;
        unsafe fn sqrt(a: Self) -> Self;
        /// `a·b − c` rounded once (fused).
        unsafe fn fmsub(a: Self, b: Self, c: Self) -> Self;
        /// `|a|`: the sign bit cleared.
        unsafe fn abs(a: Self) -> Self;
        /// `−a`: the sign bit flipped.
        unsafe fn neg(a: Self) -> Self;
        /// The lanes where `a P b`, `P` one of `_CMP_*`.
        unsafe fn cmp<const P: i32>(a: Self, b: Self) -> Self::M;
        /// `a` in the lanes of `m`, else `b`.
        unsafe fn blend(m: Self::M, a: Self, b: Self) -> Self;
        /// `a + b` in the lanes of `m`, else `a`.
        unsafe fn add_where(m: Self::M, a: Self, b: Self) -> Self;
        /// Bit `l` for lane `l`.
        unsafe fn bits(m: Self::M) -> u64;
        /// The mask of the lanes whose bit is set.
        unsafe fn mask(bits: u64) -> Self::M;
    }

    /// The operations every register type has alike, from its level's table of intrinsics
    /// (`z!`, `y!`) and compare `cmp`.
    macro_rules! arith {
        ($t:ident, $s:ident, $e:ty, $cmp:ident) => {
            #[inline(always)]
            unsafe fn load(p: *const $e) -> Self {
                // SAFETY: the trait's contract.
                unsafe { $t!($s, loadu)(p) }
            }
            #[inline(always)]
            unsafe fn store(self, p: *mut $e) {
                // SAFETY: the trait's contract.
                unsafe { $t!($s, storeu)(p, self) }
            }
            #[inline(always)]
            unsafe fn splat(x: f64) -> Self {
                // SAFETY: the trait's contract.
                unsafe { $t!($s, set1)(x as $e) }
            }
            #[inline(always)]
            unsafe fn add(a: Self, b: Self) -> Self {
                // SAFETY: the trait's contract.
                unsafe { $t!($s, add)(a, b) }
            }
            #[inline(always)]
            unsafe fn sub(a: Self, b: Self) -> Self {
                // SAFETY: the trait's contract.
                unsafe { $t!($s, sub)(a, b) }
            }
            #[inline(always)]
            unsafe fn mul(a: Self, b: Self) -> Self {
                // SAFETY: the trait's contract.
                unsafe { $t!($s, mul)(a, b) }
            }
            #[inline(always)]
            unsafe fn div(a: Self, b: Self) -> Self {
                // SAFETY: the trait's contract.
                unsafe { $t!($s, div)(a, b) }
            }
            #[inline(always)]
            unsafe fn sqrt(a: Self) -> Self {
                // SAFETY: the trait's contract.
                unsafe { $t!($s, sqrt)(a) }
            }
            #[inline(always)]
            unsafe fn fmsub(a: Self, b: Self, c: Self) -> Self {
                // SAFETY: the trait's contract (FMA is part of both levels).
                unsafe { $t!($s, fmsub)(a, b, c) }
            }
            #[inline(always)]
            unsafe fn neg(a: Self) -> Self {
                // SAFETY: the trait's contract.
                unsafe { $t!($s, xor)(a, $t!($s, set1)(-0.0)) }
            }
            #[inline(always)]
            unsafe fn cmp<const P: i32>(a: Self, b: Self) -> Self::M {
                // SAFETY: the trait's contract.
                unsafe { $cmp::<P>(a, b) }
            }
        };
    }

    /// The AVX-512 vectors: a compare's mask is a mask register.
    macro_rules! zmm {
        ($v:ty, $e:ty, $m:ty, $s:ident, $cmp:ident) => {
            impl Wide for $v {
                type E = $e;
                type M = $m;
                arith!(z, $s, $e, $cmp);
                #[inline(always)]
                unsafe fn abs(a: Self) -> Self {
                    // SAFETY: the trait's contract.
                    unsafe { z!($s, abs)(a) }
                }
                #[inline(always)]
                unsafe fn blend(m: $m, a: Self, b: Self) -> Self {
                    // SAFETY: the trait's contract.
                    unsafe { z!($s, blend)(m, b, a) }
                }
                #[inline(always)]
                unsafe fn add_where(m: $m, a: Self, b: Self) -> Self {
                    // SAFETY: the trait's contract.
                    unsafe { z!($s, mask_add)(a, m, a, b) }
                }
                #[inline(always)]
                unsafe fn bits(m: $m) -> u64 {
                    m as u64
                }
                #[inline(always)]
                unsafe fn mask(bits: u64) -> $m {
                    bits as $m
                }
            }
        };
    }

    /// The AVX-512 intrinsic of an operation on `pd` or `ps` vectors.
    macro_rules! z {
        (pd, loadu) => {
            _mm512_loadu_pd
        };
        (pd, storeu) => {
            _mm512_storeu_pd
        };
        (pd, set1) => {
            _mm512_set1_pd
        };
        (pd, add) => {
            _mm512_add_pd
        };
        (pd, sub) => {
            _mm512_sub_pd
        };
        (pd, mul) => {
            _mm512_mul_pd
        };
        (pd, div) => {
            _mm512_div_pd
        };
        (pd, sqrt) => {
            _mm512_sqrt_pd
        };
        (pd, fmsub) => {
            _mm512_fmsub_pd
        };
        (pd, abs) => {
            _mm512_abs_pd
        };
        (pd, xor) => {
            _mm512_xor_pd
        };
        (pd, blend) => {
            _mm512_mask_blend_pd
        };
        (pd, mask_add) => {
            _mm512_mask_add_pd
        };
        (ps, loadu) => {
            _mm512_loadu_ps
        };
        (ps, storeu) => {
            _mm512_storeu_ps
        };
        (ps, set1) => {
            _mm512_set1_ps
        };
        (ps, add) => {
            _mm512_add_ps
        };
        (ps, sub) => {
            _mm512_sub_ps
        };
        (ps, mul) => {
            _mm512_mul_ps
        };
        (ps, div) => {
            _mm512_div_ps
        };
        (ps, sqrt) => {
            _mm512_sqrt_ps
        };
        (ps, fmsub) => {
            _mm512_fmsub_ps
        };
        (ps, abs) => {
            _mm512_abs_ps
        };
        (ps, xor) => {
            _mm512_xor_ps
        };
        (ps, blend) => {
            _mm512_mask_blend_ps
        };
        (ps, mask_add) => {
            _mm512_mask_add_ps
        };
    }

    zmm!(__m512d, f64, __mmask8, pd, _mm512_cmp_pd_mask);
    zmm!(__m512, f32, __mmask16, ps, _mm512_cmp_ps_mask);

    /// The AVX2 vectors: a compare's mask is the vector of all-ones (or zero) lanes.
    macro_rules! ymm {
        ($v:ty, $e:ty, $s:ident, $cmp:ident) => {
            impl Wide for $v {
                type E = $e;
                type M = $v;
                arith!(y, $s, $e, $cmp);
                #[inline(always)]
                unsafe fn abs(a: Self) -> Self {
                    // SAFETY: the trait's contract.
                    unsafe { y!($s, andnot)(y!($s, set1)(-0.0), a) }
                }
                #[inline(always)]
                unsafe fn blend(m: Self, a: Self, b: Self) -> Self {
                    // SAFETY: the trait's contract.
                    unsafe { y!($s, blendv)(b, a, m) }
                }
                #[inline(always)]
                unsafe fn add_where(m: Self, a: Self, b: Self) -> Self {
                    // `a + 0` is `a` but for `a = −0`, which the counts that use this never are.
                    // SAFETY: the trait's contract.
                    unsafe { y!($s, add)(a, y!($s, and)(m, b)) }
                }
                #[inline(always)]
                unsafe fn bits(m: Self) -> u64 {
                    // SAFETY: the trait's contract.
                    unsafe { y!($s, movemask)(m) as u64 }
                }
                #[inline(always)]
                unsafe fn mask(bits: u64) -> Self {
                    // SAFETY: the trait's contract.
                    unsafe { y!($s, from_bits)(bits) }
                }
            }
        };
    }

    /// The AVX2 intrinsic of an operation on `pd` or `ps` vectors.
    macro_rules! y {
        (pd, loadu) => {
            _mm256_loadu_pd
        };
        (pd, storeu) => {
            _mm256_storeu_pd
        };
        (pd, set1) => {
            _mm256_set1_pd
        };
        (pd, add) => {
            _mm256_add_pd
        };
        (pd, sub) => {
            _mm256_sub_pd
        };
        (pd, mul) => {
            _mm256_mul_pd
        };
        (pd, div) => {
            _mm256_div_pd
        };
        (pd, sqrt) => {
            _mm256_sqrt_pd
        };
        (pd, fmsub) => {
            _mm256_fmsub_pd
        };
        (pd, andnot) => {
            _mm256_andnot_pd
        };
        (pd, and) => {
            _mm256_and_pd
        };
        (pd, xor) => {
            _mm256_xor_pd
        };
        (pd, blendv) => {
            _mm256_blendv_pd
        };
        (pd, movemask) => {
            _mm256_movemask_pd
        };
        (pd, from_bits) => {
            mask_pd
        };
        (ps, loadu) => {
            _mm256_loadu_ps
        };
        (ps, storeu) => {
            _mm256_storeu_ps
        };
        (ps, set1) => {
            _mm256_set1_ps
        };
        (ps, add) => {
            _mm256_add_ps
        };
        (ps, sub) => {
            _mm256_sub_ps
        };
        (ps, mul) => {
            _mm256_mul_ps
        };
        (ps, div) => {
            _mm256_div_ps
        };
        (ps, sqrt) => {
            _mm256_sqrt_ps
        };
        (ps, fmsub) => {
            _mm256_fmsub_ps
        };
        (ps, andnot) => {
            _mm256_andnot_ps
        };
        (ps, and) => {
            _mm256_and_ps
        };
        (ps, xor) => {
            _mm256_xor_ps
        };
        (ps, blendv) => {
            _mm256_blendv_ps
        };
        (ps, movemask) => {
            _mm256_movemask_ps
        };
        (ps, from_bits) => {
            mask_ps
        };
    }

    ymm!(__m256d, f64, pd, _mm256_cmp_pd);
    ymm!(__m256, f32, ps, _mm256_cmp_ps);

    /// All-ones in the lanes whose bit is set: the bits in every lane, each lane tested for its
    /// own.
    ///
    /// # Safety
    /// AVX2.
    #[inline(always)]
    unsafe fn mask_pd(bits: u64) -> __m256d {
        // SAFETY: AVX2 (the contract).
        unsafe {
            let lane = _mm256_setr_epi64x(1, 2, 4, 8);
            let b = _mm256_and_si256(_mm256_set1_epi64x(bits as i64), lane);
            _mm256_castsi256_pd(_mm256_cmpeq_epi64(b, lane))
        }
    }

    /// As [`mask_pd`], eight 32-bit lanes.
    ///
    /// # Safety
    /// AVX2.
    #[inline(always)]
    pub(crate) unsafe fn mask_ps(bits: u64) -> __m256 {
        // SAFETY: AVX2 (the contract).
        unsafe {
            let lane = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
            let b = _mm256_and_si256(_mm256_set1_epi32(bits as i32), lane);
            _mm256_castsi256_ps(_mm256_cmpeq_epi32(b, lane))
        }
    }
}
