//! # eepnet-capi
//!
//! A C ABI for [`eepnet_core`], built as a static library (`libeepnet_capi.a`) with the header
//! `include/eepnet.h` generated from this file by cbindgen. It serves the default pipeline on
//! KITTI's geometry ([`Config::KITTI_GEOMETRY`]: the level rig prior, guided matching, RANSAC
//! capped at 500, as `eepnet register` and the firmware image run it); the RANSAC seed is a
//! per-call argument. The result says where the pose came from and what the prior found
//! (`prior_flags`, `prior`).
//!
//! ## Call sequence
//!
//! 1. `eepnet_workspace_size()` and `eepnet_workspace_align()`: reserve that many bytes at that
//!    alignment (a `static` array, a linker section, or `aligned_alloc`). `eepnet_config()`
//!    gives the dims the inputs must have (map and crop sizes, descriptor width, weight count).
//! 2. `eepnet_workspace_init(memory, bytes, &ws)`: zeroes the memory, writes a small header,
//!    and hands back the workspace handle (the same address). Once per memory block.
//! 3. Per frame, either `eepnet_register_network(ws, &sweep, &image, &network, seed, &result)`,
//!    where `network.run` is the CNN as a callback that the core calls on its front end's
//!    outputs (the reflectance map and the camera crop) and that hands back the two dense
//!    feature maps and the matching weights; or, with features computed beforehand (an
//!    accelerator pipelined one frame behind), `eepnet_register(ws, &sweep, &image, &features,
//!    &weights, seed, &result)`. Both run the core's one stage sequence. The result is written completely on every return path once `result` itself
//!    is valid: the pose and counts on success, zeros and the status with its detail otherwise.
//!
//! ## Safety at the boundary
//!
//! Every pointer is checked for NULL and for the alignment of its type; every length for
//! overflow and against the sizes the configuration implies (the core checks the rest and its
//! errors map one-to-one to [`EepnetStatus`] codes). What cannot be checked from inside is that a
//! pointer really addresses as many elements as its length says; that is the caller's contract.
//!
//! ## Panics
//!
//! The core does not panic on data (a project rule, tested on real frames). As a second line of
//! defence every entry point runs its body inside [`std::panic::catch_unwind`] and turns a panic
//! into [`EepnetStatus::Panic`], so no unwind ever reaches C code (Rust 1.81+ would abort the
//! process at an `extern "C"` boundary rather than unwind into C; catching it first gives the
//! caller a status instead of an abort). That guard needs `std` (the default feature `std`):
//! this build is for hosted C programs (Linux ECUs, test benches).
//!
//! **Bare metal.** Without the feature (`default-features = false`) the crate is `#![no_std]`
//! and links nothing but the core; the entry points run their bodies directly, and its
//! `#[panic_handler]` calls C's `abort()`. `capi/bare/` builds that variant with
//! `panic = "abort"` (a profile setting, hence its own workspace) for an ECU image without an
//! unwinder: `cargo build --release --manifest-path capi/bare/Cargo.toml` leaves
//! `libeepnet_capi.a` in `capi/bare/target/release/deps/` (same header); the C test program
//! links against it with no library but libc (`capi/tests/c_program.rs`, run by `.ci/run`).
//!
//! ## Threads
//!
//! No global state. One workspace serves one call at a time: a second concurrent call on the
//! same workspace returns [`EepnetStatus::WorkspaceBusy`] (an atomic flag in the header), so
//! threads that register in parallel each need their own workspace.

#![cfg_attr(not(feature = "std"), no_std)]

use core::ffi::{c_char, c_void};
use core::mem::{align_of, size_of};
use core::sync::atomic::{AtomicU32, Ordering};
#[cfg(feature = "std")]
use std::panic::{catch_unwind, AssertUnwindSafe};

use eepnet_core::frontend::{AzimuthWindow, DenseDescriptors, EdgePixel};
use eepnet_core::matching::{weights_len, Match};
use eepnet_core::pipeline::{
    CameraFrame, Config, DenseFeatures, FeatureNetwork, Frame, NetworkInputs, NetworkOutput,
    PoseSource, RegisterError, Registrar, Registration, Sweep, WindowSource, Workspace,
    WorkspaceBuffers, WorkspaceLengths, WorkspaceParts, BUFFERS,
};
use eepnet_core::{Correspondence, Intrinsics};

pub mod status;

pub use status::EepnetStatus;
use status::Failure;

/// The configuration this library serves: the default geometry-first pipeline on KITTI's setup.
pub const CONFIG: Config = Config::KITTI_GEOMETRY;

/// First 8 bytes of an initialised workspace ("EEPNETWS" in ASCII, little-endian).
const MAGIC: u64 = u64::from_le_bytes(*b"EEPNETWS");

/// The header at the start of the workspace memory.
#[repr(C)]
struct Header {
    magic: u64,
    bytes: usize,
    busy: AtomicU32,
}

/// An initialised workspace (opaque to C: a pointer to the caller's memory).
pub struct EepnetWorkspace {
    _opaque: [u8; 0],
}

const fn max(a: usize, b: usize) -> usize {
    if a > b {
        a
    } else {
        b
    }
}

