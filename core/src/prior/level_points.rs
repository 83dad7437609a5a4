//! The LiDAR edge pixels' points packed by map column, for the azimuth search's level probes.
//!
//! A level probe (pitch and roll 0, at the sensor's origin) sees only the map columns around
//! its azimuth ([`super::search`]). Scanning every edge pixel to test its column, then fetching
//! its point through the index map and testing its range, cost most of the search (about 17 of
//! the azimuth stage's 116 M instructions went to the column test alone on the firmware's
//! `worst-prior` scenario). Here the points at [`MIN_RANGE_M`] or beyond are copied once per
//! frame, in column order, with the index of where each column's points start, so that a probe
//! reads only its columns' points, contiguous. A probe applies a level rotation at the origin
//! by its four nonzero products ([`LevelRows`]), in `f32` (the sweep's precision; session 12:
//! `f64` before, the same cell for all but a point a rounding step from a cell's edge), and
//! sums in column order (not the edge buffer's).

use super::edge_points::{EdgePoints, MIN_RANGE_M};
use super::field::EdgeField;
use crate::floor::floor_f32;
use crate::frontend::AzimuthWindow;
use crate::{Intrinsics, Pose};

/// `f32` of the packed points for at most `max_edges` edge pixels (`x, y, z` each, metres).
pub const fn xyz_len(max_edges: usize) -> usize {
    3 * max_edges
}

/// `u32` of the column index of a map `map_width` columns wide (one start per column and the
/// end).
pub const fn column_index_len(map_width: usize) -> usize {
    map_width + 1
}

/// The points behind the LiDAR edge pixels at [`MIN_RANGE_M`] or beyond, in map column order.
#[derive(Debug, Clone, Copy)]
pub struct LevelPoints<'a> {
    /// `x, y, z` per point, metres (the sweep's `f32`).
    xyz: &'a [f32],
    /// Point index where each column starts; `starts[map_width]` is the number of points.
    starts: &'a [u32],
    map_width: usize,
}

impl<'a> LevelPoints<'a> {
    /// Packs `points` into `xyz` ([`xyz_len`] of the edge pixels) and `starts`
    /// ([`column_index_len`] of the map width) by a counting sort on the column. `None` when
    /// either buffer is too short.
    pub fn pack(
        points: &EdgePoints<'_>,
        xyz: &'a mut [f32],
        starts: &'a mut [u32],
    ) -> Option<Self> {
        let w = points.map_width;
        let starts = starts.get_mut(..column_index_len(w))?;
        let xyz = xyz.get_mut(..xyz_len(points.edges.len()))?;
        starts.fill(0);
        let far = |i: usize| {
            points
                .point(i)
                .filter(|x| x.norm_squared() >= MIN_RANGE_M * MIN_RANGE_M)
        };
        for (i, e) in points.edges.iter().enumerate() {
            if usize::from(e.u) < w && far(i).is_some() {
                starts[usize::from(e.u) + 1] += 1;
            }
        }
        for c in 0..w {
            starts[c + 1] += starts[c];
        }
        // `starts[c]` is the next free slot of column `c` while filling, so afterwards it is
        // the start of column `c + 1`; shifted back below.
        for (i, e) in points.edges.iter().enumerate() {
            let c = usize::from(e.u);
            let Some(x) = far(i).filter(|_| c < w) else {
                continue;
            };
            let at = starts[c] as usize * 3;
            // Exact: the point was an `f32` in the sweep.
            xyz[at..at + 3].copy_from_slice(&[x.x as f32, x.y as f32, x.z as f32]);
            starts[c] += 1;
        }
        for c in (1..=w).rev() {
            starts[c] = starts[c - 1];
        }
        starts[0] = 0;
        Some(Self {
            xyz,
            starts,
            map_width: w,
        })
    }

    /// Points packed.
    pub fn len(&self) -> usize {
        self.starts.last().map_or(0, |&n| n as usize)
    }

    /// Whether no point was packed.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The packed points of the columns `[from, to)` (clamped to the map).
    fn columns(&self, from: usize, to: usize) -> &[f32] {
        let (from, to) = (from.min(self.map_width), to.min(self.map_width));
        if from >= to {
            return &[];
        }
        let (a, b) = (self.starts[from] as usize, self.starts[to] as usize);
        &self.xyz[a * 3..b * 3]
    }

