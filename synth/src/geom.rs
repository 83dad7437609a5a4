//! Ray casting over simple primitives: a ground plane, yawed boxes, vertical cylinders and
//! axis-aligned ellipsoids, indexed by a uniform 2D grid over the ground (street scenes are
//! 2.5D: tall in places, but spread out in x and y).
//!
//! A ray walks the grid cells it crosses (Amanatides and Woo's 3D-DDA, here in 2D) and tests the
//! primitives listed in each cell; a hit counts only if it lies before the cell's exit, so the
//! first hit found is the nearest and the walk stops there. The ground plane `z = ground_z` is
//! tested once per ray. All lengths are metres, in the world frame (x, y on the ground, z up).

/// A 3-vector of `f32`.
pub type V3 = [f32; 3];

/// `a + s b`.
#[inline]
pub fn madd(a: V3, b: V3, s: f32) -> V3 {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

/// Dot product.
#[inline]
pub fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `v / |v|` (unchanged if zero).
#[inline]
pub fn normalise(v: V3) -> V3 {
    let n = dot(v, v).sqrt();
    if n > 0.0 {
        [v[0] / n, v[1] / n, v[2] / n]
    } else {
        v
    }
}

/// The shape of a primitive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A box with centre `c`, half extents `h` along its own axes, turned by `yaw` (radians,
    /// about z) from the world axes.
    Box {
        /// Centre, metres.
        c: V3,
        /// Half extents (length, width, height), metres.
        h: V3,
        /// cos and sin of the yaw.
        cs: [f32; 2],
    },
    /// A vertical cylinder: axis at `(x, y)`, radius `r`, from `z0` to `z1`.
    Cylinder {
        /// Axis position, metres.
        x: f32,
        /// Axis position, metres.
        y: f32,
        /// Radius, metres.
        r: f32,
        /// Bottom, metres.
        z0: f32,
        /// Top, metres.
        z1: f32,
    },
    /// An axis-aligned ellipsoid with centre `c` and radii `r`.
    Ellipsoid {
        /// Centre, metres.
        c: V3,
        /// Radii, metres.
        r: V3,
    },
}

impl Shape {
    /// A box turned by `yaw` radians.
    pub fn yawed_box(c: V3, h: V3, yaw: f32) -> Self {
        Shape::Box {
            c,
            h,
            cs: [yaw.cos(), yaw.sin()],
        }
    }

    /// The xy bounding rectangle `[x0, y0, x1, y1]` and the top z.
    pub fn bounds(&self) -> ([f32; 4], f32) {
        match *self {
            Shape::Box { c, h, cs } => {
                let ex = h[0] * cs[0].abs() + h[1] * cs[1].abs();
                let ey = h[0] * cs[1].abs() + h[1] * cs[0].abs();
                ([c[0] - ex, c[1] - ey, c[0] + ex, c[1] + ey], c[2] + h[2])
            }
            Shape::Cylinder { x, y, r, z1, .. } => ([x - r, y - r, x + r, y + r], z1),
            Shape::Ellipsoid { c, r } => (
                [c[0] - r[0], c[1] - r[1], c[0] + r[0], c[1] + r[1]],
                c[2] + r[2],
            ),
        }
    }

