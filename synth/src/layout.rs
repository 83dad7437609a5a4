//! The layout builder: a street scene from a seed (streets along x, an optional junction along y,
//! kerbs, buildings, parked cars, poles, signs, vegetation and road paint), in the world frame of
//! [`super::scene`] (ground at `z = -1.73 m`). What the surfaces look like is the scene's
//! business; this module only places them.

use super::geom::{Grid, Prim, Shape, V3};
use super::scene::{Layout, Lighting, Paint, PaintIndex, Region, Scene, Surface, SENSOR_HEIGHT_M};
use super::texture::hash;
use eepnet_core::rng::SplitMix64;

/// Builds scenes; one per (seed, index).
struct Builder {
    rng: SplitMix64,
    prims: Vec<Prim>,
    paint: Vec<Paint>,
    regions: Vec<Region>,
    next_param: u32,
}

const GZ: f32 = -SENSOR_HEIGHT_M;

impl Builder {
    fn u(&mut self, lo: f32, hi: f32) -> f32 {
        self.rng.uniform(lo as f64, hi as f64) as f32
    }

    fn chance(&mut self, p: f32) -> bool {
        self.rng.next_f64() < p as f64
    }

    fn param(&mut self) -> u32 {
        self.next_param = self.next_param.wrapping_add(1);
        (self.rng.next_u64() as u32) ^ self.next_param
    }

    fn push(&mut self, shape: Shape, s: Surface) {
        let param = self.param();
        self.prims.push(Prim {
            shape,
            material: s as u16,
            param,
        });
    }

    fn push_p(&mut self, shape: Shape, s: Surface, param: u32) {
        self.prims.push(Prim {
            shape,
            material: s as u16,
            param,
        });
    }

    /// A box standing on height `z0` with footprint centre `(x, y)`, size `(lx, ly, lz)`.
    fn stand(&mut self, x: f32, y: f32, z0: f32, size: V3, yaw: f32, s: Surface) {
        self.push(
            Shape::yawed_box(
                [x, y, z0 + size[2] / 2.0],
                [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0],
                yaw,
            ),
            s,
        );
    }

    /// A car with its centre at `(x, y)`, heading `yaw`.
    fn car(&mut self, x: f32, y: f32, yaw: f32) {
        let colour = self.param();
        let len = self.u(3.8, 4.9);
        let wid = self.u(1.65, 1.9);
        let body_h = self.u(0.65, 0.9);
        let clear = 0.28;
        let (c, s) = (yaw.cos(), yaw.sin());
        let at = |a: f32, b: f32| (x + a * c - b * s, y + a * s + b * c);
        let z_body = GZ + clear;
        self.push_p(
            Shape::yawed_box(
                [x, y, z_body + body_h / 2.0],
                [len / 2.0, wid / 2.0, body_h / 2.0],
                yaw,
            ),
            Surface::CarBody,
            colour,
        );
        let cab_len = len * self.u(0.45, 0.6);
        let cab_h = self.u(0.45, 0.65);
        let (cx, cy) = at(-len * 0.08, 0.0);
        self.push_p(
            Shape::yawed_box(
                [cx, cy, z_body + body_h + cab_h / 2.0],
                [cab_len / 2.0, wid / 2.0 - 0.08, cab_h / 2.0],
                yaw,
            ),
            Surface::CarCabin,
            colour,
        );
        for (a, b) in [(0.33, 0.47), (0.33, -0.47), (-0.33, 0.47), (-0.33, -0.47)] {
            let (wx, wy) = at(a * len, b * wid);
            self.stand(wx, wy, GZ, [0.66, 0.22, 0.62], yaw, Surface::Tyre);
        }
        // Plates and tail lights at both ends.
        for end in [1.0f32, -1.0] {
            let (px, py) = at(end * (len / 2.0 + 0.01), 0.0);
            let zp = z_body + body_h * 0.35;
            self.push(
                Shape::yawed_box([px, py, zp], [0.02, 0.26, 0.06], yaw),
                Surface::Plate,
            );
            if end < 0.0 {
                for side in [1.0f32, -1.0] {
                    let (tx, ty) = at(-(len / 2.0 + 0.01), side * (wid / 2.0 - 0.2));
                    self.push(
                        Shape::yawed_box([tx, ty, z_body + body_h * 0.7], [0.02, 0.15, 0.06], yaw),
                        Surface::TailLight,
                    );
                }
            }
        }
    }

