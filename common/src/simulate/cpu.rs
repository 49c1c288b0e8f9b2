//! Which vector unit the RK4 kernel runs on: the widest this CPU has, or the one named by
//! `SUSPENSION_SIMD` (`avx512`, `avx2` or `portable`, read once per process). The arithmetic is
//! the same in every variant, so forcing one changes the speed, never the bits; forcing exists to
//! prove that (tests run every variant the machine has) and to compare speeds.

use std::cell::Cell;
use std::sync::OnceLock;

/// A build of the RK4 kernel for one kind of vector unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SimdVariant {
    Avx512,
    Avx2,
    Portable,
}

/// The environment variable that forces a variant.
pub const ENV: &str = "SUSPENSION_SIMD";

impl SimdVariant {
    pub const ALL: [SimdVariant; 3] = [SimdVariant::Avx512, SimdVariant::Avx2, SimdVariant::Portable];

    pub fn name(self) -> &'static str {
        match self {
            SimdVariant::Avx512 => "avx512",
            SimdVariant::Avx2 => "avx2",
            SimdVariant::Portable => "portable",
        }
    }

    /// Whether this CPU can run the variant.
    pub fn is_available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            SimdVariant::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512dq")
                    && std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            SimdVariant::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            SimdVariant::Avx512 | SimdVariant::Avx2 => false,
            SimdVariant::Portable => true,
        }
    }

    /// The variants this CPU can run, widest first.
    pub fn available() -> Vec<SimdVariant> {
        Self::ALL.into_iter().filter(|v| v.is_available()).collect()
    }
}

/// A `SUSPENSION_SIMD` value that cannot be used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SimdError {
    #[error("{ENV}={0:?} is not a kernel variant: use avx512, avx2 or portable (or leave it unset)")]
    Unknown(String),
    #[error("{ENV}={0} asks for a vector unit this CPU does not have (it has: {1})")]
    Unavailable(&'static str, String),
}

/// Parses a `SUSPENSION_SIMD` value and checks the CPU has it (`None`: no value, the widest).
pub fn parse(value: Option<&str>) -> Result<Option<SimdVariant>, SimdError> {
    let Some(value) = value.map(str::trim).filter(|v| !v.is_empty()) else { return Ok(None) };
    let variant = SimdVariant::ALL
        .into_iter()
        .find(|v| v.name().eq_ignore_ascii_case(value))
        .ok_or_else(|| SimdError::Unknown(value.to_string()))?;
    if !variant.is_available() {
        let names: Vec<&str> = SimdVariant::available().into_iter().map(SimdVariant::name).collect();
        return Err(SimdError::Unavailable(variant.name(), names.join(", ")));
    }
    Ok(Some(variant))
}

static CHOSEN: OnceLock<SimdVariant> = OnceLock::new();

/// The process's variant: the one [`choose`] fixed, else the widest the CPU has.
pub fn selected() -> SimdVariant {
    *CHOSEN.get_or_init(|| SimdVariant::available()[0])
}

/// Fixes the process's variant from a `SUSPENSION_SIMD` value, which the caller reads from its
/// environment (the simulator reads none): a value naming no variant, or one this CPU lacks, is
/// refused with the names to use. The first choice of a process holds; later ones only check.
pub fn choose(value: Option<&str>) -> Result<SimdVariant, SimdError> {
    let forced = parse(value)?;
    Ok(*CHOSEN.get_or_init(|| forced.unwrap_or_else(|| SimdVariant::available()[0])))
}

thread_local! {
    static FORCED: Cell<Option<SimdVariant>> = const { Cell::new(None) };
}

/// Runs `f` with the kernel on `variant` on this thread (for tests and benchmarks comparing
/// variants in one process). Panics if the CPU lacks the variant: that would be undefined behaviour.
pub fn with_variant<T>(variant: SimdVariant, f: impl FnOnce() -> T) -> T {
    assert!(variant.is_available(), "this CPU cannot run the {} kernel", variant.name());
    /// Puts the previous choice back however `f` ends (a panic included).
    struct Restore(Option<SimdVariant>);
    impl Drop for Restore {
        fn drop(&mut self) {
            FORCED.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(FORCED.with(|c| c.replace(Some(variant))));
    f()
}

/// The variant the kernel uses on this thread now.
pub fn current() -> SimdVariant {
    FORCED.with(|c| c.get()).unwrap_or_else(selected)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_variant_is_named_or_refused_with_the_names_to_use() {
        assert_eq!(parse(None), Ok(None));
        assert_eq!(parse(Some("")), Ok(None));
        assert_eq!(parse(Some("portable")), Ok(Some(SimdVariant::Portable)));
        assert_eq!(parse(Some(" PORTABLE ")), Ok(Some(SimdVariant::Portable)));
        let e = parse(Some("sse9")).unwrap_err().to_string();
        assert!(e.contains("SUSPENSION_SIMD") && e.contains("avx512, avx2 or portable"), "{e}");
        for v in SimdVariant::ALL {
            match parse(Some(v.name())) {
                Ok(got) => assert!(v.is_available() && got == Some(v)),
                Err(e) => assert!(!v.is_available() && e.to_string().contains("does not have"), "{e}"),
            }
        }
    }
}
