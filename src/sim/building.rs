//! Building geometry: where people can walk, and where the map has nodes.
//!
//! Walkable space is a union of axis-aligned rectangles ("areas": corridors,
//! rooms, halls, doorways, stair landings and flights), each with a ground
//! surface, flat or a ramp (a stair flight seen by a walker). Anything not
//! inside an area is wall, shaft or outside; walls have thickness (adjacent
//! rooms are separated by a gap that only doorway areas bridge), so a path
//! that crosses a wall leaves the union. Obstacles (columns, desks) are
//! rectangles with a height range inside areas.
//!
//! Stacked storeys overlap in plan; a point in space belongs to an area when
//! it lies above the area's rectangle at a height above its ground within the
//! band a walker's head can be in ([`HEAD_BAND`], or a robot's sensor:
//! [`Building::sensor_band`]), which tells the storeys apart.

use nalgebra::Vector3;
use serde::Serialize;
use std::collections::BTreeSet;

/// Heights above the ground (m) at which a walker's head-mounted or
/// hand-held sensor can be: from a low hand-held position to a tall person's
/// helmet.
pub const HEAD_BAND: (f64, f64) = (0.9, 2.4);

/// An axis-aligned rectangle in plan (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rect {
    /// Smallest x.
    pub x0: f64,
    /// Smallest y.
    pub y0: f64,
    /// Largest x.
    pub x1: f64,
    /// Largest y.
    pub y1: f64,
}

impl Rect {
    /// The rectangle `[x0, x1] × [y0, y1]` (corners in any order).
    pub fn new(x0: f64, y0: f64, x1: f64, y1: f64) -> Self {
        Self {
            x0: x0.min(x1),
            y0: y0.min(y1),
            x1: x0.max(x1),
            y1: y0.max(y1),
        }
    }

    /// The square of side `size` centred on `(x, y)`.
    pub fn square(x: f64, y: f64, size: f64) -> Self {
        let h = size / 2.0;
        Self::new(x - h, y - h, x + h, y + h)
    }

    /// Whether `(x, y)` lies inside (boundary included).
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }

    /// Distance from `(x, y)` to the rectangle (0 inside).
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        let dx = (self.x0 - x).max(x - self.x1).max(0.0);
        let dy = (self.y0 - y).max(y - self.y1).max(0.0);
        dx.hypot(dy)
    }

    /// The rectangle grown by `d` on every side (shrunk for negative `d`).
    pub fn expand(&self, d: f64) -> Self {
        Self {
            x0: self.x0 - d,
            y0: self.y0 - d,
            x1: self.x1 + d,
            y1: self.y1 + d,
        }
    }

    /// Area (m²).
    pub fn area(&self) -> f64 {
        (self.x1 - self.x0).max(0.0) * (self.y1 - self.y0).max(0.0)
    }

    /// The centre.
    pub fn centre(&self) -> (f64, f64) {
        ((self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0)
    }
}

/// The ground surface of an area.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Ground {
    /// A flat floor at height z (m).
    Flat(f64),
    /// A stair flight seen as a ramp: the ground rises linearly from `z_from`
    /// where the coordinate (x when `along_x`, else y) equals `from`, to
    /// `z_to` where it equals `to`.
    Ramp {
        /// Whether the flight runs along x (else along y).
        along_x: bool,
        /// Coordinate of the bottom end (m).
        from: f64,
        /// Coordinate of the top end (m).
        to: f64,
        /// Ground height at `from` (m).
        z_from: f64,
        /// Ground height at `to` (m).
        z_to: f64,
    },
}

impl Ground {
    /// The ground height at `(x, y)` (m).
    pub fn height(&self, x: f64, y: f64) -> f64 {
        match *self {
            Ground::Flat(z) => z,
            Ground::Ramp {
                along_x,
                from,
                to,
                z_from,
                z_to,
            } => {
                let c = if along_x { x } else { y };
                let u = ((c - from) / (to - from)).clamp(0.0, 1.0);
                z_from + u * (z_to - z_from)
            }
        }
    }
}

/// What an area is (for documentation, metadata and walk speed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum AreaKind {
    /// A corridor.
    Corridor,
    /// An office or other room.
    Room,
    /// A large open hall.
    Hall,
    /// A doorway through a wall.
    Door,
    /// A flat stair landing.
    Landing,
    /// A stair flight.
    Stairs,
}

/// One walkable rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Area {
    /// What it is.
    pub kind: AreaKind,
    /// Its extent in plan.
    pub rect: Rect,
    /// Its ground surface.
    pub ground: Ground,
    /// The storey it belongs to (a flight belongs to the storey it starts on).
    pub floor: usize,
    /// The zone it belongs to; modes choose which zones are mapped and which
    /// are walked by the query (see [`crate::sim::scene`]).
    pub zone: u32,
}

/// An obstacle inside walkable space.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Obstacle {
    /// Its footprint.
    pub rect: Rect,
    /// Bottom height (m).
    pub z0: f64,
    /// Top height (m).
    pub z1: f64,
}

