//! Front-end benchmarks, one per stage, on a real KITTI frame (`../shared/data/kitti`, 000000:
//! 115 k points, 1242 x 375 image), plus the whole front end.
//! Run: `cargo bench -p eepnet-core --bench frontend`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use eepnet_core::frontend::*;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/kitti");
const FRAME: &str = "000000";

fn sweep() -> Vec<[f32; 4]> {
    let bytes = std::fs::read(format!("{DATA}/velodyne/{FRAME}.bin")).expect("velodyne file");
    bytes
        .chunks_exact(16)
        .map(|c| {
            core::array::from_fn(|k| f32::from_le_bytes(c[4 * k..4 * k + 4].try_into().unwrap()))
        })
        .collect()
}

fn image() -> (Vec<u8>, usize, usize) {
    let img = ::image::open(format!("{DATA}/image_2/{FRAME}.png"))
        .expect("png")
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    (img.into_raw(), w, h)
}

struct Bufs {
    ids: Vec<u16>,
    map: Vec<f32>,
    index: Vec<u32>,
    scratch: Vec<f32>,
    cam: Vec<f32>,
    edges: Vec<EdgePixel>,
}

impl Bufs {
    fn new(n: usize) -> Self {
        Self {
            ids: vec![0; n],
            map: vec![0.0; 64 * 1024],
            index: vec![0; 64 * 1024],
            scratch: vec![0.0; 160 * 512],
            cam: vec![0.0; 160 * 512],
            edges: vec![EdgePixel::default(); 3000],
        }
    }
}

/// The whole front end: laser ids, projection, wavelet, both edge sets, camera preprocessing.
fn whole(pts: &[[f32; 4]], rgb: &[u8], w: usize, h: usize, b: &mut Bufs) -> usize {
    let cfg = ProjectionConfig::KITTI;
    recover_laser_ids(pts, None, &LaserIdConfig::HDL64, &mut b.ids).unwrap();
    let mut map = ReflectanceMap::new(&mut b.map, 64, 1024).unwrap();
    let mut index = IndexMap::new(&mut b.index, 64, 1024).unwrap();
    project(pts, &b.ids, &cfg, &mut map, &mut index).unwrap();
    wavelet_denoise(&mut map, &WaveletConfig::PAPER, &mut b.scratch).unwrap();
    let cfg_r = EdgeConfig::REFLECTANCE;
    let r = edge_pixels(
        map.grey(),
        Some(&index),
        &cfg_r,
        &mut b.scratch,
        &mut b.edges,
    )
    .unwrap();
    let mut cam = CameraImage::new(&mut b.cam, 160, 512).unwrap();
    preprocess_camera(rgb, w, h, &mut cam).unwrap();
    let cfg_c = EdgeConfig::CAMERA;
    let c = edge_pixels(cam.grey(), None, &cfg_c, &mut b.scratch, &mut b.edges).unwrap();
    r.selected + c.selected
}

fn bench(c: &mut Criterion) {
    let pts = sweep();
    let (rgb, w, h) = image();
    let mut b = Bufs::new(pts.len());
    let mut g = c.benchmark_group("frontend");
    g.bench_function("laser_ids", |bn| {
        bn.iter(|| {
            recover_laser_ids(black_box(&pts), None, &LaserIdConfig::HDL64, &mut b.ids).unwrap()
        })
    });
    let cfg = ProjectionConfig::KITTI;
    g.bench_function("projection", |bn| {
        bn.iter(|| {
            let mut map = ReflectanceMap::new(&mut b.map, 64, 1024).unwrap();
            let mut index = IndexMap::new(&mut b.index, 64, 1024).unwrap();
            project(black_box(&pts), &b.ids, &cfg, &mut map, &mut index).unwrap()
        })
    });
    let raw = b.map.clone();
    g.bench_function("wavelet", |bn| {
        bn.iter(|| {
            b.map.copy_from_slice(&raw);
            let mut map = ReflectanceMap::new(&mut b.map, 64, 1024).unwrap();
            wavelet_denoise(&mut map, &WaveletConfig::PAPER, &mut b.scratch).unwrap()
        })
    });
    g.bench_function("edges_reflectance", |bn| {
        bn.iter(|| {
            let map = Grey::new(&b.map, 64, 1024).unwrap();
            let index = IndexMap::new(&mut b.index, 64, 1024).unwrap();
            let cfg = EdgeConfig::REFLECTANCE;
            edge_pixels(map, Some(&index), &cfg, &mut b.scratch, &mut b.edges).unwrap()
        })
    });
    g.bench_function("camera", |bn| {
        bn.iter(|| {
            let mut cam = CameraImage::new(&mut b.cam, 160, 512).unwrap();
            preprocess_camera(black_box(&rgb), w, h, &mut cam).unwrap()
        })
    });
    g.bench_function("edges_camera", |bn| {
        bn.iter(|| {
            let cam = Grey::new(&b.cam, 160, 512).unwrap();
            edge_pixels(cam, None, &EdgeConfig::CAMERA, &mut b.scratch, &mut b.edges).unwrap()
        })
    });
    g.bench_function("whole", |bn| {
        bn.iter(|| whole(black_box(&pts), &rgb, w, h, &mut b))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
