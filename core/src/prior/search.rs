//! The azimuth search: the level camera's `psi` (and its pitch and roll inside the tolerance)
//! that lays the LiDAR edge pixels on the camera's edges.
//!
//! Score of a LiDAR -> camera pose `T` over the edge pixels' points `x_i` (crop pixels):
//!
//! ```text
//! S(T) = sum_{i in view} f(K_crop T x_i) / sqrt(n_view)        (f: the EdgeField, 0..1)
//! ```
//!
//! the mean field value times the square root of the number in view, so that a pose which sees
//! more edges with the same agreement scores higher, but not in proportion. Measured on
//! `kitti_raw` (`docs/prior.md`): this score finds `psi` (median error 0.4 deg from the view head's
//! window), but its count term also rewards a pitch that brings more road into view, so a tilt
//! search on it runs away (pitch 8 deg on a level rig). Subtracting the field's chance level
//! from each point (the standardised score `z`, [`EdgeField::moments`]) removes that bias but
//! loses `psi` (median error 26 deg), so `psi` is searched on `S` and the tilt on `z`. Even on
//! `z` the tilt runs away on a quarter of the KITTI cases (pitch 9 deg, `--tilt-tolerance
//! 10`; docs/prior.md): the directional Sobel edges of both sides are vertical edges (a
//! horizontal gradient), and a vertical edge moved up or down still lies on itself, so pitch is
//! barely seen. [`PriorConfig::LEVEL`] therefore assumes level (tilt tolerance 0) until the
//! front end gives edges that constrain pitch. Points nearer than [`MIN_RANGE_M`] are left
//! out: their pixel moves most with the lever arm the prior ignores.
//!
//! The search: `psi` over the range at `coarse_step` with the camera level (the whole circle at
//! `full_circle_step`, whose peaks are searched again at `coarse_step` between their
//! neighbours); the local maxima of that scan are the candidates, and the [`CANDIDATES`] best
//! are refined in `psi` (at the fine step over one coarse step each side). The best refined
//! one then has its pitch and roll searched inside the tolerance (coarse, then fine, on `z`)
//! and `psi` once more. The confidence is `1 - S_2 / S_1`: `S_1` the best refined level
//! score, `S_2` the best coarse score more than 10 degrees away from it over the range's
//! `context` (the whole view-head window, wider than the range searched) (0: two directions fit as well; near 1: one stands
//! out). [`AzimuthEstimate::standing`] is `z` at the level estimate; below
//! [`LEVEL_DOUBT_STANDING`] the estimate says the level prior is doubtful.

use nalgebra::{Rotation3, Vector3};

pub use super::edge_points::{EdgePoints, MIN_RANGE_M};
use super::field::EdgeField;
use super::level_points::LevelPoints;
use super::PriorConfig;
use crate::frontend::AzimuthWindow;
use crate::{Intrinsics, Pose};

/// Below this [`AzimuthEstimate::standing`] the level prior is doubtful: its best azimuth lays
/// the LiDAR edges on the camera's edges hardly better than chance, as when the camera is
/// pitched or rolled beyond what is searched, or the azimuth is wrong. Chosen on training and
/// synthetic data (K = 4 of `train/kitti_raw`, `kitti`, and the synthetic drives of
/// `tools/calibrate_vs_frames.sh`): it flags 66 % of the wrong azimuths on the training drive
/// and 24 % of the right ones, all right ones on a rig pitched 4 deg and rolled -2 deg, 46 % of
/// the wrong ones on a side camera, and 0-4 % of the right ones on `kitti` and a level
/// synthetic rig (docs/prior.md).
pub const LEVEL_DOUBT_STANDING: f64 = 1.0;
/// Coarse candidates refined.
pub const CANDIDATES: usize = 3;
/// Width of the sectors whose best coarse scores are the candidates, degrees.
const SECTOR_DEG: f64 = 10.0;
const SECTORS: usize = 36;

/// The LiDAR -> camera rotation of a camera looking along azimuth `psi` (radians, LiDAR frame,
/// counter-clockwise from +x), pitched by `pitch` (about the camera's x, positive: looking
/// down) and rolled by `roll` (about its z): `Rx(pitch) Rz(roll) R_level Rz(-psi)`.
pub fn level_rotation(psi: f64, pitch: f64, roll: f64) -> Rotation3<f64> {
    let level = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, -1.0, 0.0, //
        0.0, 0.0, -1.0, //
        1.0, 0.0, 0.0,
    ));
    let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), -psi);
    let tilt = Rotation3::from_axis_angle(&Vector3::x_axis(), pitch)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
    tilt * level * yaw
}

