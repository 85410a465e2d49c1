//! Which SIMD level runs: the best this CPU runs, or the one `CAROM_SIMD` asks for. Every
//! x86-64 build holds the kernels of every level ([`super::isa`]); a build whose baseline
//! instructions the CPU lacks (`target-cpu=native` elsewhere), or a level it cannot run, is
//! refused before any kernel runs (never an illegal instruction).

use std::sync::OnceLock;

/// The lane layer's instruction-set levels, lowest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// The build's baseline (x86-64-v2, or any other target): the per-lane loops.
    Portable,
    /// AVX2 and FMA: x86-64-v3.
    Avx2,
    /// AVX-512 F, BW, CD, DQ, VL: x86-64-v4.
    Avx512,
}

impl Level {
    pub const ALL: [Level; 3] = [Level::Portable, Level::Avx2, Level::Avx512];

    pub fn name(self) -> &'static str {
        match self {
            Level::Portable => "portable",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }

    pub fn parse(name: &str) -> Option<Level> {
        Level::ALL.into_iter().find(|l| l.name() == name.trim())
    }

    /// The CPU features a level's kernels are compiled with (those of [`super::isa::vectorize`]).
    pub fn features(self) -> &'static [&'static str] {
        const V3: [&str; 8] = [
            "avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "lzcnt", "movbe",
        ];
        const V4: [&str; 13] = [
            "avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "lzcnt", "movbe", "avx512f", "avx512bw",
            "avx512cd", "avx512dq", "avx512vl",
        ];
        match self {
            Level::Portable => &[],
            Level::Avx2 => &V3,
            Level::Avx512 => &V4,
        }
    }

    /// The levels a build for this target holds: every one on x86-64, else the portable.
    pub fn built() -> &'static [Level] {
        if cfg!(target_arch = "x86_64") {
            &Level::ALL
        } else {
            &Level::ALL[..1]
        }
    }

    /// The highest level whose features are all in `have`.
    pub fn best_of(have: &[&str]) -> Level {
        let ok = |l: Level| l.features().iter().all(|f| have.contains(f));
        Level::ALL
            .into_iter()
            .rev()
            .find(|&l| ok(l))
            .unwrap_or(Level::Portable)
    }
}

/// `(name, enabled at compile time, present on this CPU)` for the x86 features the compiler
/// may use once enabled (`target-cpu=native` enables all the build machine has).
macro_rules! x86_features {
    ($($f:tt),* $(,)?) => {
        #[cfg(target_arch = "x86_64")]
        fn x86() -> Vec<(&'static str, bool, bool)> {
            vec![$(($f, cfg!(target_feature = $f), std::arch::is_x86_feature_detected!($f))),*]
        }
    };
}

x86_features!(
    "sse3",
    "ssse3",
    "sse4.1",
    "sse4.2",
    "popcnt",
    "avx",
    "avx2",
    "fma",
    "bmi1",
    "bmi2",
    "lzcnt",
    "f16c",
    "movbe",
    "adx",
    "aes",
    "pclmulqdq",
    "sha",
    "gfni",
    "vaes",
    "vpclmulqdq",
    "avx512f",
    "avx512bw",
    "avx512cd",
    "avx512dq",
    "avx512vl",
    "avx512ifma",
    "avx512vbmi",
    "avx512vbmi2",
    "avx512vnni",
    "avx512bitalg",
    "avx512vpopcntdq",
    "avx512bf16",
    "avx512fp16",
);

/// What this build and this CPU offer.
#[derive(Clone, Debug)]
pub struct Config {
    /// The features the build was compiled with (its code may use any of them).
    pub compiled: Vec<&'static str>,
    /// The features this CPU has (of those the build knows).
    pub cpu: Vec<&'static str>,
}