    /// `S(T)` over the points in the map columns `columns` (all when `None`) and the number in
    /// view: the search's [`super::search::edge_score`] for a pose whose view those columns
    /// hold.
    pub fn score(
        &self,
        pose: &Pose,
        k_crop: &Intrinsics,
        field: &EdgeField<'_>,
        columns: Option<&AzimuthWindow>,
    ) -> (f64, usize) {
        let w = self.map_width;
        if w == 0 {
            return (0.0, 0);
        }
        // Any window's fields (they are public): its start reduced to the map, at most the
        // whole map wide, wrapping round the seam as one or two runs.
        let (a, b) = match columns {
            None => ((0, w), (0, 0)),
            Some(c) => {
                let (s, width) = (c.start % w, c.width.min(w));
                if s + width <= w {
                    ((s, s + width), (0, 0))
                } else {
                    ((s, w), (0, s + width - w))
                }
            }
        };
        let (mut sum, mut n) = (0.0f64, 0usize);
        let level = LevelRows::of(pose);
        for run in [self.columns(a.0, a.1), self.columns(b.0, b.1)] {
            let (s, k) = match &level {
                Some(l) => score_run_level(run, l, k_crop, field),
                None => score_run(run, pose, k_crop, field),
            };
            sum += s;
            n += k;
        }
        if n == 0 {
            return (0.0, 0);
        }
        (sum / libm::sqrt(n as f64), n)
    }
}

/// The rows of a level rotation at the origin (`prior::level_rotation(psi, 0, 0)`, no
/// translation): `[m00 m01 0; 0 0 -1; m20 m21 0]`, so that the camera point is
/// `(m00 x + m01 y, -z, m20 x + m21 y)`, the same values the full product gives (its other
/// terms are exact zeros), in a third of the multiply-adds.
struct LevelRows([f64; 4]);

impl LevelRows {
    /// The pose these rows are the rotation of (no translation).
    fn pose(&self) -> Pose {
        let [m00, m01, m20, m21] = self.0;
        let m = nalgebra::Matrix3::new(m00, m01, 0.0, 0.0, 0.0, -1.0, m20, m21, 0.0);
        Pose::new(
            nalgebra::Rotation3::from_matrix_unchecked(m),
            nalgebra::Vector3::zeros(),
        )
    }

    /// `pose`'s rows when it has that shape exactly, else `None`.
    fn of(pose: &Pose) -> Option<Self> {
        let m = pose.rotation.matrix();
        let zeros = [m[(0, 2)], m[(1, 0)], m[(1, 1)], m[(2, 2)]];
        let level = zeros.iter().all(|&v| v == 0.0)
            && m[(1, 2)] == -1.0
            && pose.translation.iter().all(|&v| v == 0.0);
        level.then(|| Self([m[(0, 0)], m[(0, 1)], m[(2, 0)], m[(2, 1)]]))
    }
}

