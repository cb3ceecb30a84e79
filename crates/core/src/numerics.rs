//! Floating-point mode of the process: subnormal ("denormal") numbers flushed to zero.
//!
//! A trained net can hold weights that decayed to ~1e-25 (units that stopped receiving
//! gradient). Their products with small activations are subnormal floats, which x86 cores
//! handle in microcode at a fraction of the normal speed: VINS's 500-candidate acting on a
//! fully trained Fetch checkpoint ran about 10x slower per trial than on a freshly initialised
//! one of the same shape, nearly all of it inside sgemm. Flushing subnormals to zero (FTZ and
//! DAZ in MXCSR, what `torch.set_flush_denormal(True)` does) removes that; it changes no
//! number larger than 1.2e-38.
//!
//! The mode is per thread and a thread starts with its creator's, so the binaries set it
//! first thing in `main`, before torch, rayon or tokio start threads.

/// What [`init`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DenormalMode {
    /// Subnormals are flushed to zero on this thread and the threads it starts from now on.
    Flushed,
    /// Not an x86_64 build: the default mode was left.
    Unsupported,
}

/// Sets the process's floating-point mode (subnormals flushed). Call it at the start of
/// `main`.
pub fn init() -> DenormalMode {
    flush_denormals()
}

/// Flushes subnormal results and inputs to zero on the calling thread (and on the threads it
/// starts afterwards).
pub fn flush_denormals() -> DenormalMode {
    #[cfg(target_arch = "x86_64")]
    {
        /// MXCSR bits: flush-to-zero (15) and denormals-are-zero (6).
        const FTZ_DAZ: u32 = 0x8040;
        #[allow(deprecated)]
        // SAFETY: reading and writing MXCSR has no memory effects. Only the FTZ and DAZ bits
        // are set; exception masks and the rounding mode stay as they were, so no
        // floating-point operation can trap and rounding is unchanged.
        #[allow(unsafe_code)]
        unsafe {
            use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
            _mm_setcsr(_mm_getcsr() | FTZ_DAZ);
        }
        DenormalMode::Flushed
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        DenormalMode::Unsupported
    }
}

#[cfg(test)]
mod tests {
    use std::hint::black_box;

    /// Half the smallest normal f32: a subnormal unless the mode flushes it.
    fn halved() -> f32 {
        black_box(f32::MIN_POSITIVE) / black_box(2.0f32)
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn subnormals_flush_to_zero_here_and_in_threads_started_after() {
        let before = std::thread::spawn(halved).join().expect("thread");
        assert!(before > 0.0, "a fresh thread keeps subnormals: {before}");
        assert_eq!(super::flush_denormals(), super::DenormalMode::Flushed);
        assert_eq!(halved(), 0.0);
        // normal numbers are untouched
        assert_eq!(black_box(3.0f32) / black_box(2.0f32), 1.5);
        assert_eq!(std::thread::spawn(halved).join().expect("thread"), 0.0);
    }
}
