//! One whole frame through [`Registrar::register`] on a fixture the test builds itself (no
//! `../shared`): a street canyon (ground, two facades, a far wall ahead and behind, two boxes)
//! painted with near-infrared checkerboards, seen by a simulated 64-ring LiDAR and by a KITTI-sized
//! camera under a known extrinsic. The camera image is rendered from the same surfaces and the
//! same paint, so the camera's edges lie where the LiDAR's reflectance edges are.
//!
//! The CNN is replaced by an oracle ([`Oracle`], the idea of the host's `run/oracle.rs`): each
//! descriptor is a position code of where a pixel's point lands in the crop under a pose the test
//! chooses, so the matching layer pairs each LiDAR edge point with the camera edge pixel nearest to
//! that place. Every other stage is the core's own: laser ids from the ring field, the LaserID x
//! azimuth map, the wavelet filter, both Sobel edge sets, the camera crop, descriptor sampling,
//! the matching layer, the correspondences through the index map, EPnP + LO-RANSAC + LM.
//!
//! With the oracle built from the true extrinsic the pose must come back within
//! [`ROT_TOL_DEG`] / [`TRANS_TOL_M`] (measured: 0.09 deg, 0.016 m, 362 of 445 correspondences
//! inliers); with an oracle built from an extrinsic 4 deg and 0.4 m off, the pose must follow the
//! features there and not land on the truth (so the first check depends on every stage carrying
//! the features through, not on a lucky fixture).

use eepnet_core::frontend::{CameraCrop, DenseDescriptors, IndexMap};
use eepnet_core::matching::weights_len;
use eepnet_core::pipeline::{
    CameraFrame, Config, DenseFeatures, FeatureNetwork, Frame, NetworkInputs, NetworkOutput,
    RegisterError, Registrar, Registration, Sweep, Workspace,
};
use eepnet_core::protocol::metrics::{geodesic_deg, rte};
use eepnet_core::{Intrinsics, Pose};
use nalgebra::{Rotation3, Vector3};

/// Geodesic rotation error the oracle frame must stay under, degrees.
const ROT_TOL_DEG: f64 = 0.5;
/// Translation error the oracle frame must stay under, metres.
const TRANS_TOL_M: f64 = 0.1;

/// KITTI's left colour camera: image size and P2's intrinsics.
const WIDTH: usize = 1242;
const HEIGHT: usize = 375;
fn intrinsics() -> Intrinsics {
    Intrinsics::new(721.5377, 721.5377, 609.5593, 172.854)
}

/// LiDAR height above the ground, metres.
const LIDAR_Z: f64 = 1.73;
/// Rings of the simulated sensor, top beam first, and its vertical field (degrees).
const RINGS: usize = 64;
const ELEV_TOP_DEG: f64 = 2.0;
const ELEV_BOTTOM_DEG: f64 = -24.8;
/// Azimuth steps per ring (twice the map's 1024 columns, so every column fills).
const STEPS: usize = 2048;

/// The true extrinsic, LiDAR -> camera: the camera looks 25 deg left of the LiDAR's forward axis,
/// pitched down 2 deg, rolled 1 deg, 0.3 m from the LiDAR.
fn truth() -> Pose {
    // Camera axes in LiDAR terms: z_cam = x_lidar, x_cam = -y_lidar, y_cam = -z_lidar.
    let base = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, -1.0, 0.0, //
        0.0, 0.0, -1.0, //
        1.0, 0.0, 0.0,
    ));
    let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), 25f64.to_radians());
    let pitch = Rotation3::from_axis_angle(&Vector3::x_axis(), 2f64.to_radians());
    let roll = Rotation3::from_axis_angle(&Vector3::z_axis(), 1f64.to_radians());
    // Yaw and the base act in the LiDAR frame; pitch and roll in the camera's.
    let r = roll * pitch * base * yaw;
    Pose::new(r, Vector3::new(0.06, -0.08, -0.27))
}

/// One surface of the scene: the ray parameter of a hit and the paint there.
struct Hit {
    t: f64,
    reflectance: f64,
}