/// [`score_run`] for a [`LevelRows`] pose.
///
/// A block of points at a time: their field cells first, branch-free in `f32` (the divisions,
/// the view test and the floors vectorise, eight to a 256-bit vector; a point too near the
/// camera gets a NaN column, which the view test rejects; a point out of view gets
/// [`OUT_OF_VIEW`]), then the field and the sum (`f64`) in point order. The pixel is the
/// `f64` one rounded to `f32` precision (relative 6e-8: 4e-5 px across a 600 px crop), so a
/// point takes another cell than [`score_run`] would only within that of a cell's edge. On the
/// firmware's `worst-prior` the probes took 12.6 M instructions in `f64`, 8.6 M in `f32`;
/// the training drive (K = 4 and 10, with and without the view head's window) registers the
/// same cases with the same medians, and `calibrate`'s table is unchanged (docs/firmware.md,
/// session 12). A crop whose cells do not fit a `u32` takes [`score_run`].
fn score_run_level(
    xyz: &[f32],
    rows: &LevelRows,
    k: &Intrinsics,
    field: &EdgeField<'_>,
) -> (f64, usize) {
    const BLOCK: usize = 32;
    let [m00, m01, m20, m21] = rows.0;
    let (w, h) = field.size();
    // `floor_f32` holds below 2^22, and the cells must fit a `u32` below the sentinel.
    let small = (1..FLOOR_LIMIT).contains(&w) && (1..FLOOR_LIMIT).contains(&h);
    if !small || w.checked_mul(h).is_none_or(|n| n >= OUT_OF_VIEW as usize) {
        return score_run(xyz, &rows.pose(), k, field);
    }
    let (wf, hf) = (w as f32 - 0.5, h as f32 - 0.5);
    let (w32, h32) = (w as u32, h as u32);
    let (mut sum, mut n) = (0.0f64, 0usize);
    let mut cells = [OUT_OF_VIEW; BLOCK];
    let [m00, m01, m20, m21] = [m00 as f32, m01 as f32, m20 as f32, m21 as f32];
    let (fx, fy, cx, cy) = (k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32);
    let near = (MIN_RANGE_M * 0.5) as f32;
    // In view, `u + 0.5` is in `[0, w]` and `v + 0.5` in `[0, h]` (below 2^22, tested above):
    // `u + 0.5` rounds in `f32`, so just below `w - 0.5` it can reach `w` (at `w = 1`:
    // `0.49999997 + 0.5 = 1.0`) where the exact floor is `w - 1`; the clamps take that back,
    // so the cell is the one `at_inside` would take for this pixel and lies below `w h`.
    for block in xyz.chunks(3 * BLOCK) {
        let pts = block.chunks_exact(3);
        let m = pts.len();
        for (cell, p) in cells.iter_mut().zip(pts) {
            let (x, y, z) = (p[0], p[1], p[2]);
            let cz = m20 * x + m21 * y;
            let u = fx * (m00 * x + m01 * y) / cz + cx;
            let u = if cz <= near { f32::NAN } else { u };
            let v = fy * -z / cz + cy;
            // Written so that NaN fails it too.
            let inside = u >= -0.5 && v >= -0.5 && u < wf && v < hf;
            let col = floor_f32(u + 0.5).min(w32 - 1);
            let row = floor_f32(v + 0.5).min(h32 - 1);
            *cell = if inside {
                row.wrapping_mul(w32).wrapping_add(col)
            } else {
                OUT_OF_VIEW
            };
        }
        for &cell in &cells[..m] {
            if cell != OUT_OF_VIEW {
                sum += f64::from(field.at_cell(cell as usize));
                n += 1;
            }
        }
    }
    (sum, n)
}

/// The sides from which [`score_run_level`] takes [`score_run`]: `floor_f32`'s range, 2^22.
const FLOOR_LIMIT: usize = 1 << 22;

/// The cell of a point out of view in [`score_run_level`].
const OUT_OF_VIEW: u32 = u32::MAX;

/// The field summed over the points of `xyz` in view under `pose`, and their number.
fn score_run(xyz: &[f32], pose: &Pose, k: &Intrinsics, field: &EdgeField<'_>) -> (f64, usize) {
    let m = pose.rotation.matrix();
    let t = &pose.translation;
    let (w, h) = field.size();
    let (wf, hf) = (w as f64 - 0.5, h as f64 - 0.5);
    let (mut sum, mut n) = (0.0f64, 0usize);
    for p in xyz.chunks_exact(3) {
        let x = nalgebra::Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let c = m * x + t;
        if c.z <= MIN_RANGE_M * 0.5 {
            continue;
        }
        let u = k.fx * c.x / c.z + k.cx;
        let v = k.fy * c.y / c.z + k.cy;
        // Written so that NaN fails it too (`at_inside`'s promise).
        if !(u >= -0.5 && v >= -0.5 && u < wf && v < hf) {
            continue;
        }
        sum += f64::from(field.at_inside(u, v));
        n += 1;
    }
    (sum, n)
}

#[cfg(test)]
pub(crate) mod tests {
    extern crate std;
    use super::*;
    use crate::frontend::EdgePixel;
    use std::vec;
    use std::vec::Vec;