    /// Nearest hit with `t` in `(t_min, t_max)`: `(t, outward unit normal, local coordinates)`.
    /// Local coordinates are the hit point in the primitive's own frame (boxes: relative to the
    /// centre along the box axes; others: relative to the centre/axis in world axes).
    #[inline]
    pub fn hit(&self, o: V3, d: V3, t_min: f32, t_max: f32) -> Option<(f32, V3, V3)> {
        match *self {
            Shape::Box { c, h, cs } => {
                let p = [o[0] - c[0], o[1] - c[1], o[2] - c[2]];
                // World -> box: rotate by -yaw.
                let lo = [
                    cs[0] * p[0] + cs[1] * p[1],
                    -cs[1] * p[0] + cs[0] * p[1],
                    p[2],
                ];
                let ld = [
                    cs[0] * d[0] + cs[1] * d[1],
                    -cs[1] * d[0] + cs[0] * d[1],
                    d[2],
                ];
                let (mut t0, mut t1) = (t_min, t_max);
                let mut axis = 0usize;
                let mut sign = 1.0f32;
                for k in 0..3 {
                    let inv = 1.0 / ld[k];
                    let (mut a, mut b) = ((-h[k] - lo[k]) * inv, (h[k] - lo[k]) * inv);
                    let mut s = -1.0;
                    if a > b {
                        std::mem::swap(&mut a, &mut b);
                        s = 1.0;
                    }
                    if a > t0 {
                        t0 = a;
                        axis = k;
                        sign = s;
                    }
                    t1 = t1.min(b);
                    if t0 > t1 {
                        return None;
                    }
                }
                if t0 <= t_min {
                    return None; // origin inside the box: no entering hit
                }
                let mut ln = [0.0; 3];
                ln[axis] = sign;
                let n = [
                    cs[0] * ln[0] - cs[1] * ln[1],
                    cs[1] * ln[0] + cs[0] * ln[1],
                    ln[2],
                ];
                Some((t0, n, madd(lo, ld, t0)))
            }
            Shape::Cylinder { x, y, r, z0, z1 } => {
                let (px, py) = (o[0] - x, o[1] - y);
                let a = d[0] * d[0] + d[1] * d[1];
                let mut best: Option<(f32, V3, V3)> = None;
                if a > 1e-12 {
                    let b = px * d[0] + py * d[1];
                    let cc = px * px + py * py - r * r;
                    let disc = b * b - a * cc;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        if t > t_min && t < t_max {
                            let z = o[2] + t * d[2];
                            if z >= z0 && z <= z1 {
                                let (hx, hy) = (px + t * d[0], py + t * d[1]);
                                best = Some((t, [hx / r, hy / r, 0.0], [hx, hy, z - z0]));
                            }
                        }
                    }
                }
                // Caps.
                if d[2].abs() > 1e-9 {
                    for (zc, nz) in [(z1, 1.0f32), (z0, -1.0)] {
                        let t = (zc - o[2]) / d[2];
                        if t > t_min && t < best.map_or(t_max, |b| b.0) {
                            let (hx, hy) = (px + t * d[0], py + t * d[1]);
                            if hx * hx + hy * hy <= r * r && nz * d[2] < 0.0 {
                                best = Some((t, [0.0, 0.0, nz], [hx, hy, zc - z0]));
                            }
                        }
                    }
                }
                best
            }
            Shape::Ellipsoid { c, r } => {
                let p = [
                    (o[0] - c[0]) / r[0],
                    (o[1] - c[1]) / r[1],
                    (o[2] - c[2]) / r[2],
                ];
                let q = [d[0] / r[0], d[1] / r[1], d[2] / r[2]];
                let a = dot(q, q);
                let b = dot(p, q);
                let cc = dot(p, p) - 1.0;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                if t <= t_min || t >= t_max {
                    return None;
                }
                let u = madd(p, q, t);
                let n = normalise([u[0] / r[0], u[1] / r[1], u[2] / r[2]]);
                Some((t, n, u))
            }
        }
    }
}

/// A hit on one shape: distance, outward normal, local coordinates (see [`Shape::hit`]).
pub type ShapeHit = (f32, V3, V3);

/// Whether a primitive hit at a point stops a shadow ray.
pub type Blocks<'a> = &'a dyn Fn(&Prim, V3) -> bool;

/// A placed primitive: its shape and its material id (an index the scene interprets).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prim {
    /// Geometry.
    pub shape: Shape,
    /// Material id (see `scene::Surface`).
    pub material: u16,
    /// Free parameter of the material (e.g. a colour variant or a facade's window pattern seed).
    pub param: u32,
}

/// The nearest hit of a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray, metres.
    pub t: f32,
    /// Outward unit normal (world).
    pub n: V3,
    /// Primitive index, or `None` for the ground plane.
    pub prim: Option<u32>,
    /// Local coordinates of the hit on the primitive (see [`Shape::hit`]).
    pub local: V3,
}

/// Primitives indexed by a uniform grid over the ground.
#[derive(Debug, Clone)]
pub struct Grid {
    /// The primitives.
    pub prims: Vec<Prim>,
    /// Height of the ground plane, metres.
    pub ground_z: f32,
    x0: f32,
    y0: f32,
    cell: f32,
    nx: usize,
    ny: usize,
    z_top: f32,
    /// Cell `k`'s primitives are `items[start[k]..start[k + 1]]`.
    start: Vec<u32>,
    items: Vec<u32>,
    /// Highest point of any primitive in each cell (rays above it skip the cell).
    cell_top: Vec<f32>,
    /// Whether a primitive lies in more than one cell (those go through the mailbox).
    big: Vec<bool>,
}

