//! Procedural street scenes: what every surface looks like to the LiDAR (near-infrared
//! reflectance) and to the camera (linear RGB albedo). The layout of a scene, from a seed, is
//! built in [`super::layout`].
//!
//! World frame: x, y on the ground, z up, the LiDAR at `(sensor.x, sensor.y, 0)` and the ground
//! at `z = -1.73 m` (KITTI's sensor height). Streets run along x; a junction adds one along y.
//!
//! Materials follow how real surfaces look at 905 nm and in red light:
//! - paint (lane lines, crosswalks, parking lines) and retroreflective sheeting (signs, plates,
//!   tail-light reflectors) are bright in both, so their outlines are edges on both sides;
//! - glass gives no LiDAR return (a hole, so a range/reflectance edge) and is dark in the camera;
//! - vegetation is bright in near infrared but dark in red;
//! - asphalt, concrete and bark carry multi-scale texture that moves both channels together;
//! - facade and car colours vary freely while their near-infrared reflectance stays in a narrow
//!   band (colour-only edges), and sun shadows exist only in the camera.

use super::geom::{Grid, Hit, Prim, Shape, V3};
use super::texture::{cell, fbm, hash, to_grid_line, unit, value2};

/// KITTI's LiDAR height above the road, metres.
pub const SENSOR_HEIGHT_M: f32 = 1.73;

/// What a surface is made of (the `material` id of a [`Prim`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u16)]
pub enum Surface {
    /// Road surface.
    Asphalt = 0,
    /// Raised sidewalk (top: paving slabs; sides: the curb).
    Sidewalk,
    /// Grass verge or lawn.
    Grass,
    /// Building facade with windows and a door (param: pattern seed).
    Facade,
    /// Free-standing wall (param: colour seed).
    Wall,
    /// Fence posts and rails.
    Fence,
    /// Metal pole.
    Pole,
    /// Retroreflective sign plate (param: sign type).
    Sign,
    /// Car body (param: paint colour seed).
    CarBody,
    /// Car cabin: glass sides and a painted roof (param: paint colour seed).
    CarCabin,
    /// Tyres.
    Tyre,
    /// Licence plate (retroreflective, dark characters).
    Plate,
    /// Tail-light reflector.
    TailLight,
    /// Tree trunk.
    Bark,
    /// Tree crown, bush, hedge.
    Foliage,
    /// Concrete (bollards, barriers, bins).
    Concrete,
}

impl Surface {
    fn from_u16(v: u16) -> Self {
        use Surface::*;
        const ALL: [Surface; 16] = [
            Asphalt, Sidewalk, Grass, Facade, Wall, Fence, Pole, Sign, CarBody, CarCabin, Tyre,
            Plate, TailLight, Bark, Foliage, Concrete,
        ];
        ALL.get(v as usize).copied().unwrap_or(Concrete)
    }
}

/// What a ray sees where it hits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Linear RGB albedo, 0..1.
    pub rgb: V3,
    /// Near-infrared (905 nm) reflectance, 0..1 (KITTI intensity scale before incidence and
    /// range effects).
    pub nir: f32,
    /// Glass: no LiDAR return; the camera sees a dim reflection of the sky.
    pub glass: bool,
    /// Retroreflective: LiDAR intensity barely falls with incidence.
    pub retro: bool,
    /// Share of LiDAR pulses that pass through (foliage gaps, fence mesh).
    pub porous: f32,
    /// Depth of the space behind glass, metres (a room; a car's cabin).
    pub behind_m: f32,
    /// Glossy (car paint): pulses mostly glance off unless they meet the surface head-on.
    pub glossy: bool,
}

impl Sample {
    fn new(rgb: V3, nir: f32) -> Self {
        Self {
            rgb,
            nir,
            glass: false,
            retro: false,
            porous: 0.0,
            behind_m: 4.0,
            glossy: false,
        }
    }
}

/// A painted rectangle on the ground (axis-aligned, world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Paint {
    /// `[x0, y0, x1, y1]`, metres.
    pub rect: [f32; 4],
    /// White (`false`) or yellow (`true`).
    pub yellow: bool,
}

/// A ground region with its own surface (later regions win).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    /// `[x0, y0, x1, y1]`, metres.
    pub rect: [f32; 4],
    /// Asphalt or grass.
    pub surface: Surface,
}

