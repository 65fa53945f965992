//! Hot loops compiled for the widest vector instructions the CPU has: the crate is built for
//! baseline x86-64, so fixed-width loops (sixteen f32 lanes of a kNN scan, eight f64 columns of a
//! triangular sweep) are otherwise two values an instruction.

/// `wide_fn!(fn name(args) = inner);` defines `name`, which calls `inner` (an `#[inline(always)]`
/// fn, so that it is compiled into each copy) from a copy built for AVX-512, else AVX2, when the
/// CPU has it. (A closure passed to one generic wrapper is not inlined into it: checked with
/// `perf annotate`, its loops stayed SSE2.)
macro_rules! wide_fn {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) = $inner:path;) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512($($arg: $ty),*) {
                    $inner($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) {
                    $inner($($arg),*)
                }
                if is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the feature just checked
                    return unsafe { avx512($($arg),*) };
                }
                if is_x86_feature_detected!("avx2") {
                    // SAFETY: as above
                    return unsafe { avx2($($arg),*) };
                }
            }
            $inner($($arg),*)
        }
    };
}
pub(super) use wide_fn;
