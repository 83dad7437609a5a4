//! A global allocator that forwards to the system allocator and counts every call, in total and
//! per thread, so a frame's allocations can be read off the thread that ran it.
//!
//! Install it in a binary or test with
//! `#[global_allocator] static A: CountingAlloc = CountingAlloc;`.

#![allow(unsafe_code)] // implementing GlobalAlloc is unsafe by definition

#[allow(unused_imports)]
use std::prelude::rust_2021::*;
#[allow(unused_imports)]
use std::{format, vec};

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

static TOTAL: AtomicU64 = AtomicU64::new(0);

std::thread_local! {
    // Const-initialised and without a destructor: native TLS, so touching it never allocates.
    static THREAD: Cell<u64> = const { Cell::new(0) };
}

/// Counts `alloc`, `alloc_zeroed`, `realloc` and `dealloc` calls, then forwards to [`System`].
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAlloc;

fn note() {
    TOTAL.fetch_add(1, Ordering::Relaxed);
    let _ = THREAD.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged; the counters
// are atomics or thread-locals that never allocate.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded contract.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: forwarded contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note();
        // SAFETY: forwarded contract.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocator calls made so far on the calling thread (0 when [`CountingAlloc`] is not the
/// global allocator).
pub fn thread_calls() -> u64 {
    THREAD.try_with(Cell::get).unwrap_or(0)
}

/// Allocator calls made so far by the whole process.
pub fn total_calls() -> u64 {
    TOTAL.load(Ordering::Relaxed)
}