/// `S(T)` ([module docs](self)) and the number of points in view.
pub fn edge_score(
    points: &EdgePoints<'_>,
    pose: &Pose,
    k_crop: &Intrinsics,
    field: &EdgeField<'_>,
) -> (f64, usize) {
    let m = pose.rotation.matrix();
    let t = &pose.translation;
    let (w, h) = field.size();
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (_, x) in points.iter() {
        if x.norm_squared() < MIN_RANGE_M * MIN_RANGE_M {
            continue;
        }
        let c = m * x + t;
        if c.z <= MIN_RANGE_M * 0.5 {
            continue;
        }
        let u = k_crop.fx * c.x / c.z + k_crop.cx;
        let v = k_crop.fy * c.y / c.z + k_crop.cy;
        // Written so that NaN fails it too (`at_inside`'s promise).
        if !(u >= -0.5 && v >= -0.5 && u < w as f64 - 0.5 && v < h as f64 - 0.5) {
            continue;
        }
        sum += f64::from(field.at_inside(u, v));
        n += 1;
    }
    if n == 0 {
        return (0.0, 0);
    }
    (sum / libm::sqrt(n as f64), n)
}

/// The map columns a level camera (pitch and roll 0, at the sensor's origin) looking along
/// `psi` can see through a `w`-pixel-wide crop with intrinsics `k`, one column of margin each
/// side; `None` when the view is too wide to narrow (a half angle of 80 deg or more).
///
/// A point at azimuth `a` lands at `u = cx - fx tan(a - psi)`, so it is in view only for
/// `a - psi` in `[atan((cx - w + 0.5) / fx), atan((cx + 0.5) / fx)]`; its map column is
/// `floor((1 - a / pi) W / 2)` ([`crate::frontend::column_of`]).
fn level_view_columns(
    psi: f64,
    k: &Intrinsics,
    w: usize,
    map_width: usize,
) -> Option<AzimuthWindow> {
    let lo = libm::atan((k.cx - w as f64 + 0.5) / k.fx);
    let hi = libm::atan((k.cx + 0.5) / k.fx);
    let limit = 80f64.to_radians();
    if !(lo.is_finite() && hi.is_finite()) || lo < -limit || hi > limit || map_width == 0 {
        return None;
    }
    let mw = map_width as f64;
    // Columns fall as the azimuth grows: the view's first column is that of psi + hi.
    let col = |a: f64| libm::floor((1.0 - a / core::f64::consts::PI) * 0.5 * mw);
    let first = col(psi + hi) - 1.0;
    let width = col(psi + lo) - col(psi + hi) + 3.0;
    let start = first % mw;
    let start = if start < 0.0 { start + mw } else { start } as usize;
    AzimuthWindow::new(start, width.max(1.0) as usize, map_width).ok()
}

/// Where the search looks for `psi`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SearchRange {
    /// All 360 degrees.
    Full,
    /// `centre +- half_width`, radians.
    Around {
        /// Centre, radians.
        centre: f64,
        /// Half width, radians.
        half_width: f64,
        /// Half width of the span the confidence is judged over, radians (at least
        /// `half_width`; more: the coarse scan goes on to it for the confidence's `S_2` only,
        /// so that a lone peak in a narrow range is not called certain).
        context: f64,
    },
}

/// What the search found.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct AzimuthEstimate {
    /// The camera's azimuth, radians in `(-pi, pi]`.
    pub psi: f64,
    /// Pitch, radians.
    pub pitch: f64,
    /// Roll, radians.
    pub roll: f64,
    /// `S` at the estimate.
    pub score: f64,
    /// LiDAR edge pixels in view at the estimate.
    pub in_view: usize,
    /// The standardised score `z` at the level estimate: how many standard errors the field
    /// under the LiDAR edge pixels stands above the field's mean (chance is 0).
    pub standing: f64,
    /// `1 - S_2 / S_1`, 0..1 ([module docs](self)).
    pub confidence: f32,
    /// Whether the full circle was searched.
    pub full_circle: bool,
    /// The other refined candidates more than [`ALTERNATIVE_APART_DEG`] from `psi`, best
    /// score first: the azimuths that fit almost as well (level), for a caller that tests more
    /// than one hypothesis when the confidence is low.
    pub alternatives: [Option<AzimuthCandidate>; CANDIDATES - 1],
}

/// A refined azimuth candidate of the search (level).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct AzimuthCandidate {
    /// Azimuth, radians in `(-pi, pi]`.
    pub psi: f64,
    /// `S` there.
    pub score: f64,
}

/// Least distance of an [`AzimuthEstimate::alternatives`] entry from the estimate, degrees
/// (nearer ones are the same peak).
pub const ALTERNATIVE_APART_DEG: f64 = 1.0;

impl AzimuthEstimate {
    /// Whether the level prior is doubtful here ([`LEVEL_DOUBT_STANDING`]): the result should
    /// say so rather than hand out a confident prior.
    pub fn level_doubtful(&self) -> bool {
        // NaN (no score) is doubtful too.
        self.standing.is_nan() || self.standing < LEVEL_DOUBT_STANDING
    }

    /// The rotation of the estimate ([`level_rotation`]).
    pub fn rotation(&self) -> Rotation3<f64> {
        level_rotation(self.psi, self.pitch, self.roll)
    }
}

