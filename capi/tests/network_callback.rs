//! `eepnet_register_network`: the CNN as a C callback that the core calls on its front end's
//! outputs. On a real frame it gives the same pose as `eepnet_register` with the same features;
//! the callback sees the map and crop of the configuration; a failing or NULL callback fails
//! the frame with `EEPNET_STATUS_NETWORK_FAILED` and a zeroed result.

mod common;

use std::ffi::c_void;
use std::ptr;

use common::{prepare, CInputs, RANSAC_SEED};
use eepnet_capi::{
    eepnet_config, eepnet_register, eepnet_register_network, eepnet_workspace_init,
    eepnet_workspace_size, EepnetFeatures, EepnetNetwork, EepnetNetworkInputs, EepnetResult,
    EepnetStatus, EepnetWeights, EepnetWorkspace,
};

/// What the callback hands back, and what it saw.
struct Ctx {
    features: EepnetFeatures,
    weights: EepnetWeights,
    /// Returned by the callback.
    rc: i32,
    calls: usize,
    /// `(map_height, map_width, crop_height, crop_width)` seen, and whether the map had any
    /// non-zero pixel.
    seen: Option<(u32, u32, u32, u32, bool)>,
}

unsafe extern "C" fn callback(
    ctx: *mut c_void,
    inputs: *const EepnetNetworkInputs,
    features: *mut EepnetFeatures,
    weights: *mut EepnetWeights,
) -> i32 {
    let ctx = unsafe { &mut *ctx.cast::<Ctx>() };
    let i = unsafe { &*inputs };
    let map = unsafe {
        std::slice::from_raw_parts(i.reflectance_map, (i.map_height * i.map_width) as usize)
    };
    ctx.calls += 1;
    ctx.seen = Some((
        i.map_height,
        i.map_width,
        i.crop_height,
        i.crop_width,
        map.iter().any(|v| *v != 0.0),
    ));
    unsafe {
        features.write(ctx.features);
        weights.write(ctx.weights);
    }
    ctx.rc
}

fn workspace(mem: &mut Vec<u64>) -> *mut EepnetWorkspace {
    *mem = vec![0; eepnet_workspace_size() / 8 + 1];
    let mut ws = ptr::null_mut();
    let s =
        unsafe { eepnet_workspace_init(mem.as_mut_ptr().cast(), eepnet_workspace_size(), &mut ws) };
    assert_eq!(s, EepnetStatus::Ok);
    ws
}

fn with_callback(ws: *mut EepnetWorkspace, i: &CInputs, net: &EepnetNetwork) -> EepnetResult {
    let mut r = common::poisoned_result();
    let s = unsafe { eepnet_register_network(ws, &i.sweep, &i.image, net, RANSAC_SEED, &mut r) };
    assert_eq!(s, r.status);
    r
}

#[test]
fn the_callback_gives_the_same_pose_as_features_given_beforehand() {
    let p = prepare();
    let i = p.c_inputs();
    let mut mem = Vec::new();
    let ws = workspace(&mut mem);
    let mut direct = common::poisoned_result();
    let s = unsafe {
        eepnet_register(
            ws,
            &i.sweep,
            &i.image,
            &i.features,
            &i.weights,
            RANSAC_SEED,
            &mut direct,
        )
    };
    assert_eq!(s, EepnetStatus::Ok);
    let mut ctx = Ctx {
        features: i.features,
        weights: i.weights,
        rc: 0,
        calls: 0,
        seen: None,
    };
    let net = EepnetNetwork {
        run: Some(callback),
        ctx: (&mut ctx as *mut Ctx).cast(),
    };
    let r = with_callback(ws, &i, &net);
    assert_eq!(r.status, EepnetStatus::Ok);
    assert_eq!(r, direct);
    assert_eq!(ctx.calls, 1);
    let c = eepnet_config();
    assert_eq!(
        ctx.seen,
        Some((c.map_height, c.map_width, c.crop_height, c.crop_width, true))
    );
}

#[test]
fn a_failing_or_missing_callback_fails_the_frame() {
    let p = prepare();
    let i = p.c_inputs();
    let mut mem = Vec::new();
    let ws = workspace(&mut mem);
    // The callback reaches the context only through this pointer; the test too.
    let ctx: *mut Ctx = Box::into_raw(Box::new(Ctx {
        features: i.features,
        weights: i.weights,
        rc: 7,
        calls: 0,
        seen: None,
    }));
    let net = EepnetNetwork {
        run: Some(callback),
        ctx: ctx.cast(),
    };
    let r = with_callback(ws, &i, &net);
    assert_eq!(r.status, EepnetStatus::NetworkFailed);
    assert_eq!(r.detail, [7, 0, 0]);
    assert_eq!((r.pose, r.matches, r.inliers), ([0.0; 16], 0, 0));
    assert_eq!(unsafe { (*ctx).calls }, 1);

    let none = EepnetNetwork {
        run: None,
        ctx: ptr::null_mut(),
    };
    assert_eq!(
        with_callback(ws, &i, &none).status,
        EepnetStatus::NetworkFailed
    );
    // Outputs the callback leaves NULL are the boundary's NULL-pointer failure.
    unsafe {
        (*ctx).rc = 0;
        (*ctx).features.camera.data = ptr::null();
    }
    let r = with_callback(ws, &i, &net);
    assert_eq!(r.status, EepnetStatus::NullPointer);
    drop(unsafe { Box::from_raw(ctx) });
    // A NULL network struct is refused before any work.
    let mut out = common::poisoned_result();
    let s = unsafe {
        eepnet_register_network(ws, &i.sweep, &i.image, ptr::null(), RANSAC_SEED, &mut out)
    };
    assert_eq!(
        (s, out.status),
        (EepnetStatus::NullPointer, EepnetStatus::NullPointer)
    );
}
