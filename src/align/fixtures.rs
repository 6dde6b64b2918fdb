//! Alignment scenarios with exact ground truth, shared by the tests and the
//! sweep example: maps of one building's field (dipoles in the floor and
//! ceiling slabs plus Earth's field, [`crate::fixtures::dipole_field`]),
//! each sampled on its own BCO lattice in its own gravity frame — the
//! lattice is laid out in the map's frame, node positions are mapped into
//! the building frame `w` to evaluate the field, and the field vectors are
//! rotated back into the map's frame by the yaw — with optional Gaussian
//! noise on every field component.

use crate::fixtures::{dipole_field, random_transform};
use crate::map::{MagneticMap, bco_lattice};
use crate::sim::field::{Dipole, DipoleField};
use crate::transform::GravityTransform;
use nalgebra::{Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Storey height of [`two_floor_building`] (m).
pub const FLOOR_HEIGHT: f64 = 3.6;

/// Walking-height band of the maps above a floor (m): the band
/// [`crate::fixtures::room`] maps.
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
