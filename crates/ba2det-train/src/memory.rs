//! Keeping freed memory for reuse instead of handing it back to the operating system.
//!
//! burn's flex backend allocates a fresh buffer for nearly every tensor operation (several megabytes each for
//! the detector's activations at batch 8). glibc's allocator serves such sizes above its dynamic mmap threshold
//! with a new `mmap` and returns them with `munmap`, and trims the top of its heaps when they shrink, so every
//! training step page-faults its whole working set in again (the kernel zeroes each page). Measured on 2 cores
//! (`examples/throughput.rs`, the GEMM convolutions): the training step 38.4 → 51.8 images/s with freed memory
//! kept. Other allocators measured the same way (with burn's convolution): mimalloc as it comes ×0.99, mimalloc
//! with purging off ×1.25 (its option needs the same kind of FFI call as below), jemalloc ×0.53, glibc with
//! these settings ×1.19. ARCHITECTURE.md has the table.

/// The largest mmap threshold glibc accepts on 64-bit targets (`DEFAULT_MMAP_THRESHOLD_MAX`, 32 MiB).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MMAP_THRESHOLD: libc::c_int = 32 << 20;

/// Makes glibc's allocator keep freed memory: allocations up to 32 MiB come from its heaps (not from their own
/// `mmap`), heaps are never trimmed, and they grow in steps of 256 MiB. The process keeps its peak heap
/// resident — what a training step needs again at the next step anyway. Call it once, first thing in a
/// binary's `main` that trains or runs the detector; a no-op where the C library is not glibc. Returns whether
/// every setting was taken.
pub fn retain_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let settings = [
            (libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD),
            (libc::M_TRIM_THRESHOLD, libc::c_int::MAX),
            (libc::M_TOP_PAD, 256 << 20),
        ];
        settings.into_iter().all(|(parameter, value)| {
            // SAFETY: `mallopt` only sets a tuning parameter of glibc's allocator (it takes the allocator's
            // lock); the values are in the ranges glibc documents, and it reports a refused one by returning 0.
            #[allow(unsafe_code)]
            let taken = unsafe { libc::mallopt(parameter, value) };
            taken == 1
        })
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    /// glibc takes every setting (on the machines the tests run on, Linux with glibc).
    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn glibc_takes_the_settings() {
        assert!(super::retain_freed_memory());
    }
}