impl Config {
    /// This build on this CPU.
    pub fn here() -> Config {
        #[cfg(target_arch = "x86_64")]
        {
            let all = x86();
            Config {
                compiled: all.iter().filter(|f| f.1).map(|f| f.0).collect(),
                cpu: all.iter().filter(|f| f.2).map(|f| f.0).collect(),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Config {
            compiled: vec![],
            cpu: vec![],
        }
    }

    /// The level of the features the build was compiled with throughout (its baseline).
    pub fn compiled_level(&self) -> Level {
        Level::best_of(&self.compiled)
    }

    /// The best level this CPU runs.
    pub fn cpu_level(&self) -> Level {
        Level::best_of(&self.cpu)
    }

    /// The compiled-in features this CPU lacks: the build cannot run here if any.
    pub fn missing(&self) -> Vec<&'static str> {
        let cpu = &self.cpu;
        self.compiled
            .iter()
            .copied()
            .filter(|f| !cpu.contains(f))
            .collect()
    }

    /// The level that runs, given `CAROM_SIMD`'s value `asked` (`None` or empty: the best
    /// this CPU runs). Refused, with the reason: a build this CPU cannot run, an unknown
    /// name, a level this CPU lacks, or one this target has no kernels for.
    pub fn choose(&self, asked: Option<&str>) -> Result<Level, String> {
        let missing = self.missing();
        if !missing.is_empty() {
            return Err(format!(
                "this carom was compiled for a CPU with {} (built with target-cpu=native on \
                 another machine?); this CPU lacks them: build it here (pip install . \
                 --no-binary carom) without RUSTFLAGS=\"-C target-cpu=...\"",
                missing.join(", ")
            ));
        }
        let best = *Level::built()
            .iter()
            .rfind(|&&l| l <= self.cpu_level())
            .unwrap_or(&Level::Portable);
        let Some(name) = asked.map(str::trim).filter(|s| !s.is_empty()) else {
            return Ok(best);
        };
        let names = Level::ALL.map(Level::name).join(", ");
        let Some(level) = Level::parse(name) else {
            return Err(format!(
                "CAROM_SIMD={name:?} is not a level: one of {names}"
            ));
        };
        if !Level::built().contains(&level) {
            return Err(format!(
                "CAROM_SIMD={name}: this target has no {name} kernels (only portable)"
            ));
        }
        if level > self.cpu_level() {
            return Err(format!(
                "CAROM_SIMD={name}: this CPU cannot run it (it runs up to {})",
                self.cpu_level().name()
            ));
        }
        Ok(level)
    }
}

/// The `CAROM_SIMD` environment variable, if set.
pub fn asked() -> Option<String> {
    std::env::var("CAROM_SIMD").ok()
}

/// The level that runs in this process: [`Config::choose`] on this CPU and `CAROM_SIMD` as
/// it was when first asked (or why none can).
pub fn active() -> Result<Level, String> {
    static ACTIVE: OnceLock<Result<Level, String>> = OnceLock::new();
    ACTIVE
        .get_or_init(|| Config::here().choose(asked().as_deref()))
        .clone()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(compiled: &[&'static str], cpu: &[&'static str]) -> Config {
        Config {
            compiled: compiled.to_vec(),
            cpu: cpu.to_vec(),
        }
    }

    fn v(level: Level) -> &'static [&'static str] {
        level.features()
    }

    #[test]
    fn levels_by_their_features() {
        let (v3, v4) = (v(Level::Avx2), v(Level::Avx512));
        assert_eq!(Level::best_of(&[]), Level::Portable);
        assert_eq!(Level::best_of(&["avx2", "fma"]), Level::Portable);
        assert_eq!(Level::best_of(v3), Level::Avx2);
        assert_eq!(Level::best_of(v4), Level::Avx512);
        assert_eq!(Level::best_of(&v4[..v4.len() - 1]), Level::Avx2);
        assert!(v3.iter().all(|f| v4.contains(f)));
        for l in Level::ALL {
            assert_eq!(Level::parse(l.name()), Some(l));
        }
        assert_eq!(Level::parse("sse"), None);
    }

    #[test]
    fn a_build_the_cpu_cannot_run_is_refused_naming_what_it_lacks() {
        let c = config(v(Level::Avx512), v(Level::Avx2));
        let e = c.choose(None).unwrap_err();
        assert!(
            e.contains("avx512f, avx512bw, avx512cd, avx512dq, avx512vl"),
            "{e}"
        );
        assert!(config(v(Level::Avx2), v(Level::Avx512))
            .choose(None)
            .is_ok());
    }

    #[test]
    fn carom_simd_names_a_level_this_cpu_runs_and_none_is_the_best() {
        let c = config(&[], v(Level::Avx2));
        assert_eq!(c.choose(None), Ok(Level::Avx2));
        assert_eq!(c.choose(Some("")), Ok(Level::Avx2));
        assert_eq!(c.choose(Some(" portable ")), Ok(Level::Portable));
        let e = c.choose(Some("avx")).unwrap_err();
        assert!(e.contains("one of portable, avx2, avx512"), "{e}");
        let e = c.choose(Some("avx512")).unwrap_err();
        assert!(
            e.contains("this CPU cannot run it (it runs up to avx2)"),
            "{e}"
        );
        // A build for a higher baseline runs the lower levels' kernels too.
        let c = config(v(Level::Avx512), v(Level::Avx512));
        assert_eq!(c.choose(None), Ok(Level::Avx512));
        assert_eq!(c.choose(Some("portable")), Ok(Level::Portable));
    }

    #[test]
    fn this_build_runs_here_at_its_best_level() {
        let c = Config::here();
        assert!(c.missing().is_empty(), "{c:?}");
        assert_eq!(c.choose(None), Ok(c.cpu_level()));
        assert!(c.compiled_level() <= c.cpu_level());
    }
}