const fn align_up(x: usize, a: usize) -> usize {
    x.div_ceil(a) * a
}

/// Alignment the workspace memory needs: the largest of its element types.
const ALIGN: usize = {
    let mut a = align_of::<Header>();
    a = max(a, align_of::<u16>());
    a = max(a, align_of::<f32>());
    a = max(a, align_of::<u32>());
    a = max(a, align_of::<EdgePixel>());
    a = max(a, align_of::<Match>());
    a = max(a, align_of::<Correspondence>());
    max(a, align_of::<bool>())
};

/// Byte offset of every buffer after the header (the core's arena layout of
/// [`WorkspaceBuffers`], by name), their lengths, and the total size.
#[derive(Debug, Clone, Copy)]
struct Layout {
    offsets: WorkspaceBuffers<usize>,
    lens: WorkspaceLengths,
    total: usize,
}

const fn layout(cfg: &Config) -> Layout {
    let lens = cfg.workspace_lengths();
    let (offsets, end) = lens.arena(size_of::<Header>());
    Layout {
        offsets,
        lens,
        total: align_up(end, ALIGN),
    }
}

const LAYOUT: Layout = layout(&CONFIG);

/// Size of the workspace memory: [`Config::workspace_bytes`] plus the header and the padding
/// that aligns each buffer.
pub const WORKSPACE_BYTES: usize = LAYOUT.total;
const _: () = assert!(WORKSPACE_BYTES >= CONFIG.workspace_bytes());
const _: () = assert!(WORKSPACE_BYTES <= CONFIG.workspace_bytes() + 128 + 16 * BUFFERS);

/// The sizes of the library's configuration (KITTI) that a caller needs to build its inputs.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EepnetConfigInfo {
    /// Bytes of workspace memory (`eepnet_workspace_size()`).
    pub workspace_bytes: usize,
    /// Alignment of the workspace memory, bytes (`eepnet_workspace_align()`).
    pub workspace_align: usize,
    /// Most points a sweep may hold.
    pub max_points: usize,
    /// Reflectance-map rows `H` (the LiDAR feature map covers `H x W` input pixels).
    pub map_height: u32,
    /// Reflectance-map columns `W`.
    pub map_width: u32,
    /// Camera-crop rows (160; the camera feature map covers the crop).
    pub crop_height: u32,
    /// Camera-crop columns (512).
    pub crop_width: u32,
    /// Descriptor width `C`: the channel count of both feature maps.
    pub descriptor_dim: u32,
    /// Sensor rings (laser ids must be below this).
    pub rings: u32,
    /// `f32` count of the matching weights, `2 (C^2 + 2C + 1)`.
    pub weights_len: usize,
    /// Most matches (and correspondences) a frame can give, `min(N_r, N_c)`.
    pub max_matches: usize,
}

/// A LiDAR sweep as C holds it.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct EepnetSweep {
    /// `n_points x 4` floats, `x, y, z` (metres, LiDAR frame) and reflectance (0..1) per point,
    /// in the sensor's order (KITTI `.bin` order: ring by ring).
    pub points: *const f32,
    /// Number of points (at most `max_points`).
    pub n_points: usize,
    /// Optional (NULL: same as `points`): the `n_points x 4` points the pose is estimated
    /// against, for the paper's protocol where the map is projected from the rotated sweep and
    /// the pose sees the rotated and translated one. Point `i` must be point `i` of `points`.
    pub pose_points: *const f32,
    /// Optional (NULL: recovered from point order): ring (laser id) per point, `n_points`.
    pub rings: *const u16,
}

/// A camera image: interleaved RGB8, row-major, with its pinhole intrinsics.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct EepnetImage {
    /// `height` rows of `stride` bytes.
    pub rgb: *const u8,
    /// Bytes readable at `rgb` (at least `stride * height`).
    pub len: usize,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Bytes per row; must be `3 * width` (padded rows are not supported yet).
    pub stride: u32,
    /// Focal length x, pixels (full resolution).
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

/// One dense descriptor map, channel-major (`channels x height x width`, an NCHW output with
/// N = 1), one cell per `stride` input pixels.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct EepnetFeatureMap {
    /// The values.
    pub data: *const f32,
    /// Floats readable at `data` (at least `channels * height * width`).
    pub len: usize,
    /// Channels; must be the descriptor width `C`.
    pub channels: u32,
    /// Rows of the map.
    pub height: u32,
    /// Columns of the map.
    pub width: u32,
    /// Input pixels per cell (4 for the CNN, 1 for a full-resolution map).
    pub stride: u32,
}

/// The CNN's two outputs.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct EepnetFeatures {
    /// Over the `H x W` reflectance map.
    pub reflectance: EepnetFeatureMap,
    /// Over the 160 x 512 camera crop.
    pub camera: EepnetFeatureMap,
    /// The azimuth window the camera sees (a view head's, or known from the rig), map columns
    /// from `window_start` (wrapping past the last); the LiDAR edge pixels are selected again
    /// inside it and the azimuth is searched around its centre. `window_width` 0: no window
    /// (the azimuth search covers the full circle).
    pub window_start: u32,
    /// Columns of the window (0: none), at most the map's width.
    pub window_width: u32,
}

