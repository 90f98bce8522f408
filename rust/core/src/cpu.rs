//! CPU state hygiene at the entry of long computations.

/// Clears the upper halves of the vector registers (`vzeroupper`). Code that leaves them dirty
/// (seen after faer's kernels, and from whatever ran in the host process before a call from
/// Python) makes every later SSE instruction, libm's `exp` and `ln` included, several times
/// slower on recent Intel cores: a spectral clustering at n = 1000 took 0.2 s instead of 0.07 s.
#[inline]
pub fn clear_upper_vector_state() {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx") {
        // SAFETY: AVX was detected.
        unsafe { std::arch::x86_64::_mm256_zeroupper() };
    }
}

/// Whether the CPU runs AVX2 and FMA, for kernels compiled for both beside a portable build.
#[cfg(target_arch = "x86_64")]
#[inline]
pub fn has_avx2_fma() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}
