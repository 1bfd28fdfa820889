//! A counting global allocator, so that "the hot path allocates nothing per frame" is measured:
//! the binary installs it (the `bench` command reports allocations per frame) and the allocation
//! tests install it in their own test binary.
//!
//! Counts are kept process-wide (atomics) and per thread (a const thread-local, which needs no
//! allocation or destructor of its own); the per-thread count lets a test look at one thread's
//! path while other threads of the test harness run.
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOCATOR: fisheye_depth::allocations::CountingAllocator =
//!     fisheye_depth::allocations::CountingAllocator;
//! ```

// A GlobalAlloc impl is unsafe by definition; it only forwards to the system allocator.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

/// Allocations of at least this size are counted apart: a frame is 256 000 bytes, so anything of
/// this size on the per-frame path is a frame-sized copy.
pub const LARGE_ALLOCATION_BYTES: usize = 64 * 1024;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static LARGE_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static ALLOCATED_BYTES: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    static THREAD_LARGE_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// The system allocator, counting every allocation and reallocation.
pub struct CountingAllocator;

/// Counts at one moment; subtract two to get what happened between them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AllocationCounts {
    pub allocations: u64,
    pub large_allocations: u64,
    pub bytes: u64,
}

impl AllocationCounts {
    /// What was counted since `earlier`.
    #[must_use]
    pub fn since(self, earlier: Self) -> Self {
        Self {
            allocations: self.allocations.wrapping_sub(earlier.allocations),
            large_allocations: self
                .large_allocations
                .wrapping_sub(earlier.large_allocations),
            bytes: self.bytes.wrapping_sub(earlier.bytes),
        }
    }
}

impl std::ops::AddAssign for AllocationCounts {
    fn add_assign(&mut self, other: Self) {
        self.allocations += other.allocations;
        self.large_allocations += other.large_allocations;
        self.bytes += other.bytes;
    }
}

/// Process-wide counts (zero unless [`CountingAllocator`] is the global allocator).
pub fn process_counts() -> AllocationCounts {
    AllocationCounts {
        allocations: ALLOCATIONS.load(Ordering::Relaxed),
        large_allocations: LARGE_ALLOCATIONS.load(Ordering::Relaxed),
        bytes: ALLOCATED_BYTES.load(Ordering::Relaxed),
    }
}

/// Counts of the calling thread (bytes are not kept per thread).
pub fn thread_counts() -> AllocationCounts {
    AllocationCounts {
        allocations: THREAD_ALLOCATIONS.with(Cell::get),
        large_allocations: THREAD_LARGE_ALLOCATIONS.with(Cell::get),
        bytes: 0,
    }
}

/// Whether the counting allocator is installed (it has seen at least one allocation).
pub fn is_counting() -> bool {
    ALLOCATIONS.load(Ordering::Relaxed) > 0
}

fn count(size: usize) {
    ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    ALLOCATED_BYTES.fetch_add(size as u64, Ordering::Relaxed);
    let large = size >= LARGE_ALLOCATION_BYTES;
    if large {
        LARGE_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
    // `try_with`: the thread-local is gone while a thread is being torn down.
    let _ = THREAD_ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
    if large {
        let _ = THREAD_LARGE_ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
    }
}

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}