/// The matching layer's weights: `weights_len` floats in the core's layout (`W_r, b_r, w_zr,
/// b_zr`, then the same for the camera side; PyTorch `nn.Linear` order).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct EepnetWeights {
    /// The floats.
    pub data: *const f32,
    /// Their number; must be `eepnet_config().weights_len`.
    pub len: usize,
}

/// What `eepnet_register` found (all zeros except `status` and `detail` on failure).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EepnetResult {
    /// LiDAR -> camera extrinsic, 4 x 4 row-major (`p_cam = R p_lidar + t`, metres).
    pub pose: [f64; 16],
    /// RMS reprojection error of the inliers, pixels.
    pub rms_px: f64,
    /// Matches from the matching layer.
    pub matches: u32,
    /// 3D-2D correspondences handed to RANSAC.
    pub correspondences: u32,
    /// RANSAC inliers.
    pub inliers: u32,
    /// RANSAC iterations run.
    pub iterations: u32,
    /// The call's status (also its return value).
    pub status: EepnetStatus,
    /// What the rig prior did, bits: [`PRIOR_RAN`], [`PRIOR_CHOSEN`], [`PRIOR_LEVEL_DOUBTFUL`],
    /// [`PRIOR_FULL_CIRCLE`] (0: no prior ran).
    pub prior_flags: u32,
    /// The error's numbers (see each status), zeros on success.
    pub detail: [u64; 3],
    /// The rig prior's azimuth estimate (zeros when [`PRIOR_RAN`] is not set).
    pub prior: EepnetPrior,
}

/// `prior_flags`: the rig prior ran (its figures are in `prior`).
pub const PRIOR_RAN: u32 = 1;
/// `prior_flags`: the pose is the prior's (matching did not beat it).
pub const PRIOR_CHOSEN: u32 = 2;
/// `prior_flags`: the level prior is doubtful (its edges stand below
/// `LEVEL_DOUBT_STANDING` above chance): the camera may be pitched or rolled beyond the
/// tolerance, or the azimuth wrong. Treat the pose with suspicion.
pub const PRIOR_LEVEL_DOUBTFUL: u32 = 4;
/// `prior_flags`: the azimuth was searched over the full circle (no window).
pub const PRIOR_FULL_CIRCLE: u32 = 8;

/// The rig prior's azimuth estimate (`eepnet_core::prior::AzimuthEstimate`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EepnetPrior {
    /// The camera's azimuth in the LiDAR frame as the map shows it, radians.
    pub psi_rad: f64,
    /// Pitch, radians (0 unless a tilt tolerance is searched).
    pub pitch_rad: f64,
    /// Roll, radians.
    pub roll_rad: f64,
    /// `1 - S_2 / S_1`, 0..1: how far the best azimuth stands above the best other one.
    pub confidence: f64,
    /// The standardised edge score at the estimate (chance is 0).
    pub standing: f64,
}

impl EepnetResult {
    fn failed(f: Failure) -> Self {
        Self {
            pose: [0.0; 16],
            rms_px: 0.0,
            matches: 0,
            correspondences: 0,
            inliers: 0,
            iterations: 0,
            status: f.status,
            prior_flags: 0,
            detail: f.detail,
            prior: EepnetPrior::default(),
        }
    }

    fn from_registration(r: &Registration) -> Self {
        let m = r.pose.rotation.matrix();
        let t = &r.pose.translation;
        let mut pose = [0.0; 16];
        for i in 0..3 {
            for j in 0..3 {
                pose[4 * i + j] = m[(i, j)];
            }
            pose[4 * i + 3] = t[i];
        }
        pose[15] = 1.0;
        let u32_sat = |n: usize| u32::try_from(n).unwrap_or(u32::MAX);
        Self {
            pose,
            rms_px: r.ransac.map_or(0.0, |x| x.rms_px),
            matches: u32_sat(r.matches),
            correspondences: u32_sat(r.correspondences),
            inliers: u32_sat(r.ransac.map_or(0, |x| x.inliers)),
            iterations: r.ransac.map_or(0, |x| x.iterations),
            status: EepnetStatus::Ok,
            prior_flags: r.prior.map_or(0, |p| {
                let a = &p.azimuth;
                PRIOR_RAN
                    | if r.source == PoseSource::Prior {
                        PRIOR_CHOSEN
                    } else {
                        0
                    }
                    | if a.level_doubtful() {
                        PRIOR_LEVEL_DOUBTFUL
                    } else {
                        0
                    }
                    | if a.full_circle { PRIOR_FULL_CIRCLE } else { 0 }
            }),
            detail: [0; 3],
            prior: r.prior.map_or(EepnetPrior::default(), |p| EepnetPrior {
                psi_rad: p.azimuth.psi,
                pitch_rad: p.azimuth.pitch,
                roll_rad: p.azimuth.roll,
                confidence: f64::from(p.azimuth.confidence),
                standing: p.azimuth.standing,
            }),
        }
    }
}

