//! Alignment scenarios with exact ground truth, shared by the tests and the
//! sweep example: maps of one building's field (dipoles in the floor and
//! ceiling slabs plus Earth's field, [`crate::sim::room::dipole_field`]),
//! each sampled on its own BCO lattice in its own gravity frame — the
//! lattice is laid out in the map's frame, node positions are mapped into
//! the building frame `w` to evaluate the field, and the field vectors are
//! rotated back into the map's frame by the yaw — with optional Gaussian
//! noise on every field component.
//!
//! The same from the building simulator's scenes ([`scene_pair`],
//! [`scene_pair_from`]): the true field of a [`Scene`]'s sources over the
//! volume `maght simulate` maps, cut into two maps, each on its own lattice
//! in its own frame.

use crate::map::{MagneticMap, bco_lattice};
use crate::sim::building::Ground;
use crate::sim::field::{Dipole, DipoleField};
use crate::sim::room::{dipole_field, random_transform};
use crate::sim::scene::{MAP_BAND, MAP_INSET, Mode, Scene};
use crate::transform::GravityTransform;
use nalgebra::{Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Storey height of [`two_floor_building`] (m).
pub const FLOOR_HEIGHT: f64 = 3.6;

/// Walking-height band of the maps above a floor (m): the band
/// [`crate::testkit::room`] maps.
pub const BAND: (f64, f64) = (0.75, 1.75);

/// A building of side `size` with one dipole per 10 m² of floor
/// ([`dipole_field`]).
pub fn building(seed: u64, size: f64) -> DipoleField {
    dipole_field(seed, size, (size * size / 10.0).round() as usize)
}

/// Two storeys of [`building`]: the ground floor's sources, and another
/// seed's sources [`FLOOR_HEIGHT`] higher (the slab between the floors
/// holds both floors' sources).
pub fn two_floor_building(seed: u64, size: f64) -> DipoleField {
    let mut field = building(seed, size);
    let upper = building(seed ^ 0xF100_0001, size);
    field.dipoles.extend(upper.dipoles.iter().map(|d| Dipole {
        position: d.position + Vector3::new(0.0, 0.0, FLOOR_HEIGHT),
        moment: d.moment,
    }));
    field
}

/// The horizontal extent of a map, in the building frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Footprint {
    /// An axis-aligned rectangle `[min, max]`.
    Rect {
        /// Lower corner (x, y).
        min: [f64; 2],
        /// Upper corner (x, y).
        max: [f64; 2],
    },
    /// A disc.
    Disc {
        /// Centre (x, y).
        centre: [f64; 2],
        /// Radius (m).
        radius: f64,
    },
}

impl Footprint {
    /// Whether the horizontal point `(x, y)` lies inside.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        match *self {
            Footprint::Rect { min, max } => {
                (min[0]..=max[0]).contains(&x) && (min[1]..=max[1]).contains(&y)
            }
            Footprint::Disc { centre, radius } => {
                Vector2::new(x - centre[0], y - centre[1]).norm() <= radius
            }
        }
    }

    /// Corners of a horizontal bounding rectangle.
    fn corners(&self) -> [Vector2<f64>; 4] {
        let (lo, hi) = match *self {
            Footprint::Rect { min, max } => (min, max),
            Footprint::Disc { centre, radius } => (
                [centre[0] - radius, centre[1] - radius],
                [centre[0] + radius, centre[1] + radius],
            ),
        };
        [
            Vector2::new(lo[0], lo[1]),
            Vector2::new(hi[0], lo[1]),
            Vector2::new(lo[0], hi[1]),
            Vector2::new(hi[0], hi[1]),
        ]
    }
}