    fn tree(&mut self, x: f32, y: f32, z0: f32) {
        let trunk_h = self.u(1.8, 3.5);
        let r = self.u(0.12, 0.28);
        self.push(
            Shape::Cylinder {
                x,
                y,
                r,
                z0,
                z1: z0 + trunk_h + 0.5,
            },
            Surface::Bark,
        );
        let cr = self.u(1.8, 4.0);
        let ch = cr * self.u(0.9, 1.5);
        let ry = cr * self.u(0.85, 1.15);
        let zc = z0 + trunk_h + ch * 0.8;
        self.push(
            Shape::Ellipsoid {
                c: [x, y, zc],
                r: [cr, ry, ch],
            },
            Surface::Foliage,
        );
        // Lobes: a lumpy outline and self-shadowing.
        for _ in 0..2 + self.rng.below(4) {
            let a = self.u(0.0, std::f32::consts::TAU);
            let (dr, dz) = (self.u(0.5, 0.95), self.u(-0.4, 0.7));
            let lr = cr * self.u(0.35, 0.6);
            let c = [x + a.cos() * cr * dr, y + a.sin() * ry * dr, zc + dz * ch];
            let lz = lr * self.u(0.7, 1.1);
            self.push(Shape::Ellipsoid { c, r: [lr, lr, lz] }, Surface::Foliage);
        }
    }

    fn bush(&mut self, x: f32, y: f32, z0: f32) {
        let r = self.u(0.5, 1.4);
        let h = r * self.u(0.5, 0.9);
        let ry = r * self.u(0.7, 1.3);
        self.push(
            Shape::Ellipsoid {
                c: [x, y, z0 + h * 0.6],
                r: [r, ry, h],
            },
            Surface::Foliage,
        );
    }

    fn pole(&mut self, x: f32, y: f32, z0: f32, facing: f32) {
        let h = self.u(4.0, 8.0);
        let r = self.u(0.06, 0.14);
        self.push(
            Shape::Cylinder {
                x,
                y,
                r,
                z0,
                z1: z0 + h,
            },
            Surface::Pole,
        );
        if self.chance(0.5) {
            // Street lamp arm towards the road.
            let arm = self.u(1.0, 2.2);
            self.push(
                Shape::yawed_box(
                    [x, y - facing * arm / 2.0, z0 + h - 0.1],
                    [0.06, arm / 2.0, 0.05],
                    0.0,
                ),
                Surface::Pole,
            );
        }
    }

    fn sign(&mut self, x: f32, y: f32, z0: f32, yaw: f32) {
        let h = self.u(2.0, 2.6);
        self.push(
            Shape::Cylinder {
                x,
                y,
                r: 0.04,
                z0,
                z1: z0 + h,
            },
            Surface::Pole,
        );
        let size = self.u(0.3, 0.45);
        let (c, s) = (yaw.cos(), yaw.sin());
        self.push(
            Shape::yawed_box(
                [x + 0.06 * c, y + 0.06 * s, z0 + h + size * 0.9],
                [0.015, size, size],
                yaw,
            ),
            Surface::Sign,
        );
    }

    fn facade_row(&mut self, x0: f32, x1: f32, y_front: f32, side: f32, z0: f32) {
        let mut x = x0;
        while x < x1 {
            let w = self.u(6.0, 22.0);
            if self.chance(0.12) {
                x += self.u(3.0, 10.0); // a gap between buildings
                continue;
            }
            let h = self.u(5.0, 22.0);
            let depth = self.u(8.0, 14.0);
            let setback = self.u(0.0, 2.0);
            let yc = y_front + side * (setback + depth / 2.0);
            self.stand(x + w / 2.0, yc, z0, [w, depth, h], 0.0, Surface::Facade);
            if setback > 0.9 {
                // A front garden: a hedge or bushes between the sidewalk and the house.
                let yg = y_front + side * setback / 2.0;
                if self.chance(0.5) {
                    let hh = self.u(0.6, 1.6);
                    self.stand(
                        x + w / 2.0,
                        yg,
                        z0,
                        [w - 0.6, setback * 0.6, hh],
                        0.0,
                        Surface::Foliage,
                    );
                } else {
                    let mut bx = x + self.u(0.3, 1.5);
                    while bx < x + w {
                        self.bush(bx, yg, z0);
                        bx += self.u(1.0, 3.0);
                    }
                }
            }
            if self.chance(0.35) && h > 7.0 {
                // Balconies: a slab and a parapet in front of some bays of the upper floors.
                let face = y_front + side * setback;
                let floor = self.u(2.9, 3.4);
                let bw = self.u(1.8, 3.5);
                let pitch = bw + self.u(1.5, 4.0);
                let mut fz = z0 + floor + 0.4;
                while fz + 1.2 < z0 + h {
                    let mut bx = x + self.u(0.5, 2.0);
                    while bx + bw < x + w - 0.3 {
                        let yb = face - side * 0.5;
                        self.stand(
                            bx + bw / 2.0,
                            yb,
                            fz,
                            [bw, 1.0, 0.15],
                            0.0,
                            Surface::Concrete,
                        );
                        let ym = face - side * 0.97;
                        self.stand(
                            bx + bw / 2.0,
                            ym,
                            fz + 0.15,
                            [bw, 0.06, 0.9],
                            0.0,
                            Surface::Wall,
                        );
                        bx += pitch;
                    }
                    fz += floor;
                }
            }
            x += w;
        }
    }