/// Runs `f`, turning a panic into [`EepnetStatus::Panic`].
#[cfg(feature = "std")]
fn guarded<T>(f: impl FnOnce() -> Result<T, Failure>) -> Result<T, Failure> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or(Err(Failure::new(EepnetStatus::Panic)))
}

/// Runs `f` (no `std`: a panic goes to [`panic`], which aborts).
#[cfg(not(feature = "std"))]
fn guarded<T>(f: impl FnOnce() -> Result<T, Failure>) -> Result<T, Failure> {
    f()
}

#[cfg(not(feature = "std"))]
extern "C" {
    fn abort() -> !;
}

/// The bare-metal build's panic handler: C's `abort()` (newlib, picolibc and glibc all have it),
/// which the image's runtime turns into its fault handling. The core does not panic on data
/// (property-tested); this is for a bug.
#[cfg(not(feature = "std"))]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    // SAFETY: C's `abort` takes nothing and never returns.
    unsafe { abort() }
}

/// On hosted targets (Linux and the like) the precompiled `core` is built for unwinding and its
/// unwind tables name this personality routine, so a `no_std`, `panic = "abort"` static library
/// linked there needs the symbol although nothing unwinds. Bare-metal targets (`target_os =
/// "none"`) ship an abort-only `core` and do not.
#[cfg(all(not(feature = "std"), not(target_os = "none")))]
#[no_mangle]
extern "C" fn rust_eh_personality() {}

fn status_of(r: Result<(), Failure>) -> EepnetStatus {
    match r {
        Ok(()) => EepnetStatus::Ok,
        Err(f) => f.status,
    }
}

/// Checks a pointer to one `T`: not NULL, aligned.
fn check_ptr<T>(p: *const T) -> Result<(), Failure> {
    if p.is_null() {
        return Err(Failure::new(EepnetStatus::NullPointer));
    }
    let addr = p as usize;
    if !addr.is_multiple_of(align_of::<T>()) {
        return Err(Failure::with(
            EepnetStatus::Misaligned,
            [addr, align_of::<T>(), 0],
        ));
    }
    Ok(())
}

/// Reads a `T` the caller passed by pointer.
///
/// # Safety
/// `p`, if not NULL and aligned, points at a valid `T`.
unsafe fn read<T: Copy>(p: *const T) -> Result<T, Failure> {
    check_ptr(p)?;
    // SAFETY: checked non-NULL and aligned; validity is the caller's contract.
    Ok(unsafe { *p })
}

/// A slice of `len` elements at `p`, checked for NULL, alignment and size overflow.
///
/// # Safety
/// `p`, if it passes the checks, addresses `len` initialised `T` that stay unchanged for `'a`.
unsafe fn slice<'a, T>(p: *const T, len: usize) -> Result<&'a [T], Failure> {
    check_ptr(p)?;
    if len
        .checked_mul(size_of::<T>())
        .is_none_or(|b| b > isize::MAX as usize)
    {
        return Err(Failure::with(EepnetStatus::LengthOverflow, [len, 0, 0]));
    }
    // SAFETY: non-NULL, aligned, size within isize::MAX; extent is the caller's contract.
    Ok(unsafe { core::slice::from_raw_parts(p, len) })
}

/// Bytes of workspace memory to reserve for the library's configuration.
#[no_mangle]
pub extern "C" fn eepnet_workspace_size() -> usize {
    WORKSPACE_BYTES
}

/// Alignment, in bytes, the workspace memory must have.
#[no_mangle]
pub extern "C" fn eepnet_workspace_align() -> usize {
    ALIGN
}

/// The sizes of the library's configuration (for building inputs).
#[no_mangle]
pub extern "C" fn eepnet_config() -> EepnetConfigInfo {
    let u = |n: usize| u32::try_from(n).unwrap_or(u32::MAX);
    EepnetConfigInfo {
        workspace_bytes: WORKSPACE_BYTES,
        workspace_align: ALIGN,
        max_points: CONFIG.max_points,
        map_height: u(CONFIG.projection.height),
        map_width: u(CONFIG.projection.width),
        crop_height: u(CONFIG.crop.height),
        crop_width: u(CONFIG.crop.width),
        descriptor_dim: u(CONFIG.descriptor_dim),
        rings: u(CONFIG.projection.rings),
        weights_len: weights_len(CONFIG.descriptor_dim),
        max_matches: CONFIG.max_matches(),
    }
}

/// A static, NUL-terminated description of a status code (`"EEPNET_STATUS_...: meaning"`);
/// `"unknown status"` for a value that is no status. Never NULL.
#[no_mangle]
pub extern "C" fn eepnet_status_str(status: i32) -> *const c_char {
    match EepnetStatus::from_code(status) {
        Some(s) => s.as_c_str(),
        None => c"unknown status".as_ptr(),
    }
}