/// The street layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// A street with sidewalks and facades on both sides.
    Street,
    /// A street crossed by another, with crosswalks.
    Junction,
    /// A country road: grass verges, trees, fences, few buildings.
    OpenRoad,
    /// A narrow lane between walls and facades.
    Alley,
    /// A parking lot with rows of cars.
    ParkingLot,
}

/// The sun and sky of a scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lighting {
    /// Unit vector towards the sun (world).
    pub sun: V3,
    /// Sun irradiance (linear RGB).
    pub sun_rgb: V3,
    /// Sky irradiance on an upward surface (linear RGB).
    pub sky_rgb: V3,
    /// Sky colour at the horizon and at the zenith (radiance, linear RGB).
    pub horizon: V3,
    /// Zenith colour.
    pub zenith: V3,
    /// Exposure multiplier of the camera.
    pub exposure: f32,
}

/// A generated scene.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The layout drawn.
    pub layout: Layout,
    /// Geometry.
    pub grid: Grid,
    /// Ground regions (default: [`Scene::ground_default`]).
    pub regions: Vec<Region>,
    /// Surface of the ground outside every region.
    pub ground_default: Surface,
    /// Road paint.
    pub paint: Vec<Paint>,
    pub(super) paint_cells: PaintIndex,
    /// Light.
    pub light: Lighting,
    /// Sensor position on the ground plane `(x, y)` and heading (radians), world frame.
    pub sensor: [f32; 3],
    /// Seed of the textures.
    pub seed: u64,
}

/// The paint rectangles by 4 m ground cell, for the per-ray lookup.
#[derive(Debug, Clone)]
pub(super) struct PaintIndex {
    x0: f32,
    y0: f32,
    cell: f32,
    nx: usize,
    ny: usize,
    cells: Vec<Vec<u32>>,
}

impl PaintIndex {
    pub(super) fn new(paint: &[Paint]) -> Self {
        let cell = 4.0;
        let (x0, y0, nx, ny) = (-150.0, -150.0, 75, 75);
        let mut cells = vec![Vec::new(); nx * ny];
        for (k, p) in paint.iter().enumerate() {
            let r = p.rect;
            let i0 = ((r[0] - x0) / cell).floor().max(0.0) as usize;
            let i1 = (((r[2] - x0) / cell).floor().max(0.0) as usize).min(nx - 1);
            let j0 = ((r[1] - y0) / cell).floor().max(0.0) as usize;
            let j1 = (((r[3] - y0) / cell).floor().max(0.0) as usize).min(ny - 1);
            for j in j0..=j1.max(j0) {
                for i in i0..=i1.max(i0) {
                    if i < nx && j < ny {
                        cells[j * nx + i].push(k as u32);
                    }
                }
            }
        }
        Self {
            x0,
            y0,
            cell,
            nx,
            ny,
            cells,
        }
    }

    fn at(&self, x: f32, y: f32) -> &[u32] {
        let i = ((x - self.x0) / self.cell).floor();
        let j = ((y - self.y0) / self.cell).floor();
        if i < 0.0 || j < 0.0 || i >= self.nx as f32 || j >= self.ny as f32 {
            return &[];
        }
        &self.cells[j as usize * self.nx + i as usize]
    }
}