/// A building: storeys, walkable areas and obstacles.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Building {
    /// Floor level of each storey (m), from the lowest.
    pub floors: Vec<f64>,
    /// Storey height, floor to floor (m).
    pub storey_height: f64,
    /// Walkable areas.
    pub areas: Vec<Area>,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Heights above the ground (m) at which the sensor can be:
    /// [`HEAD_BAND`] for people, lower for a robot.
    pub sensor_band: (f64, f64),
}

impl Building {
    /// A building of `floors` storeys `storey_height` apart, from level 0,
    /// with nothing walkable yet.
    pub fn empty(floors: usize, storey_height: f64) -> Self {
        Self {
            floors: (0..floors).map(|f| f as f64 * storey_height).collect(),
            storey_height,
            areas: Vec::new(),
            obstacles: Vec::new(),
            sensor_band: HEAD_BAND,
        }
    }

    /// The ground height under `(x, y)` closest to `z_hint`, over all areas
    /// containing the point; `None` outside walkable space.
    pub fn ground_near(&self, x: f64, y: f64, z_hint: f64) -> Option<f64> {
        self.areas
            .iter()
            .filter(|a| a.rect.contains(x, y))
            .map(|a| a.ground.height(x, y))
            .min_by(|a, b| (a - z_hint).abs().total_cmp(&(b - z_hint).abs()))
    }

    /// The area containing the sensor position `p`: above its rectangle, at
    /// a height above its ground within [`Building::sensor_band`].
    pub fn area_at(&self, p: &Vector3<f64>) -> Option<&Area> {
        self.areas.iter().find(|a| self.holds(a, p.x, p.y, p.z))
    }

    fn holds(&self, a: &Area, x: f64, y: f64, z: f64) -> bool {
        if !a.rect.contains(x, y) {
            return false;
        }
        let h = z - a.ground.height(x, y);
        (self.sensor_band.0..=self.sensor_band.1).contains(&h)
    }

    /// Whether a walker whose sensor is at `p` stands in free space with at
    /// least `clearance` to every wall and obstacle: `p` and the eight points
    /// at distance `clearance` around it (in plan, same height) each lie in
    /// some area ([`Building::area_at`]), and no obstacle whose height range
    /// meets the walker's body (from the ground to the sensor) lies within
    /// `clearance`.
    pub fn is_free(&self, p: &Vector3<f64>, clearance: f64) -> bool {
        let inside = |x: f64, y: f64| self.areas.iter().any(|a| self.holds(a, x, y, p.z));
        if !inside(p.x, p.y) {
            return false;
        }
        let diag = clearance / 2f64.sqrt();
        let probes = [
            (clearance, 0.0),
            (-clearance, 0.0),
            (0.0, clearance),
            (0.0, -clearance),
            (diag, diag),
            (diag, -diag),
            (-diag, diag),
            (-diag, -diag),
        ];
        if !probes.iter().all(|(dx, dy)| inside(p.x + dx, p.y + dy)) {
            return false;
        }
        let feet = p.z - self.sensor_band.1;
        !self
            .obstacles
            .iter()
            .any(|o| o.z1 > feet && o.z0 < p.z && o.rect.distance(p.x, p.y) < clearance)
    }

    /// The nodes of the paper's BCO lattice (step `lambda`, origin at
    /// (0, 0, 0), see [`crate::map::bco_lattice`]) inside the walkable volume
    /// of the areas of `zones`: above each area's rectangle shrunk by
    /// `inset`, at heights `band.0..=band.1` above its ground, and not inside
    /// an obstacle. Sorted by lattice index `(i, j, k)`, without duplicates
    /// where areas overlap.
    pub fn map_nodes(
        &self,
        zones: &[u32],
        lambda: f64,
        band: (f64, f64),
        inset: f64,
    ) -> Vec<Vector3<f64>> {
        let mut nodes = BTreeSet::new();
        for a in self.areas.iter().filter(|a| zones.contains(&a.zone)) {
            let r = a.rect.expand(-inset);
            let (i0, i1) = (
                (r.x0 / lambda).ceil() as i64,
                (r.x1 / lambda).floor() as i64,
            );
            let (j0, j1) = (
                (r.y0 / lambda).ceil() as i64,
                (r.y1 / lambda).floor() as i64,
            );
            for i in i0..=i1 {
                for j in j0..=j1 {
                    let (x, y) = (i as f64 * lambda, j as f64 * lambda);
                    let shift = if (i + j).rem_euclid(2) == 1 { 0.5 } else { 0.0 };
                    let g = a.ground.height(x, y);
                    let k0 = ((g + band.0) / lambda - shift - 1e-9).ceil() as i64;
                    let k1 = ((g + band.1) / lambda - shift + 1e-9).floor() as i64;
                    for k in k0..=k1 {
                        let z = (k as f64 + shift) * lambda;
                        let blocked = self
                            .obstacles
                            .iter()
                            .any(|o| z >= o.z0 && z <= o.z1 && o.rect.contains(x, y));
                        if !blocked {
                            nodes.insert((i, j, k));
                        }
                    }
                }
            }
        }
        nodes
            .into_iter()
            .map(|(i, j, k)| {
                let shift = if (i + j).rem_euclid(2) == 1 { 0.5 } else { 0.0 };
                Vector3::new(
                    i as f64 * lambda,
                    j as f64 * lambda,
                    (k as f64 + shift) * lambda,
                )
            })
            .collect()
    }

