//! The per-frame loops compiled a second time for AVX2, chosen at run time.
//!
//! The package targets the x86-64 baseline, where the compiler vectorises
//! dense SIFT's and RootSIFT's loops four `f32` lanes wide (SSE2). Most
//! x86-64 CPUs have AVX2, whose registers hold eight. [`run`] calls a
//! closure inside a function compiled with AVX2 enabled, when the CPU says
//! it has it, so whatever is inlined into that closure is vectorised eight
//! wide; elsewhere (and on arm64, whose NEON is four lanes wide) it is a
//! plain call.
//!
//! The same bits either way: AVX2 is no licence to reorder or fuse float
//! operations (Rust never does either on its own; FMA is not enabled), so
//! each lane computes what the scalar code says, in its order. Tests in
//! `dsift` and `descriptor` hold each dispatched pass to the same pass
//! compiled for the baseline, bit for bit, and `tests/vlfeat_dsift.rs`
//! holds dense SIFT to VLFeat's bits on whichever path the CPU takes.
//!
//! What is vectorised is only what is inlined: the closure must be
//! `#[inline(always)]`, and so must the functions it calls, or they stay
//! compiled for the baseline (`cargo bench --bench instructions` shows it).

/// `f()`, compiled with AVX2 where this CPU has it.
#[inline(always)]
pub fn run<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has just said it has AVX2.
        return unsafe { with_avx2(f) };
    }
    f()
}

/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(test)]
mod tests {
    #[test]
    fn runs_the_closure_once_and_returns_its_value() {
        let mut calls = 0;
        let got = super::run(
            #[inline(always)]
            || {
                calls += 1;
                (1..=10).sum::<u32>()
            },
        );
        assert_eq!((got, calls), (55, 1));
    }
}
