//! A work-around for a slowdown that faer's dense kernels leave behind on x86-64.
//!
//! faer's matrix products (the `gemm` crate) run AVX-512 or AVX2 code and return with the upper
//! halves of the vector registers still in use (no `vzeroupper`). bel is compiled for baseline
//! x86-64, so its own loops and libm's `exp` are legacy SSE code, and on Intel cores every such
//! instruction then pays a state-transition penalty on that thread. Measured on a 2-core Xeon
//! VM: CPD's rigid E-step on the cactus pair took 38.7 s after one non-rigid CPD run and 2.4 s
//! before it, identical work. Clearing the state on every rayon worker after faer has run
//! restores the speed. Written by hand because no crate does it; it is one instruction.

/// Clears the upper vector-register state on every thread of the current rayon pool and on the
/// caller (a no-op on CPUs without AVX and off x86-64).
pub fn clear_upper_vector_state() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        rayon::broadcast(|_| zero_upper());
        zero_upper();
    }
}

#[cfg(target_arch = "x86_64")]
fn zero_upper() {
    #[target_feature(enable = "avx")]
    fn vzeroupper() {
        std::arch::x86_64::_mm256_zeroupper();
    }
    // SAFETY: only reached after `is_x86_feature_detected!("avx")` found AVX on this CPU.
    unsafe { vzeroupper() }
}