/// A checkerboard of two paints with `cell` metres cells over the surface coordinates `(a, b)`.
fn checker(a: f64, b: f64, cell: f64, dark: f64, bright: f64) -> f64 {
    let i = (a / cell).floor() as i64 + (b / cell).floor() as i64;
    if i.rem_euclid(2) == 0 {
        dark
    } else {
        bright
    }
}

/// Axis-aligned box `[lo, hi]`; returns the entry hit and the face's coordinates.
fn hit_box(o: &Vector3<f64>, d: &Vector3<f64>, lo: [f64; 3], hi: [f64; 3]) -> Option<(f64, usize)> {
    let (mut t0, mut t1, mut axis) = (0.0f64, f64::INFINITY, usize::MAX);
    for k in 0..3 {
        if d[k].abs() < 1e-12 {
            if o[k] < lo[k] || o[k] > hi[k] {
                return None;
            }
            continue;
        }
        let (a, b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
        let (near, far) = if a < b { (a, b) } else { (b, a) };
        if near > t0 {
            t0 = near;
            axis = k;
        }
        t1 = t1.min(far);
        if t0 > t1 {
            return None;
        }
    }
    (axis != usize::MAX && t0 > 1e-6).then_some((t0, axis))
}

/// The first surface a ray from `o` along `d` (LiDAR frame) meets, if any.
fn cast(o: &Vector3<f64>, d: &Vector3<f64>) -> Option<Hit> {
    let mut best: Option<Hit> = None;
    let mut offer = |t: f64, reflectance: f64| {
        if t > 1e-6 && best.as_ref().is_none_or(|b| t < b.t) {
            best = Some(Hit { t, reflectance });
        }
    };
    let at = |t: f64| o + d * t;
    // Ground: 3 m checkerboard of asphalt and paint.
    if d.z < -1e-9 {
        let t = (-LIDAR_Z - o.z) / d.z;
        let p = at(t);
        if p.x.abs() < 60.0 && p.y.abs() < 9.0 {
            offer(t, checker(p.x, p.y + 0.5, 3.0, 0.12, 0.55));
        }
    }
    // Facades left (y = +9) and right (y = -9): 1.2 m cells from the ground up to 12 m.
    for (y, shift) in [(9.0, 0.0), (-9.0, 0.6)] {
        if d.y.abs() > 1e-9 {
            let t = (y - o.y) / d.y;
            let p = at(t);
            if p.x.abs() < 60.0 && p.z > -LIDAR_Z && p.z < 12.0 {
                offer(t, checker(p.x + shift, p.z + LIDAR_Z, 1.2, 0.15, 0.8));
            }
        }
    }
    // Walls ahead (x = 45) and behind (x = -35).
    for x in [45.0, -35.0] {
        if d.x.abs() > 1e-9 {
            let t = (x - o.x) / d.x;
            let p = at(t);
            if p.y.abs() < 9.0 && p.z > -LIDAR_Z && p.z < 12.0 {
                offer(t, checker(p.y, p.z + LIDAR_Z, 1.5, 0.1, 0.7));
            }
        }
    }
    // Two parked boxes (vans) with bright stripes, on the camera's side of the street.
    let boxes = [
        ([9.0, 4.0, -LIDAR_Z], [13.5, 6.0, 0.6]),
        ([20.0, -6.5, -LIDAR_Z], [24.0, -4.5, 0.9]),
    ];
    for (lo, hi) in boxes {
        if let Some((t, axis)) = hit_box(o, d, lo, hi) {
            let p = at(t);
            let (a, b) = match axis {
                0 => (p.y, p.z),
                1 => (p.x, p.z),
                _ => (p.x, p.y),
            };
            offer(t, checker(a, b, 0.7, 0.2, 0.9));
        }
    }
    best
}

/// The sweep, ring by ring from the top beam, and each point's ring.
fn sweep() -> (Vec<[f32; 4]>, Vec<u16>) {
    let (mut points, mut rings) = (Vec::new(), Vec::new());
    let origin = Vector3::zeros();
    for ring in 0..RINGS {
        let f = ring as f64 / (RINGS - 1) as f64;
        let elev = (ELEV_TOP_DEG + f * (ELEV_BOTTOM_DEG - ELEV_TOP_DEG)).to_radians();
        for step in 0..STEPS {
            let az = (step as f64 + 0.5) / STEPS as f64 * std::f64::consts::TAU;
            let d = Vector3::new(elev.cos() * az.cos(), elev.cos() * az.sin(), elev.sin());
            if let Some(h) = cast(&origin, &d) {
                if h.t < 1.5 || h.t > 120.0 {
                    continue;
                }
                let p = d * h.t;
                points.push([p.x as f32, p.y as f32, p.z as f32, h.reflectance as f32]);
                rings.push(ring as u16);
            }
        }
    }
    (points, rings)
}

/// The camera image under `pose`: the same paint as the LiDAR's reflectance, in every channel
/// (red is what the front end reads), a flat sky where no surface is.
fn render(pose: &Pose) -> Vec<u8> {
    let k = intrinsics();
    let inv = pose.inverse();
    let origin = inv.transform(&Vector3::zeros());
    let mut rgb = vec![0u8; WIDTH * HEIGHT * 3];
    for v in 0..HEIGHT {
        for u in 0..WIDTH {
            let ray_cam = Vector3::new(
                (u as f64 + 0.5 - k.cx) / k.fx,
                (v as f64 + 0.5 - k.cy) / k.fy,
                1.0,
            );
            let d = inv.transform(&ray_cam) - origin;
            let value = cast(&origin, &d).map_or(0.45, |h| h.reflectance);
            let byte = (value * 255.0).round().clamp(0.0, 255.0) as u8;
            let i = 3 * (v * WIDTH + u);
            rgb[i..i + 3].copy_from_slice(&[byte, byte, byte]);
        }
    }
    rgb
}

/// Shortest and longest wavelength of the position code, crop pixels.
const WAVELENGTHS_PX: (f64, f64) = (3.0, 800.0);
/// `S = GAIN2 e . e' / sqrt(C)`: a sharp peak at the true partner.
const GAIN2: f32 = 160.0;

/// The position code `e(q)` of crop position `q` at pixel `pix` of each channel plane.
fn write_code(out: &mut [f32], plane: usize, pix: usize, dim: usize, q: [f64; 2]) {
    let m = dim / 2;
    let norm = 1.0 / (m as f64).sqrt();
    for k in 0..m {
        let t = k as f64 / (m - 1).max(1) as f64;
        let wavelength = WAVELENGTHS_PX.0 * (WAVELENGTHS_PX.1 / WAVELENGTHS_PX.0).powf(t);
        let theta = k as f64 * 2.399_963_229_728_653; // golden angle
        let w = std::f64::consts::TAU / wavelength;
        let (s, c) = (w * theta.cos() * q[0] + w * theta.sin() * q[1]).sin_cos();
        out[(2 * k) * plane + pix] = (c * norm) as f32;
        out[(2 * k + 1) * plane + pix] = (s * norm) as f32;
    }
}

/// A stand-in for the CNN: position codes of where each map pixel's point lands in the crop under
/// `pose`, and of each crop pixel's own position; matching weights that are a scaled identity
/// with a matchability that always says yes. Built on the front end's outputs, as the CNN is.
struct Oracle<'a> {
    pose: Pose,
    points: &'a [[f32; 4]],
    reflectance: Vec<f32>,
    camera: Vec<f32>,
    weights: Vec<f32>,
    calls: usize,
}