/// Sets up a workspace in `memory` (`bytes` long, aligned to `eepnet_workspace_align()`):
/// zeroes it, writes the header, and stores the handle (the same address) in `*out`.
///
/// Errors: `NULL_POINTER` (`memory` or `out`), `MISALIGNED`, `WORKSPACE_MEMORY_TOO_SMALL`.
/// On error `*out` is left unchanged.
///
/// # Safety
/// `memory` addresses `bytes` writable bytes that nothing else uses while the workspace lives;
/// `out` addresses a writable pointer.
#[no_mangle]
pub unsafe extern "C" fn eepnet_workspace_init(
    memory: *mut c_void,
    bytes: usize,
    out: *mut *mut EepnetWorkspace,
) -> EepnetStatus {
    status_of(guarded(|| {
        check_ptr(out.cast_const())?;
        let base = memory.cast::<u8>();
        if base.is_null() {
            return Err(Failure::new(EepnetStatus::NullPointer));
        }
        if !(base as usize).is_multiple_of(ALIGN) {
            return Err(Failure::with(
                EepnetStatus::Misaligned,
                [base as usize, ALIGN, 0],
            ));
        }
        if bytes < WORKSPACE_BYTES {
            return Err(Failure::with(
                EepnetStatus::WorkspaceMemoryTooSmall,
                [WORKSPACE_BYTES, bytes, 0],
            ));
        }
        // SAFETY: `base` is non-NULL, aligned for `Header` (ALIGN >= its alignment) and
        // addresses at least WORKSPACE_BYTES writable bytes (caller's contract, length
        // checked). Zeroes are valid values of every element type, `bool` included.
        unsafe {
            core::ptr::write_bytes(base, 0, WORKSPACE_BYTES);
            base.cast::<Header>().write(Header {
                magic: MAGIC,
                bytes: WORKSPACE_BYTES,
                busy: AtomicU32::new(0),
            });
            out.write(memory.cast::<EepnetWorkspace>());
        }
        Ok(())
    }))
}

/// Clears the busy flag when a call ends, also by a panic.
struct BusyGuard<'a>(&'a AtomicU32);

impl Drop for BusyGuard<'_> {
    fn drop(&mut self) {
        self.0.store(0, Ordering::Release);
    }
}

/// A mutable slice of `len` elements at byte `offset` of the workspace (one buffer of the
/// layout, named by the caller: `part(base, LAYOUT.offsets.map, LAYOUT.lens.map)`).
///
/// # Safety
/// `base` is an initialised workspace; `offset` and `len` are one buffer's, of element type `T`;
/// no other live reference covers that buffer.
unsafe fn part<'a, T>(base: *mut u8, offset: usize, len: usize) -> &'a mut [T] {
    // SAFETY: the layout places the buffer inside the WORKSPACE_BYTES checked at init, aligned
    // for `T`, disjoint from the header and every other buffer; init zeroed it (valid `T`s).
    unsafe { core::slice::from_raw_parts_mut(base.add(offset).cast::<T>(), len) }
}