/// `field` (in `w`) sampled on the BCO lattice of step `lambda` laid out in
/// frame `m` (placed by `w_from_m`), over `footprint` and the height band
/// `z` (both in `w`); positions and fields in `m`, plus Gaussian noise of
/// standard deviation `noise` µT on every component (seeded by `seed`).
/// With `with_std` the map carries a `std` column equal to `noise`.
#[allow(clippy::too_many_arguments)]
pub fn sample_map(
    field: &DipoleField,
    footprint: &Footprint,
    z: (f64, f64),
    w_from_m: &GravityTransform,
    lambda: f64,
    noise: f64,
    seed: u64,
    with_std: bool,
) -> MagneticMap {
    let m_from_w = w_from_m.inverse();
    // The lattice box in m: the footprint's bounding rectangle mapped into m.
    let corners: Vec<Vector3<f64>> = footprint
        .corners()
        .iter()
        .flat_map(|c| [z.0, z.1].map(|h| m_from_w.apply(Vector3::new(c.x, c.y, h))))
        .collect();
    let lo = corners.iter().fold(corners[0], |a, c| a.inf(c));
    let hi = corners.iter().fold(corners[0], |a, c| a.sup(c));
    // The band's bottom is a lattice plane in m, so every map samples the
    // same heights above its floor.
    let lo = Vector3::new(lo.x, lo.y, z.0 - w_from_m.z);
    let hi = Vector3::new(hi.x, hi.y, z.1 - w_from_m.z);
    let noise_dist = Normal::new(0.0, noise.max(0.0)).ok();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0015_E5EE_D000);
    let mut map = MagneticMap::default();
    for p in bco_lattice(lo, hi, lambda) {
        let pw = w_from_m.apply(p);
        if !footprint.contains(pw.x, pw.y) {
            continue;
        }
        let mut f = m_from_w.rotate(field.field_at(&pw));
        if let Some(d) = &noise_dist {
            if noise > 0.0 {
                f += Vector3::new(d.sample(&mut rng), d.sample(&mut rng), d.sample(&mut rng));
            }
        }
        map.positions.push(p);
        map.fields.push(f);
    }
    if with_std {
        map.std = Some(vec![noise.max(0.0); map.len()]);
    }
    map
}

/// Two maps and the truth that links them.
#[derive(Debug, Clone)]
pub struct MapPair {
    /// Map A, in its frame.
    pub a: MagneticMap,
    /// Map B, in its frame.
    pub b: MagneticMap,
    /// The true `a_from_b`.
    pub a_from_b: GravityTransform,
    /// Fraction of B's nodes whose footprint point lies inside A's.
    pub overlap: f64,
}

/// Side of the building of [`overlapping_pair`] (m).
pub const PAIR_BUILDING: f64 = 44.0;
/// Map A of [`overlapping_pair`]: a 20 m square.
pub const PAIR_A: Footprint = Footprint::Rect {
    min: [4.0, 8.0],
    max: [24.0, 28.0],
};
/// Radius of map B of [`overlapping_pair`] (m).
pub const PAIR_B_RADIUS: f64 = 9.0;

/// The fraction of a disc of radius `radius` whose centre lies `d` beyond
/// a straight edge that is on the far side of the edge (a circular segment).
fn segment_fraction(d: f64, radius: f64) -> f64 {
    let u = (d / radius).clamp(-1.0, 1.0);
    (u.acos() - u * (1.0 - u * u).sqrt()) / std::f64::consts::PI
}

/// A pair of maps of one building: A a 20 m square ([`PAIR_A`]), B a disc of
/// radius 9 m ([`PAIR_B_RADIUS`]) placed across A's east edge so that about
/// `overlap` (0 to 1) of its area lies inside A, each in a random frame
/// (translations up to 100 m, any yaw), with `noise` µT per component.
pub fn overlapping_pair(seed: u64, overlap: f64, noise: f64, with_std: bool) -> MapPair {
    let field = building(seed, PAIR_BUILDING);
    let disc = pair_disc(overlap);
    pair_from(&field, &field, disc, seed, noise, with_std)
}