fn wrap(a: f64) -> f64 {
    let tau = core::f64::consts::TAU;
    let mut a = a % tau;
    if a <= -core::f64::consts::PI {
        a += tau;
    } else if a > core::f64::consts::PI {
        a -= tau;
    }
    a
}

/// One pose of the search and its score.
#[derive(Debug, Clone, Copy)]
struct Probe {
    angles: [f64; 3],
    score: f64,
    /// The standardised score `(sum_i f(u_i) - n mean f) / (std f sqrt n)`: how far the
    /// points in view stand above chance, with no reward for more of them in view (what the
    /// tilt search climbs).
    z: f64,
    in_view: usize,
}

struct Scorer<'s, 'a> {
    points: &'s EdgePoints<'a>,
    /// The same points packed by column, for the level probes.
    level: &'s LevelPoints<'a>,
    k: &'s Intrinsics,
    field: &'s EdgeField<'a>,
    min_points: usize,
    /// The field's mean and standard deviation ([`EdgeField::moments`]).
    chance: (f64, f64),
}

impl Scorer<'_, '_> {
    fn probe(&self, angles: [f64; 3]) -> Probe {
        let pose = Pose::new(
            level_rotation(angles[0], angles[1], angles[2]),
            Vector3::zeros(),
        );
        // A level probe sees only the columns around its azimuth: it reads only their packed
        // points (most of the circle is skipped, for a 70-degree crop).
        let (s, n) = if angles[1] == 0.0 && angles[2] == 0.0 {
            let columns = level_view_columns(
                angles[0],
                self.k,
                self.field.size().0,
                self.points.map_width,
            );
            self.level
                .score(&pose, self.k, self.field, columns.as_ref())
        } else {
            edge_score(self.points, &pose, self.k, self.field)
        };
        let enough = n >= self.min_points;
        let (mean, std) = self.chance;
        let z = if enough && std > 0.0 {
            (s - libm::sqrt(n as f64) * mean) / std
        } else {
            f64::NEG_INFINITY
        };
        Probe {
            angles,
            score: if enough { s } else { 0.0 },
            z,
            in_view: n,
        }
    }

    /// The best of `from`'s axis `axis` over `+- half` at `step` (radians), clamped to
    /// `+- limit` for the tilt axes: on the plain score for `psi` (axis 0), on the
    /// standardised one for the tilt axes.
    fn line(&self, from: Probe, axis: usize, half: f64, step: f64, limit: f64) -> Probe {
        let key = |p: &Probe| if axis == 0 { p.score } else { p.z };
        let mut best = from;
        let steps = libm::ceil(half / step) as i64;
        for k in -steps..=steps {
            if k == 0 {
                continue;
            }
            let mut a = from.angles;
            a[axis] += k as f64 * step;
            if axis > 0 && libm::fabs(a[axis]) > limit + 1e-12 {
                continue;
            }
            let p = self.probe(a);
            if key(&p) > key(&best) {
                best = p;
            }
        }
        best
    }

    /// `psi` refined from a coarse candidate, level.
    fn refine_azimuth(&self, start: Probe, cfg: &PriorConfig) -> Probe {
        let (coarse, fine) = steps(cfg);
        self.line(start, 0, coarse, fine, 0.0)
    }

    /// Pitch, then roll, inside the tolerance (on the standardised score), then `psi` again.
    fn refine_tilt(&self, start: Probe, cfg: &PriorConfig) -> Probe {
        let (coarse, fine) = steps(cfg);
        let pitch_lim = f64::from(cfg.tilt_tolerance_deg).to_radians();
        if pitch_lim <= 0.0 {
            return start;
        }
        let roll_lim = pitch_lim * 0.5;
        let mut p = self.line(start, 1, pitch_lim, coarse, pitch_lim);
        p = self.line(p, 1, coarse, fine, pitch_lim);
        p = self.line(p, 2, roll_lim, coarse, roll_lim);
        p = self.line(p, 2, coarse, fine, roll_lim);
        self.line(p, 0, coarse, fine, 0.0)
    }
}

/// The best level coarse score beyond the searched range but inside its `context`, more than
/// `far` from `psi` (0 when the context adds nothing).
fn context_second(
    scorer: &Scorer<'_, '_>,
    range: SearchRange,
    step: f64,
    psi: f64,
    far: f64,
) -> f64 {
    let SearchRange::Around {
        centre,
        half_width,
        context,
    } = range
    else {
        return 0.0;
    };
    let (hw, ctx) = (
        half_width.clamp(step, core::f64::consts::PI),
        context.min(core::f64::consts::PI),
    );
    let n = libm::ceil((ctx - hw).max(0.0) / step) as usize;
    let mut best = 0.0f64;
    for k in 1..=n {
        for side in [-1.0, 1.0] {
            let a = wrap(centre + side * (hw + k as f64 * step));
            if libm::fabs(wrap(a - psi)) > far {
                best = best.max(scorer.probe([a, 0.0, 0.0]).score);
            }
        }
    }
    best
}