    /// A map 64 columns wide with edge pixels in every column, some points nearer than the
    /// least range, some pixels without a point.
    pub(crate) fn scene() -> (Vec<EdgePixel>, Vec<u32>, Vec<[f32; 4]>) {
        let w = 64;
        let mut edges = Vec::new();
        let mut index = vec![u32::MAX; 4 * w];
        let mut points = Vec::new();
        for k in 0..200usize {
            let (u, v) = ((k * 37) % w, (k * 11) % 4);
            if index[v * w + u] != u32::MAX {
                continue;
            }
            edges.push(EdgePixel {
                u: u as u16,
                v: v as u16,
                ..EdgePixel::ZERO
            });
            if k % 13 == 0 {
                continue; // no point behind this pixel
            }
            // Column u looks along azimuth (1 - 2 (u + 0.5) / w) pi.
            let a = (1.0 - 2.0 * (u as f64 + 0.5) / w as f64) * core::f64::consts::PI;
            let r = if k % 7 == 0 {
                2.0
            } else {
                5.0 + k as f64 * 0.1
            };
            index[v * w + u] = points.len() as u32;
            points.push([
                (r * a.cos()) as f32,
                (r * a.sin()) as f32,
                (v as f32 - 1.5) * 0.4,
                0.5,
            ]);
        }
        (edges, index, points)
    }

