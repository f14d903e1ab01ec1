//! The no-alloc guard: a counting global allocator. Every allocation,
//! zeroed allocation and reallocation of the whole process bumps a counter
//! (and every deallocation another), so a [`Window`] opened before the
//! per-frame loop and read after it proves that the loop touched the heap
//! zero times — the property a microcontroller build without an allocator
//! has by construction.
//!
//! The counters are process-wide on purpose: nothing else may run while the
//! loop runs (the simulator is single-threaded), and a helper thread that
//! allocated would show up as a failure rather than hide.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

/// The system allocator with counters.
#[derive(Debug)]
pub struct CountingAlloc;

static ALLOCS: AtomicU64 = AtomicU64::new(0);
static DEALLOCS: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);

fn count(layout: &Layout) {
    ALLOCS.fetch_add(1, Ordering::Relaxed);
    BYTES.fetch_add(layout.size() as u64, Ordering::Relaxed);
}

// SAFETY: every method forwards to `System` with the arguments it was given
// unchanged, so `System`'s guarantees (valid, aligned, non-aliased blocks)
// are this allocator's; the counters are atomics and never allocate.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(&layout);
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract (non-zero size), which is `System`'s.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count(&layout);
        // SAFETY: as for `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        DEALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: `ptr` was allocated by this allocator, i.e. by `System`, with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(new_size as u64, Ordering::Relaxed);
        // SAFETY: `ptr` came from `System` with `layout`; the caller upholds `new_size`'s contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Heap counters at one moment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    /// Allocations, zeroed allocations and reallocations.
    pub allocations: u64,
    /// Deallocations.
    pub deallocations: u64,
    /// Bytes requested by those allocations.
    pub bytes: u64,
}

/// The counters now.
pub fn counts() -> Counts {
    Counts {
        allocations: ALLOCS.load(Ordering::SeqCst),
        deallocations: DEALLOCS.load(Ordering::SeqCst),
        bytes: BYTES.load(Ordering::SeqCst),
    }
}

/// A measuring window: [`Window::open`] before the code under test,
/// [`Window::close`] after it.
#[derive(Debug, Clone, Copy)]
pub struct Window {
    start: Counts,
}

impl Window {
    /// Starts counting.
    pub fn open() -> Window {
        Window { start: counts() }
    }

    /// What happened since [`Window::open`].
    pub fn close(self) -> Counts {
        let now = counts();
        Counts {
            allocations: now.allocations - self.start.allocations,
            deallocations: now.deallocations - self.start.deallocations,
            bytes: now.bytes - self.start.bytes,
        }
    }
}
