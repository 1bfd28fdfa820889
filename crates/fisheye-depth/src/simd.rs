//! The widest vector instructions the CPU has, for the per-pixel loops around the model.
//!
//! The crate is built for the architecture's baseline (SSE2 on x86-64: 4 lanes of f32), so one
//! binary runs on any CPU of it. A function declared through [`kernel!`] is compiled twice, as
//! built and with AVX2 (8 lanes), and runs the AVX2 copy where the CPU has it (detected at run
//! time, a cached load). Kernels are plain loops over fixed-size chunks that the compiler
//! vectorizes; the functions they call in their loops are `#[inline(always)]`, so they are
//! compiled inside each copy. No fused multiply-add is enabled, so both copies do the same IEEE
//! operations in the same order and give the same bits (each kernel's tests compare them
//! through [`baseline`]). Elsewhere (aarch64: NEON is the baseline) a kernel runs as built.

/// Declares `fn NAME(ARGS) -> R { BODY }` compiled twice, as built and with AVX2, running the
/// AVX2 copy where the CPU has it. Arguments are `name: Type`.
macro_rules! kernel {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block
    ) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body

            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2")]
            fn avx2($($arg: $ty),*) $(-> $ret)? {
                body($($arg),*)
            }

            #[cfg(target_arch = "x86_64")]
            if $crate::simd::use_avx2() {
                #[allow(unsafe_code)]
                // SAFETY: `use_avx2` is true only where the CPU has AVX2, all `avx2` requires.
                return unsafe { avx2($($arg),*) };
            }
            body($($arg),*)
        }
    };
}
pub(crate) use kernel;

/// Whether kernels run their AVX2 copy: the CPU has AVX2 (and, in tests, no [`baseline`] is
/// in force on this thread).
#[inline]
pub fn use_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        #[cfg(test)]
        if FORCE_BASELINE.with(std::cell::Cell::get) {
            return false;
        }
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
thread_local! {
    static FORCE_BASELINE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with every kernel on this thread taking its copy as built: the reference the
/// tests compare the AVX2 copy against, bit for bit.
#[cfg(test)]
pub fn baseline<R>(f: impl FnOnce() -> R) -> R {
    FORCE_BASELINE.with(|force| force.set(true));
    let result = f();
    FORCE_BASELINE.with(|force| force.set(false));
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    kernel! {
        fn depths(values: &[f32], out: &mut [f32]) {
            for (o, &s) in out.iter_mut().zip(values) {
                *o = 1.0 / (9.99 * s.clamp(0.0, 1.0) + 0.01);
            }
        }
    }

    #[test]
    fn both_copies_of_a_kernel_give_the_same_bits() {
        let values: Vec<f32> = (0..1001).map(|i| (i as f32 * 0.37).sin()).collect();
        let (mut wide, mut narrow) = (vec![0.0; values.len()], vec![0.0; values.len()]);
        depths(&values, &mut wide);
        baseline(|| depths(&values, &mut narrow));
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&wide), bits(&narrow));
    }
}