/// The coarse and fine steps, radians.
fn steps(cfg: &PriorConfig) -> (f64, f64) {
    (
        f64::from(cfg.coarse_step_deg).to_radians(),
        f64::from(cfg.fine_step_deg).to_radians(),
    )
}

/// The [`CANDIDATES`] local maxima of the coarse scan with the best scores, best first.
#[derive(Default)]
struct Candidates {
    best: [Option<Probe>; CANDIDATES],
}

impl Candidates {
    /// Offers `mid` when it is a local maximum between `before` and `after` (a missing
    /// neighbour: the range ends there; a tie with the one before: not a new peak).
    fn offer_peak(&mut self, before: Option<&Probe>, mid: Option<&Probe>, after: Option<&Probe>) {
        let Some(mid) = mid else { return };
        let peak = mid.score > 0.0
            && before.is_none_or(|b| mid.score > b.score)
            && after.is_none_or(|a| mid.score >= a.score);
        if !peak {
            return;
        }
        let mut item = *mid;
        for slot in self.best.iter_mut() {
            match slot {
                Some(q) if q.score >= item.score => {}
                _ => match slot.replace(item) {
                    Some(q) => item = q,
                    None => break,
                },
            }
        }
    }
}

/// The azimuth (and tilt) of the level prior over `range` ([module docs](self)); `None` when
/// no direction sees `cfg.min_points` edge pixels.
pub fn search_azimuth(
    points: &EdgePoints<'_>,
    level: &LevelPoints<'_>,
    k_crop: &Intrinsics,
    field: &EdgeField<'_>,
    range: SearchRange,
    cfg: &PriorConfig,
) -> Option<AzimuthEstimate> {
    let scorer = Scorer {
        points,
        level,
        k: k_crop,
        field,
        min_points: cfg.min_points,
        chance: field.moments(),
    };
    let coarse = f64::from(cfg.coarse_step_deg).to_radians();
    let (start, span, full) = match range {
        SearchRange::Full => (-core::f64::consts::PI, core::f64::consts::TAU, true),
        SearchRange::Around {
            centre, half_width, ..
        } => {
            let hw = half_width.clamp(coarse, core::f64::consts::PI);
            (centre - hw, 2.0 * hw, hw >= core::f64::consts::PI)
        }
    };
    // The whole circle (however it was asked for) at its own step, never finer than coarse.
    let step = if full {
        f64::from(cfg.full_circle_step_deg).to_radians().max(coarse)
    } else {
        coarse
    };
    let n = (libm::ceil(span / step) as usize).max(1);
    let mut sectors = [None::<Probe>; SECTORS];
    let sector_of = |psi: f64| {
        let deg = wrap(psi).to_degrees() + 180.0;
        ((deg / SECTOR_DEG) as usize).min(SECTORS - 1)
    };
    let mut cands = Candidates::default();
    // The scan's local maxima, streamed: `prev` the two probes before, `first` the first two
    // (the full circle closes on them).
    let (mut prev, mut first) = ([None::<Probe>; 2], [None::<Probe>; 2]);
    for k in 0..n {
        let psi = wrap(start + k as f64 * step);
        let p = scorer.probe([psi, 0.0, 0.0]);
        let s = &mut sectors[sector_of(psi)];
        if p.score > 0.0 && s.is_none_or(|b| p.score > b.score) {
            *s = Some(p);
        }
        if let Some(slot) = first.get_mut(k) {
            *slot = Some(p);
        }
        if prev[0].is_some() {
            cands.offer_peak(prev[0].as_ref(), prev[1].as_ref(), Some(&p));
        }
        prev = [prev[1], Some(p)];
    }
    if full {
        // Around the seam: the last probe between its predecessor and the first; the first
        // between the last and the second.
        cands.offer_peak(prev[0].as_ref(), prev[1].as_ref(), first[0].as_ref());
        cands.offer_peak(prev[1].as_ref(), first[0].as_ref(), first[1].as_ref());
    } else {
        // An end of the range is a candidate when it beats its one neighbour.
        cands.offer_peak(None, first[0].as_ref(), first[1].as_ref());
        cands.offer_peak(prev[0].as_ref(), prev[1].as_ref(), None);
    }
    let mut refined = [None::<Probe>; CANDIDATES];
    for (slot, c) in refined.iter_mut().zip(cands.best.iter()) {
        // A scan coarser than the coarse step: a pass at the coarse step between the peak's
        // neighbours first.
        *slot = c
            .map(|c| {
                if step > coarse {
                    // Within the scan's neighbours (themselves probed already).
                    scorer.line(c, 0, step - coarse, coarse, 0.0)
                } else {
                    c
                }
            })
            .map(|c| scorer.refine_azimuth(c, cfg));
    }
    let best = refined
        .iter()
        .flatten()
        .copied()
        .max_by(|a, b| a.score.total_cmp(&b.score))?;
    if best.score <= 0.0 {
        return None;
    }
    let alternatives = alternatives_to(&refined, best.angles[0]);
    let (level_score, standing) = (best.score, best.z);
    let best = scorer.refine_tilt(best, cfg);
    let psi = wrap(best.angles[0]);
    let far = SECTOR_DEG.to_radians();
    let second = sectors
        .iter()
        .flatten()
        .filter(|p| libm::fabs(wrap(p.angles[0] - psi)) > far)
        .map(|p| p.score)
        .fold(0.0f64, f64::max)
        .max(context_second(&scorer, range, step, psi, far));
    Some(AzimuthEstimate {
        psi,
        pitch: best.angles[1],
        roll: best.angles[2],
        score: best.score,
        in_view: best.in_view,
        standing,
        // Against the level score: the sectors' maxima are level too.
        confidence: (1.0 - second / level_score).clamp(0.0, 1.0) as f32,
        full_circle: full,
        alternatives,
    })
}

