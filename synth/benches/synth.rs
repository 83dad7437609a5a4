//! Time of one synthetic frame and of its parts (`cargo bench -p eepnet-synth --bench synth`).
//! The target is one frame (sweep + image) under 0.5 s on the 2-core development machine.

use criterion::{criterion_group, criterion_main, Criterion};
use eepnet_synth::{camera, layout, lidar, render_frame, LidarConfig, SynthOptions};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("synth");
    g.sample_size(10);
    let opts = SynthOptions::default();
    g.bench_function("scene", |b| b.iter(|| black_box(layout::generate(1, 3))));
    let s = layout::generate(1, 3);
    g.bench_function("lidar_sweep", |b| {
        b.iter(|| black_box(lidar::sweep(&s, &LidarConfig::KITTI, 9)))
    });
    let calib = eepnet_synth::frame_calib(1, 3, &opts);
    let (k, pose) = (calib.intrinsics(2).unwrap(), calib.velo_to_cam(2).unwrap());
    g.bench_function("camera_image", |b| {
        b.iter(|| black_box(camera::render(&s, &k, &pose, 1242, 375, 9)))
    });
    g.bench_function("frame", |b| {
        b.iter(|| black_box(render_frame(1, 3, &opts).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
