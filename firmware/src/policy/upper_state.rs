//! The vector registers' upper halves, which tract leaves dirty on x86-64.
//!
//! tract-linalg 0.23's x86-64 matrix kernels (FMA and AVX-512, hand-written assembly)
//! return without `vzeroupper`. Until the thread clears the upper halves, every
//! legacy-SSE instruction after them, that is all the baseline x86-64 code around them
//! (fusion, the planners), pays for a false dependency on them: fusion measured 2.4 times
//! slower after an inference than before one (10.9 ms against 4.6 ms in the onboard
//! bench). aarch64 (the Pi) has no such state.

/// Clears the vector registers' upper halves, where the CPU has them.
#[inline]
pub(super) fn clear() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX (checked above), all `vzeroupper` needs. It zeroes only
        // the upper halves, which the compiler knows the intrinsic clobbers.
        #[allow(unsafe_code)]
        unsafe {
            core::arch::x86_64::_mm256_zeroupper();
        }
    }
}
