//! A counting global allocator (per thread), for the no-allocation tests of `deltaloop-channels` and
//! `deltaloop-nodes` (each includes this file with `#[path]`): [`allocs`] is the number of allocations the
//! current thread has made.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator unchanged; only counts calls on the current thread.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made so far by the current thread.
pub fn allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

#[test]
fn allocator_counts_allocations() {
    // The instrument itself must be able to fail.
    let before = allocs();
    let v: Vec<u64> = Vec::with_capacity(10);
    std::hint::black_box(&v);
    assert!(allocs() > before);
}