    #[test]
    fn only_a_level_pose_at_the_origin_takes_the_short_product() {
        let (s, c) = (libm::sin(0.7), libm::cos(0.7));
        let level = nalgebra::Matrix3::new(s, -c, 0.0, 0.0, 0.0, -1.0, c, s, 0.0);
        let pose = |m, t| Pose::new(nalgebra::Rotation3::from_matrix_unchecked(m), t);
        let zero = nalgebra::Vector3::zeros();
        let rows = LevelRows::of(&pose(level, zero)).unwrap();
        assert_eq!(rows.0, [s, -c, c, s]);
        let tilted = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), 0.01);
        assert!(LevelRows::of(&pose(tilted.matrix() * level, zero)).is_none());
        assert!(LevelRows::of(&pose(level, nalgebra::Vector3::new(0.0, 0.0, 0.5))).is_none());
    }

    /// The block form of the level probe against one point at a time in the same `f32`
    /// arithmetic: the same sum, bit for bit, and the same count, for points near, behind,
    /// beside and in front of the camera; and close to the general `f64` probe.
    #[test]
    fn the_block_level_probe_is_the_point_by_point_one() {
        let k = Intrinsics {
            fx: 300.0,
            fy: 300.0,
            cx: 256.0,
            cy: 80.0,
        };
        let mut buf = vec![0.0f32; 512 * 160];
        let edges: Vec<EdgePixel> = (0..400u16)
            .map(|i| EdgePixel {
                u: (i * 37) % 512,
                v: (i * 11) % 160,
                response: 1.0,
            })
            .collect();
        let field = EdgeField::build(&mut buf, 512, 160, &edges, 8.0).unwrap();
        let mut rng = crate::rng::SplitMix64::new(3);
        let xyz: Vec<f32> = (0..3 * 1001)
            .map(|_| rng.uniform(-40.0, 40.0) as f32)
            .collect();
        for psi in [-3.0, -1.0, 0.0, 0.4, 2.5] {
            let pose = Pose::new(
                crate::prior::level_rotation(psi, 0.0, 0.0),
                nalgebra::Vector3::zeros(),
            );
            let rows = LevelRows::of(&pose).unwrap();
            let [m00, m01, m20, m21] = rows.0.map(|v| v as f32);
            let (fx, fy, cx, cy) = (k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32);
            let (mut sum, mut n) = (0.0f64, 0usize);
            for p in xyz.chunks_exact(3) {
                let (x, y, z) = (p[0], p[1], p[2]);
                let cz = m20 * x + m21 * y;
                if cz <= (MIN_RANGE_M * 0.5) as f32 {
                    continue;
                }
                let u = fx * (m00 * x + m01 * y) / cz + cx;
                let v = fy * -z / cz + cy;
                if !(u >= -0.5 && v >= -0.5 && u < 511.5 && v < 159.5) {
                    continue;
                }
                // The block's arithmetic: the pixel's floors in `f32`, clamped to the crop.
                let (col, row) = (floor_f32(u + 0.5).min(511), floor_f32(v + 0.5).min(159));
                sum += f64::from(field.at_cell((row * 512 + col) as usize));
                n += 1;
            }
            let (s, m) = score_run_level(&xyz, &rows, &k, &field);
            assert!(n > 20, "{n}");
            assert_eq!((s.to_bits(), m), (sum.to_bits(), n), "psi {psi}");
            // Against the general `f64` probe: the same points in view but for a rounding
            // step at the crop's edge, the sum within what a few cells' differences make.
            let (s64, m64) = score_run(&xyz, &pose, &k, &field);
            assert!(m.abs_diff(m64) <= 2, "psi {psi}: {m} in view against {m64}");
            assert!(
                (s - s64).abs() <= 0.02 * s64.abs().max(1.0),
                "psi {psi}: {s} against {s64}"
            );
        }
    }

    /// A pixel just below `w - 0.5` whose `u + 0.5` rounds up to `w` in `f32` (a crop one
    /// pixel wide, `u = 0.49999997`) reads its own cell, not the next row's: the score of the
    /// general `f64` probe.
    #[test]
    fn a_pixel_rounding_up_to_the_width_keeps_its_cell() {
        let mut buf = vec![0.0f32; 2];
        let edges = [EdgePixel {
            u: 0,
            v: 0,
            response: 1.0,
        }];
        let field = EdgeField::build(&mut buf, 1, 2, &edges, 2.0).unwrap();
        let pose = Pose::new(
            crate::prior::level_rotation(0.0, 0.0, 0.0),
            nalgebra::Vector3::zeros(),
        );
        let rows = LevelRows::of(&pose).unwrap();
        let edge_u = 0.499_999_97f32;
        let k = Intrinsics {
            fx: 300.0,
            fy: 300.0,
            cx: f64::from(edge_u),
            cy: 0.0,
        };
        // On the optical axis: the pixel is `(cx, cy)` exactly, in both arithmetics.
        let axis = pose.rotation.inverse() * nalgebra::Vector3::z() * 10.0;
        let xyz = [axis.x as f32, axis.y as f32, axis.z as f32];
        assert_eq!(edge_u + 0.5, 1.0, "the case this test is about");
        let (s, n) = score_run_level(&xyz, &rows, &k, &field);
        let (s64, n64) = score_run(&xyz, &pose, &k, &field);
        assert_eq!((n, n64), (1, 1));
        assert_eq!(s, s64);
        assert_eq!(s, 1.0);
    }

    #[test]
    fn packing_keeps_every_far_point_once_in_column_order() {
        let (edges, index, points) = scene();
        let pts = EdgePoints {
            edges: &edges,
            index: &index,
            map_width: 64,
            points: &points,
        };
        let (mut xyz, mut starts) = (vec![0.0; xyz_len(edges.len())], vec![0; 65]);
        let packed = LevelPoints::pack(&pts, &mut xyz, &mut starts).unwrap();
        let far: Vec<(u16, [f32; 3])> = edges
            .iter()
            .enumerate()
            .filter_map(|(i, e)| {
                let x = pts.point(i)?;
                (x.norm_squared() >= MIN_RANGE_M * MIN_RANGE_M)
                    .then(|| (e.u, [x.x as f32, x.y as f32, x.z as f32]))
            })
            .collect();
        assert!(far.len() > 50 && far.len() < edges.len(), "{}", far.len());
        assert_eq!(packed.len(), far.len());
        for c in 0..64u16 {
            let mut want: Vec<[f32; 3]> = far
                .iter()
                .filter(|(u, _)| *u == c)
                .map(|(_, x)| *x)
                .collect();
            let mut got: Vec<[f32; 3]> = packed
                .columns(usize::from(c), usize::from(c) + 1)
                .chunks_exact(3)
                .map(|p| [p[0], p[1], p[2]])
                .collect();
            want.sort_by(|a, b| a.partial_cmp(b).unwrap());
            got.sort_by(|a, b| a.partial_cmp(b).unwrap());
            assert_eq!(got, want, "column {c}");
        }
        // Too short a buffer is refused, not overrun.
        let mut short = vec![0; 64];
        assert!(LevelPoints::pack(&pts, &mut xyz, &mut short).is_none());
        let mut few = vec![0.0; 3];
        assert!(LevelPoints::pack(&pts, &mut few, &mut starts).is_none());
    }
}