    fn sidewalk(&mut self, x0: f32, x1: f32, y0: f32, y1: f32) {
        self.push(
            Shape::yawed_box(
                [(x0 + x1) / 2.0, (y0 + y1) / 2.0, GZ + 0.075],
                [(x1 - x0) / 2.0, (y1 - y0) / 2.0, 0.075],
                0.0,
            ),
            Surface::Sidewalk,
        );
    }

    fn lane_lines(&mut self, x0: f32, x1: f32, half: f32, lanes: u32, yellow_centre: bool) {
        // Edge lines.
        for y in [-half + 0.3, half - 0.3] {
            self.paint.push(Paint {
                rect: [x0, y - 0.07, x1, y + 0.07],
                yellow: false,
            });
        }
        let lw = 2.0 * (half - 0.3) / lanes as f32;
        for k in 1..lanes {
            let y = -half + 0.3 + k as f32 * lw;
            let centre = k == lanes / 2;
            if centre && (yellow_centre || self.chance(0.3)) {
                self.paint.push(Paint {
                    rect: [x0, y - 0.07, x1, y + 0.07],
                    yellow: yellow_centre,
                });
            } else {
                let (dash, gap) = (self.u(2.0, 4.0), self.u(4.0, 8.0));
                let mut x = x0 + self.u(0.0, gap);
                while x < x1 {
                    self.paint.push(Paint {
                        rect: [x, y - 0.07, x + dash, y + 0.07],
                        yellow: false,
                    });
                    x += dash + gap;
                }
            }
        }
    }

    /// Crosswalk stripes across a road running along x at `x`, for `|y| < half`.
    fn crosswalk_x(&mut self, x: f32, half: f32) {
        let mut y = -half + 0.4;
        while y < half - 0.4 {
            self.paint.push(Paint {
                rect: [x - 1.5, y, x + 1.5, y + 0.5],
                yellow: false,
            });
            y += 1.0;
        }
        self.paint.push(Paint {
            rect: [x - 2.3, -half, x - 2.0, half],
            yellow: false,
        });
    }

    fn crosswalk_y(&mut self, y: f32, x0: f32, x1: f32) {
        let mut x = x0 + 0.4;
        while x < x1 - 0.4 {
            self.paint.push(Paint {
                rect: [x, y - 1.5, x + 0.5, y + 1.5],
                yellow: false,
            });
            x += 1.0;
        }
    }

    /// Street furniture along a sidewalk at `y` (its centre line), `side` = +1 left, -1 right.
    fn furniture(&mut self, x0: f32, x1: f32, y: f32, side: f32, z0: f32, trees: f32) {
        let mut x = x0 + self.u(0.0, 6.0);
        while x < x1 {
            let r = self.rng.next_f64() as f32;
            if r < trees {
                self.tree(x, y, z0);
            } else if r < trees + 0.2 {
                self.pole(x, y, z0, side);
            } else if r < trees + 0.32 {
                let yaw = if self.chance(0.5) {
                    std::f32::consts::PI
                } else {
                    0.0
                };
                let yaw = yaw + self.u(-0.3, 0.3);
                self.sign(x, y, z0, yaw);
            } else if r < trees + 0.42 {
                self.bush(x, y + side * 0.5, z0);
            } else if r < trees + 0.5 {
                self.stand(x, y, z0, [0.25, 0.25, 0.9], 0.0, Surface::Concrete);
            }
            x += self.u(4.0, 14.0);
        }
    }

