//! Magnetic sources of the simulated buildings: how much steel each kind
//! of building element holds and how it is magnetised (the magnitudes of
//! the [module documentation](super)), and the helpers the buildings are
//! laid out with (areas, staircases, column lines, wall objects).

use super::{EARTH_FIELD, MovableObject};
use crate::sim::building::{Area, AreaKind, Building, Ground, Obstacle, Rect};
use crate::sim::field::{Dipole, LineSegment};
use crate::sim::random::{Stream, normal3, rng, uniform};
use nalgebra::Vector3;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

/// Remanent moment σ per axis (A·m²) of the 1 m² of one slab mesh that a
/// slab dipole stands for.
pub(super) const SLAB_SIGMA: f64 = 40.0;
/// The same for the thinner slab of a stair flight, per dipole every 0.5 m.
pub(super) const STAIR_SIGMA: f64 = 12.0;
/// Remanent moment per length σ per axis (A·m) of a column's bars.
pub(super) const COLUMN_SIGMA: f64 = 80.0;
/// Induced moment per length (A·m) of a column's bars along its axis, per
/// unit of Earth's field projected on it.
pub(super) const COLUMN_INDUCED: f64 = 15.0;
/// Remanent moment per length σ per axis (A·m) of a beam's bars.
pub(super) const BEAM_SIGMA: f64 = 50.0;
/// Induced moment per length (A·m) of a beam's bars along its axis.
pub(super) const BEAM_INDUCED: f64 = 10.0;

/// Accumulates magnetic sources.
pub(super) struct Sources {
    pub(super) rng: ChaCha8Rng,
    pub(super) earth_dir: Vector3<f64>,
    pub(super) dipoles: Vec<Dipole>,
    pub(super) lines: Vec<LineSegment>,
    pub(super) movable: Vec<MovableObject>,
    pub(super) counts: BTreeMap<&'static str, usize>,
}

impl Sources {
    pub(super) fn new(seed: u64) -> Self {
        Self {
            rng: rng(seed, Stream::Sources),
            earth_dir: Vector3::from(EARTH_FIELD).normalize(),
            dipoles: Vec::new(),
            lines: Vec::new(),
            movable: Vec::new(),
            counts: BTreeMap::new(),
        }
    }

    /// A compact object: remanent moment of σ `sigma` per axis plus
    /// `induced` A·m² along Earth's field. Returns its dipole index.
    pub(super) fn object(
        &mut self,
        kind: &'static str,
        p: Vector3<f64>,
        sigma: f64,
        induced: f64,
    ) -> usize {
        let moment = normal3(&mut self.rng, sigma) + self.earth_dir * induced;
        self.dipoles.push(Dipole {
            position: p,
            moment,
        });
        *self.counts.entry(kind).or_insert(0) += 1;
        self.dipoles.len() - 1
    }

    /// A movable object standing in area `area`.
    pub(super) fn movable(
        &mut self,
        kind: &'static str,
        p: Vector3<f64>,
        sigma: f64,
        induced: f64,
        area: usize,
    ) {
        let dipole = self.object(kind, p, sigma, induced);
        self.movable.push(MovableObject { kind, dipole, area });
    }

    /// A bar from `a` to `b` in `pieces` of independent remanent
    /// magnetisation (σ `sigma` A·m per axis) plus `induced` A·m along the
    /// bar's axis times the axis' share of Earth's field (an elongated soft
    /// steel body magnetises along its length).
    pub(super) fn bar(
        &mut self,
        kind: &'static str,
        a: Vector3<f64>,
        b: Vector3<f64>,
        pieces: usize,
        sigma: f64,
        induced: f64,
    ) {
        let axis = (b - a).normalize();
        let along = axis * (induced * axis.dot(&self.earth_dir));
        for i in 0..pieces {
            let (u0, u1) = (i as f64 / pieces as f64, (i + 1) as f64 / pieces as f64);
            let m = normal3(&mut self.rng, sigma) + along;
            self.lines.push(LineSegment {
                start: a.lerp(&b, u0),
                end: a.lerp(&b, u1),
                moment_per_length: m,
            });
        }
        *self.counts.entry(kind).or_insert(0) += pieces;
    }

    /// The rebar of a slab whose top surface is at `z`: two meshes (3 cm and
    /// 20 cm below the surface) of dipoles every `spacing` m over
    /// `footprint`, except over `holes`, each of random moment σ `sigma`
    /// A·m² per axis.
    pub(super) fn slab(
        &mut self,
        z: f64,
        footprint: Rect,
        holes: &[Rect],
        spacing: f64,
        sigma: f64,
    ) {
        for (depth, shift) in [(0.03, 0.0), (0.20, 0.5)] {
            let nx = ((footprint.x1 - footprint.x0) / spacing).floor() as usize;
            let ny = ((footprint.y1 - footprint.y0) / spacing).floor() as usize;
            for i in 0..nx {
                for j in 0..ny {
                    let x = footprint.x0 + (i as f64 + 0.25 + shift * 0.5) * spacing;
                    let y = footprint.y0 + (j as f64 + 0.25 + shift * 0.5) * spacing;
                    if holes.iter().any(|h| h.contains(x, y)) {
                        continue;
                    }
                    self.object("slab rebar", Vector3::new(x, y, z - depth), sigma, 0.0);
                }
            }
        }
    }

