//! The process's allocator settings.

/// Keeps memory the process frees for its next allocations instead of handing it back to the
/// OS at once (glibc's malloc; elsewhere nothing to do). Each plan allocates and frees tens of
/// MB of clouds, and memory handed back is faulted in again, page by page, by the next plan:
/// thousands of page faults a plan, a fifth of its time. Returns whether the allocator took
/// the settings (true where there is nothing to set).
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        use std::ffi::c_int;
        extern "C" {
            fn mallopt(param: c_int, value: c_int) -> c_int;
        }
        const M_TRIM_THRESHOLD: c_int = -1;
        const M_MMAP_THRESHOLD: c_int = -3;
        // Blocks up to 32 MB (glibc's largest threshold) come from the heap, and up to 256 MB
        // of free heap is kept; both fixed, so glibc's adaptive thresholds stay off.
        // SAFETY: mallopt only sets malloc's parameters; it takes malloc's lock itself.
        unsafe {
            mallopt(M_MMAP_THRESHOLD, 32 << 20) == 1 && mallopt(M_TRIM_THRESHOLD, 256 << 20) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    true
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_allocator_takes_the_settings() {
        assert!(super::keep_freed_memory());
    }
}
