//! The no_std / no-alloc guard. This binary is `#![no_std]`, has its own panic handler and no
//! global allocator, and uses the core. `cargo check -p eepnet-nostd-check` on it alone fails if
//! `std` leaks into `eepnet-core`'s dependency graph (duplicate `panic_impl` lang item); the
//! `cargo tree` feature check in `.ci/run` catches `alloc` and `std` features switched on.
#![no_std]
#![no_main]

use core::panic::PanicInfo;

#[panic_handler]
fn panic(_info: &PanicInfo) -> ! {
    loop {}
}

/// Entry point a linker script would name; it exercises the pose stage on static storage.
#[no_mangle]
pub extern "C" fn eepnet_nostd_entry() -> i32 {
    let k = eepnet_core::Intrinsics::new(700.0, 700.0, 600.0, 180.0);
    i32::from(k.is_valid())
}
