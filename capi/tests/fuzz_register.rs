//! Seeded, time-bounded, structure-aware fuzzing of `eepnet_register`, the C ABI's per-frame
//! entry point, through the same `extern "C"` function C calls. Each execution starts from the
//! real recorded frame of `common::prepare` (oracle features; a call that registers) and spoils
//! a few fields at random: point counts, ring buffers, image dims, strides and lengths, the
//! intrinsics, feature-map shapes, strides and lengths, misaligned feature pointers, NaNs and
//! infinities in the sweep, the features and the weights, the weight count, the seed.
//! Every length handed over stays within the test's own buffers (the one contract the library
//! cannot check from inside), so any crash is the library's.
//!
//! A failure is: a panic caught at the boundary (`EEPNET_STATUS_PANIC`, a bug by the C ABI's
//! contract), a return value that differs from `result.status`, a success with a non-finite
//! pose, or one call slower than 20 s (a hang). It runs for `EEPNET_FUZZ_MS` milliseconds
//! (default 1500) from seed `EEPNET_FUZZ_SEED` and prints its executions per second
//! (`cargo test -p eepnet-capi --test fuzz_register -- --nocapture`).

mod common;

use std::ptr;
use std::time::{Duration, Instant};

use common::{prepare, CInputs};
use eepnet_capi::{
    eepnet_register, eepnet_workspace_align, eepnet_workspace_init, eepnet_workspace_size,
    EepnetStatus, EepnetWorkspace,
};
use eepnet_core::rng::SplitMix64;

const INTERESTING_U32: &[u32] = &[
    0,
    1,
    2,
    3,
    4,
    7,
    8,
    64,
    160,
    255,
    512,
    1024,
    65535,
    u32::MAX,
];
const INTERESTING_F64: &[f64] = &[
    0.0,
    -1.0,
    1e-300,
    1e300,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    721.5,
    -721.5,
    5000.0,
];
const INTERESTING_F32: &[f32] = &[f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, 1e-40];

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn pick<T: Copy>(rng: &mut SplitMix64, v: &[T]) -> T {
    v[rng.below(v.len())]
}

/// The buffers one execution may spoil (copies, so that the prepared frame stays valid).
struct Buffers {
    points: Vec<[f32; 4]>,
    rings: Vec<u16>,
    feat_r: Vec<f32>,
    feat_c: Vec<f32>,
    weights: Vec<f32>,
}

/// Spoils 1 to 4 fields of `i` (and of `b`, whose buffers `i` then points into).
fn spoil(rng: &mut SplitMix64, i: &mut CInputs, b: &mut Buffers) -> u64 {
    let mut seed = common::RANSAC_SEED;
    for _ in 0..1 + rng.below(4) {
        match rng.below(12) {
            0 => i.sweep.n_points = rng.below(i.sweep.n_points + 1),
            1 => {
                for r in b.rings.iter_mut() {
                    *r = if rng.below(4) == 0 {
                        rng.next_u64() as u16
                    } else {
                        *r
                    };
                }
                i.sweep.rings = b.rings.as_ptr();
            }
            2 => i.sweep.pose_points = ptr::null(),
            3 => {
                let k = rng.below(b.points.len());
                b.points[k][rng.below(4)] = pick(rng, INTERESTING_F32);
                i.sweep.points = b.points.as_ptr().cast();
                i.sweep.pose_points = b.points.as_ptr().cast();
            }
            4 => match rng.below(3) {
                0 => i.image.width = pick(rng, INTERESTING_U32),
                1 => i.image.height = pick(rng, INTERESTING_U32),
                _ => i.image.stride = pick(rng, INTERESTING_U32),
            },
            5 => i.image.len = rng.below(i.image.len + 1),
            6 => match rng.below(4) {
                0 => i.image.fx = pick(rng, INTERESTING_F64),
                1 => i.image.fy = pick(rng, INTERESTING_F64),
                2 => i.image.cx = pick(rng, INTERESTING_F64),
                _ => i.image.cy = pick(rng, INTERESTING_F64),
            },
            7 => {
                let m = if rng.below(2) == 0 {
                    &mut i.features.reflectance
                } else {
                    &mut i.features.camera
                };
                match rng.below(5) {
                    0 => m.channels = pick(rng, INTERESTING_U32),
                    1 => m.height = pick(rng, INTERESTING_U32),
                    2 => m.width = pick(rng, INTERESTING_U32),
                    3 => m.stride = pick(rng, INTERESTING_U32),
                    _ => m.len = rng.below(m.len + 1),
                }
            }
            8 => {
                // A feature pointer one byte off (misaligned), length shortened to stay inside.
                let m = &mut i.features.camera;
                m.data = m.data.cast::<u8>().wrapping_add(1).cast();
                m.len = m.len.saturating_sub(1);
            }
            9 => {
                let (v, which) = if rng.below(2) == 0 {
                    (&mut b.feat_r, 0)
                } else {
                    (&mut b.feat_c, 1)
                };
                let k = rng.below(v.len());
                v[k] = pick(rng, INTERESTING_F32);
                if which == 0 {
                    i.features.reflectance.data = b.feat_r.as_ptr();
                } else {
                    i.features.camera.data = b.feat_c.as_ptr();
                }
            }
            10 => {
                if rng.below(2) == 0 {
                    i.weights.len = rng.below(i.weights.len + 1);
                } else {
                    let k = rng.below(b.weights.len());
                    b.weights[k] = pick(rng, INTERESTING_F32);
                    i.weights.data = b.weights.as_ptr();
                }
            }
            _ => seed = rng.next_u64(),
        }
    }
    seed
}

