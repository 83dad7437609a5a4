//! The no_std / no-alloc guard. This binary is `#![no_std]`, has its own panic handler and no
//! global allocator, and uses the core. `cargo check -p eepnet-nostd-check` on it alone fails if
//! `std` leaks into `eepnet-core`'s dependency graph (duplicate `panic_impl` lang item); the
//! `cargo tree` feature check in `.ci/run` catches `alloc` and `std` features switched on.
#![no_std]
#![no_main]

use core::panic::PanicInfo;

use eepnet_core::pipeline::{Config, Registrar};
use eepnet_core::pose::ransac::{columns_len, estimate, RansacConfig};
use eepnet_core::{Correspondence, Intrinsics};

#[panic_handler]
fn panic(_info: &PanicInfo) -> ! {
    loop {}
}

/// Entry point a linker script would name. It instantiates the pose stage on stack buffers and
/// the whole-frame pipeline for the production configuration, so their code is checked here.
#[no_mangle]
pub extern "C" fn eepnet_nostd_entry() -> i32 {
    let k = Intrinsics::new(700.0, 700.0, 600.0, 180.0);
    let corr: [Correspondence; 16] = core::array::from_fn(|i| {
        let x = i as f64;
        Correspondence::new([x, 0.5 * x, 10.0 + x], [600.0 + 7.0 * x, 180.0 + 3.0 * x])
    });
    let mut inliers = [false; 16];
    let mut columns = [0.0f64; columns_len(16)];
    let pose_ok = estimate(&corr, &k, &RansacConfig::PAPER, &mut inliers, &mut columns).is_ok();
    let pipeline_ok = Registrar::new(Config::KITTI).is_ok();
    i32::from(pose_ok) + i32::from(pipeline_ok)
}
