//! A simulated spinning LiDAR: by default the Velodyne HDL-64E as KITTI recorded it; also a
//! VLP-16, an HDL-32E and an Ouster OS1-128 ([`LidarModel`]: their laser elevations and azimuth
//! steps, the rest of the model alike), with the intensity on another scale if asked.
//!
//! - 64 lasers in two blocks. The elevations are the median per-ring elevations measured on the
//!   real sweeps in `../shared/data/kitti` (points beyond 5 m, ring from point order): the upper
//!   block from +2.58 deg down to -7.73 deg in steps of about 1/3 deg, the lower from -8.35 deg down
//!   to -24.27 deg in steps of about 1/2 deg.
//! - Azimuth step [`LidarConfig::azimuth_step_deg`]: 0.1795 deg by default, the median spacing
//!   within a ring measured on the same real sweeps (about 2000 firings per ring and 115 k points
//!   per sweep). The sensor's data sheet quotes 0.08-0.09 deg, but KITTI's files hold about half
//!   that many points per ring, so the default follows the files.
//! - Range noise N(0, 2 cm) along the beam; no return beyond 120 m, from the sky, or
//!   from the ego vehicle's roof and mast (azimuth sectors per ring read off the real sweeps);
//!   random dropouts, more through foliage and at grazing incidence on dark surfaces.
//! - Intensity: `rho * (0.7 + 0.3 cos(theta))` (retroreflectors: `0.9 + 0.1 cos(theta)`), times
//!   `clamp(1 - (r - 20 m) / 40 m, 0, 1)` (the real sweeps' mean intensity holds to about 20 m and
//!   is near 0 beyond 60 m), plus N(0, 0.04), minus a floor of 0.08 (weak returns read 0: about
//!   18 % of KITTI's points), clamped to 0..1 and rounded to 2 decimals (KITTI's files hold about
//!   70 distinct values). Each laser has its own gain (0.86 .. 1.26) and offset (+-0.02), fixed
//!   for the sensor, which gives the horizontal bands of real reflectance maps.
//! - Car paint is glossy: a pulse returns with probability `0.15 + 0.85 cos^6(theta)`, so parked
//!   cars are mostly holes with returns where the beam meets the body head-on, as in KITTI.
//! - Glass: 75 % of pulses come back from the space behind (a room: up to 4 m deeper; a car's
//!   cabin: up to 1 m), dim; the rest are lost.
//! - Order: ring by ring from the top beam; within a ring, the azimuth `a = -atan2(y, -x)` rises
//!   from -pi (straight ahead, then turning left) to +pi, as in KITTI, so the core's point-order
//!   laser-id recovery finds the rings.

use super::geom::{dot, V3};
use super::scene::Scene;
use super::texture::{gauss, hash, unit};
use rayon::prelude::*;

/// Measured elevations of KITTI's 64 lasers, degrees, top first (module doc).
pub const KITTI_ELEVATIONS_DEG: [f32; 64] = [
    2.583, 2.234, 2.006, 1.549, 1.304, 0.892, 0.633, 0.248, -0.099, -0.5, -0.79, -1.128, -1.499,
    -1.837, -2.159, -2.511, -2.808, -3.195, -3.458, -3.835, -4.127, -4.476, -4.79, -5.112, -5.495,
    -5.817, -6.117, -6.394, -6.771, -7.138, -7.361, -7.734, -8.353, -8.873, -9.342, -9.738,
    -10.202, -10.804, -11.298, -11.717, -12.171, -12.594, -13.119, -13.64, -14.209, -14.649,
    -15.146, -15.506, -16.125, -16.65, -17.219, -17.679, -18.181, -18.585, -19.082, -19.655,
    -20.197, -20.817, -21.347, -21.762, -22.209, -22.853, -23.694, -24.268,
];

/// Velodyne VLP-16: 16 lasers from +15 to -15 deg in 2-degree steps (data sheet), top first.
pub const VLP16_ELEVATIONS_DEG: [f32; 16] = [
    15.0, 13.0, 11.0, 9.0, 7.0, 5.0, 3.0, 1.0, -1.0, -3.0, -5.0, -7.0, -9.0, -11.0, -13.0, -15.0,
];

/// Velodyne HDL-32E: 32 lasers from +10.67 to -30.67 deg in steps of 4/3 deg (data sheet).
pub const HDL32_ELEVATIONS_DEG: [f32; 32] = {
    let mut e = [0.0f32; 32];
    let mut i = 0;
    while i < 32 {
        e[i] = 10.67 - 1.333_333 * i as f32;
        i += 1;
    }
    e
};

/// Ouster OS1-128 (uniform beam spacing): 128 beams over +22.5 .. -22.5 deg (data sheet).
pub const OS128_ELEVATIONS_DEG: [f32; 128] = {
    let mut e = [0.0f32; 128];
    let mut i = 0;
    while i < 128 {
        e[i] = 22.5 - 45.0 * i as f32 / 127.0;
        i += 1;
    }
    e
};

