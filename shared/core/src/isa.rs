//! The vector instructions the hot loops run with, chosen when the program starts.
//!
//! The build targets the baseline of the architecture, so one binary runs on any x86-64 CPU.
//! The planner's leaf kernel and the estimator's sums are compiled twice: once for that
//! baseline and once with AVX2 and FMA, which [`Isa::detect`] picks when the CPU has them.
//! Both copies give the same bits: Rust never fuses or reorders floating-point operations on
//! its own, and `mul_add` is correctly rounded with or without FMA hardware, so only the speed
//! depends on the CPU.
//!
//! fimrh-core needs `unsafe` for one reason only: calling a function compiled for instructions
//! the CPU may lack (the `#[target_feature]` copies here and in `estimate/kernel.rs`, which
//! are `unsafe fn` for that reason alone). Each such call is guarded by an [`Isa`] that only
//! [`Isa::detect`] can make choose them.

use std::sync::OnceLock;

/// A choice of instructions for the hot loops. Only [`Isa::detect`] can choose AVX2 and FMA,
/// and only on a CPU that has them, which is what makes calling the AVX2 copies sound.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Isa {
    avx2_fma: bool,
}

impl Isa {
    /// The baseline instructions of the architecture, on every CPU.
    pub const PORTABLE: Isa = Isa { avx2_fma: false };

    /// The fastest choice this CPU allows (looked up once per process).
    pub fn detect() -> Isa {
        static DETECTED: OnceLock<Isa> = OnceLock::new();
        *DETECTED.get_or_init(|| Isa {
            avx2_fma: avx2_fma_available(),
        })
    }

    /// True if the AVX2 and FMA copies run.
    pub fn avx2_fma(self) -> bool {
        self.avx2_fma
    }

    /// A short name: `avx2+fma` or `portable`.
    pub fn name(self) -> &'static str {
        if self.avx2_fma {
            "avx2+fma"
        } else {
            "portable"
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn avx2_fma_available() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
fn avx2_fma_available() -> bool {
    false
}

/// Define `$fast` (AVX2 and FMA) and `$portable` (baseline) copies of the method `$body`, which
/// must be `#[inline(always)]` so that each copy is compiled with its own instructions, and
/// `$name`, which calls the one that `$isa` (an expression of `self`) chooses.
macro_rules! dispatch {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident / $fast:ident / $portable:ident
            (&$self:ident $(, $arg:ident : $ty:ty)* $(,)?) $(-> $ret:ty)?
            = $body:ident by $isa:expr
    ) => {
        $(#[$meta])*
        #[inline]
        #[allow(unsafe_code)]
        $vis fn $name(&$self $(, $arg: $ty)*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            if $isa.avx2_fma() {
                // SAFETY: an `Isa` chooses AVX2 and FMA only on a CPU that has them.
                return unsafe { $self.$fast($($arg),*) };
            }
            $self.$portable($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        #[inline(never)]
        #[allow(unsafe_code)]
        unsafe fn $fast(&$self $(, $arg: $ty)*) $(-> $ret)? {
            $self.$body($($arg),*)
        }

        #[inline(never)]
        fn $portable(&$self $(, $arg: $ty)*) $(-> $ret)? {
            $self.$body($($arg),*)
        }
    };
}
pub(crate) use dispatch;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detection_is_stable_and_the_portable_choice_never_uses_avx2() {
        assert_eq!(Isa::detect(), Isa::detect());
        assert!(!Isa::PORTABLE.avx2_fma());
        assert_eq!(Isa::PORTABLE.name(), "portable");
        #[cfg(target_arch = "x86_64")]
        assert_eq!(
            Isa::detect().avx2_fma(),
            std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
        );
    }
}