    /// A reinforced concrete column at `(x, y)` from `z0` to `z1`, one bar
    /// per storey of height `storey` in 3 pieces.
    pub(super) fn column(&mut self, x: f64, y: f64, z0: f64, z1: f64, storey: f64, sigma: f64) {
        let storeys = ((z1 - z0) / storey).round().max(1.0) as usize;
        let h = (z1 - z0) / storeys as f64;
        for s in 0..storeys {
            let (a, b) = (z0 + s as f64 * h, z0 + (s + 1) as f64 * h);
            self.bar(
                "column",
                Vector3::new(x, y, a),
                Vector3::new(x, y, b),
                3,
                sigma,
                COLUMN_INDUCED,
            );
        }
    }

    /// The services in a corridor's ceiling void, 2.9 m above its floor: a
    /// cable tray and a ventilation duct of galvanised sheet steel along the
    /// corridor's length, 0.4 m either side of its centre line, in sections
    /// (3 m and 1.5 m) of independent magnetisation. About 1.3 m above a
    /// helmet, they are the nearest steel in most corridors.
    pub(super) fn ceiling_services(&mut self, rect: Rect, floor_z: f64) {
        let along_x = rect.x1 - rect.x0 >= rect.y1 - rect.y0;
        let (cx, cy) = rect.centre();
        let z = floor_z + 2.9;
        for (offset, section, sigma, kind) in
            [(-0.4, 3.0, 8.0, "cable tray"), (0.4, 1.5, 15.0, "duct")]
        {
            let (a, b) = if along_x {
                (
                    Vector3::new(rect.x0, cy + offset, z),
                    Vector3::new(rect.x1, cy + offset, z),
                )
            } else {
                (
                    Vector3::new(cx + offset, rect.y0, z),
                    Vector3::new(cx + offset, rect.y1, z),
                )
            };
            let pieces = ((b - a).norm() / section).ceil().max(1.0) as usize;
            self.bar(kind, a, b, pieces, sigma, 5.0);
        }
    }

    /// A steel door frame across a wall: jambs at `a` and `b` (plan), 2.1 m
    /// high, and a lintel.
    pub(super) fn door_frame(&mut self, a: (f64, f64), b: (f64, f64), floor_z: f64) {
        let p = |(x, y): (f64, f64), z: f64| Vector3::new(x, y, floor_z + z);
        self.bar("door frame", p(a, 0.0), p(a, 2.1), 1, 2.0, 2.0);
        self.bar("door frame", p(b, 0.0), p(b, 2.1), 1, 2.0, 2.0);
        self.bar("door frame", p(a, 2.1), p(b, 2.1), 1, 2.0, 2.0);
    }
}

/// Adds a flat area and returns its index.
pub(super) fn area(
    b: &mut Building,
    kind: AreaKind,
    rect: Rect,
    z: f64,
    floor: usize,
    zone: u32,
) -> usize {
    b.areas.push(Area {
        kind,
        rect,
        ground: Ground::Flat(z),
        floor,
        zone,
    });
    b.areas.len() - 1
}

/// A dog-leg staircase in plan: flight A in lane `lane_a` (a y range) from
/// `x_start` to `x_mid`, a 1.5 m half-landing beyond `x_mid`, flight B back
/// in `lane_b`; the floor landing lies before `x_start`.
pub(super) struct Staircase {
    pub(super) x_start: f64,
    pub(super) x_mid: f64,
    pub(super) lane_a: (f64, f64),
    pub(super) lane_b: (f64, f64),
}

