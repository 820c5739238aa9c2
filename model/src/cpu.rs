//! How the CPU does floating point for the `flex` backend: subnormal numbers flushed to zero.
//!
//! A network fine-tuned from a trained checkpoint (`infer train --init`) carries weights,
//! activations and gradients small enough to go subnormal (below 1.2e-38 in f32), and x86
//! cores take a microcode assist of about a hundred cycles for each operation on one. On the
//! 2-core machine a fine-tuning epoch took 2-3.6x the time of the same epoch from fresh weights
//! (67 against 36 s at 10% of KITTI, 1,410 against 393 s at 100%), with the same graph and
//! settings; flushing them to zero removes the difference. TensorFlow flushes them in its CPU
//! thread pools for the same reason; PyTorch leaves it to `torch.set_flush_denormal`. A value
//! below 1.2e-38 changes no prediction (the networks' outputs are metres and
//! logits), but it changes the bytes: `INFER_DENORMALS=keep` runs without flushing, as every
//! run before this setting did, so those checkpoints can be reproduced bit for bit.

/// The environment variable that keeps subnormal arithmetic (`keep`); unset or `flush`
/// flushes, anything else is an error naming it.
pub const DENORMALS_ENV: &str = "INFER_DENORMALS";

/// Whether subnormals are flushed, from [`DENORMALS_ENV`].
pub fn flush_from_env() -> anyhow::Result<bool> {
    match std::env::var(DENORMALS_ENV) {
        Ok(v) => flush_setting(Some(&v)),
        Err(std::env::VarError::NotPresent) => flush_setting(None),
        Err(e) => anyhow::bail!("{DENORMALS_ENV}: {e}"),
    }
}

/// Whether subnormals are flushed, given [`DENORMALS_ENV`]'s value (`None`: unset).
fn flush_setting(value: Option<&str>) -> anyhow::Result<bool> {
    match value {
        None | Some("flush") => Ok(true),
        Some("keep") => Ok(false),
        Some(v) => anyhow::bail!("{DENORMALS_ENV}={v:?}: `flush` (the default) or `keep`"),
    }
}

/// Sets up the process's compute threads: rayon's global pool (which burn's `flex` backend and
/// gemm run on) with every thread flushing subnormals where `flush`, and the calling thread
/// too. Call once, before any tensor work; a second call is an error (rayon's pool is built
/// once).
pub fn init_compute_threads(flush: bool) -> anyhow::Result<()> {
    if flush {
        flush_subnormals_on_this_thread();
    }
    let mut pool = rayon::ThreadPoolBuilder::new();
    if flush {
        pool = pool.start_handler(|_| flush_subnormals_on_this_thread());
    }
    pool.build_global().map_err(|e| anyhow::anyhow!("setting up the compute threads: {e}"))
}

/// Threads of the compute pool (rayon's global pool, which `flex` and gemm run on).
pub fn compute_threads() -> usize {
    rayon::current_num_threads()
}

/// Flushes subnormal results to zero and reads subnormal inputs as zero on the calling thread
/// (x86-64: MXCSR's FTZ and DAZ bits; aarch64: FPCR's FZ bit); elsewhere nothing changes.
#[allow(unsafe_code)]
pub fn flush_subnormals_on_this_thread() {
    #[cfg(target_arch = "x86_64")]
    {
        /// MXCSR bit 15 (flush to zero) and bit 6 (denormals are zero).
        const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);
        let mut csr: u32 = 0;
        // SAFETY: stmxcsr stores the 32-bit control register to the given address, a live
        // local; ldmxcsr loads it back with two mode bits set and no exception unmasked, so
        // no code that runs after it can fault because of it (SSE2 is baseline on x86-64).
        unsafe {
            core::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack, preserves_flags));
            csr |= FTZ_DAZ;
            core::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, readonly, preserves_flags));
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        /// FPCR bit 24 (flush to zero).
        const FZ: u64 = 1 << 24;
        let mut fpcr: u64;
        // SAFETY: reads and writes the floating-point control register of this thread only,
        // setting one mode bit and leaving the exception traps as they were.
        unsafe {
            core::arch::asm!("mrs {}, fpcr", out(reg) fpcr, options(nomem, nostack, preserves_flags));
            fpcr |= FZ;
            core::arch::asm!("msr fpcr, {}", in(reg) fpcr, options(nomem, nostack, preserves_flags));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The smallest normal f32 halved: a subnormal, unless the thread flushes it.
    fn halve(x: f32) -> f32 {
        std::hint::black_box(x) * std::hint::black_box(0.5)
    }

    #[test]
    fn a_flushing_thread_gives_zero_where_arithmetic_would_go_subnormal() {
        // Its own thread, so the test's mode does not leak into other tests.
        let (before, after) = std::thread::spawn(|| {
            let before = halve(f32::MIN_POSITIVE);
            flush_subnormals_on_this_thread();
            (before, halve(f32::MIN_POSITIVE))
        })
        .join()
        .unwrap();
        assert!(before > 0.0 && before.is_subnormal(), "{before}");
        if cfg!(any(target_arch = "x86_64", target_arch = "aarch64")) {
            assert_eq!(after, 0.0);
        }
    }

    #[test]
    fn the_setting_is_read_from_its_variable_and_a_bad_value_is_named() {
        assert!(!flush_setting(Some("keep")).unwrap());
        assert!(flush_setting(Some("flush")).unwrap());
        let e = flush_setting(Some("off")).unwrap_err().to_string();
        assert!(e.contains("INFER_DENORMALS") && e.contains("off"), "{e}");
        assert!(flush_setting(None).unwrap());
    }
}