/// Which spinning LiDAR is simulated: its laser elevations and azimuth step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LidarModel {
    /// Velodyne HDL-64E, as KITTI's files show it ([`KITTI_ELEVATIONS_DEG`], 0.1795 deg).
    #[default]
    Hdl64,
    /// Velodyne VLP-16 at 10 Hz: 16 lasers, 0.2 deg.
    Vlp16,
    /// Velodyne HDL-32E at 10 Hz: 32 lasers, 0.16 deg.
    Hdl32,
    /// Ouster OS1-128 in its 1024 x 10 mode: 128 beams, 360 / 1024 deg.
    Os128,
}

impl LidarModel {
    /// The laser elevations, degrees, top first: ring `i` is `elevations()[i]`.
    pub fn elevations(self) -> &'static [f32] {
        match self {
            Self::Hdl64 => &KITTI_ELEVATIONS_DEG,
            Self::Vlp16 => &VLP16_ELEVATIONS_DEG,
            Self::Hdl32 => &HDL32_ELEVATIONS_DEG,
            Self::Os128 => &OS128_ELEVATIONS_DEG,
        }
    }

    /// Azimuth step between firings, degrees.
    pub fn azimuth_step_deg(self) -> f32 {
        match self {
            Self::Hdl64 => 0.1795,
            Self::Vlp16 => 0.2,
            Self::Hdl32 => 0.16,
            Self::Os128 => 360.0 / 1024.0,
        }
    }

    /// The model's name, as `eepnet synth --lidar` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Hdl64 => "hdl64",
            Self::Vlp16 => "vlp16",
            Self::Hdl32 => "hdl32",
            Self::Os128 => "os128",
        }
    }
}

/// LiDAR settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarConfig {
    /// The sensor: its laser elevations (the ring count) and its usual azimuth step.
    pub model: LidarModel,
    /// Intensity written per unit of the 0..1 scale: 1 as KITTI's files; 255 as most
    /// Velodyne, Hesai and Ouster drivers' 8-bit intensity (written rounded to integers).
    pub intensity_scale: f32,
    /// Azimuth step between firings, degrees.
    pub azimuth_step_deg: f32,
    /// Range noise standard deviation, metres.
    pub range_sigma_m: f32,
    /// Largest range with a return, metres.
    pub max_range_m: f32,
    /// Smallest range with a return, metres.
    pub min_range_m: f32,
    /// Share of pulses lost at random.
    pub dropout: f32,
    /// Intensity noise standard deviation (0..1 scale).
    pub intensity_sigma: f32,
    /// Intensity subtracted before clamping at 0 (weak returns read 0, as in KITTI).
    pub intensity_floor: f32,
    /// Share of pulses into glass that return from behind it (0.5 .. 4.5 m deeper, dim).
    pub glass_interior: f32,
}

impl LidarConfig {
    /// KITTI's HDL-64E as its files show it (module doc).
    pub const KITTI: Self = Self {
        model: LidarModel::Hdl64,
        intensity_scale: 1.0,
        azimuth_step_deg: 0.1795,
        range_sigma_m: 0.02,
        max_range_m: 120.0,
        min_range_m: 1.5,
        dropout: 0.01,
        intensity_sigma: 0.04,
        intensity_floor: 0.08,
        glass_interior: 0.75,
    };

    /// [`LidarConfig::KITTI`]'s noise and returns with `model`'s lasers and azimuth step.
    pub fn of(model: LidarModel) -> Self {
        Self {
            model,
            azimuth_step_deg: model.azimuth_step_deg(),
            ..Self::KITTI
        }
    }
}

/// One simulated sweep.
#[derive(Debug, Clone, Default)]
pub struct Sweep {
    /// `[x, y, z, intensity]`, LiDAR frame, metres and 0..1 (times
    /// [`LidarConfig::intensity_scale`]), KITTI order.
    pub points: Vec<[f32; 4]>,
    /// Laser (ring) of each point, 0 = top beam.
    pub rings: Vec<u16>,
}

/// Whether the ego vehicle hides the beam of ring elevation `elev_deg` at KITTI azimuth `a`
/// (radians; 0 = straight back, +-pi = ahead, +pi/2 = right). Sectors read off the real sweeps.
fn ego_occluded(elev_deg: f32, a: f32) -> bool {
    let a_deg = a.to_degrees();
    // The roof behind the sensor: wider for lower beams.
    if elev_deg < -13.0 {
        let w = 3.0 + (-13.0 - elev_deg) * 2.2;
        if a_deg.abs() < w && (elev_deg < -18.0 || a_deg.abs() > w - 4.0 || elev_deg < -15.0) {
            return true;
        }
    }
    // A mast on the right rear.
    if elev_deg < -15.3 && (100.0..116.0).contains(&a_deg) {
        return true;
    }
    // The bonnet ahead.
    elev_deg < -20.5 && a_deg.abs() > 165.0
}