impl Staircase {
    /// Adds the flights from storey `floor` (level `z`) to the next, `h`
    /// higher, to `b`, and returns the route from the floor landing up to
    /// the next storey's landing (same plan position, `h` higher).
    pub(super) fn build(
        &self,
        b: &mut Building,
        floor: usize,
        zone: u32,
        z: f64,
        h: f64,
    ) -> Vec<Vector3<f64>> {
        let Staircase {
            x_start,
            x_mid,
            lane_a,
            lane_b,
        } = *self;
        let dir = (x_mid - x_start).signum();
        let x_end = x_mid + 1.5 * dir;
        let ramp = |from: f64, to: f64, z_from: f64, z_to: f64| Ground::Ramp {
            along_x: true,
            from,
            to,
            z_from,
            z_to,
        };
        b.areas.push(Area {
            kind: AreaKind::Stairs,
            rect: Rect::new(x_start, lane_a.0, x_mid, lane_a.1),
            ground: ramp(x_start, x_mid, z, z + h / 2.0),
            floor,
            zone,
        });
        let landing = Rect::new(x_mid, lane_a.0.min(lane_b.0), x_end, lane_a.1.max(lane_b.1));
        area(b, AreaKind::Landing, landing, z + h / 2.0, floor, zone);
        b.areas.push(Area {
            kind: AreaKind::Stairs,
            rect: Rect::new(x_start, lane_b.0, x_mid, lane_b.1),
            ground: ramp(x_mid, x_start, z + h / 2.0, z + h),
            floor,
            zone,
        });
        let ya = (lane_a.0 + lane_a.1) / 2.0;
        let yb = (lane_b.0 + lane_b.1) / 2.0;
        let xt = x_mid + 0.75 * dir;
        // The floor landing's centre line, in line with each lane, so that
        // the walker lines up with a flight before taking it and never cuts
        // the corner of the stair well between the lanes.
        let xl = x_start - 0.75 * dir;
        vec![
            Vector3::new(xl, ya, z),
            Vector3::new(x_start, ya, z),
            Vector3::new(x_mid, ya, z + h / 2.0),
            Vector3::new(xt, ya, z + h / 2.0),
            Vector3::new(xt, yb, z + h / 2.0),
            Vector3::new(x_mid, yb, z + h / 2.0),
            Vector3::new(x_start, yb, z + h),
            Vector3::new(xl, yb, z + h),
        ]
    }
}

/// Columns on the line `(from, to)` every `step` metres, skipping
/// those whose centre is in walkable space; a column whose 0.4 m footprint
/// reaches into walkable space becomes an obstacle.
pub(super) fn column_line(
    s: &mut Sources,
    b: &mut Building,
    placed: &mut Vec<(f64, f64)>,
    (from, to): ((f64, f64), (f64, f64)),
    step: f64,
    z: (f64, f64),
    sigma: f64,
) {
    let len = (to.0 - from.0).hypot(to.1 - from.1);
    let n = (len / step).round().max(1.0) as usize;
    for i in 0..=n {
        let u = i as f64 / n as f64;
        let (x, y) = (from.0 + u * (to.0 - from.0), from.1 + u * (to.1 - from.1));
        if placed.iter().any(|&(px, py)| (px - x).hypot(py - y) < 1.0) {
            continue;
        }
        if b.areas.iter().any(|a| a.rect.contains(x, y)) {
            continue;
        }
        let foot = Rect::square(x, y, 0.4);
        if b.areas
            .iter()
            .any(|a| a.rect.distance(x, y) < 0.2 && a.rect.area() > 0.0)
        {
            b.obstacles.push(Obstacle {
                rect: foot,
                z0: z.0 - 1.0,
                z1: z.1 + 1.0,
            });
        }
        placed.push((x, y));
        s.column(x, y, z.0, z.1, 3.5, sigma);
    }
}

/// Objects along the long walls of corridor `rect` (just outside it, in
/// niches and rooms, never in walkable space), at random positions `every`
/// metres on average.
pub(super) fn wall_objects(
    s: &mut Sources,
    b: &Building,
    rect: Rect,
    area_index: usize,
    floor_z: f64,
    every: f64,
    kinds: &[(&'static str, f64, f64, f64, bool)],
) {
    let along_x = rect.x1 - rect.x0 >= rect.y1 - rect.y0;
    let (lo, hi) = if along_x {
        (rect.x0, rect.x1)
    } else {
        (rect.y0, rect.y1)
    };
    let count = ((hi - lo) / every).round() as usize;
    for _ in 0..count {
        let c = uniform(&mut s.rng, lo + 1.0, hi - 1.0);
        let side = s.rng.random_bool(0.5);
        let depth = uniform(&mut s.rng, 0.15, 0.6);
        let (x, y) = if along_x {
            (
                c,
                if side {
                    rect.y1 + depth
                } else {
                    rect.y0 - depth
                },
            )
        } else {
            (
                if side {
                    rect.x1 + depth
                } else {
                    rect.x0 - depth
                },
                c,
            )
        };
        let k = s.rng.random_range(0..kinds.len());
        let (kind, height, sigma, induced, movable) = kinds[k];
        if b.areas.iter().any(|a| a.rect.contains(x, y)) {
            continue;
        }
        let p = Vector3::new(x, y, floor_z + height);
        if movable {
            s.movable(kind, p, sigma, induced, area_index);
        } else {
            s.object(kind, p, sigma, induced);
        }
    }
}

/// Corridor objects: (kind, height above floor, σ A·m², induced A·m², movable).
pub(super) const CORRIDOR_OBJECTS: &[(&str, f64, f64, f64, bool)] = &[
    ("fire extinguisher", 0.6, 3.0, 1.0, false),
    ("fire extinguisher", 0.6, 3.0, 1.0, false),
    ("electrical cabinet", 1.2, 20.0, 10.0, false),
    ("locker", 1.0, 20.0, 10.0, true),
    ("printer", 0.8, 10.0, 5.0, true),
    ("trolley", 0.5, 8.0, 4.0, true),
    ("waste bin", 0.3, 2.0, 1.0, true),
    ("vending machine", 0.9, 50.0, 30.0, true),
];