impl<'a> Oracle<'a> {
    fn new(pose: Pose, points: &'a [[f32; 4]]) -> Self {
        Self {
            pose,
            points,
            reflectance: Vec::new(),
            camera: Vec::new(),
            weights: Vec::new(),
            calls: 0,
        }
    }
}

impl FeatureNetwork for Oracle<'_> {
    fn run<'s>(
        &'s mut self,
        inputs: &NetworkInputs<'_>,
    ) -> Result<NetworkOutput<'s>, RegisterError> {
        self.calls += 1;
        let cfg = inputs.config;
        let dim = cfg.descriptor_dim;
        let (h, w) = (cfg.projection.height, cfg.projection.width);
        let crop: CameraCrop = inputs.front.crop;
        let k = inputs.front.intrinsics;
        let plane_r = h * w;
        self.reflectance = vec![0.0; dim * plane_r];
        for (pix, &i) in inputs.index_map.iter().enumerate().take(plane_r) {
            if i == IndexMap::EMPTY {
                continue;
            }
            let p = self.points[i as usize];
            let pc = self.pose.transform(&Vector3::new(
                f64::from(p[0]),
                f64::from(p[1]),
                f64::from(p[2]),
            ));
            let Some(full) = k.project(&pc) else {
                continue;
            };
            let q = crop.from_full(full);
            let inside = q[0] >= -0.5
                && q[1] >= -0.5
                && q[0] < crop.width as f64 - 0.5
                && q[1] < crop.height as f64 - 0.5;
            if inside {
                write_code(&mut self.reflectance, plane_r, pix, dim, q);
            }
        }
        let plane_c = crop.width * crop.height;
        self.camera = vec![0.0; dim * plane_c];
        for v in 0..crop.height {
            for u in 0..crop.width {
                write_code(
                    &mut self.camera,
                    plane_c,
                    v * crop.width + u,
                    dim,
                    [u as f64, v as f64],
                );
            }
        }
        self.weights = vec![0.0; weights_len(dim)];
        let side = dim * dim + 2 * dim + 1;
        for s in 0..2 {
            for i in 0..dim {
                self.weights[s * side + i * dim + i] = GAIN2.sqrt();
            }
            self.weights[s * side + dim * dim + 2 * dim] = 10.0;
        }
        let reflectance = DenseDescriptors::new(&self.reflectance, dim, h, w, 1)?;
        let camera = DenseDescriptors::new(&self.camera, dim, crop.height, crop.width, 1)?;
        Ok(NetworkOutput {
            features: DenseFeatures {
                reflectance,
                camera,
            },
            weights: &self.weights,
            window: None,
        })
    }
}