fn lerp3(a: V3, b: V3, t: f32) -> V3 {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn scale3(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// Paint colours of cars and facades (linear RGB) with their NIR reflectance.
const CAR_PAINT: [(V3, f32); 8] = [
    ([0.70, 0.70, 0.72], 0.30),  // white
    ([0.02, 0.02, 0.025], 0.06), // black
    ([0.35, 0.36, 0.38], 0.22),  // silver
    ([0.45, 0.03, 0.03], 0.24),  // red
    ([0.03, 0.08, 0.30], 0.14),  // blue
    ([0.10, 0.10, 0.11], 0.10),  // dark grey
    ([0.15, 0.25, 0.10], 0.18),  // green
    ([0.55, 0.40, 0.08], 0.26),  // gold
];

const WALL_PAINT: [(V3, f32); 7] = [
    ([0.60, 0.55, 0.45], 0.42), // beige plaster
    ([0.30, 0.09, 0.05], 0.36), // brick
    ([0.70, 0.70, 0.68], 0.45), // white plaster
    ([0.22, 0.22, 0.22], 0.30), // grey stone
    ([0.50, 0.25, 0.12], 0.38), // ochre
    ([0.12, 0.16, 0.22], 0.32), // slate blue
    ([0.40, 0.38, 0.34], 0.35), // concrete
];

impl Scene {
    /// Whether `prim` stops sunlight at `x`: foliage lets it through in patches (dappled
    /// shadows), everything else blocks it.
    pub fn blocks_sun(&self, prim: &Prim, x: V3) -> bool {
        prim.material != Surface::Foliage as u16
            || value2(
                self.seed ^ 0xDA,
                x[0] * 2.5 + x[2] * 1.3,
                x[1] * 2.5 - x[2] * 1.7,
            ) > 0.3
    }

    /// Whether the camera sees through foliage at this hit (a gap between leaves).
    pub fn see_through(&self, hit: &Hit, x: V3) -> bool {
        let Some(k) = hit.prim else { return false };
        self.grid.prims[k as usize].material == Surface::Foliage as u16
            && value2(
                self.seed ^ 0xDB,
                x[0] * 4.0 + x[2] * 2.1,
                x[1] * 4.0 - x[2] * 3.3,
            ) * value2(self.seed ^ 0xDC, x[2] * 5.0 - x[0], x[1] * 1.3 + x[0] * 4.1)
                > 0.33
    }

    /// The surface sample at a hit.
    pub fn sample(&self, hit: &Hit, p: V3) -> Sample {
        let s = self.seed;
        let Some(k) = hit.prim else {
            return self.ground(p[0], p[1]);
        };
        let prim = &self.grid.prims[k as usize];
        let l = hit.local;
        let n = hit.n;
        let grain = || fbm(s ^ 0x51, p[0] * 3.0 + p[2], p[1] * 3.0 + p[2] * 0.7, 1.0, 3);
        match Surface::from_u16(prim.material) {
            Surface::Sidewalk => {
                if n[2] < 0.5 {
                    // Curb face: light concrete, weathered.
                    let v = 0.85 + 0.3 * grain();
                    Sample::new(scale3([0.42, 0.41, 0.39], v), 0.5 * v)
                } else {
                    // Paving: slabs or small setts (per scene), each stone its own shade.
                    let size = if prim.param.is_multiple_of(3) {
                        0.22
                    } else {
                        0.6
                    };
                    let slab = cell(s ^ 0x77, p[0], p[1], [size, size]);
                    let joint = to_grid_line(p[0], size).min(to_grid_line(p[1], size)) < 0.025;
                    let stain = fbm(s ^ 0x78, p[0], p[1], 3.0, 3);
                    let v = if joint {
                        0.45
                    } else {
                        0.7 + 0.5 * slab + 0.3 * (stain - 0.5)
                    };
                    Sample::new(scale3([0.36, 0.35, 0.33], v), 0.47 * v)
                }
            }
            Surface::Grass => self.grass(p[0], p[1]),
            Surface::Facade => self.facade(prim, l, n),
            Surface::Wall => {
                let (c, nir) = WALL_PAINT[(prim.param % 7) as usize];
                let v = 0.8 + 0.4 * grain();
                Sample::new(scale3(c, v), nir * (0.85 + 0.3 * grain()))
            }
            Surface::Fence => {
                let mut m = Sample::new(scale3([0.16, 0.15, 0.14], 0.8 + 0.4 * grain()), 0.22);
                m.porous = 0.1;
                m
            }
            Surface::Pole => Sample::new(scale3([0.28, 0.29, 0.30], 0.8 + 0.4 * grain()), 0.30),
            Surface::Concrete => Sample::new(scale3([0.40, 0.39, 0.36], 0.8 + 0.4 * grain()), 0.34),
            Surface::Sign => self.sign(prim, l, n),
            Surface::CarBody => {
                let (c, nir) = CAR_PAINT[(prim.param % 8) as usize];
                let mut m = Sample::new(c, nir);
                m.glossy = true;
                m
            }
            Surface::CarCabin => {
                let (c, nir) = CAR_PAINT[(prim.param % 8) as usize];
                if n[2] > 0.5 {
                    let mut m = Sample::new(c, nir);
                    m.glossy = true;
                    m
                } else {
                    // Pillars (painted) between the side and end windows.
                    if let Shape::Box { h, cs, .. } = prim.shape {
                        let side = n[2].abs() < 0.5 && (cs[0] * n[0] + cs[1] * n[1]).abs() < 0.5;
                        let along = if side { l[0] / h[0] } else { l[1] / h[1] };
                        let pillar = along.abs() > 0.9 || (side && along.abs() < 0.06);
                        if pillar || l[2] < -0.8 * h[2] {
                            let mut m = Sample::new(c, nir);
                            m.glossy = true;
                            return m;
                        }
                    }
                    let mut g = glass();
                    g.behind_m = 1.0;
                    g
                }
            }
            Surface::Tyre => Sample::new([0.025, 0.025, 0.025], 0.05),
            Surface::Plate => {
                // Local x along the plate (boxes store local coords along their axes): characters
                // are dark bars in the middle band.
                let u = l[1];
                let ch = (u * 18.0).floor() as i64;
                let dark = l[2].abs() < 0.035
                    && u.abs() < 0.22
                    && !hash(prim.param as u64, ch as u64).is_multiple_of(3);
                let mut m = if dark {
                    Sample::new([0.03, 0.03, 0.03], 0.08)
                } else {
                    Sample::new([0.75, 0.74, 0.62], 0.92)
                };
                m.retro = !dark;
                m
            }
            Surface::TailLight => {
                let mut m = Sample::new([0.40, 0.02, 0.02], 0.75);
                m.retro = true;
                m
            }
            Surface::Bark => {
                let v = 0.6 + 0.8 * fbm(s ^ 0x99, l[2] * 4.0, (l[0] + l[1]) * 10.0, 1.0, 3);
                Sample::new(scale3([0.10, 0.07, 0.045], v), 0.28 * v)
            }
            Surface::Foliage => {
                let leaf = value2(s ^ 0xAB, p[0] * 9.0 + p[2] * 3.0, p[1] * 9.0 - p[2] * 5.0);
                let blob = fbm(s ^ 0xAC, p[0] + p[2], p[1] - p[2], 1.5, 2);
                let speck = value2(
                    s ^ 0xAD,
                    p[0] * 23.0 - p[2] * 7.0,
                    p[1] * 23.0 + p[2] * 11.0,
                );
                let v = 0.2 + 1.2 * leaf * blob + 0.4 * blob + 1.6 * (speck - 0.55).max(0.0);
                let tint = unit(hash(prim.param as u64, 5));
                let mut m = Sample::new(
                    scale3([0.08 + 0.06 * tint, 0.14 + 0.06 * tint, 0.04], v),
                    0.34 * (0.4 + 1.2 * leaf),
                );
                m.porous = 0.15;
                m
            }
            Surface::Asphalt => self.ground(p[0], p[1]),
        }
    }

    fn grass(&self, x: f32, y: f32) -> Sample {
        let s = self.seed;
        let v = fbm(s ^ 0x33, x, y, 2.0, 4);
        let fine = value2(s ^ 0x34, x * 12.0, y * 12.0);
        let dry = fbm(s ^ 0x35, x, y, 9.0, 2);
        let rgb = lerp3([0.05, 0.13, 0.03], [0.16, 0.15, 0.06], dry);
        let k = 0.7 + 0.5 * v + 0.25 * fine;
        Sample::new(scale3(rgb, k), (0.44 + 0.22 * fine) * (0.8 + 0.4 * v))
    }

    /// The ground at `(x, y)`: regions, then paint on asphalt.
    pub fn ground(&self, x: f32, y: f32) -> Sample {
        let mut surf = self.ground_default;
        for r in &self.regions {
            if x >= r.rect[0] && x <= r.rect[2] && y >= r.rect[1] && y <= r.rect[3] {
                surf = r.surface;
            }
        }
        if surf == Surface::Grass {
            return self.grass(x, y);
        }
        let s = self.seed;
        // Asphalt: patches (metres), grain (centimetres), a few cracks and repairs.
        let patch = fbm(s ^ 0x11, x, y, 6.0, 3);
        let grain = value2(s ^ 0x12, x * 25.0, y * 25.0);
        let repair = cell(s ^ 0x13, x, y, [7.0, 3.0]) > 0.93;
        let crack = (fbm(s ^ 0x14, x, y, 2.0, 3) - 0.5).abs() < 0.006;
        let mut v = 0.75 + 0.5 * patch + 0.2 * (grain - 0.5);
        if repair {
            v *= 0.7;
        }
        if crack {
            v *= 0.5;
        }
        for &k in self.paint_cells.at(x, y) {
            let p = &self.paint[k as usize];
            let r = p.rect;
            if !(x >= r[0] && x <= r[2] && y >= r[1] && y <= r[3]) {
                continue;
            }
            let wear = fbm(s ^ 0x15, x, y, 1.0, 2);
            if wear > 0.18 {
                let w = 0.75 + 0.3 * wear;
                let rgb = if p.yellow {
                    [0.62, 0.45, 0.06]
                } else {
                    [0.72, 0.72, 0.70]
                };
                let mut m = Sample::new(scale3(rgb, w), 0.75 * w);
                m.retro = true;
                return m;
            }
        }
        Sample::new(scale3([0.085, 0.085, 0.09], v), 0.29 + 0.22 * v * v)
    }

    fn facade(&self, prim: &Prim, l: V3, n: V3) -> Sample {
        let seed = prim.param as u64;
        let (c, nir) = WALL_PAINT[(hash(seed, 1) % 7) as usize];
        let Shape::Box { h, cs, .. } = prim.shape else {
            return Sample::new(c, nir);
        };
        // Position on the face: u along the face, v above the ground.
        let ln_x = cs[0] * n[0] + cs[1] * n[1];
        let u = if ln_x.abs() > 0.5 { l[1] } else { l[0] };
        let v = l[2] + h[2];
        let win_w = 0.9 + 0.8 * unit(hash(seed, 2));
        let win_h = 1.2 + 0.6 * unit(hash(seed, 3));
        let bay = win_w + 0.8 + 1.6 * unit(hash(seed, 4));
        let floor = 2.9 + 0.6 * unit(hash(seed, 5));
        let frame = 0.07 + 0.05 * unit(hash(seed, 6));
        let ground_floor = floor + 0.4;
        let grain = fbm(seed ^ 0x7A, u * 2.0, v * 2.0, 1.0, 3);
        // Colour-only texture: posters and stains vary the colour, barely the NIR.
        let blotch = fbm(seed ^ 0x7B, u, v, 2.5, 2);
        let nir_k = 0.3 + 0.9 * unit(hash(seed, 10));
        let mut wall = Sample::new(
            lerp3(
                scale3(c, 0.7 + 0.6 * grain),
                scale3(c, 0.45),
                blotch * blotch,
            ),
            nir * nir_k * (0.85 + 0.3 * grain),
        );
        // Colour-only panels: posters, painted bands, signage (NIR unchanged).
        let pu = ((u + 500.0) / 3.7).floor();
        let pv = (v / 1.9).floor();
        let ph = hash(seed ^ 0x9A, (pu as i64 * 977 + pv as i64) as u64);
        if ph.is_multiple_of(11) {
            let fu = (u + 500.0) - pu * 3.7;
            let fv = v - pv * 1.9;
            if (0.4..2.4).contains(&fu) && (0.3..1.5).contains(&fv) {
                let k = unit(ph >> 8);
                wall.rgb = [
                    0.1 + 0.7 * k,
                    0.1 + 0.6 * unit(ph >> 20),
                    0.1 + 0.6 * unit(ph >> 32),
                ];
            }
        }
        // Brick courses on brick walls.
        // Brick (and stone-block) walls: mortar joints, staggered, and brick-to-brick shade.
        let kind = hash(seed, 1) % 7;
        if kind == 1 || kind == 4 || hash(seed, 11).is_multiple_of(4) {
            let (bh, bw) = if kind == 1 { (0.075, 0.24) } else { (0.3, 0.6) };
            let row = (v / bh).floor();
            let uo = u + if row as i64 % 2 == 0 { 0.0 } else { bw / 2.0 };
            let shade = 0.8
                + 0.4
                    * unit(hash(
                        seed ^ 0x61,
                        ((uo / bw).floor() as i64 * 7919 + row as i64) as u64,
                    ));
            wall.rgb = scale3(wall.rgb, shade);
            if to_grid_line(v, bh) < 0.008 || to_grid_line(uo, bw) < 0.008 {
                wall.rgb = scale3(wall.rgb, 1.8);
                wall.nir *= 1.1;
            }
        }
        // A plinth band.
        if v < 0.4 {
            return Sample::new(scale3([0.2, 0.2, 0.19], 0.8 + 0.3 * grain), 0.25);
        }
        let uu = u + 1000.0;
        let iu = (uu / bay).floor();
        let fu = uu - iu * bay - (bay - win_w) / 2.0;
        if v < ground_floor {
            // Door or shop window every few bays.
            let kind = hash(seed ^ 9, iu as u64) % 4;
            let (dw, dh) = if kind == 0 {
                (1.1, 2.2)
            } else {
                (win_w + 0.5, 2.3)
            };
            let fu2 = uu - iu * bay - (bay - dw) / 2.0;
            if (-frame..dw + frame).contains(&fu2) && v < 0.4 + dh + frame {
                if fu2 < 0.0 || fu2 > dw || v > 0.4 + dh {
                    return frame_paint(seed);
                }
                if kind == 0 {
                    let wood = 0.7 + 0.6 * fbm(seed ^ 3, fu2 * 8.0, v, 1.0, 2);
                    return Sample::new(scale3([0.18, 0.09, 0.04], wood), 0.30);
                }
                return glass();
            }
            return wall;
        }
        let fv = (v - ground_floor) % floor - (floor - win_h) * 0.45;
        let lit = hash(
            seed ^ 0x55,
            iu as u64 * 131 + ((v - ground_floor) / floor) as u64,
        ) % 9;
        if (-frame..win_w + frame).contains(&fu) && (-frame..win_h + frame).contains(&fv) {
            if fu < 0.0 || fu > win_w || fv < 0.0 || fv > win_h {
                return frame_paint(seed);
            }
            // Window: glass, sometimes with a mullion.
            if lit == 0 && (fu - win_w / 2.0).abs() < frame * 0.5 {
                return frame_paint(seed);
            }
            let room = hash(
                seed ^ 0x56,
                iu as u64 * 131 + ((v - ground_floor) / floor) as u64,
            );
            let k = if room.is_multiple_of(3) {
                unit(room >> 8)
            } else {
                0.0
            };
            // Curtains cover the top part of some windows.
            if room % 5 == 1 && fv > win_h * 0.6 {
                return glass_lit(0.5 + 0.5 * unit(room >> 16));
            }
            // Curtains with vertical folds in some windows (colour only).
            if room % 4 == 2 && (fu < win_w * 0.3 || fu > win_w * 0.7) {
                let fold = 0.55 + 0.45 * (fu * 31.0).sin();
                return glass_lit((0.4 + 0.6 * unit(room >> 24)) * fold);
            }
            return glass_lit(k);
        }
        wall
    }

    fn sign(&self, prim: &Prim, l: V3, n: V3) -> Sample {
        let Shape::Box { h, cs, .. } = prim.shape else {
            return Sample::new([0.5, 0.5, 0.5], 0.5);
        };
        let ln_x = cs[0] * n[0] + cs[1] * n[1];
        // The plate is thin along its local x; its face points along local +x.
        if ln_x < 0.5 {
            return Sample::new([0.30, 0.30, 0.31], 0.28); // back and edges: bare metal
        }
        let (u, v) = (l[1] / h[1], l[2] / h[2]);
        let r = (u * u + v * v).sqrt();
        let kind = prim.param % 4;
        let (outer, inner): ((V3, f32), (V3, f32)) = match kind {
            0 => (([0.50, 0.02, 0.02], 0.85), ([0.78, 0.78, 0.76], 0.95)), // red ring, white
            1 => (([0.02, 0.10, 0.45], 0.80), ([0.78, 0.78, 0.76], 0.95)), // blue, white arrow
            2 => (([0.80, 0.60, 0.02], 0.90), ([0.03, 0.03, 0.03], 0.10)), // yellow, black mark
            _ => (([0.78, 0.78, 0.76], 0.95), ([0.50, 0.02, 0.02], 0.85)), // white, red
        };
        let m = if kind == 1 {
            if u.abs() < 0.15 && v.abs() < 0.6 {
                inner
            } else {
                outer
            }
        } else if (kind == 0 && r < 0.7) || (kind != 0 && u.abs().max(v.abs()) < 0.45) {
            inner
        } else {
            outer
        };
        let mut s = Sample::new(m.0, m.1);
        s.retro = m.1 > 0.5;
        s
    }
}

fn glass() -> Sample {
    glass_lit(0.0)
}

/// Glass with a room behind it of brightness `k` (0..1: curtains, lit rooms; colour only).
fn glass_lit(k: f32) -> Sample {
    let mut m = Sample::new([0.02 + 0.3 * k, 0.025 + 0.27 * k, 0.03 + 0.2 * k], 0.0);
    m.glass = true;
    m
}

fn frame_paint(seed: u64) -> Sample {
    if hash(seed, 8).is_multiple_of(3) {
        Sample::new([0.05, 0.05, 0.05], 0.12) // dark frames
    } else {
        Sample::new([0.72, 0.72, 0.70], 0.55) // white frames
    }
}
