//! Run-time choice of instruction set for the per-particle passes: one binary runs everywhere, and
//! where the CPU has AVX2 a pass is compiled with it (VEX encoding, 4-lane vectors). Rust never
//! fuses `a * b + c` implicitly, so both versions give the same bits.

/// Whether the CPU has AVX2.
#[inline]
pub(crate) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Defines `fn $name(args) -> ret { body }` compiled twice, for baseline x86-64 and with AVX2,
/// calling the AVX2 one when the CPU has it. Every argument type must be written out (no
/// generics); the body is inlined into each.
macro_rules! avx2_pass {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[allow(clippy::too_many_arguments)]
            #[inline(always)]
            fn body($($arg: $ty),*) -> $ret $body
            #[cfg(target_arch = "x86_64")]
            {
                #[allow(clippy::too_many_arguments)]
                #[target_feature(enable = "avx2")]
                fn wide($($arg: $ty),*) -> $ret {
                    body($($arg),*)
                }
                if $crate::isa::has_avx2() {
                    // SAFETY: the CPU has AVX2, checked just above.
                    return unsafe { wide($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}
pub(crate) use avx2_pass;
