//! The LiDAR edge pixels with the points behind them: what the azimuth search, the prior pose
//! and the edge score read.

use nalgebra::Vector3;

use crate::frontend::EdgePixel;

/// Points nearer than this are not scored, metres.
pub const MIN_RANGE_M: f64 = 3.0;

/// The LiDAR edge pixels with the points behind them (through the index map).
#[derive(Debug, Clone, Copy)]
pub struct EdgePoints<'a> {
    /// The edge pixels (map coordinates).
    pub edges: &'a [EdgePixel],
    /// The index map (`H x map_width`).
    pub index: &'a [u32],
    /// Columns of the map.
    pub map_width: usize,
    /// The points the index map indexes, `[x, y, z, reflectance]`, metres.
    pub points: &'a [[f32; 4]],
}

impl EdgePoints<'_> {
    /// The index-map entry of `e` (`None`: a column outside the map, which would alias into
    /// the next row).
    fn at(&self, e: &EdgePixel) -> Option<usize> {
        (usize::from(e.u) < self.map_width)
            .then(|| usize::from(e.v) * self.map_width + usize::from(e.u))
    }

    /// The point behind edge pixel `i` (`None`: no such pixel, a column outside the map, or
    /// no point behind it).
    pub fn point(&self, i: usize) -> Option<Vector3<f64>> {
        let e = self.edges.get(i)?;
        let at = self.at(e)?;
        let p = self.points.get(*self.index.get(at)? as usize)?;
        Some(Vector3::new(
            f64::from(p[0]),
            f64::from(p[1]),
            f64::from(p[2]),
        ))
    }

    /// The point behind each edge pixel, with the point's index (pixels without a point
    /// skipped).
    pub fn iter(&self) -> impl Iterator<Item = (usize, Vector3<f64>)> + '_ {
        self.edges.iter().filter_map(move |e| {
            let i = *self.index.get(self.at(e)?)? as usize;
            let p = self.points.get(i)?;
            Some((
                i,
                Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])),
            ))
        })
    }
}