/// B's disc for a target overlap with [`PAIR_A`].
pub fn pair_disc(overlap: f64) -> Footprint {
    let Footprint::Rect { min, max } = PAIR_A else {
        unreachable!("PAIR_A is a rectangle")
    };
    let (east, cy) = (max[0], (min[1] + max[1]) / 2.0);
    let centre_x = if overlap >= 1.0 {
        (min[0] + max[0]) / 2.0
    } else {
        // The fraction inside A falls from 1 to 0 as the centre moves
        // east by d from −R to R: bisect on d.
        let (mut lo, mut hi) = (-PAIR_B_RADIUS, PAIR_B_RADIUS);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if segment_fraction(mid, PAIR_B_RADIUS) > overlap {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        east + 0.5 * (lo + hi)
    };
    Footprint::Disc {
        centre: [centre_x, cy],
        radius: PAIR_B_RADIUS,
    }
}

/// A over [`PAIR_A`] in `field_a`, B over `disc` in `field_b` (at the same
/// heights, or a floor up with `z_b`), in random frames drawn from `seed`.
pub fn pair_from(
    field_a: &DipoleField,
    field_b: &DipoleField,
    disc: Footprint,
    seed: u64,
    noise: f64,
    with_std: bool,
) -> MapPair {
    pair_at_heights(field_a, field_b, disc, BAND, seed, noise, with_std)
}

/// Like [`pair_from`] with B's height band `z_b` in `w`.
pub fn pair_at_heights(
    field_a: &DipoleField,
    field_b: &DipoleField,
    disc: Footprint,
    z_b: (f64, f64),
    seed: u64,
    noise: f64,
    with_std: bool,
) -> MapPair {
    let w_from_a = random_transform(seed.wrapping_mul(2).wrapping_add(1), 100.0);
    let w_from_b = random_transform(seed.wrapping_mul(2).wrapping_add(2), 100.0);
    let a = sample_map(
        field_a,
        &PAIR_A,
        BAND,
        &w_from_a,
        0.5,
        noise,
        seed ^ 0xA,
        with_std,
    );
    let b = sample_map(
        field_b,
        &disc,
        z_b,
        &w_from_b,
        0.5,
        noise,
        seed ^ 0xB,
        with_std,
    );
    let overlap = b
        .positions
        .iter()
        .filter(|p| {
            let pw = w_from_b.apply(**p);
            // The lattice's top layer lands on BAND.1 up to rounding.
            PAIR_A.contains(pw.x, pw.y) && (BAND.0 - 1e-6..=BAND.1 + 1e-6).contains(&pw.z)
        })
        .count() as f64
        / b.len().max(1) as f64;
    MapPair {
        a,
        b,
        a_from_b: w_from_a.inverse().compose(&w_from_b),
        overlap,
    }
}

/// The part of a simulator scene ([`crate::sim::scene::Scene`]) a map of
/// [`scene_map`] covers, in the building frame `w`: the walkable volume of
/// the scene's mapped zones (the volume `maght simulate` maps: areas shrunk
/// by [`MAP_INSET`], heights [`MAP_BAND`] above the ground, obstacles
/// excluded) with `x` in `x.0..=x.1`, on storey `floor` only when given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneRegion {
    /// The range of the building's `x` kept (m).
    pub x: (f64, f64),
    /// Only the flat-floored areas of this storey (stair flights and
    /// landings excluded, so that two storeys share no node); `None`: all
    /// storeys and stairs.
    pub floor: Option<usize>,
}

impl SceneRegion {
    /// The whole mapped volume.
    pub const ALL: SceneRegion = SceneRegion {
        x: (f64::NEG_INFINITY, f64::INFINITY),
        floor: None,
    };

    /// Whether the point `p` (in `w`) lies in the region of `scene`.
    pub fn contains(&self, scene: &Scene, p: &Vector3<f64>) -> bool {
        if !(self.x.0..=self.x.1).contains(&p.x) {
            return false;
        }
        let b = &scene.building;
        let mapped = &scene.zones(Mode::Normal).mapped;
        let in_area = b.areas.iter().any(|a| {
            if !mapped.contains(&a.zone) || !a.rect.expand(-MAP_INSET).contains(p.x, p.y) {
                return false;
            }
            if let Some(f) = self.floor
                && !(a.floor == f && matches!(a.ground, Ground::Flat(_)))
            {
                return false;
            }
            let h = p.z - a.ground.height(p.x, p.y);
            (MAP_BAND.0 - 1e-6..=MAP_BAND.1 + 1e-6).contains(&h)
        });
        in_area
            && !b
                .obstacles
                .iter()
                .any(|o| p.z >= o.z0 && p.z <= o.z1 && o.rect.contains(p.x, p.y))
    }
}

/// The true field of `scene` (its survey-time sources, without the map
/// errors `maght simulate` adds) sampled on the BCO lattice of step
/// `lambda` laid out in frame `m` (placed by `w_from_m`), at the lattice
/// nodes inside `region`; positions and fields in `m` (field vectors
/// rotated by the yaw), plus Gaussian noise of standard deviation `noise`
/// µT on every component (seeded by `seed`). The lattice's planes lie at the
/// band's bottom above each storey (storeys are a whole number of λ apart
/// in the scenes), so every map samples the same heights above its floor,
/// while its columns follow its own frame.
pub fn scene_map(
    scene: &Scene,
    region: &SceneRegion,
    w_from_m: &GravityTransform,
    lambda: f64,
    noise: f64,
    seed: u64,
) -> MagneticMap {
    let m_from_w = w_from_m.inverse();
    let fp = scene.building.footprint();
    let (x0, x1) = (fp.x0.max(region.x.0), fp.x1.min(region.x.1));
    let floors = &scene.building.floors;
    let (z0, z1) = match region.floor {
        Some(f) => (floors[f] + MAP_BAND.0, floors[f] + MAP_BAND.1),
        None => (
            floors.first().copied().unwrap_or(0.0) + MAP_BAND.0,
            floors.last().copied().unwrap_or(0.0) + MAP_BAND.1,
        ),
    };
    let mut map = MagneticMap::default();
    if x0 > x1 {
        return map;
    }
    let corners: Vec<Vector3<f64>> = [(x0, fp.y0), (x1, fp.y0), (x0, fp.y1), (x1, fp.y1)]
        .iter()
        .flat_map(|&(x, y)| [z0, z1].map(|h| m_from_w.apply(Vector3::new(x, y, h))))
        .collect();
    let lo = corners.iter().fold(corners[0], |a, c| a.inf(c));
    let hi = corners.iter().fold(corners[0], |a, c| a.sup(c));
    let lo = Vector3::new(lo.x, lo.y, z0 - w_from_m.z);
    let hi = Vector3::new(hi.x, hi.y, z1 - w_from_m.z);
    let (nodes, places): (Vec<_>, Vec<_>) = bco_lattice(lo, hi, lambda)
        .into_iter()
        .map(|p| (p, w_from_m.apply(p)))
        .filter(|(_, pw)| region.contains(scene, pw))
        .unzip();
    let fields = scene.field.field_at_many(&places);
    let noise_dist = Normal::new(0.0, noise.max(0.0)).ok();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5CE7_E5EE_D000);
    for (p, b) in nodes.into_iter().zip(fields) {
        let mut f = m_from_w.rotate(b);
        if let Some(d) = &noise_dist
            && noise > 0.0
        {
            f += Vector3::new(d.sample(&mut rng), d.sample(&mut rng), d.sample(&mut rng));
        }
        map.positions.push(p);
        map.fields.push(f);
    }
    map
}