/// The azimuth of `pose`'s optical axis in the LiDAR frame, radians (counter-clockwise from +x).
pub fn optical_azimuth(pose: &Pose) -> f64 {
    let axis = pose.rotation.inverse() * Vector3::z();
    libm::atan2(axis.y, axis.x)
}

/// The azimuth estimate a nominal extrinsic `pose` stands for (`PriorConfig::nominal`): `psi`
/// the azimuth of its optical axis, pitch and roll read from its axes (exact for a camera at
/// pitch or roll alone: `pitch = asin(-a_z)`, `a` the optical axis in the LiDAR frame; `roll =
/// asin(x_z)`, `x` the camera's x axis), the score, standing and points in view of `pose`'s own
/// rotation at the sensor's origin (as the search scores a probe), confidence 1 (the caller's
/// prior is not in doubt), no alternatives.
pub fn nominal_estimate(
    points: &EdgePoints<'_>,
    pose: &Pose,
    k_crop: &Intrinsics,
    field: &EdgeField<'_>,
) -> AzimuthEstimate {
    let rt = pose.rotation.inverse();
    let axis = rt * Vector3::z();
    let x = rt * Vector3::x();
    let psi = optical_azimuth(pose);
    let probe = Pose::new(pose.rotation, Vector3::zeros());
    let (score, in_view) = edge_score(points, &probe, k_crop, field);
    let (mean, std) = field.moments();
    let standing = if in_view > 0 && std > 0.0 {
        (score - libm::sqrt(in_view as f64) * mean) / std
    } else {
        f64::NAN
    };
    AzimuthEstimate {
        psi,
        pitch: libm::asin((-axis.z).clamp(-1.0, 1.0)),
        roll: libm::asin(x.z.clamp(-1.0, 1.0)),
        score,
        in_view,
        standing,
        confidence: 1.0,
        full_circle: false,
        alternatives: [None; CANDIDATES - 1],
    }
}

/// `nominal` turned about the LiDAR's z axis by `delta` (radians): the same camera looking
/// `delta` further counter-clockwise, its translation kept (`R Rz(-delta)`, `t`).
pub fn turned(nominal: &Pose, delta: f64) -> Pose {
    let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), -delta);
    Pose::new(nominal.rotation * yaw, nominal.translation)
}

/// The azimuth correction of a nominal extrinsic (`PriorConfig::nominal`): the turn `delta`
/// (radians, within `+- cfg.window_margin_deg`) of [`turned`] whose edge score `S` over the
/// posed points is best, coarse then fine as the level search; pitch, roll and translation stay
/// the nominal's. Returns `delta`.
pub fn nominal_turn(
    points: &EdgePoints<'_>,
    nominal: &Pose,
    k_crop: &Intrinsics,
    field: &EdgeField<'_>,
    cfg: &PriorConfig,
) -> f64 {
    let (coarse, fine) = steps(cfg);
    let half = f64::from(cfg.window_margin_deg).to_radians();
    let score = |d: f64| edge_score(points, &turned(nominal, d), k_crop, field).0;
    let best_on = |from: f64, half: f64, step: f64| {
        let n = libm::ceil(half / step) as i64;
        (-n..=n)
            .map(|k| from + k as f64 * step)
            .filter(|d| libm::fabs(*d) <= half + 1e-12)
            .map(|d| (d, score(d)))
            .fold(
                (from, f64::NEG_INFINITY),
                |b, x| if x.1 > b.1 { x } else { b },
            )
            .0
    };
    let d = best_on(0.0, half, coarse);
    best_on(d, coarse, fine).clamp(-half, half)
}

