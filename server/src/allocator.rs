//! One setting of glibc's allocator, made before anything else runs.
//!
//! glibc serves an allocation from its heaps below the mmap threshold and
//! maps it on its own above. The threshold starts at 128 KiB and, by
//! default, rises to the size of any mapped block that is freed. A run
//! frees many large short-lived blocks (search scratch, the optimiser's
//! matrices, submap copies), and what was measured is the outcome: with
//! the loop-closure searches on two threads, intel's peak RSS was
//! 374–724 MiB from run to run for 257 MiB in use (`malloc_stats`: the
//! main and the pose-graph worker's arenas held the excess), and 281 MiB
//! with the threshold held at 128 KiB. The likely mechanism: once the
//! threshold has risen, the loop-closure grid levels, hundreds of KiB each
//! and kept for the whole run, land in the heaps between short-lived
//! blocks, whose holes stay resident. Setting it explicitly turns the rise
//! off.
//! `MALLOC_MMAP_THRESHOLD_` in the environment still wins.

/// The fixed threshold, bytes. intel peaked at 281, 283 and 284 MiB with
/// 128 KiB (glibc's starting value), 512 KiB and 2 MiB.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MMAP_THRESHOLD: libc::c_int = 512 * 1024;

/// Holds glibc's mmap threshold fixed, unless the environment sets it.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
pub fn hold_mmap_threshold() {
    if std::env::var_os("MALLOC_MMAP_THRESHOLD_").is_some() {
        return;
    }
    // SAFETY: mallopt only changes a parameter of the allocator; it is
    // called once, at the start of main, before any other thread exists.
    #[allow(unsafe_code)]
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD);
    }
}

/// Other allocators need nothing.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn hold_mmap_threshold() {}