/// Heap storage for a workspace: one `Vec` per row of the core's table of buffers.
macro_rules! heap_storage {
    ([] $( $(#[$doc:meta])* $name:ident / $cap:ident : $ty:ty = $zero:expr, |$c:ident| $len:expr; )*) => {
        struct Storage {
            $( $name: Vec<$ty>, )*
        }

        impl Storage {
            fn new(config: &Config) -> Self {
                let n = config.workspace_lengths();
                Self { $( $name: vec![$zero; n.$name], )* }
            }
        }
    };
}

eepnet_core::workspace_table!(heap_storage);

/// The fixture, built once per test.
struct Scene {
    points: Vec<[f32; 4]>,
    rings: Vec<u16>,
    rgb: Vec<u8>,
}

fn scene() -> Scene {
    let (points, rings) = sweep();
    let rgb = render(&truth());
    Scene { points, rings, rgb }
}

/// Registers the scene's frame with an oracle built from `oracle_pose`.
fn register(scene: &Scene, oracle_pose: Pose) -> (Result<Registration, RegisterError>, usize) {
    register_with(scene, oracle_pose, Config::KITTI, &scene.points)
}

/// [`register`] under `config`, the front end projecting `projected` (the pose sees the
/// scene's points).
fn register_with(
    scene: &Scene,
    oracle_pose: Pose,
    config: Config,
    projected: &[[f32; 4]],
) -> (Result<Registration, RegisterError>, usize) {
    let registrar = Registrar::new(config).expect("the config is valid");
    let mut storage = Storage::new(&config);
    let mut ws = Workspace::from_parts(&config, eepnet_core::workspace_parts!(&mut storage))
        .expect("storage sized by the config");
    let frame = Frame {
        sweep: Sweep {
            points: projected,
            rings: Some(&scene.rings),
        },
        posed: &scene.points,
        camera: CameraFrame {
            rgb: &scene.rgb,
            width: WIDTH,
            height: HEIGHT,
            intrinsics: intrinsics(),
        },
    };
    let mut oracle = Oracle::new(oracle_pose, &scene.points);
    let result = registrar.register(&mut ws, &frame, &mut oracle);
    (result, oracle.calls)
}

#[test]
fn a_frame_without_a_prior_ends_there_unless_dense_matching_may_run() {
    let scene = scene();
    let gt = truth();
    // The front end's sweep scaled by 1/64 (exact: the map, its edges and the ring order stay
    // the same), so every point is nearer than the azimuth search's 3 m: no prior. The pose
    // still sees the scene's points through the index map.
    let near: Vec<[f32; 4]> = scene
        .points
        .iter()
        .map(|p| [p[0] / 64.0, p[1] / 64.0, p[2] / 64.0, p[3]])
        .collect();
    let geometry = Config::KITTI_GEOMETRY;
    assert!(!geometry.prior.dense_when_weak);
    let (result, _) = register_with(&scene, gt, geometry, &near);
    assert_eq!(result.err(), Some(RegisterError::NoPrior));
    // With dense matching allowed, the frame is the paper's pipeline: the oracle's partners
    // over the whole image, and the true pose.
    let mut dense = geometry;
    dense.prior.dense_when_weak = true;
    let (result, _) = register_with(&scene, gt, dense, &near);
    let r = result.expect("dense matching registers the oracle frame");
    assert!(r.prior.is_none(), "{:?}", r.prior);
    assert!(r.ransac.is_some());
    let (rot, trans) = (geodesic_deg(&gt, &r.pose), rte(&gt, &r.pose));
    assert!(
        rot < ROT_TOL_DEG && trans < TRANS_TOL_M,
        "pose off the truth by {rot:.3} deg, {trans:.3} m"
    );
}

#[test]
fn a_whole_frame_registers_to_the_true_extrinsic() {
    let scene = scene();
    assert!(
        scene.points.len() > 100_000,
        "{} points",
        scene.points.len()
    );
    let gt = truth();
    let (result, calls) = register(&scene, gt);
    assert_eq!(calls, 1, "the network runs once per frame");
    let r = result.expect("the oracle frame registers");
    // The front end saw the sensor as built: every ring from the ring field, a full map, both
    // edge sets filled.
    assert_eq!(r.front.laser_ids.rings, RINGS);
    let fill = r.front.projection.filled as f64 / (64.0 * 1024.0);
    assert!(fill > 0.9, "map fill {fill}");
    assert!(r.front.edges_r.selected > 1000, "{:?}", r.front.edges_r);
    assert!(r.front.edges_c.selected > 1000, "{:?}", r.front.edges_c);
    let ransac = r.ransac.expect("a pose from matching");
    assert!(
        r.correspondences >= 100,
        "{} correspondences",
        r.correspondences
    );
    assert!(
        ransac.inliers * 2 >= r.correspondences,
        "{} inliers of {}",
        ransac.inliers,
        r.correspondences
    );
    let (rot, trans) = (geodesic_deg(&gt, &r.pose), rte(&gt, &r.pose));
    println!(
        "{} matches, {} correspondences, {} inliers, rms {:.2} px: {rot:.3} deg, {trans:.3} m",
        r.matches, r.correspondences, ransac.inliers, ransac.rms_px
    );
    assert!(
        rot < ROT_TOL_DEG && trans < TRANS_TOL_M,
        "pose off the truth by {rot:.3} deg, {trans:.3} m"
    );
}

#[test]
fn features_from_a_wrong_extrinsic_do_not_land_on_the_truth() {
    let scene = scene();
    let gt = truth();
    // The oracle believes the camera is turned 4 deg further and 0.4 m to the side.
    let wrong = Pose::new(
        Rotation3::from_axis_angle(&Vector3::y_axis(), 4f64.to_radians()) * gt.rotation,
        gt.translation + Vector3::new(0.4, 0.0, 0.0),
    );
    let (result, _) = register(&scene, wrong);
    let r = result.expect("the wrong oracle's frame registers too");
    let (rot, trans) = (geodesic_deg(&gt, &r.pose), rte(&gt, &r.pose));
    let followed = geodesic_deg(&wrong, &r.pose);
    println!(
        "wrong oracle: {rot:.3} deg, {trans:.3} m from the truth, {followed:.3} deg from its pose"
    );
    assert!(
        rot > 2.0 && trans > 0.2,
        "a wrong oracle still gave the truth ({rot:.3} deg, {trans:.3} m)"
    );
    assert!(
        followed < 1.0,
        "the pose did not follow the features ({followed:.3} deg)"
    );
}