/// The refined candidates more than [`ALTERNATIVE_APART_DEG`] from `psi` and from each other,
/// best score first.
fn alternatives_to(
    refined: &[Option<Probe>; CANDIDATES],
    psi: f64,
) -> [Option<AzimuthCandidate>; CANDIDATES - 1] {
    let mut sorted = *refined;
    sorted.sort_unstable_by(|a, b| {
        let s = |p: &Option<Probe>| p.map_or(f64::NEG_INFINITY, |p| p.score);
        s(b).total_cmp(&s(a))
    });
    let apart = ALTERNATIVE_APART_DEG.to_radians();
    let mut out = [None; CANDIDATES - 1];
    let mut n = 0;
    for p in sorted.iter().flatten().filter(|p| p.score > 0.0) {
        let a = wrap(p.angles[0]);
        let near = |b: f64| libm::fabs(wrap(a - b)) <= apart;
        let taken = out[..n]
            .iter()
            .flatten()
            .any(|c: &AzimuthCandidate| near(c.psi));
        if near(psi) || taken || n == out.len() {
            continue;
        }
        out[n] = Some(AzimuthCandidate {
            psi: a,
            score: p.score,
        });
        n += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frontend::EdgePixel;

    #[test]
    fn level_rotation_looks_along_psi() {
        let r = level_rotation(0.0, 0.0, 0.0);
        // Forward (+x) is the optical axis, left (+y) is -x_cam, up (+z) is -y_cam.
        assert!((r * Vector3::x() - Vector3::z()).norm() < 1e-12);
        assert!((r * Vector3::y() + Vector3::x()).norm() < 1e-12);
        assert!((r * Vector3::z() + Vector3::y()).norm() < 1e-12);
        let psi = 1.0f64;
        let r = level_rotation(psi, 0.0, 0.0);
        let dir = Vector3::new(psi.cos(), psi.sin(), 0.0);
        assert!((r * dir - Vector3::z()).norm() < 1e-12);
        // Positive pitch looks down: a point below the horizon moves to the image centre.
        let r = level_rotation(0.0, 0.1, 0.0);
        let below = Vector3::new(1.0, 0.0, -(0.1f64).tan());
        let c = r * below;
        assert!(c.x.abs() < 1e-12 && c.y.abs() < 1e-9 && c.z > 0.0);
    }

    /// A scene that looks different in every direction (point heights vary with azimuth), the
    /// camera edges made by projecting it from a known azimuth: the full-circle search finds
    /// that azimuth, and a window around a wrong one does not pull it there.
    #[test]
    fn the_search_finds_the_azimuth_the_edges_were_made_from() {
        let n = 720;
        let mut points = [[0.0f32; 4]; 720];
        let mut edges = [EdgePixel {
            u: 0,
            v: 0,
            response: 1.0,
        }; 720];
        let mut index = [0u32; 720];
        for (k, p) in points.iter_mut().enumerate() {
            let az = (k as f64 * 0.5).to_radians();
            // Heights from a hash of k: no rotation of the scene looks like another.
            let z = (((k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 59) as f64) * 0.1 - 1.5;
            *p = [
                (20.0 * az.cos()) as f32,
                (20.0 * az.sin()) as f32,
                z as f32,
                0.5,
            ];
            // The map column of the point, as the projection puts it (one row, one point a
            // column).
            let col = crate::frontend::column_of(p[0], p[1], n);
            edges[k].u = col as u16;
            index[col] = k as u32;
        }
        let k_crop = Intrinsics::new(360.0, 360.0, 255.5, 79.5);
        let truth = 0.7f64;
        let rot = Pose::new(level_rotation(truth, 0.0, 0.0), Vector3::zeros());
        let mut cam = [EdgePixel {
            u: 0,
            v: 0,
            response: 1.0,
        }; 720];
        let mut nc = 0;
        for p in &points {
            let x = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let c = rot.transform(&x);
            if c.z <= 1.0 {
                continue;
            }
            if let Some([u, v]) = k_crop.project(&c) {
                if (0.0..511.5).contains(&u) && (0.0..159.5).contains(&v) {
                    cam[nc].u = (u + 0.5) as u16;
                    cam[nc].v = (v + 0.5) as u16;
                    nc += 1;
                }
            }
        }
        assert!(nc > 50, "{nc} camera edges");
        let mut buf = [0.0f32; 512 * 160];
        let field = EdgeField::build(&mut buf, 512, 160, &cam[..nc], 8.0).unwrap();
        let pts = EdgePoints {
            edges: &edges,
            index: &index,
            map_width: n,
            points: &points,
        };
        let (mut xyz, mut starts) = ([0.0f32; 3 * 720], [0u32; 721]);
        let level = LevelPoints::pack(&pts, &mut xyz, &mut starts).unwrap();
        let cfg = PriorConfig::LEVEL;
        let search = |range| search_azimuth(&pts, &level, &k_crop, &field, range, &cfg);
        let est = search(SearchRange::Full).unwrap();
        assert!(est.full_circle);
        assert!(
            libm::fabs(wrap(est.psi - truth)) < 0.2f64.to_radians(),
            "{est:?}"
        );
        // The runners-up are other directions that fit less well.
        for a in est.alternatives.iter().flatten() {
            assert!(libm::fabs(wrap(a.psi - est.psi)) > ALTERNATIVE_APART_DEG.to_radians());
            assert!(a.score > 0.0 && a.score <= est.score, "{est:?}");
        }
        // The true direction stands out, but not by much: on this clean scene the best other
        // direction scores about 90 % of it (confidence about 0.1; see the module docs).
        assert!(est.confidence > 0.05, "{est:?}");
        // Searching only around a direction 90 degrees off finds no azimuth near the truth.
        let off = SearchRange::Around {
            centre: truth + 1.6,
            half_width: 0.3,
            context: 0.3,
        };
        if let Some(e) = search(off) {
            assert!(libm::fabs(wrap(e.psi - truth)) > 1.0, "{e:?}");
        }
        // A range too narrow to hold a rival is certain on its own; judged over the whole
        // circle (`context`), the same peak is as confident as the full-circle search says.
        let narrow = |context| SearchRange::Around {
            centre: truth,
            half_width: 0.05,
            context,
        };
        // The true azimuth stands well above chance; the clean scene is not doubtful.
        assert!(
            est.standing > 3.0 * LEVEL_DOUBT_STANDING && !est.level_doubtful(),
            "{est:?}"
        );
        let lone = search(narrow(0.05)).unwrap();
        assert!(lone.confidence > 0.99, "{lone:?}");
        let judged = search(narrow(core::f64::consts::PI)).unwrap();
        assert!(
            (judged.confidence - est.confidence).abs() < 0.05,
            "{judged:?} against {est:?}"
        );
    }

    /// The columns a level probe scores hold every point it can see: for points all around
    /// the sensor and azimuths all around the circle, a point that projects into the crop
    /// under the level rotation lies in a column of `level_view_columns`.
    #[test]
    fn a_level_probe_skips_only_columns_it_cannot_see() {
        let k = Intrinsics::new(359.0, 359.0, 255.5, 79.5);
        let (w, h, mw) = (512usize, 160usize, 1024usize);
        let mut rng = crate::rng::SplitMix64::new(5);
        let (mut seen, mut skipped) = (0, 0);
        for _ in 0..200 {
            let psi = rng.uniform(-4.0, 4.0);
            let cols = level_view_columns(psi, &k, w, mw).unwrap();
            assert!(cols.width < mw / 3, "{cols:?}");
            let pose = Pose::new(level_rotation(psi, 0.0, 0.0), Vector3::zeros());
            for _ in 0..200 {
                let a = rng.uniform(-3.2, 3.2);
                let (r, z) = (rng.uniform(3.0, 80.0), rng.uniform(-3.0, 3.0));
                let x = Vector3::new(r * libm::cos(a), r * libm::sin(a), z);
                let col = crate::frontend::column_of(x.x as f32, x.y as f32, mw);
                let c = pose.transform(&x);
                let inside = c.z > 0.1
                    && k.project(&c).is_some_and(|[u, v]| {
                        u >= -0.5 && v >= -0.5 && u < w as f64 - 0.5 && v < h as f64 - 0.5
                    });
                if inside {
                    seen += 1;
                    assert!(cols.contains(col), "psi {psi} a {a} col {col} {cols:?}");
                } else if !cols.contains(col) {
                    skipped += 1;
                }
            }
        }
        assert!(
            seen > 1000 && skipped > 20_000,
            "{seen} seen, {skipped} skipped"
        );
    }

    /// The alternatives: the other refined candidates, best first, each more than
    /// [`ALTERNATIVE_APART_DEG`] from the estimate and from each other, none with no score.
    #[test]
    fn alternatives_are_the_other_peaks_best_first() {
        let probe = |deg: f64, score: f64| {
            Some(Probe {
                angles: [deg.to_radians(), 0.0, 0.0],
                score,
                z: 0.0,
                in_view: 100,
            })
        };
        let psi = |c: Option<AzimuthCandidate>| c.map(|c| (c.psi.to_degrees() * 10.0).round());
        // Sorted by score; the estimate itself is left out.
        let alt = alternatives_to(&[probe(10.0, 5.0), probe(20.0, 7.0), probe(0.0, 9.0)], 0.0);
        assert_eq!(alt.map(psi), [Some(200.0), Some(100.0)]);
        assert_eq!(alt[0].unwrap().score, 7.0);
        // Within a degree of the estimate: the same peak; two near each other: the better one.
        let alt = alternatives_to(&[probe(0.5, 8.0), probe(30.0, 6.0), probe(30.8, 6.5)], 0.0);
        assert_eq!(alt.map(psi), [Some(308.0), None]);
        // No score, or no candidate: none; across the seam at 180 deg the distance wraps.
        let half_turn = core::f64::consts::PI;
        let alt = alternatives_to(&[probe(-179.5, 4.0), probe(50.0, 0.0), None], half_turn);
        assert_eq!(alt, [None, None]);
    }

    /// A nominal extrinsic turned by `delta` looks `delta` further counter-clockwise, keeps its
    /// translation, and its estimate reads its pitch and roll back.
    #[test]
    fn a_turned_nominal_looks_further_round_and_keeps_its_tilt() {
        let (pitch, roll) = (0.03f64, -0.02f64);
        let nominal = Pose::new(
            level_rotation(0.4, pitch, 0.0),
            Vector3::new(0.1, -0.2, 0.3),
        );
        for delta in [-0.1f64, 0.0, 0.05] {
            let t = turned(&nominal, delta);
            let got = wrap(optical_azimuth(&t) - optical_azimuth(&nominal));
            assert!((got - delta).abs() < 1e-12, "{delta}: {got}");
            assert_eq!(t.translation, nominal.translation);
        }
        let edges = [EdgePixel::ZERO; 0];
        let pts = EdgePoints {
            edges: &edges,
            index: &[],
            map_width: 1,
            points: &[],
        };
        let mut buf = [0.0f32; 16 * 8];
        let field = EdgeField::build(&mut buf, 16, 8, &[], 2.0).unwrap();
        let k = Intrinsics::new(10.0, 10.0, 8.0, 4.0);
        for (p, r) in [(pitch, 0.0), (0.0, roll)] {
            let e = nominal_estimate(
                &pts,
                &Pose::new(level_rotation(0.4, p, r), Vector3::zeros()),
                &k,
                &field,
            );
            assert!(
                (e.psi - 0.4).abs() < 1e-9 && (e.pitch - p).abs() < 1e-9,
                "{e:?}"
            );
            assert!((e.roll - r).abs() < 1e-9 && e.confidence == 1.0, "{e:?}");
            assert_eq!(e.in_view, 0);
        }
    }

    #[test]
    fn wrap_stays_in_the_half_open_circle() {
        for a in [-7.0, -3.2, 0.0, 3.2, 7.0, core::f64::consts::PI] {
            let w = wrap(a);
            assert!(w > -core::f64::consts::PI - 1e-12 && w <= core::f64::consts::PI);
            assert!((w.cos() - a.cos()).abs() < 1e-9 && (w.sin() - a.sin()).abs() < 1e-9);
        }
    }

    #[test]
    fn a_packed_level_probe_scores_as_the_edge_pixels_do() {
        extern crate std;
        let (edges, index, points) = crate::prior::level_points::tests::scene();
        let pts = EdgePoints {
            edges: &edges,
            index: &index,
            map_width: 64,
            points: &points,
        };
        let (mut xyz, mut starts) = (
            std::vec![0.0; crate::prior::level_points::xyz_len(edges.len())],
            std::vec![0; 65],
        );
        let packed = LevelPoints::pack(&pts, &mut xyz, &mut starts).unwrap();
        let (w, h) = (64usize, 32usize);
        let values: std::vec::Vec<f32> = (0..w * h)
            .map(|i| ((i * 7919) % 101) as f32 / 100.0)
            .collect();
        let field = EdgeField::view(&values, w, h).unwrap();
        let k = Intrinsics {
            fx: 30.0,
            fy: 30.0,
            cx: 32.0,
            cy: 16.0,
        };
        let (mut seen, mut seen_tilted) = (0, 0);
        for step in 0..36 {
            let psi = (step as f64 * 10.0 - 180.0).to_radians();
            let pose = Pose::new(level_rotation(psi, 0.0, 0.0), Vector3::zeros());
            let (s0, n0) = edge_score(&pts, &pose, &k, &field);
            let (s1, n1) = packed.score(&pose, &k, &field, None);
            // The level probe projects in `f32`: a point a rounding step from a cell's edge
            // (or the crop's) may take the neighbouring cell, so close, not equal.
            assert!(n0.abs_diff(n1) <= 1, "psi {psi}: {n0} {n1}");
            assert!((s0 - s1).abs() <= 0.02 * s0.abs().max(1.0), "{s0} {s1}");
            // Only the columns the probe can see: the same points in view, the same score as
            // the whole map's level probe (up to the order of the sum).
            let cols = level_view_columns(psi, &k, w, 64).unwrap();
            let (s2, n2) = packed.score(&pose, &k, &field, Some(&cols));
            assert!(cols.width < 64);
            assert_eq!(n1, n2, "psi {psi}");
            assert!((s1 - s2).abs() <= 1e-12 * s1.abs().max(1.0), "{s1} {s2}");
            // A window whose (public) fields make no sense reads the whole map once.
            let odd = AzimuthWindow {
                start: usize::MAX,
                width: usize::MAX,
                map_width: 0,
            };
            let (s3, n3) = packed.score(&pose, &k, &field, Some(&odd));
            assert_eq!(n1, n3, "psi {psi}");
            assert!((s1 - s3).abs() <= 1e-12 * s1.abs().max(1.0), "{s1} {s3}");
            // A pose that is not level at the origin takes the full product: the same score
            // over the whole map.
            let tilted = Pose::new(
                level_rotation(psi, 0.05, -0.03),
                Vector3::new(0.1, 0.0, 0.2),
            );
            let (s4, n4) = edge_score(&pts, &tilted, &k, &field);
            let (s5, n5) = packed.score(&tilted, &k, &field, None);
            assert_eq!(n4, n5, "psi {psi}");
            assert!((s4 - s5).abs() <= 1e-12 * s4.abs().max(1.0), "{s4} {s5}");
            seen_tilted += n4;
            seen += n0;
        }
        assert!(seen > 0 && seen_tilted > 0);
    }
}
