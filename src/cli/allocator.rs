//! The binary's allocator policy.

/// Let glibc's allocator keep freed memory for the next allocation instead of handing it back
/// to the kernel. The preprocessing allocates and frees vectors of 1–30 MiB in every stage and
/// every round; with glibc's defaults many of them are mapped and unmapped each time, and each
/// fresh page costs a fault and a clearing on the thread that allocates (bunny_256's smooth
/// field: 100–120 k page faults against 64 k, the main thread's serial time 245–265 → 190–240
/// ms, the whole 5–8 % faster; BENCHMARKS.md, session 27). For the commands that preprocess and
/// exit; not the viewer, which would hold its preprocessing's peak for as long as it runs.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // glibc's largest allowed mmap threshold (half its 64 MiB heap size): allocations up
        // to it come from the heap; the trim threshold keeps up to 1 GiB of freed memory.
        const MMAP_THRESHOLD: libc::c_int = 32 << 20;
        const TRIM_THRESHOLD: libc::c_int = 1 << 30;
        // SAFETY: mallopt only sets the allocator's parameters; it is called before any other
        // thread starts.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD);
            libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD);
        }
    }
}