/// The [`WorkspaceParts`] of the arena at `base`: one [`part`] per row of the core's table of
/// buffers, at [`LAYOUT`]'s offsets and lengths. Expands inside an `unsafe` block whose caller
/// holds the arena exclusively (the conditions of [`part`]).
macro_rules! arena_parts {
    ([$base:ident] $( $(#[$doc:meta])* $name:ident / $cap:ident : $ty:ty = $zero:expr, |$c:ident| $len:expr; )*) => {
        WorkspaceParts {
            $( $name: part($base, LAYOUT.offsets.$name, LAYOUT.lens.$name), )*
        }
    };
}

/// Registers one frame whose features the caller computed beforehand: the core's sequence
/// (front end on `sweep` and `image`, the two feature maps and `weights` as the network's
/// output, matching, EPnP + LO-RANSAC seeded with `seed`, LM). Writes `*result` on every
/// return path except a NULL or misaligned `result`, and returns the same status as
/// `result->status`.
///
/// # Safety
/// `ws` came from `eepnet_workspace_init` and its memory is still valid; every pointer in the
/// structs addresses as many elements as its length field says (NULL where the field allows
/// it), and nothing writes to them during the call; `result` addresses a writable
/// `EepnetResult`.
#[no_mangle]
pub unsafe extern "C" fn eepnet_register(
    ws: *mut EepnetWorkspace,
    sweep: *const EepnetSweep,
    image: *const EepnetImage,
    features: *const EepnetFeatures,
    weights: *const EepnetWeights,
    seed: u64,
    result: *mut EepnetResult,
) -> EepnetStatus {
    if let Err(f) = check_ptr(result.cast_const()) {
        return f.status;
    }
    let out = guarded(|| {
        // SAFETY: forwarded from this function's contract.
        unsafe {
            let mut network = Recorded {
                pointers: (features, weights),
                read: None,
                failure: None,
            };
            register(ws, sweep, image, &mut network, seed)
        }
    });
    // SAFETY: `result` checked non-NULL and aligned; writable by contract.
    unsafe { write_result(result, out) }
}

/// Registers one frame with the CNN as a callback: the core runs its front end, then calls
/// `network->run(network->ctx, &inputs, &features, &weights)` once with the reflectance map and
/// the camera crop (valid during the call), which fills `features` and `weights` with pointers
/// to memory that stays valid until this function returns, and returns 0 (any other value
/// fails the frame with `EEPNET_STATUS_NETWORK_FAILED`, detail: the value); then the rest of
/// the sequence as [`eepnet_register`].
///
/// # Safety
/// As [`eepnet_register`]; `network` addresses an `EepnetNetwork` whose `run` (NULL refused)
/// keeps the contract above.
#[no_mangle]
pub unsafe extern "C" fn eepnet_register_network(
    ws: *mut EepnetWorkspace,
    sweep: *const EepnetSweep,
    image: *const EepnetImage,
    network: *const EepnetNetwork,
    seed: u64,
    result: *mut EepnetResult,
) -> EepnetStatus {
    if let Err(f) = check_ptr(result.cast_const()) {
        return f.status;
    }
    let out = guarded(|| {
        // SAFETY: forwarded from this function's contract.
        unsafe {
            let mut network = Callback {
                pointer: network,
                network: None,
                failure: None,
            };
            register(ws, sweep, image, &mut network, seed)
        }
    });
    // SAFETY: `result` checked non-NULL and aligned; writable by contract.
    unsafe { write_result(result, out) }
}

/// Writes the outcome to `*result` and returns its status.
///
/// # Safety
/// `result` is non-NULL, aligned and writable.
unsafe fn write_result(
    result: *mut EepnetResult,
    out: Result<Registration, Failure>,
) -> EepnetStatus {
    let r = match out {
        Ok(r) => EepnetResult::from_registration(&r),
        Err(f) => EepnetResult::failed(f),
    };
    // SAFETY: the caller's contract.
    unsafe { result.write(r) };
    r.status
}

/// What the network callback sees: the front end's outputs, valid during the callback.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct EepnetNetworkInputs {
    /// The filtered reflectance map, `map_height x map_width` floats, row-major, 0..255.
    pub reflectance_map: *const f32,
    /// Rows of the map `H`.
    pub map_height: u32,
    /// Columns of the map `W`.
    pub map_width: u32,
    /// The camera crop, `crop_height x crop_width` floats, row-major, red channel 0..255.
    pub camera_crop: *const f32,
    /// Rows of the crop (160).
    pub crop_height: u32,
    /// Columns of the crop (512).
    pub crop_width: u32,
}

/// The CNN as C holds it: `run(ctx, inputs, features, weights)` fills `features` and `weights`
/// and returns 0 on success.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct EepnetNetwork {
    /// The callback (NULL fails the frame with `EEPNET_STATUS_NETWORK_FAILED`).
    pub run: Option<
        unsafe extern "C" fn(
            ctx: *mut c_void,
            inputs: *const EepnetNetworkInputs,
            features: *mut EepnetFeatures,
            weights: *mut EepnetWeights,
        ) -> i32,
    >,
    /// Passed to `run` unchanged.
    pub ctx: *mut c_void,
}

/// The features of one frame as checked core views, or the boundary's failure (kept in
/// `failure`, since the core's trait speaks `RegisterError`).
///
/// # Safety
/// The maps' and the weights' pointers address as many floats as their lengths say, unchanged
/// for `'s`.
unsafe fn network_output<'s>(
    features: &EepnetFeatures,
    weights: &EepnetWeights,
    failure: &mut Option<Failure>,
) -> Result<NetworkOutput<'s>, RegisterError> {
    // SAFETY: the caller's contract.
    let checked = unsafe {
        (|| {
            Ok::<_, Failure>(NetworkOutput {
                features: DenseFeatures {
                    reflectance: feature_map(&features.reflectance)?,
                    camera: feature_map(&features.camera)?,
                },
                weights: slice(weights.data, weights.len)?,
                window: known_window(features)?.map(WindowSource::Known),
            })
        })()
    };
    checked.map_err(|f| {
        *failure = Some(f);
        RegisterError::Network
    })
}

/// The features' window over the reflectance map's columns, checked (`None`: width 0).
fn known_window(f: &EepnetFeatures) -> Result<Option<AzimuthWindow>, Failure> {
    let (start, width) = (f.window_start as usize, f.window_width as usize);
    if width == 0 {
        return Ok(None);
    }
    let columns = f.reflectance.width as usize;
    if start >= columns || width > columns {
        return Err(Failure::with(
            EepnetStatus::WindowOutOfMap,
            [start, width, columns],
        ));
    }
    AzimuthWindow::new(start, width, columns)
        .map(Some)
        .map_err(|_| Failure::new(EepnetStatus::WindowOutOfMap))
}

/// Features the caller computed before the call ([`eepnet_register`]).
struct Recorded {
    pointers: (*const EepnetFeatures, *const EepnetWeights),
    /// The structs, read by [`BoundaryNetwork::read_inputs`].
    read: Option<(EepnetFeatures, EepnetWeights)>,
    failure: Option<Failure>,
}

impl FeatureNetwork for Recorded {
    fn run<'s>(&'s mut self, _: &NetworkInputs<'_>) -> Result<NetworkOutput<'s>, RegisterError> {
        let Some((features, weights)) = &self.read else {
            return Err(RegisterError::Network);
        };
        // SAFETY: `eepnet_register`'s contract: the maps stay valid and unchanged for the call,
        // which outlives `'s` (the network is a local of the call).
        unsafe { network_output(features, weights, &mut self.failure) }
    }
}

