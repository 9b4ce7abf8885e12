//! The extension's global allocator: the system allocator, with every block of 4 MiB or more
//! advised to transparent huge pages (`madvise(MADV_HUGEPAGE)`, Linux), as numpy does for its
//! own arrays. Reading a 1 GB `.tck` fills a 1 GB point buffer; with 4 KiB pages the kernel
//! takes ~250,000 page faults to hand it out (most of the load time, BENCHMARKS.md), with 2 MiB
//! pages ~500. The advice changes neither contents nor addresses, and is only a hint: where
//! huge pages are off (`never`) it does nothing. This is the crate's only `unsafe`.

use std::alloc::{GlobalAlloc, Layout, System};

/// Blocks from this size on are advised.
const HUGE_FROM: usize = 4 << 20;

/// [`System`] plus the advice above.
pub struct HugePageAlloc;

// SAFETY: every method forwards to `System` with the caller's arguments unchanged, so the
// `GlobalAlloc` contract holds as it does for `System`; `advise` only adds a hint on memory
// the block already owns.
unsafe impl GlobalAlloc for HugePageAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract, which `System` shares.
        let p = unsafe { System.alloc(layout) };
        advise(p, layout.size());
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        advise(p, layout.size());
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` (every allocation here does) with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: `ptr` came from `System` with `layout`; the caller upholds `realloc`'s rest.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        advise(p, new_size);
        p
    }
}

/// Advises the whole pages of the block `p..p + len` to huge pages, when it is large.
fn advise(p: *mut u8, len: usize) {
    #[cfg(target_os = "linux")]
    if !p.is_null() && len >= HUGE_FROM {
        const PAGE: usize = 4096;
        let start = (p as usize).div_ceil(PAGE) * PAGE;
        let end = (p as usize + len) / PAGE * PAGE;
        if end > start {
            // SAFETY: the range lies inside the block just allocated, which the process owns;
            // MADV_HUGEPAGE neither moves nor changes its contents, and a failure is ignored
            // (the hint is then not taken).
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (p, len);
}