#[test]
fn fuzz_eepnet_register() {
    let p = prepare();
    assert_eq!(eepnet_workspace_align(), 8);
    let mut mem = vec![0u64; eepnet_workspace_size() / 8 + 1];
    let mut ws: *mut EepnetWorkspace = ptr::null_mut();
    let s =
        unsafe { eepnet_workspace_init(mem.as_mut_ptr().cast(), eepnet_workspace_size(), &mut ws) };
    assert_eq!(s, EepnetStatus::Ok);

    let mut rng = SplitMix64::new(env_u64("EEPNET_FUZZ_SEED", 0x1717_f00d) ^ 0xca91);
    let budget = Duration::from_millis(env_u64("EEPNET_FUZZ_MS", 1500));
    let (t0, mut execs, mut ok, mut slowest) = (Instant::now(), 0u64, 0u64, Duration::ZERO);
    while t0.elapsed() < budget || execs == 0 {
        let mut b = Buffers {
            points: p.posed.clone(),
            rings: vec![0; p.posed.len()],
            feat_r: p.feat_r.clone(),
            feat_c: p.feat_c.as_ref().clone(),
            weights: p.weights.clone(),
        };
        let mut i = p.c_inputs();
        let seed = spoil(&mut rng, &mut i, &mut b);
        let mut r = common::poisoned_result();
        let t = Instant::now();
        let s = unsafe {
            eepnet_register(
                ws,
                &i.sweep,
                &i.image,
                &i.features,
                &i.weights,
                seed,
                &mut r,
            )
        };
        let dt = t.elapsed();
        slowest = slowest.max(dt);
        execs += 1;
        let what = format!(
            "execution {execs}: {:?} {:?} {:?}",
            i.sweep, i.image, i.features
        );
        assert_eq!(s, r.status, "return value and result.status differ, {what}");
        assert_ne!(
            s,
            EepnetStatus::Panic,
            "a panic reached the C boundary, {what}"
        );
        assert!(dt < Duration::from_secs(20), "took {dt:?}, {what}");
        if s == EepnetStatus::Ok {
            ok += 1;
            assert!(r.pose.iter().all(|v| v.is_finite()), "{what}");
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    eprintln!(
        "fuzz eepnet_register: {execs} executions in {secs:.2} s ({:.1} execs/s, {ok} registered), \
         slowest {:.0} ms, 0 crashes",
        execs as f64 / secs,
        slowest.as_secs_f64() * 1e3
    );
}