/// Casts one sweep of `scene` from its sensor pose.
pub fn sweep(scene: &Scene, cfg: &LidarConfig, key: u64) -> Sweep {
    let n = (360.0 / cfg.azimuth_step_deg).floor() as usize;
    let step = std::f32::consts::TAU / n as f32;
    let [sx, sy, yaw] = scene.sensor;
    let (cy, sn) = (yaw.cos(), yaw.sin());
    let elevations = cfg.model.elevations();
    let rings: Vec<Vec<[f32; 4]>> = (0..elevations.len())
        .into_par_iter()
        .map(|ring| {
            let elev = elevations[ring];
            let (ce, se) = (elev.to_radians().cos(), elev.to_radians().sin());
            let offset = unit(hash(key ^ 0xA11, ring as u64)) * step;
            // Each laser has its own intensity calibration (horizontal bands in real maps).
            let gain = 0.86 + 0.4 * unit(hash(0x1A5E, ring as u64));
            let bias = 0.04 * (unit(hash(0x1A5F, ring as u64)) - 0.5);
            let mut out = Vec::with_capacity(n);
            for k in 0..n {
                let a = -std::f32::consts::PI + (k as f32 + 0.02) * step + 0.96 * offset;
                if ego_occluded(elev, a) {
                    continue;
                }
                let h = hash(key, ((ring as u64) << 20) | k as u64);
                if unit(h) < cfg.dropout {
                    continue;
                }
                // LiDAR frame direction with -atan2(y, -x) = a.
                let d_l = [-a.cos() * ce, -a.sin() * ce, se];
                let d_w = [cy * d_l[0] - sn * d_l[1], sn * d_l[0] + cy * d_l[1], d_l[2]];
                let o = [sx, sy, 0.0];
                let Some(hit) = scene.grid.trace(o, d_w, 0.05, cfg.max_range_m) else {
                    continue;
                };
                if hit.t < cfg.min_range_m {
                    continue;
                }
                let p = [
                    o[0] + hit.t * d_w[0],
                    o[1] + hit.t * d_w[1],
                    o[2] + hit.t * d_w[2],
                ];
                let m = scene.sample(&hit, p);
                let h2 = hash(h, 77);
                let (mut t, mut nir, mut retro) = (hit.t, m.nir, m.retro);
                let cos_i = (-dot(hit.n, d_w)).clamp(0.0, 1.0);
                if m.glass {
                    // Most pulses through a window come back from the room behind it.
                    if unit(h2) > cfg.glass_interior {
                        continue;
                    }
                    t += m.behind_m * (0.1 + 0.9 * unit(hash(h, 81)));
                    nir = 0.05 + 0.3 * unit(hash(h, 82) >> 3);
                    retro = false;
                } else {
                    if m.porous > 0.0 && unit(h2) < m.porous {
                        continue;
                    }
                    // Car paint is a mirror for the laser except head-on (real sweeps show
                    // parked cars as holes with a few returns).
                    if m.glossy && unit(hash(h, 83)) > 0.15 + 0.85 * cos_i.powi(6) {
                        continue;
                    }
                    // Grazing returns from dark surfaces are often lost.
                    if cos_i < 0.15 && m.nir < 0.2 && unit(hash(h, 78)) < 0.5 {
                        continue;
                    }
                }
                if t > cfg.max_range_m {
                    continue;
                }
                let shape = if retro {
                    0.9 + 0.1 * cos_i
                } else {
                    0.7 + 0.3 * cos_i
                };
                // Intensity holds to about 20 m and is gone by about 60 m (real sweeps).
                let fall = (1.0 - (t - 20.0) / 40.0).clamp(0.0, 1.0);
                let fall = if retro { fall.max(0.5) } else { fall };
                let raw =
                    gain * nir * shape * fall + bias + cfg.intensity_sigma * gauss(hash(h, 79))
                        - cfg.intensity_floor;
                let intensity = quantise(raw.clamp(0.0, 1.0), cfg.intensity_scale);
                let r = t + cfg.range_sigma_m * gauss(hash(h, 80));
                out.push([d_l[0] * r, d_l[1] * r, d_l[2] * r, intensity]);
            }
            out
        })
        .collect();
    let mut s = Sweep::default();
    for (ring, pts) in rings.into_iter().enumerate() {
        s.rings.extend(std::iter::repeat_n(ring as u16, pts.len()));
        s.points.extend(pts);
    }
    s
}

/// `v` (0..1) on the `scale`: KITTI's 2 decimals at scale 1, whole numbers at 255 (and any
/// scale above 1).
fn quantise(v: f32, scale: f32) -> f32 {
    if scale > 1.0 {
        (v * scale).round()
    } else {
        (v * scale * 100.0).round() / 100.0
    }
}

/// A point's direction `d` (unit, LiDAR frame) in KITTI azimuth (radians).
pub fn kitti_azimuth(d: V3) -> f32 {
    -d[1].atan2(-d[0])
}