    fn parked_cars(&mut self, x0: f32, x1: f32, y: f32, density: f32) {
        let mut x = x0 + self.u(0.0, 5.0);
        while x < x1 {
            if self.chance(density) {
                let yaw = self.u(-0.04, 0.04)
                    + if self.chance(0.5) {
                        0.0
                    } else {
                        std::f32::consts::PI
                    };
                let y = y + self.u(-0.15, 0.15);
                self.car(x, y, yaw);
            }
            x += self.u(5.2, 7.5);
        }
    }

    fn street(&mut self, half: f32, with_junction: bool) -> (f32, f32) {
        let (x0, x1) = (-110.0, 110.0);
        let walk = self.u(2.0, 5.0);
        let lanes = if half > 5.0 { 4 } else { 2 };
        let yellow = self.chance(0.2);
        let jx = self.u(8.0, 35.0);
        let jhalf = self.u(4.0, 7.0);
        let segments: Vec<(f32, f32)> = if with_junction {
            vec![(x0, jx - jhalf - walk), (jx + jhalf + walk, x1)]
        } else {
            vec![(x0, x1)]
        };
        for &(a, b) in &segments {
            self.lane_lines(a, b, half, lanes, yellow);
            for side in [1.0f32, -1.0] {
                let yin = side * half;
                let yout = side * (half + walk);
                self.sidewalk(a, b, yin.min(yout), yin.max(yout));
                self.facade_row(a, b, yout, side, GZ);
                let trees = self.u(0.35, 0.8);
                self.furniture(a, b, side * (half + 0.6), side, GZ + 0.15, trees);
                let density = self.u(0.2, 0.8);
                self.parked_cars(a, b, side * (half - 1.2), density);
            }
        }
        if with_junction {
            self.crosswalk_x(jx - jhalf - walk + 2.5, half);
            self.crosswalk_x(jx + jhalf + walk - 2.5, half);
            // The cross street along y.
            for side in [1.0f32, -1.0] {
                let (ya, yb) = if side > 0.0 {
                    (half + walk, 110.0)
                } else {
                    (-110.0, -half - walk)
                };
                for xs in [jx - jhalf - walk, jx + jhalf] {
                    self.sidewalk(xs, xs + walk, ya, yb);
                }
                self.crosswalk_y(side * (half + walk + 2.5), jx - jhalf, jx + jhalf);
                // Facades along the cross street.
                for (xs, dir) in [(jx - jhalf - walk, -1.0f32), (jx + jhalf + walk, 1.0)] {
                    let mut y = ya;
                    while y < yb {
                        let w = self.u(8.0, 20.0);
                        let h = self.u(5.0, 20.0);
                        let depth = self.u(8.0, 14.0);
                        self.stand(
                            xs + dir * depth / 2.0,
                            y + w / 2.0,
                            GZ,
                            [depth, w, h],
                            0.0,
                            Surface::Facade,
                        );
                        y += w + if self.chance(0.15) {
                            self.u(3.0, 8.0)
                        } else {
                            0.0
                        };
                    }
                }
            }
            // Traffic at the junction.
            if self.chance(0.6) {
                let y = self.u(-20.0, 20.0);
                let x = jx + self.u(-2.0, 2.0);
                self.car(x, y, std::f32::consts::FRAC_PI_2);
            }
        }
        // Moving traffic in other lanes.
        let n = self.rng.below(4);
        for _ in 0..n {
            let x = self.u(-40.0, 60.0);
            let y = self.u(-half + 2.0, half - 2.0);
            if x.abs() > 6.0 {
                self.car(x, y, if y > 0.0 { std::f32::consts::PI } else { 0.0 });
            }
        }
        (half, walk)
    }