/// The caller's network callback ([`eepnet_register_network`]).
struct Callback {
    pointer: *const EepnetNetwork,
    /// The struct, read by [`BoundaryNetwork::read_inputs`].
    network: Option<EepnetNetwork>,
    failure: Option<Failure>,
}

impl FeatureNetwork for Callback {
    fn run<'s>(
        &'s mut self,
        inputs: &NetworkInputs<'_>,
    ) -> Result<NetworkOutput<'s>, RegisterError> {
        let Some(net) = self.network else {
            return Err(RegisterError::Network);
        };
        let Some(run) = net.run else {
            self.failure = Some(Failure::new(EepnetStatus::NetworkFailed));
            return Err(RegisterError::Network);
        };
        let cfg = inputs.config;
        let dims = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
        let ni = EepnetNetworkInputs {
            reflectance_map: inputs.reflectance_map.as_ptr(),
            map_height: dims(cfg.projection.height),
            map_width: dims(cfg.projection.width),
            camera_crop: inputs.camera_crop.as_ptr(),
            crop_height: dims(cfg.crop.height),
            crop_width: dims(cfg.crop.width),
        };
        let null_map = EepnetFeatureMap {
            data: core::ptr::null(),
            len: 0,
            channels: 0,
            height: 0,
            width: 0,
            stride: 0,
        };
        let mut features = EepnetFeatures {
            reflectance: null_map,
            camera: null_map,
            window_start: 0,
            window_width: 0,
        };
        let mut weights = EepnetWeights {
            data: core::ptr::null(),
            len: 0,
        };
        // SAFETY: the callback's contract (`eepnet_register_network`); the inputs live through
        // the call, the outputs are locals it fills.
        let rc = unsafe { run(net.ctx, &ni, &mut features, &mut weights) };
        if rc != 0 {
            let code = usize::try_from(rc).unwrap_or(usize::MAX);
            self.failure = Some(Failure::with(EepnetStatus::NetworkFailed, [code, 0, 0]));
            return Err(RegisterError::Network);
        }
        // SAFETY: the callback's contract: what it wrote stays valid until
        // `eepnet_register_network` returns, which outlives `'s`.
        unsafe { network_output(&features, &weights, &mut self.failure) }
    }
}

/// What the boundary adds to a network: its C structs read (checked for NULL and alignment)
/// after the workspace's checks, and the boundary failure it kept during the frame (the core's
/// trait speaks `RegisterError`).
trait BoundaryNetwork {
    /// Reads the caller's structs.
    ///
    /// # Safety
    /// The pointers the network was built with address valid structs (the entry's contract).
    unsafe fn read_inputs(&mut self) -> Result<(), Failure>;
    /// The boundary failure kept during the frame, if any.
    fn take_failure(&mut self) -> Option<Failure>;
}

impl BoundaryNetwork for Recorded {
    unsafe fn read_inputs(&mut self) -> Result<(), Failure> {
        // SAFETY: the caller's contract.
        self.read = Some(unsafe { (read(self.pointers.0)?, read(self.pointers.1)?) });
        Ok(())
    }
    fn take_failure(&mut self) -> Option<Failure> {
        self.failure.take()
    }
}

impl BoundaryNetwork for Callback {
    unsafe fn read_inputs(&mut self) -> Result<(), Failure> {
        // SAFETY: the caller's contract.
        self.network = Some(unsafe { read(self.pointer)? });
        Ok(())
    }
    fn take_failure(&mut self) -> Option<Failure> {
        self.failure.take()
    }
}

/// The checked view of one feature map.
///
/// # Safety
/// `m.data` addresses `m.len` floats that stay unchanged for `'a`.
unsafe fn feature_map<'a>(m: &EepnetFeatureMap) -> Result<DenseDescriptors<'a>, Failure> {
    // SAFETY: the caller's contract.
    let data = unsafe { slice(m.data, m.len)? };
    Ok(DenseDescriptors::new(
        data,
        m.channels as usize,
        m.height as usize,
        m.width as usize,
        m.stride as usize,
    )?)
}

