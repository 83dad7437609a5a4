//! Stack high-water marks by painting.
//!
//! [`paint`] fills [`PAINT_BYTES`] of the stack below the caller with a pattern (through a local
//! array in a function that then returns); after the code under test ran, [`used_since`] scans
//! that region from its deep end for the first byte that is no longer the pattern. The distance
//! from the caller's stack pointer to that byte is the stack the code used. Reading stack memory
//! that no live object owns is outside Rust's abstract machine; it is done with volatile reads of
//! addresses inside the running thread's own mapped stack, the way every embedded stack painter
//! does it, and only in this harness. Run the code on a thread whose stack is larger than
//! `PAINT_BYTES` plus the caller's frames ([`run_on_painted_thread`]).

#![allow(unsafe_code)] // reading painted, dead stack memory

#[allow(unused_imports)]
use std::prelude::rust_2021::*;
#[allow(unused_imports)]
use std::{format, vec};

use core::hint::black_box;

/// Bytes painted below the caller (1 MiB: 16 x the 64 KiB target).
pub const PAINT_BYTES: usize = 1 << 20;
const PATTERN: u8 = 0xA5;

/// A painted region and the stack pointer it was painted from.
#[derive(Debug, Clone, Copy)]
pub struct Painted {
    top: usize,
    lo: usize,
    hi: usize,
}

/// An address in the caller's current stack frame (approximates its stack pointer).
#[inline(always)]
pub fn stack_pointer() -> usize {
    let marker = 0u8;
    black_box(&marker) as *const u8 as usize
}

#[inline(never)]
fn paint_below() -> (usize, usize) {
    let mut buf = [0u8; PAINT_BYTES];
    for b in buf.iter_mut() {
        // SAFETY: `b` is a valid, exclusive reference into a live local array.
        unsafe { core::ptr::write_volatile(b, PATTERN) };
    }
    let lo = black_box(&buf).as_ptr() as usize;
    (lo, lo + PAINT_BYTES)
}

/// Paints the stack below the caller; `top` is the caller's stack pointer.
#[inline(always)]
pub fn paint() -> Painted {
    let top = stack_pointer();
    let (lo, hi) = paint_below();
    Painted { top, lo, hi }
}

/// Bytes of stack used below the painting caller's stack pointer since [`paint`] (saturating at
/// the painted depth: a result near [`PAINT_BYTES`] means "at least that").
#[inline(never)]
pub fn used_since(p: &Painted) -> usize {
    let mut a = p.lo;
    while a < p.hi {
        // SAFETY: `a` lies in this thread's stack, in the region `paint` wrote, which stays
        // mapped for the thread's lifetime; the read is volatile and of a plain byte.
        let v = unsafe { core::ptr::read_volatile(a as *const u8) };
        if v != PATTERN {
            break;
        }
        a += 1;
    }
    p.top.saturating_sub(a)
}

/// Runs `f` on a fresh thread with an 8 MiB stack (room for the painting) and returns its
/// result.
pub fn run_on_painted_thread<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    std::thread::Builder::new()
        .name("frame".into())
        .stack_size(8 << 20)
        .spawn(f)
        .expect("spawning the frame thread")
        .join()
        .expect("the frame thread panicked")
}
