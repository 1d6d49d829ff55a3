//! Large buffers kept in the process between training steps.
//!
//! Why: a training step allocates and frees the same large tensors every step (activations,
//! gradients, the convolutions' outputs: 48 x 32 x 96 x 96 floats is 57 MB). glibc's malloc
//! serves a request above its mmap threshold (dynamic, at most 32 MiB) with a fresh `mmap` and
//! returns it to the kernel on `free`, so every step page-faults and zeroes those pages again,
//! and it trims freed memory at the heap's top the same way. Measured with `train_bench`
//! (AMD EPYC, two threads, 2 interleaved rounds, 2026-12-18): at 96 px 38.4 / 41.2 -> 57.5 /
//! 60.2 images/s with mmap off and trimming off (`MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=...`),
//! in an earlier quieter set of 3 rounds 55.6 / 54.6 / 56.1 -> 65.9 / 66.1 / 70.9; at 64 px,
//! whose tensors mostly stay under the threshold, 1.03x. [`keep_freed_memory`] sets the same two
//! options from inside the process. The price: the process keeps its peak heap until it exits,
//! which for training, a benchmark run or a closed-loop suite is what it uses anyway.

/// Makes glibc's malloc serve every allocation from its heap (no `mmap` per large block) and
/// keep freed memory for the next request instead of returning it to the kernel. Call once,
/// first thing in `main`; values are unaffected (only where the memory comes from). Does
/// nothing on other C libraries and systems.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: `mallopt` only sets malloc's tuning parameters (it takes malloc's own lock);
        // both values are in the documented ranges (0 mmapped blocks; a trim threshold of
        // 2 GiB - 1).
        #[expect(unsafe_code, reason = "glibc's mallopt, a C call with no pointers")]
        let ok = unsafe {
            libc::mallopt(libc::M_MMAP_MAX, 0) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, libc::c_int::MAX) == 1
        };
        debug_assert!(ok, "mallopt refused a setting");
    }
}