    fn open_road(&mut self) {
        let half = self.u(3.2, 4.5);
        self.regions.push(Region {
            rect: [-300.0, -half - 0.6, 300.0, half + 0.6],
            surface: Surface::Asphalt,
        });
        let yellow = self.chance(0.3);
        self.lane_lines(-120.0, 120.0, half, 2, yellow);
        for side in [1.0f32, -1.0] {
            // Verge: trees, bushes, a fence or hedge, poles, the odd building.
            let mut x = -100.0 + self.u(0.0, 8.0);
            while x < 100.0 {
                let y = side * (half + self.u(2.0, 9.0));
                match self.rng.below(6) {
                    0 | 1 => self.tree(x, y, GZ),
                    2 => self.bush(x, y, GZ),
                    3 => self.pole(x, side * (half + 1.5), GZ, side),
                    4 => {
                        let yaw = if side > 0.0 {
                            std::f32::consts::PI
                        } else {
                            0.0
                        };
                        self.sign(x, side * (half + 1.2), GZ, yaw)
                    }
                    _ => {}
                }
                x += self.u(3.0, 12.0);
            }
            if self.chance(0.6) {
                let y = side * (half + self.u(4.0, 8.0));
                let (x0, x1) = (self.u(-90.0, -10.0), self.u(10.0, 90.0));
                let mut x = x0;
                while x < x1 {
                    self.stand(x, y, GZ, [0.08, 0.08, 1.3], 0.0, Surface::Fence);
                    x += 2.5;
                }
                for z in [0.35f32, 1.1] {
                    self.push(
                        Shape::yawed_box(
                            [(x0 + x1) / 2.0, y, GZ + z],
                            [(x1 - x0) / 2.0, 0.03, 0.04],
                            0.0,
                        ),
                        Surface::Fence,
                    );
                }
            } else if self.chance(0.5) {
                let y = side * (half + self.u(3.0, 7.0));
                let x0 = self.u(-80.0, 0.0);
                let len = self.u(20.0, 80.0);
                let hh = self.u(1.2, 2.2);
                self.stand(x0 + len / 2.0, y, GZ, [len, 0.9, hh], 0.0, Surface::Foliage);
            }
            for _ in 0..self.rng.below(3) {
                let x = self.u(-60.0, 80.0);
                let y = side * (half + self.u(12.0, 30.0));
                let (w, d, h) = (self.u(8.0, 16.0), self.u(8.0, 12.0), self.u(4.0, 9.0));
                let yaw = self.u(-0.2, 0.2);
                self.stand(x, y, GZ, [w, d, h], yaw, Surface::Facade);
            }
        }
        for _ in 0..self.rng.below(3) {
            let x = self.u(-50.0, 70.0);
            if x.abs() > 8.0 {
                let y = if self.chance(0.5) {
                    half / 2.0
                } else {
                    -half / 2.0
                };
                self.car(x, y, if y > 0.0 { std::f32::consts::PI } else { 0.0 });
            }
        }
    }

    fn alley(&mut self) {
        let half = self.u(3.0, 4.0);
        for side in [1.0f32, -1.0] {
            let mut x = -80.0;
            while x < 80.0 {
                let w = self.u(5.0, 15.0);
                if self.chance(0.35) {
                    let h = self.u(1.8, 3.0);
                    self.stand(
                        x + w / 2.0,
                        side * (half + 0.15),
                        GZ,
                        [w, 0.3, h],
                        0.0,
                        Surface::Wall,
                    );
                    // Something behind the wall.
                    if self.chance(0.5) {
                        self.tree(x + w / 2.0, side * (half + 3.0), GZ);
                    }
                } else {
                    let h = self.u(6.0, 15.0);
                    self.stand(
                        x + w / 2.0,
                        side * (half + 5.0),
                        GZ,
                        [w, 10.0, h],
                        0.0,
                        Surface::Facade,
                    );
                }
                x += w;
            }
            let mut x = -40.0 + self.u(0.0, 6.0);
            while x < 60.0 {
                match self.rng.below(5) {
                    0 => self.stand(
                        x,
                        side * (half - 0.5),
                        GZ,
                        [0.6, 0.6, 1.1],
                        0.0,
                        Surface::Concrete,
                    ),
                    1 => self.pole(x, side * (half - 0.2), GZ, side),
                    2 if x.abs() > 6.0 => self.car(x, side * (half - 1.0), 0.0),
                    _ => {}
                }
                x += self.u(5.0, 12.0);
            }
        }
    }

