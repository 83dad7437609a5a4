//! From 2D-2D matches to 3D-2D correspondences (paper section 3.5).
//!
//! A match pairs reflectance edge pixel `r` with camera edge pixel `c`. The reflectance pixel
//! becomes its 3D point through the index map (the nearest point that landed in that pixel,
//! paper section 3.1); the camera pixel, in crop coordinates, becomes the full-resolution pixel
//! `(2 (u + x0) + 0.5, 2 (v + y0) + 0.5)` (the centre of the 2 x 2 block the x0.5 resize
//! averaged), to be used with the original intrinsics.
//!
//! A reflectance edge pixel with no point cannot occur when the edges were extracted with the
//! index map as the validity mask (the pipeline does that); should one appear anyway (a caller's
//! own edge set), or should its point be non-finite or out of range, the match is dropped, never
//! guessed.

use crate::frontend::{CameraCrop, EdgePixel, IndexMap};
use crate::matching::Match;
use crate::Correspondence;

/// The sources of a correspondence set.
#[derive(Debug, Clone, Copy)]
pub struct MatchSources<'a> {
    /// Reflectance edge pixels `O_r` (map coordinates).
    pub edges_r: &'a [EdgePixel],
    /// Camera edge pixels `O_c` (crop coordinates).
    pub edges_c: &'a [EdgePixel],
    /// Index map, `H x W`, `u32::MAX` where empty.
    pub index: &'a [u32],
    /// Map width `W`.
    pub map_width: usize,
    /// The sweep the index map points into: `[x, y, z, reflectance]`, metres.
    pub points: &'a [[f32; 4]],
    /// The camera crop, to return to full-resolution pixels.
    pub crop: CameraCrop,
}

/// Writes one correspondence per usable match into `out` and the index of its match into
/// `origin`; returns how many were written (at most `min(out.len(), origin.len())`).
pub fn build_correspondences(
    src: &MatchSources<'_>,
    matches: &[Match],
    out: &mut [Correspondence],
    origin: &mut [u32],
) -> usize {
    let mut n = 0;
    for (mi, m) in matches.iter().enumerate() {
        if n >= out.len() || n >= origin.len() {
            break;
        }
        let Some(c) = correspondence(src, m) else {
            continue;
        };
        out[n] = c;
        origin[n] = mi as u32;
        n += 1;
    }
    n
}

fn correspondence(src: &MatchSources<'_>, m: &Match) -> Option<Correspondence> {
    let er = src.edges_r.get(m.r as usize)?;
    let ec = src.edges_c.get(m.c as usize)?;
    let pixel = usize::from(er.v)
        .checked_mul(src.map_width)?
        .checked_add(usize::from(er.u))?;
    let point_index = *src.index.get(pixel)?;
    if point_index == IndexMap::EMPTY {
        return None;
    }
    let p = src.points.get(point_index as usize)?;
    let c = Correspondence::new(
        [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])],
        src.crop.to_full([f64::from(ec.u), f64::from(ec.v)]),
    );
    c.is_finite().then_some(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_become_points_and_full_resolution_pixels() {
        // A 2 x 3 map: pixel (row 1, col 2) holds point 1, (0, 0) holds point 0, the rest empty.
        let e = IndexMap::EMPTY;
        let index = [0, e, e, e, e, 1];
        let points = [[1.0, 2.0, 3.0, 0.5], [4.0, 5.0, f32::NAN, 0.1]];
        let edges_r = [
            EdgePixel {
                u: 0,
                v: 0,
                response: 60.0,
            },
            EdgePixel {
                u: 1,
                v: 0,
                response: 60.0,
            },
            EdgePixel {
                u: 2,
                v: 1,
                response: -70.0,
            },
        ];
        let edges_c = [EdgePixel {
            u: 10,
            v: 20,
            response: 90.0,
        }];
        let crop = CameraCrop {
            x0: 55,
            y0: 13,
            width: 512,
            height: 160,
        };
        let src = MatchSources {
            edges_r: &edges_r,
            edges_c: &edges_c,
            index: &index,
            map_width: 3,
            points: &points,
            crop,
        };
        let m = |r, c| Match { r, c, score: 0.5 };
        // r = 0: point 0. r = 1: empty pixel, dropped. r = 2: non-finite point, dropped.
        // r = 7: out of range, dropped. c = 3: out of range, dropped.
        let matches = [m(0, 0), m(1, 0), m(2, 0), m(7, 0), m(0, 3)];
        let mut out = [Correspondence::default(); 5];
        let mut origin = [0u32; 5];
        let n = build_correspondences(&src, &matches, &mut out, &mut origin);
        assert_eq!(n, 1);
        assert_eq!(out[0].point, [1.0, 2.0, 3.0]);
        // (2 (10 + 55) + 0.5, 2 (20 + 13) + 0.5)
        assert_eq!(out[0].pixel, [130.5, 66.5]);
        assert_eq!(origin[0], 0);
        // A short output buffer stops early without panicking.
        let n = build_correspondences(&src, &matches, &mut out[..0], &mut origin);
        assert_eq!(n, 0);
    }
}