/// The body of [`eepnet_register`] and [`eepnet_register_network`]: the boundary's checks,
/// then the core's one sequence with `network`.
///
/// # Safety
/// As [`eepnet_register`].
unsafe fn register<N: FeatureNetwork + BoundaryNetwork>(
    ws: *mut EepnetWorkspace,
    sweep: *const EepnetSweep,
    image: *const EepnetImage,
    network: &mut N,
    seed: u64,
) -> Result<Registration, Failure> {
    let base = ws.cast::<u8>();
    check_ptr(base.cast_const())?;
    if !(base as usize).is_multiple_of(ALIGN) {
        return Err(Failure::with(
            EepnetStatus::Misaligned,
            [base as usize, ALIGN, 0],
        ));
    }
    // SAFETY: non-NULL and aligned; the caller's contract says it is an initialised workspace,
    // and the magic checks that much as far as it can.
    let header = unsafe { &*base.cast::<Header>() };
    if header.magic != MAGIC || header.bytes != WORKSPACE_BYTES {
        return Err(Failure::new(EepnetStatus::NotAWorkspace));
    }
    if header
        .busy
        .compare_exchange(0, 1, Ordering::Acquire, Ordering::Relaxed)
        .is_err()
    {
        return Err(Failure::new(EepnetStatus::WorkspaceBusy));
    }
    let _busy = BusyGuard(&header.busy);

    // SAFETY (all `read`s and `slice`s): the caller's contract.
    let (sw, img) = unsafe { (read(sweep)?, read(image)?) };
    unsafe { network.read_inputs()? };
    let n = sw.n_points;
    if n > CONFIG.max_points {
        return Err(Failure::with(
            EepnetStatus::WorkspaceTooSmall,
            [n, CONFIG.max_points, 0],
        ));
    }
    // `[f32; 4]` has the alignment of `f32` and no padding: `n` of them are the `4 n` floats.
    let points: &[[f32; 4]] = unsafe { slice(sw.points.cast(), n)? };
    let pose_points: &[[f32; 4]] = if sw.pose_points.is_null() {
        points
    } else {
        unsafe { slice(sw.pose_points.cast(), n)? }
    };
    let rings = if sw.rings.is_null() {
        None
    } else {
        Some(unsafe { slice(sw.rings, n)? })
    };

    let (w, h) = (img.width as usize, img.height as usize);
    let row = w
        .checked_mul(3)
        .ok_or(Failure::with(EepnetStatus::LengthOverflow, [w, 0, 0]))?;
    if img.stride as usize != row {
        return Err(Failure::with(
            EepnetStatus::ImageStride,
            [img.stride as usize, row, 0],
        ));
    }
    let rgb = unsafe { slice(img.rgb, img.len)? };
    let camera = CameraFrame {
        rgb,
        width: w,
        height: h,
        intrinsics: Intrinsics::new(img.fx, img.fy, img.cx, img.cy),
    };

    let mut cfg = CONFIG;
    cfg.ransac.seed = seed;
    let registrar = Registrar::new(cfg)?;
    // SAFETY: `base` is an initialised workspace (magic checked) held exclusively by this call
    // (busy flag); the buffers of the layout are disjoint.
    let mut ws =
        unsafe { Workspace::from_parts(&cfg, eepnet_core::workspace_table!(arena_parts, base))? };
    let frame = Frame {
        sweep: Sweep { points, rings },
        posed: pose_points,
        camera,
    };
    let out = registrar.register(&mut ws, &frame, network);
    match network.take_failure() {
        Some(f) => Err(f),
        None => Ok(out?),
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    #[test]
    fn layout_is_aligned_disjoint_and_inside() {
        let (o, n, e) = (LAYOUT.offsets, LAYOUT.lens, WorkspaceLengths::ELEMENTS);
        // (offset, length, (size, align)) in the arena's order.
        let parts: Vec<_> = (o.into_array().into_iter())
            .zip(n.into_array())
            .zip(e.into_array())
            .map(|((o, n), e)| (o, n, e))
            .collect();
        assert_eq!(parts.len(), BUFFERS);
        let mut end = size_of::<Header>();
        for (i, (offset, len, (size, align))) in parts.iter().enumerate() {
            assert!(*offset >= end, "buffer {i} overlaps");
            assert_eq!(offset % align, 0, "buffer {i} misaligned");
            end = offset + len * size;
        }
        assert!(end <= WORKSPACE_BYTES);
        assert_eq!(WORKSPACE_BYTES % ALIGN, 0);
    }

    #[test]
    fn a_busy_workspace_is_refused_and_a_panic_becomes_a_status() {
        let mut mem = std::vec![0u64; WORKSPACE_BYTES / 8];
        let mut ws = core::ptr::null_mut();
        let s = unsafe { eepnet_workspace_init(mem.as_mut_ptr().cast(), WORKSPACE_BYTES, &mut ws) };
        assert_eq!(s, EepnetStatus::Ok);
        let header = unsafe { &*ws.cast::<Header>() };
        let mut r = core::mem::MaybeUninit::<EepnetResult>::uninit();
        let call = |r: &mut core::mem::MaybeUninit<EepnetResult>| unsafe {
            let p = core::ptr::null();
            eepnet_register(ws, p, p.cast(), p.cast(), p.cast(), 0, r.as_mut_ptr())
        };
        header.busy.store(1, Ordering::Release);
        assert_eq!(call(&mut r), EepnetStatus::WorkspaceBusy);
        header.busy.store(0, Ordering::Release);
        // Free again: the call gets as far as the NULL sweep, and leaves the flag clear.
        assert_eq!(call(&mut r), EepnetStatus::NullPointer);
        assert_eq!(header.busy.load(Ordering::Acquire), 0);

        // A panic inside the guarded body is a status, and the busy flag is released by unwind.
        let got = guarded(|| -> Result<(), Failure> {
            let _busy = BusyGuard(&header.busy);
            header.busy.store(1, Ordering::Release);
            panic!("injected");
        });
        assert_eq!(got, Err(Failure::new(EepnetStatus::Panic)));
        assert_eq!(header.busy.load(Ordering::Acquire), 0);
    }
}