impl Grid {
    /// Builds the grid with cells of `cell` metres over the primitives' bounds.
    pub fn new(prims: Vec<Prim>, ground_z: f32, cell: f32) -> Self {
        let (mut b, mut z_top) = ([f32::MAX, f32::MAX, f32::MIN, f32::MIN], ground_z + 0.1);
        for p in &prims {
            let (r, z) = p.shape.bounds();
            b = [
                b[0].min(r[0]),
                b[1].min(r[1]),
                b[2].max(r[2]),
                b[3].max(r[3]),
            ];
            z_top = z_top.max(z);
        }
        if prims.is_empty() {
            b = [-1.0, -1.0, 1.0, 1.0];
        }
        let (x0, y0) = (b[0] - 0.01, b[1] - 0.01);
        let nx = (((b[2] - x0) / cell).ceil() as usize).max(1);
        let ny = (((b[3] - y0) / cell).ceil() as usize).max(1);
        let mut counts = vec![0u32; nx * ny + 1];
        let cells = |r: [f32; 4]| {
            let i0 = (((r[0] - x0) / cell).floor().max(0.0) as usize).min(nx - 1);
            let i1 = (((r[2] - x0) / cell).floor().max(0.0) as usize).min(nx - 1);
            let j0 = (((r[1] - y0) / cell).floor().max(0.0) as usize).min(ny - 1);
            let j1 = (((r[3] - y0) / cell).floor().max(0.0) as usize).min(ny - 1);
            (i0, i1, j0, j1)
        };
        for p in &prims {
            let (i0, i1, j0, j1) = cells(p.shape.bounds().0);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    counts[j * nx + i + 1] += 1;
                }
            }
        }
        for k in 1..counts.len() {
            counts[k] += counts[k - 1];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; *counts.last().unwrap_or(&0) as usize];
        let mut cell_top = vec![f32::NEG_INFINITY; nx * ny];
        let mut big = vec![false; prims.len()];
        for (n, p) in prims.iter().enumerate() {
            let (r, top) = p.shape.bounds();
            let (i0, i1, j0, j1) = cells(r);
            big[n] = i1 > i0 || j1 > j0;
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let k = j * nx + i;
                    items[fill[k] as usize] = n as u32;
                    fill[k] += 1;
                    cell_top[k] = cell_top[k].max(top);
                }
            }
        }
        Self {
            prims,
            ground_z,
            x0,
            y0,
            cell,
            nx,
            ny,
            z_top,
            start: counts,
            items,
            cell_top,
            big,
        }
    }

    /// The nearest hit of the unit ray `o + t d` with `t` in `(t_min, t_max)`.
    pub fn trace(&self, o: V3, d: V3, t_min: f32, t_max: f32) -> Option<Hit> {
        let mut t_end = t_max;
        let mut best: Option<Hit> = None;
        if d[2] < 0.0 {
            let t = (self.ground_z - o[2]) / d[2];
            if t > t_min && t < t_end {
                t_end = t;
                best = Some(Hit {
                    t,
                    n: [0.0, 0.0, 1.0],
                    prim: None,
                    local: madd(o, d, t),
                });
            }
        }
        // Above every primitive and rising: nothing more to find.
        if d[2] > 0.0 {
            t_end = t_end.min((self.z_top - o[2]) / d[2]);
        }
        if let Some(h) = self.walk(o, d, t_min, t_end, None) {
            return Some(h);
        }
        best
    }

    /// Whether anything (primitives only; the ground cannot shadow) blocks `o + t d` for `t` in
    /// `(t_min, t_max)`.
    pub fn occluded(&self, o: V3, d: V3, t_min: f32, t_max: f32) -> bool {
        self.occluded_by(o, d, t_min, t_max, &|_, _| true)
    }

    /// Like [`Grid::occluded`], but a primitive hit at a point blocks only if `blocks(prim,
    /// point)` says so (foliage lets light through in places).
    pub fn occluded_by(&self, o: V3, d: V3, t_min: f32, t_max: f32, blocks: Blocks<'_>) -> bool {
        let mut t_end = t_max;
        if d[2] > 0.0 {
            t_end = t_end.min((self.z_top - o[2]) / d[2]);
        }
        self.walk(o, d, t_min, t_end, Some(blocks)).is_some()
    }

    fn walk(&self, o: V3, d: V3, t_min: f32, t_max: f32, any: Option<Blocks<'_>>) -> Option<Hit> {
        if t_max <= t_min {
            return None;
        }
        let (gx1, gy1) = (
            self.x0 + self.nx as f32 * self.cell,
            self.y0 + self.ny as f32 * self.cell,
        );
        // Clip the ray to the grid rectangle.
        let (mut t0, mut t1) = (t_min, t_max);
        for (oo, dd, lo, hi) in [(o[0], d[0], self.x0, gx1), (o[1], d[1], self.y0, gy1)] {
            if dd.abs() < 1e-12 {
                if oo < lo || oo > hi {
                    return None;
                }
            } else {
                let (mut a, mut b) = ((lo - oo) / dd, (hi - oo) / dd);
                if a > b {
                    std::mem::swap(&mut a, &mut b);
                }
                t0 = t0.max(a);
                t1 = t1.min(b);
            }
        }
        if t0 > t1 {
            return None;
        }
        let px = o[0] + t0 * d[0];
        let py = o[1] + t0 * d[1];
        let mut i = (((px - self.x0) / self.cell) as isize).clamp(0, self.nx as isize - 1);
        let mut j = (((py - self.y0) / self.cell) as isize).clamp(0, self.ny as isize - 1);
        let step = |dd: f32| if dd > 0.0 { 1isize } else { -1 };
        let (si, sj) = (step(d[0]), step(d[1]));
        let next = |k: isize, s: isize, lo: f32, oo: f32, dd: f32| {
            if dd.abs() < 1e-12 {
                f32::INFINITY
            } else {
                let edge = lo + (k + if s > 0 { 1 } else { 0 }) as f32 * self.cell;
                (edge - oo) / dd
            }
        };
        let (dti, dtj) = (
            if d[0].abs() < 1e-12 {
                f32::INFINITY
            } else {
                self.cell / d[0].abs()
            },
            if d[1].abs() < 1e-12 {
                f32::INFINITY
            } else {
                self.cell / d[1].abs()
            },
        );
        let mut ti = next(i, si, self.x0, o[0], d[0]);
        let mut tj = next(j, sj, self.y0, o[1], d[1]);
        let mut t_enter = t0;
        let mut seen: [(u32, Option<ShapeHit>); 8] = [(u32::MAX, None); 8];
        let mut next_slot = 0usize;
        loop {
            let cell_end = ti.min(tj).min(t1);
            let k = j as usize * self.nx + i as usize;
            let mut best: Option<Hit> = None;
            let mut limit = cell_end.min(t_max) + 1e-4;
            let z_low = (o[2] + t_enter * d[2]).min(o[2] + cell_end * d[2]);
            let list = if z_low > self.cell_top[k] {
                &[][..]
            } else {
                &self.items[self.start[k] as usize..self.start[k + 1] as usize]
            };
            t_enter = cell_end;
            for &n in list {
                let p = &self.prims[n as usize];
                let found = if self.big[n as usize] {
                    // Mailbox: a primitive over several cells is intersected once per ray.
                    let slot = seen.iter().position(|&(id, _)| id == n);
                    let r = match slot {
                        Some(s) => seen[s].1,
                        None => {
                            let r = p.shape.hit(o, d, t_min, t_max);
                            seen[next_slot] = (n, r);
                            next_slot = (next_slot + 1) % seen.len();
                            r
                        }
                    };
                    r.filter(|h| h.0 < limit)
                } else {
                    p.shape.hit(o, d, t_min, limit)
                };
                if let Some((t, nrm, local)) = found {
                    if let Some(blocks) = any {
                        if !blocks(p, madd(o, d, t)) {
                            continue;
                        }
                        return Some(Hit {
                            t,
                            n: nrm,
                            prim: Some(n),
                            local,
                        });
                    }
                    limit = t;
                    best = Some(Hit {
                        t,
                        n: nrm,
                        prim: Some(n),
                        local,
                    });
                }
            }
            if best.is_some() {
                return best;
            }
            if cell_end >= t1 {
                return None;
            }
            if ti < tj {
                i += si;
                ti += dti;
                if i < 0 || i >= self.nx as isize {
                    return None;
                }
            } else {
                j += sj;
                tj += dtj;
                if j < 0 || j >= self.ny as isize {
                    return None;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(g: &Grid, o: V3, d: V3) -> Option<f32> {
        let mut best = if d[2] < 0.0 {
            Some((g.ground_z - o[2]) / d[2])
        } else {
            None
        };
        for p in &g.prims {
            if let Some((t, _, _)) = p.shape.hit(o, d, 1e-4, 1e4) {
                if best.is_none_or(|b| t < b) {
                    best = Some(t);
                }
            }
        }
        best
    }

    #[test]
    fn box_cylinder_ellipsoid_hits() {
        let b = Shape::yawed_box([10.0, 0.0, 0.0], [1.0, 2.0, 3.0], 0.0);
        let (t, n, _) = b.hit([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.0, 100.0).unwrap();
        assert!((t - 9.0).abs() < 1e-5 && n == [-1.0, 0.0, 0.0]);
        // Turned by 90 degrees the long axis is along y: the near face is 2 m from the centre.
        let b = Shape::yawed_box(
            [10.0, 0.0, 0.0],
            [1.0, 2.0, 3.0],
            std::f32::consts::FRAC_PI_2,
        );
        let (t, n, _) = b.hit([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.0, 100.0).unwrap();
        assert!(
            (t - 8.0).abs() < 1e-4 && (n[0] + 1.0).abs() < 1e-5,
            "{t} {n:?}"
        );
        assert!(b
            .hit([0.0, 5.0, 0.0], [1.0, 0.0, 0.0], 0.0, 100.0)
            .is_none());
        let c = Shape::Cylinder {
            x: 5.0,
            y: 0.0,
            r: 0.5,
            z0: -1.0,
            z1: 1.0,
        };
        let (t, n, _) = c.hit([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.0, 100.0).unwrap();
        assert!((t - 4.5).abs() < 1e-5 && (n[0] + 1.0).abs() < 1e-5);
        assert!(c
            .hit([0.0, 0.0, 2.0], [1.0, 0.0, 0.0], 0.0, 100.0)
            .is_none());
        let (t, n, _) = c
            .hit([5.0, 0.0, 5.0], [0.0, 0.0, -1.0], 0.0, 100.0)
            .unwrap();
        assert!((t - 4.0).abs() < 1e-5 && n == [0.0, 0.0, 1.0]);
        let e = Shape::Ellipsoid {
            c: [0.0, 0.0, 10.0],
            r: [1.0, 1.0, 2.0],
        };
        let (t, n, _) = e.hit([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.0, 100.0).unwrap();
        assert!((t - 8.0).abs() < 1e-5 && (n[2] + 1.0).abs() < 1e-5);
    }

    #[test]
    fn grid_walk_agrees_with_brute_force() {
        let mut rng = eepnet_core::rng::SplitMix64::new(7);
        let mut u = |lo: f64, hi: f64| rng.uniform(lo, hi) as f32;
        let mut prims = Vec::new();
        for k in 0..300 {
            let c = [u(-40.0, 40.0), u(-40.0, 40.0), u(-1.0, 3.0)];
            let shape = match k % 3 {
                0 => Shape::yawed_box(c, [u(0.1, 3.0), u(0.1, 3.0), u(0.2, 2.0)], u(0.0, 3.0)),
                1 => Shape::Cylinder {
                    x: c[0],
                    y: c[1],
                    r: u(0.05, 1.0),
                    z0: -1.7,
                    z1: c[2] + 2.0,
                },
                _ => Shape::Ellipsoid {
                    c,
                    r: [u(0.3, 3.0), u(0.3, 3.0), u(0.3, 3.0)],
                },
            };
            prims.push(Prim {
                shape,
                material: 0,
                param: 0,
            });
        }
        let g = Grid::new(prims, -1.73, 2.0);
        let mut r2 = eepnet_core::rng::SplitMix64::new(8);
        let mut hits = 0;
        for _ in 0..3000 {
            let o = [
                r2.uniform(-5.0, 5.0) as f32,
                r2.uniform(-5.0, 5.0) as f32,
                0.5,
            ];
            let d = normalise([
                r2.uniform(-1.0, 1.0) as f32,
                r2.uniform(-1.0, 1.0) as f32,
                r2.uniform(-0.4, 0.2) as f32,
            ]);
            let a = g.trace(o, d, 1e-4, 1e4).map(|h| h.t);
            let b = brute(&g, o, d);
            match (a, b) {
                (Some(a), Some(b)) => {
                    assert!((a - b).abs() < 1e-3, "grid {a} brute {b}");
                    hits += 1;
                }
                (None, None) => {}
                _ => panic!("grid {a:?} brute {b:?} for {o:?} {d:?}"),
            }
            // Shadow queries agree with tracing.
            let any = g.occluded(o, d, 1e-4, 1e4);
            let prim_hit = g
                .prims
                .iter()
                .any(|p| p.shape.hit(o, d, 1e-4, 1e4).is_some());
            assert_eq!(any, prim_hit);
        }
        assert!(hits > 2000, "{hits}");
    }
}
