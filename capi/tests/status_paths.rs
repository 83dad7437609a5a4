//! Every status path of the C ABI that a caller can reach, driven from Rust through the same
//! `extern "C"` functions C calls: NULL and misaligned pointers, short buffers, a bad
//! workspace, bad dims and values, and the success path on a real frame. Each failure must write
//! a zeroed result that carries the status and its numbers.

mod common;

use std::ptr;

use common::{pose_matrix, prepare, CInputs, Prepared, RANSAC_SEED};
use eepnet_capi::{
    eepnet_config, eepnet_register, eepnet_status_str, eepnet_workspace_align,
    eepnet_workspace_init, eepnet_workspace_size, status::ALL, EepnetResult, EepnetStatus,
    EepnetWorkspace,
};
use eepnet_core::pipeline::Config;

/// Workspace memory: `u64`s so the base is 8-aligned, with one spare word for misaligning.
struct Memory(Vec<u64>);

impl Memory {
    fn new() -> Self {
        assert_eq!(eepnet_workspace_align(), 8);
        Memory(vec![0; eepnet_workspace_size() / 8 + 1])
    }
    fn ptr(&mut self) -> *mut u8 {
        self.0.as_mut_ptr().cast()
    }
    fn init(&mut self) -> *mut EepnetWorkspace {
        let mut ws = ptr::null_mut();
        let s =
            unsafe { eepnet_workspace_init(self.ptr().cast(), eepnet_workspace_size(), &mut ws) };
        assert_eq!(s, EepnetStatus::Ok);
        ws
    }
}

fn run(ws: *mut EepnetWorkspace, i: &CInputs) -> EepnetResult {
    // Poison the result so that the test sees it overwritten.
    let mut r = common::poisoned_result();
    let s = unsafe {
        eepnet_register(
            ws,
            &i.sweep,
            &i.image,
            &i.features,
            &i.weights,
            RANSAC_SEED,
            &mut r,
        )
    };
    assert_eq!(s, r.status, "return value and result.status differ");
    r
}

/// `f` spoils the inputs; the call must fail with `want` and `detail` and a zeroed result.
fn expect(
    p: &Prepared,
    ws: *mut EepnetWorkspace,
    want: EepnetStatus,
    detail: Option<[u64; 3]>,
    f: impl FnOnce(&mut CInputs),
) {
    let mut i = p.c_inputs();
    f(&mut i);
    let r = run(ws, &i);
    assert_eq!(r.status, want, "{:?}", unsafe {
        std::ffi::CStr::from_ptr(eepnet_status_str(r.status as i32))
    });
    if let Some(d) = detail {
        assert_eq!(r.detail, d, "{want:?}");
    }
    assert_eq!(r.pose, [0.0; 16]);
    assert_eq!(
        (
            r.matches,
            r.correspondences,
            r.inliers,
            r.iterations,
            r.rms_px
        ),
        (0, 0, 0, 0, 0.0)
    );
}

#[test]
fn workspace_init_checks_its_arguments() {
    let mut mem = Memory::new();
    let size = eepnet_workspace_size();
    let mut ws = ptr::null_mut();
    let s = unsafe { eepnet_workspace_init(ptr::null_mut(), size, &mut ws) };
    assert_eq!(s, EepnetStatus::NullPointer);
    let s = unsafe { eepnet_workspace_init(mem.ptr().cast(), size, ptr::null_mut()) };
    assert_eq!(s, EepnetStatus::NullPointer);
    let s = unsafe { eepnet_workspace_init(mem.ptr().add(1).cast(), size, &mut ws) };
    assert_eq!(s, EepnetStatus::Misaligned);
    let s = unsafe { eepnet_workspace_init(mem.ptr().cast(), size - 1, &mut ws) };
    assert_eq!(s, EepnetStatus::WorkspaceMemoryTooSmall);
    assert!(ws.is_null(), "a failed init wrote the handle");
    let s = unsafe { eepnet_workspace_init(mem.ptr().cast(), size, &mut ws) };
    assert_eq!(s, EepnetStatus::Ok);
    assert_eq!(ws.cast::<u8>(), mem.ptr());
    // The sizes: at least the core's count of the buffers, and little more.
    let core = eepnet_capi::CONFIG.workspace_bytes();
    println!("workspace: {size} bytes, core buffers {core} bytes");
    assert!(size >= core && size < core + 1024, "{size} vs {core}");
    let cfg = eepnet_config();
    assert_eq!(cfg.workspace_bytes, size);
    assert_eq!(
        (
            cfg.map_height,
            cfg.map_width,
            cfg.crop_height,
            cfg.crop_width
        ),
        (64, 1024, 160, 512)
    );
    assert_eq!(
        (cfg.descriptor_dim, cfg.weights_len),
        (64, 2 * (64 * 64 + 2 * 64 + 1))
    );
}