    /// The plan bounding box of all areas.
    pub fn footprint(&self) -> Rect {
        self.areas.iter().fold(
            Rect {
                x0: f64::INFINITY,
                y0: f64::INFINITY,
                x1: f64::NEG_INFINITY,
                y1: f64::NEG_INFINITY,
            },
            |acc, a| Rect {
                x0: acc.x0.min(a.rect.x0),
                y0: acc.y0.min(a.rect.y0),
                x1: acc.x1.max(a.rect.x1),
                y1: acc.y1.max(a.rect.y1),
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::bco_index;

    fn two_rooms() -> Building {
        // Two 4 m rooms separated by a 0.2 m wall with a 1 m door.
        Building {
            floors: vec![0.0],
            storey_height: 3.0,
            sensor_band: crate::sim::building::HEAD_BAND,
            areas: vec![
                Area {
                    kind: AreaKind::Room,
                    rect: Rect::new(0.0, 0.0, 4.0, 4.0),
                    ground: Ground::Flat(0.0),
                    floor: 0,
                    zone: 0,
                },
                Area {
                    kind: AreaKind::Room,
                    rect: Rect::new(4.2, 0.0, 8.2, 4.0),
                    ground: Ground::Flat(0.0),
                    floor: 0,
                    zone: 1,
                },
                Area {
                    kind: AreaKind::Door,
                    rect: Rect::new(4.0, 1.5, 4.2, 2.5),
                    ground: Ground::Flat(0.0),
                    floor: 0,
                    zone: 0,
                },
            ],
            obstacles: vec![Obstacle {
                rect: Rect::square(2.0, 3.0, 0.4),
                z0: 0.0,
                z1: 3.0,
            }],
        }
    }

    #[test]
    fn walls_doors_and_obstacles() {
        let b = two_rooms();
        let at = |x, y| Vector3::new(x, y, 1.6);
        assert!(b.is_free(&at(2.0, 1.0), 0.3));
        assert!(b.is_free(&at(4.1, 2.0), 0.3), "through the door");
        assert!(!b.is_free(&at(4.1, 0.5), 0.01), "inside the wall");
        assert!(!b.is_free(&at(3.9, 0.5), 0.3), "too close to the wall");
        assert!(!b.is_free(&at(2.0, 2.6), 0.3), "too close to the column");
        assert!(
            !b.is_free(&Vector3::new(2.0, 1.0, 3.0), 0.3),
            "head too high"
        );
    }

    #[test]
    fn map_nodes_are_on_the_bco_lattice_within_the_band() {
        let b = two_rooms();
        let lambda = 0.5;
        let nodes = b.map_nodes(&[0], lambda, (0.75, 2.0), 0.0);
        assert!(!nodes.is_empty());
        for p in &nodes {
            let (i, j, k) = bco_index(*p, Vector3::zeros(), lambda);
            let shift = if (i + j).rem_euclid(2) == 1 { 0.5 } else { 0.0 };
            let q = Vector3::new(i as f64, j as f64, k as f64 + shift) * lambda;
            assert!((p - q).norm() < 1e-12);
            assert!(p.z >= 0.75 - 1e-9 && p.z <= 2.0 + 1e-9);
            assert!(p.x <= 4.2 + 1e-9, "zone 1 is not mapped");
            assert!(Rect::square(2.0, 3.0, 0.4).distance(p.x, p.y) > 0.0 || p.z > 3.0);
        }
        // A 1.25 m band holds 3 nodes of every column, shifted or not
        // (12 nodes per m² for λ = 0.5); the column's own are all gone.
        let mut per_column = std::collections::BTreeMap::new();
        for p in &nodes {
            let key = ((p.x / lambda).round() as i64, (p.y / lambda).round() as i64);
            *per_column.entry(key).or_insert(0) += 1;
        }
        assert!(per_column.values().all(|&n| n == 3));
        assert!(
            !per_column.contains_key(&(4, 6)),
            "the column at (2, 3) has no nodes"
        );
        // 9 × 9 columns in the 4 m room (the door adds none), less the column's.
        assert_eq!(per_column.len(), 81 - 1);
    }

    #[test]
    fn ramps_interpolate_between_their_ends() {
        let g = Ground::Ramp {
            along_x: true,
            from: 2.0,
            to: 5.0,
            z_from: 0.0,
            z_to: 1.5,
        };
        assert_eq!(g.height(1.0, 0.0), 0.0);
        assert!((g.height(3.5, 7.0) - 0.75).abs() < 1e-12);
        assert_eq!(g.height(9.0, 0.0), 1.5);
    }
}