/// Share of a scene's map nodes (ordered by `x`) that map A of
/// [`scene_pair`] covers: the west 60 %.
pub const SCENE_A_SHARE: f64 = 0.6;
/// Share of a scene's map nodes that map B of [`scene_pair`] covers.
pub const SCENE_B_SHARE: f64 = 0.4;

/// A pair of maps of one simulator scene, each on its own lattice in its
/// own random frame (translations up to 100 m, any yaw, drawn from `seed`)
/// with `noise` µT per component: A the west [`SCENE_A_SHARE`] of the
/// scene's mapped nodes (a cut across `x`), B a slab across `x` holding
/// [`SCENE_B_SHARE`] of them placed so that about `overlap` (0 to 1) of
/// its nodes lie west of A's cut. The cuts are quantiles of `x` over the
/// nodes `maght simulate` maps (every storey and the stairs).
pub fn scene_pair(scene: &Scene, overlap: f64, noise: f64, seed: u64) -> MapPair {
    let mut xs: Vec<f64> = scene
        .map_nodes(&scene.zones(Mode::Normal).mapped, 0.5)
        .iter()
        .map(|p| p.x)
        .collect();
    xs.sort_by(f64::total_cmp);
    let q = |f: f64| xs[((xs.len() - 1) as f64 * f.clamp(0.0, 1.0)).round() as usize];
    let overlap = overlap.clamp(0.0, 1.0);
    let cut = q(SCENE_A_SHARE);
    let region_a = SceneRegion {
        x: (f64::NEG_INFINITY, cut),
        floor: None,
    };
    let region_b = SceneRegion {
        x: (
            q(SCENE_A_SHARE - overlap * SCENE_B_SHARE),
            q(SCENE_A_SHARE + (1.0 - overlap) * SCENE_B_SHARE),
        ),
        floor: None,
    };
    scene_pair_from(scene, &region_a, scene, &region_b, noise, seed)
}

/// A over `region_a` of `scene_a`, B over `region_b` of `scene_b` (λ = 0.5
/// m), each on its own lattice in its own random frame drawn from `seed`,
/// with `noise` µT per component. The pair's `overlap` is the fraction of
/// B's nodes whose building point lies in `region_a`, and 0 when the scenes
/// differ (other kind or seed): then no transform links the maps and
/// `a_from_b` only relates the two frames as drawn. Negative pairs: two
/// scenes, or one scene's storeys (`floor` 1 and 2).
pub fn scene_pair_from(
    scene_a: &Scene,
    region_a: &SceneRegion,
    scene_b: &Scene,
    region_b: &SceneRegion,
    noise: f64,
    seed: u64,
) -> MapPair {
    let w_from_a = random_transform(seed.wrapping_mul(2).wrapping_add(1), 100.0);
    let w_from_b = random_transform(seed.wrapping_mul(2).wrapping_add(2), 100.0);
    let a = scene_map(scene_a, region_a, &w_from_a, 0.5, noise, seed ^ 0xA);
    let b = scene_map(scene_b, region_b, &w_from_b, 0.5, noise, seed ^ 0xB);
    let same = scene_a.kind == scene_b.kind && scene_a.seed == scene_b.seed;
    let overlap = if same {
        b.positions
            .iter()
            .filter(|p| region_a.contains(scene_a, &w_from_b.apply(**p)))
            .count() as f64
            / b.len().max(1) as f64
    } else {
        0.0
    };
    MapPair {
        a,
        b,
        a_from_b: w_from_a.inverse().compose(&w_from_b),
        overlap,
    }
}
