//! Keeps freed memory in the process instead of handing it back to the kernel.
//!
//! A 128³ volume of 8 channels is 64 MiB; glibc serves every allocation above 32 MiB with
//! its own `mmap` and unmaps it on free, so each of the network's hundreds of tensors per
//! step arrives as fresh pages that fault in one by one. On this project's 2-core VMs that
//! was a third of a 128³ training step (system time), and an element-wise LeakyReLU ran at
//! 2 GB/s. Serving large blocks from the heap and never trimming it reuses the same pages
//! (a timing loop of an 8 × 128³ LeakyReLU: 60 → 10 ms; conv3 1→8 at 128³: 73 → 18 ms).
//! The resident size then stays at the run's peak, which is what a training or
//! reconstruction run reaches anyway.

/// The same policy for a child process, as glibc tunables (`GLIBC_TUNABLES`): `printmesh
/// bench --torch` gives it to the PyTorch reference so both sides allocate alike (PyTorch
/// was 1.3–2.3× slower without it on the same VM, results/bench_reference.md).
pub const GLIBC_TUNABLES: &str = "glibc.malloc.mmap_max=0:glibc.malloc.trim_threshold=2147483647";

/// Tells glibc's allocator to serve large blocks from its heap and keep freed memory.
/// Elsewhere (other C libraries, other systems) the allocator keeps its own policy.
pub fn retain_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; called before any thread starts.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

/// Hands the memory freed so far back to the kernel (glibc's `malloc_trim`), for a caller
/// that measures the resident size of what comes next: `printmesh bench` before each row.
pub fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns unused heap pages to the kernel.
    unsafe {
        libc::malloc_trim(0);
    }
}