#[test]
fn status_strings_cover_every_code() {
    for s in ALL {
        let text = unsafe { std::ffi::CStr::from_ptr(eepnet_status_str(s as i32)) };
        assert!(
            text.to_str().unwrap().starts_with("EEPNET_STATUS_"),
            "{s:?}"
        );
    }
    let unknown = unsafe { std::ffi::CStr::from_ptr(eepnet_status_str(12345)) };
    assert_eq!(unknown.to_str().unwrap(), "unknown status");
    // Every status is in the integrators' status table (docs/capi.md).
    let doc =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/capi.md")).unwrap();
    let section = doc
        .split("**Status codes**")
        .nth(1)
        .expect("docs/capi.md has the status table");
    for s in ALL {
        let name = unsafe { std::ffi::CStr::from_ptr(eepnet_status_str(s as i32)) };
        let name = name.to_str().unwrap().split(':').next().unwrap();
        assert!(
            section.contains(&format!("`{name}`")),
            "docs/capi.md lacks {name}"
        );
        assert!(
            section.contains(&format!("| {} |", s as i32)),
            "docs/capi.md lacks code {}",
            s as i32
        );
    }
}

#[test]
fn every_reachable_status_on_a_real_frame() {
    let p = prepare();
    let mut mem = Memory::new();
    use EepnetStatus as S;

    // Before init: the memory is zeros, not a workspace; NULL and misaligned handles.
    let raw = mem.ptr().cast::<EepnetWorkspace>();
    expect(&p, raw, S::NotAWorkspace, None, |_| {});
    expect(&p, ptr::null_mut(), S::NullPointer, None, |_| {});
    let ws = mem.init();
    let odd = unsafe { mem.ptr().add(4) }.cast::<EepnetWorkspace>();
    expect(&p, odd, S::Misaligned, Some([odd as u64, 8, 0]), |_| {});

    // The result pointer itself: nothing can be written, the status is only returned.
    let i = p.c_inputs();
    let s = unsafe {
        eepnet_register(
            ws,
            &i.sweep,
            &i.image,
            &i.features,
            &i.weights,
            1,
            ptr::null_mut(),
        )
    };
    assert_eq!(s, S::NullPointer);
    let mut words = [0u64; 16];
    let bad_result = unsafe { words.as_mut_ptr().cast::<u8>().add(4) }.cast::<EepnetResult>();
    let s = unsafe {
        eepnet_register(
            ws,
            &i.sweep,
            &i.image,
            &i.features,
            &i.weights,
            1,
            bad_result,
        )
    };
    assert_eq!(s, S::Misaligned);
    assert_eq!(words, [0; 16], "a misaligned result was written");
    // NULL structs.
    let mut r = run(ws, &i);
    assert_eq!(r.status, S::Ok);
    for k in 0..4 {
        let s = unsafe {
            eepnet_register(
                ws,
                if k == 0 { ptr::null() } else { &i.sweep },
                if k == 1 { ptr::null() } else { &i.image },
                if k == 2 { ptr::null() } else { &i.features },
                if k == 3 { ptr::null() } else { &i.weights },
                1,
                &mut r,
            )
        };
        assert_eq!(s, S::NullPointer, "struct {k}");
    }

    // Sweep.
    let max = Config::KITTI.max_points as u64;
    expect(&p, ws, S::NullPointer, None, |i| {
        i.sweep.points = ptr::null()
    });
    expect(&p, ws, S::Misaligned, None, |i| {
        i.sweep.points = unsafe { i.sweep.points.cast::<u8>().add(1).cast() }
    });
    expect(&p, ws, S::Misaligned, None, |i| {
        i.sweep.pose_points = unsafe { i.sweep.pose_points.cast::<u8>().add(2).cast() }
    });
    expect(&p, ws, S::WorkspaceTooSmall, Some([max + 1, max, 0]), |i| {
        i.sweep.n_points = max as usize + 1
    });
    expect(&p, ws, S::WorkspaceTooSmall, None, |i| {
        i.sweep.n_points = usize::MAX
    });
    expect(&p, ws, S::FrontendEmptyInput, None, |i| {
        i.sweep.n_points = 0
    });
    let mut nan = p.projected.clone();
    nan[5][1] = f32::NAN;
    expect(&p, ws, S::FrontendNonFinite, Some([5, 0, 0]), |i| {
        i.sweep.points = nan.as_ptr().cast()
    });
    let rings = vec![64u16; p.projected.len()];
    expect(&p, ws, S::FrontendRingOutOfRange, Some([0, 64, 0]), |i| {
        i.sweep.rings = rings.as_ptr()
    });
    let odd_rings = unsafe { rings.as_ptr().cast::<u8>().add(1).cast::<u16>() };
    expect(&p, ws, S::Misaligned, None, |i| i.sweep.rings = odd_rings);
    // Every point nearer than the azimuth search's 3 m (scaled by 1/64, exactly: the map is
    // the same): no prior, and the library runs no dense matching without one.
    let near: Vec<[f32; 4]> = p
        .projected
        .iter()
        .map(|q| [q[0] / 64.0, q[1] / 64.0, q[2] / 64.0, q[3]])
        .collect();
    expect(&p, ws, S::NoPrior, None, |i| {
        i.sweep.points = near.as_ptr().cast()
    });
    // Image.
    let (w, h) = (p.frame.image.width as u64, p.frame.image.height as u64);
    expect(&p, ws, S::NullPointer, None, |i| i.image.rgb = ptr::null());
    expect(&p, ws, S::ImageStride, Some([3 * w + 1, 3 * w, 0]), |i| {
        i.image.stride += 1
    });
    expect(&p, ws, S::ImageStride, None, |i| i.image.stride -= 3);
    expect(
        &p,
        ws,
        S::FrontendBufferTooSmall,
        Some([3 * w * h, 3 * w * h - 1, 0]),
        |i| i.image.len -= 1,
    );
    expect(
        &p,
        ws,
        S::LengthOverflow,
        Some([usize::MAX as u64, 0, 0]),
        |i| i.image.len = usize::MAX,
    );
    expect(&p, ws, S::FrontendImageTooSmall, Some([600, h, 0]), |i| {
        i.image.width = 600;
        i.image.stride = 1800;
    });
    expect(&p, ws, S::FrontendEmptyInput, None, |i| {
        i.image.width = 0;
        i.image.stride = 0;
    });
    let black = vec![0u8; p.frame.image.data.len()];
    expect(&p, ws, S::NoCameraEdges, None, |i| {
        i.image.rgb = black.as_ptr()
    });
    expect(&p, ws, S::PoseNonFinite, None, |i| i.image.fx = f64::NAN);

    // Features.
    let (fr, fc) = (p.feat_r.len() as u64, p.feat_c.len() as u64);
    expect(&p, ws, S::NullPointer, None, |i| {
        i.features.camera.data = ptr::null()
    });
    expect(&p, ws, S::Misaligned, None, |i| {
        i.features.reflectance.data =
            unsafe { i.features.reflectance.data.cast::<u8>().add(2).cast() }
    });
    expect(
        &p,
        ws,
        S::FrontendBufferTooSmall,
        Some([fr, fr - 1, 0]),
        |i| i.features.reflectance.len -= 1,
    );
    expect(
        &p,
        ws,
        S::FrontendBufferTooSmall,
        Some([fc, fc - 1, 0]),
        |i| i.features.camera.len -= 1,
    );
    expect(&p, ws, S::FrontendInvalidConfig, None, |i| {
        i.features.camera.stride = 0
    });
    expect(&p, ws, S::FrontendInvalidConfig, None, |i| {
        i.features.reflectance.height = 0
    });
    expect(&p, ws, S::FeatureShape, None, |i| {
        i.features.camera.channels = 32
    });
    expect(&p, ws, S::FeatureShape, None, |i| {
        i.features.reflectance.channels = 32
    });
    // The window: its first column past the map, or wider than the map.
    let w = p.window.map_width as u64;
    expect(&p, ws, S::WindowOutOfMap, Some([w, 1, w]), |i| {
        i.features.window_start = w as u32;
        i.features.window_width = 1;
    });
    expect(&p, ws, S::WindowOutOfMap, Some([0, w + 1, w]), |i| {
        i.features.window_start = 0;
        i.features.window_width = w as u32 + 1;
    });
    let mut bad_feat = p.feat_c.to_vec();
    bad_feat.iter_mut().for_each(|x| *x = f32::INFINITY);
    expect(&p, ws, S::MatchNonFiniteDescriptor, None, |i| {
        i.features.camera.data = bad_feat.as_ptr()
    });
    // Zero reflectance descriptors: all scores tie. Where the paper's pipeline found too few
    // matches for a pose (EEPNET_STATUS_POSE_TOO_FEW_POINTS), the geometry-first one has its
    // rig prior (a no-pose outcome of matching is not a caller's error): success, with the
    // prior's figures and flags (searched around the window; without one, the full circle).
    let zeros_r = vec![0f32; p.feat_r.len()];
    let mut i = p.c_inputs();
    i.features.reflectance.data = zeros_r.as_ptr();
    let r = run(ws, &i);
    assert_eq!(r.status, S::Ok);
    let (ran, full) = (eepnet_capi::PRIOR_RAN, eepnet_capi::PRIOR_FULL_CIRCLE);
    assert_eq!(r.prior_flags & (ran | full), ran, "{r:?}");
    i.features.window_width = 0;
    let r = run(ws, &i);
    assert_eq!(r.status, S::Ok);
    assert_eq!(r.prior_flags & (ran | full), ran | full, "{r:?}");
    assert!(r.prior.standing.is_finite() && r.prior.psi_rad.abs() <= std::f64::consts::PI);
    assert!((0.0..=1.0).contains(&r.prior.confidence), "{r:?}");

    // Weights.
    let nw = p.weights.len() as u64;
    expect(&p, ws, S::NullPointer, None, |i| {
        i.weights.data = ptr::null()
    });
    expect(&p, ws, S::MatchWeightsLength, Some([nw, nw - 1, 0]), |i| {
        i.weights.len -= 1
    });
    expect(&p, ws, S::MatchWeightsLength, Some([nw, 0, 0]), |i| {
        i.weights.len = 0
    });
    let mut nan_w = p.weights.clone();
    nan_w[100] = f32::NAN;
    expect(&p, ws, S::MatchNonFiniteWeight, Some([100, 0, 0]), |i| {
        i.weights.data = nan_w.as_ptr()
    });

    // After all of that the workspace still registers the frame, to the Rust API's pose.
    let r = run(ws, &p.c_inputs());
    assert_eq!(r.status, S::Ok);
    assert_eq!(r.pose, pose_matrix(&p.reference.pose));
    assert_eq!(r.detail, [0; 3]);
    assert_eq!(r.matches as usize, p.reference.matches);
    assert_eq!(
        r.inliers as usize,
        p.reference.ransac.map_or(0, |x| x.inliers)
    );
    // A re-initialised workspace too; a workspace whose header was overwritten is refused.
    let ws = mem.init();
    assert_eq!(run(ws, &p.c_inputs()).pose, r.pose);
    unsafe { mem.ptr().write(0x55) };
    expect(&p, ws, S::NotAWorkspace, None, |_| {});
}
