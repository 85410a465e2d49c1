//! Lane code compiled for its instruction set, chosen at run time. A block of `L` lanes of
//! `T` names its level by the registers it fills ([`lanes_level`]: 64 bytes are one AVX-512
//! register, 32 one AVX2 register); the lane primitives write that level's intrinsics for
//! exactly those `(T, L)`, and each kernel's leaf runs its body through [`vectorize`], which
//! compiles it with that level's target features, so that the intrinsics and every
//! `#[inline(always)]` step inline there. The driver picks `L` from the level that runs.

use std::sync::OnceLock;

use super::level::{Config, Level};

/// The level whose registers `L` lanes of `T` fill: AVX-512 for 64 bytes, AVX2 for 32, the
/// portable per-lane loops for any other width and off x86-64.
#[inline(always)]
pub const fn lanes_level<T, const L: usize>() -> Level {
    if !cfg!(target_arch = "x86_64") {
        return Level::Portable;
    }
    match std::mem::size_of::<T>() * L {
        64 => Level::Avx512,
        32 => Level::Avx2,
        _ => Level::Portable,
    }
}

/// Whether the kernels of `L` lanes of `T` are compiled for each small number of
/// coordinates ([`crate::simd::lanes::with_dim`]): every `f64` level above the portable one,
/// and `f32` at AVX-512. Each such level compiles every kernel twelve more times; the others
/// (the portable fallback, `f32` with AVX2) take any `m` in one loop, at a loss of speed
/// for small `m` but not of bits.
pub const fn unrolls<T, const L: usize>() -> bool {
    match lanes_level::<T, L>() {
        Level::Portable => false,
        Level::Avx2 => std::mem::size_of::<T>() == 8,
        Level::Avx512 => true,
    }
}

/// The lanes of `T` a block holds at `level`: one register of it (two 64-bit entries for
/// the portable level, one SSE or NEON register).
pub const fn lanes_at<T>(level: Level) -> usize {
    let bytes = match level {
        Level::Avx512 => 64,
        Level::Avx2 => 32,
        Level::Portable => 16,
    };
    bytes / std::mem::size_of::<T>()
}

/// The best level this CPU runs (detected once).
pub fn cpu_level() -> Level {
    static CPU: OnceLock<Level> = OnceLock::new();
    *CPU.get_or_init(|| Config::here().cpu_level())
}

/// Whether this CPU runs the instructions of `L` lanes of `T`.
#[cfg(test)]
pub fn runs<T, const L: usize>() -> bool {
    lanes_level::<T, L>() <= cpu_level()
}

/// `f()` compiled for the level of `L` lanes of `T`, if this CPU runs it (a test of lane
/// code outside a kernel: run bare, its intrinsics are calls this CPU may not have).
#[cfg(test)]
pub fn at<T, const L: usize>(f: impl FnOnce()) {
    if runs::<T, L>() {
        vectorize::<T, L, _>(f);
    }
}

/// `f()`, compiled with the target features of `L` lanes of `T` ([`lanes_level`]).
/// `#[inline(always)]` code `f` calls (the lane primitives, the kernels' steps) inlines into
/// it and is compiled for that level too; give the closure `#[inline(always)]` as well.
/// Panics, before any of its instructions, on a CPU without them (the driver never asks).
#[inline(always)]
pub fn vectorize<T, const L: usize, R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    match lanes_level::<T, L>() {
        Level::Portable => {}
        level => {
            assert!(
                level <= cpu_level(),
                "{L} lanes of {} need {}, which this CPU lacks",
                std::any::type_name::<T>(),
                level.name()
            );
            // The features of `Level::features`, as the attribute needs them: literals.
            #[target_feature(enable = "avx,avx2,bmi1,bmi2,f16c,fma,lzcnt,movbe")]
            #[inline]
            fn avx2<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            #[target_feature(enable = "avx,avx2,bmi1,bmi2,f16c,fma,lzcnt,movbe")]
            #[target_feature(enable = "avx512f,avx512bw,avx512cd,avx512dq,avx512vl")]
            #[inline]
            fn avx512<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            // SAFETY: this CPU has the level's features (asserted above).
            return unsafe {
                if level == Level::Avx512 {
                    avx512(f)
                } else {
                    avx2(f)
                }
            };
        }
    }
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_name_their_level_and_each_level_its_lanes() {
        for level in Level::ALL {
            let (d, s) = (lanes_at::<f64>(level), lanes_at::<f32>(level));
            assert_eq!(s, 2 * d);
            let of = |l: usize| match l {
                2 => lanes_level::<f64, 2>(),
                4 => lanes_level::<f64, 4>(),
                8 => lanes_level::<f64, 8>(),
                _ => unreachable!(),
            };
            assert_eq!(of(d), level);
        }
        assert_eq!(lanes_level::<f64, 16>(), Level::Portable);
        assert_eq!(lanes_level::<f32, 16>(), lanes_level::<f64, 8>());
    }

    #[test]
    fn vectorized_code_gives_its_result_at_every_level_this_cpu_runs() {
        let sum = |x: &[f64]| x.iter().sum::<f64>();
        let x: Vec<f64> = (0..100).map(|i| i as f64 * 0.1).collect();
        assert_eq!(vectorize::<f64, 2, _>(|| sum(&x)), sum(&x));
        if runs::<f64, 4>() {
            assert_eq!(vectorize::<f64, 4, _>(|| sum(&x)), sum(&x));
        }
        if runs::<f64, 8>() {
            assert_eq!(vectorize::<f64, 8, _>(|| sum(&x)), sum(&x));
        }
    }
}