    fn parking_lot(&mut self) {
        let (x0, x1, y0, y1) = (-40.0, 60.0, -30.0, 30.0);
        let mut yy = -22.0;
        let row_gap = self.u(13.0, 16.0);
        while yy < y1 - 5.0 {
            // A row of bays with lines along y (bay depth 5 m), cars nose-in.
            let mut x = x0 + 2.0;
            let bay = self.u(2.4, 2.8);
            let occ = self.u(0.3, 0.8);
            while x < x1 - 2.0 {
                for dir in [-1.0f32, 1.0] {
                    let yc = yy + dir * 2.6;
                    self.paint.push(Paint {
                        rect: [x - 0.06, yc - 2.5, x + 0.06, yc + 2.5],
                        yellow: false,
                    });
                    if self.chance(occ) && (x + bay / 2.0).abs() + (yc).abs() > 6.0 {
                        let yaw = std::f32::consts::FRAC_PI_2 + self.u(-0.05, 0.05);
                        self.car(x + bay / 2.0, yc, yaw);
                    }
                }
                x += bay;
            }
            if self.chance(0.6) {
                let x = x0 + self.u(10.0, 80.0);
                self.pole(x, yy, GZ, 1.0);
            }
            // Trees on the islands between rows of bays.
            if self.chance(0.6) {
                let mut x = x0 + self.u(2.0, 10.0);
                while x < x1 {
                    self.tree(x, yy, GZ);
                    x += self.u(8.0, 20.0);
                }
            }
            yy += row_gap;
        }
        // Surrounding buildings, trees and bushes.
        let mut x = x0 - 10.0;
        while x < x1 + 10.0 {
            let w = self.u(10.0, 25.0);
            let h = self.u(5.0, 16.0);
            self.stand(
                x + w / 2.0,
                y1 + 8.0,
                GZ,
                [w, 12.0, h],
                0.0,
                Surface::Facade,
            );
            if self.chance(0.6) {
                let (tx, ty) = (x + self.u(0.0, w), y0 - self.u(2.0, 6.0));
                self.tree(tx, ty, GZ);
            } else {
                let bx = x + self.u(0.0, w);
                self.bush(bx, y0 - 2.0, GZ);
            }
            x += w;
        }
        self.regions.push(Region {
            rect: [x0 - 20.0, y0 - 2.0, x1 + 20.0, y1 + 2.0],
            surface: Surface::Asphalt,
        });
    }
}

/// Generates scene `index` of the stream `seed`.
pub fn generate(seed: u64, index: u32) -> Scene {
    let scene_seed = hash(seed, index as u64 ^ 0x5EED);
    let mut b = Builder {
        rng: SplitMix64::new(scene_seed),
        prims: Vec::new(),
        paint: Vec::new(),
        regions: Vec::new(),
        next_param: 0,
    };
    let layout = match b.rng.below(10) {
        0..=2 => Layout::Street,
        3..=5 => Layout::Junction,
        6 => Layout::OpenRoad,
        7 => Layout::Alley,
        _ => Layout::ParkingLot,
    };
    let mut ground_default = Surface::Asphalt;
    let mut sensor_y = 0.0;
    match layout {
        Layout::Street | Layout::Junction => {
            let half = b.u(3.5, 8.0);
            b.street(half, layout == Layout::Junction);
            sensor_y = -half / 2.0 + b.u(-0.5, 0.5);
        }
        Layout::OpenRoad => {
            ground_default = Surface::Grass;
            b.open_road();
            sensor_y = -1.8;
        }
        Layout::Alley => b.alley(),
        Layout::ParkingLot => {
            b.parking_lot();
            ground_default = Surface::Grass;
            sensor_y = b.u(-2.0, 2.0) - 22.0 + 7.0;
        }
    }
    let heading = b.u(-0.08, 0.08);
    // Keep the ego vehicle's own footprint clear.
    b.prims.retain(|p| {
        let (r, _) = p.shape.bounds();
        !(r[0] < 3.0 && r[2] > -3.5 && r[1] < sensor_y + 1.6 && r[3] > sensor_y - 1.6)
    });
    let elev = b.u(0.25, 1.1);
    let az = b.u(0.0, std::f32::consts::TAU);
    let cloudy = b.chance(0.15);
    let sun_k = if cloudy { b.u(0.3, 0.8) } else { b.u(2.5, 3.6) };
    let light = Lighting {
        sun: [elev.cos() * az.cos(), elev.cos() * az.sin(), elev.sin()],
        sun_rgb: [sun_k, sun_k * 0.96, sun_k * 0.88],
        sky_rgb: if cloudy {
            [0.9, 0.95, 1.0]
        } else {
            [0.45, 0.55, 0.75]
        },
        horizon: if cloudy {
            [1.0, 1.02, 1.05]
        } else {
            [1.15, 1.2, 1.3]
        },
        zenith: if cloudy {
            [0.7, 0.73, 0.78]
        } else {
            [0.35, 0.6, 1.2]
        },
        exposure: b.u(0.7, 1.3),
    };
    let paint_cells = PaintIndex::new(&b.paint);
    Scene {
        layout,
        grid: Grid::new(b.prims, GZ, 2.0),
        regions: b.regions,
        ground_default,
        paint: b.paint,
        paint_cells,
        light,
        sensor: [0.0, sensor_y, heading],
        seed: scene_seed,
    }
}
