//! Analytic rooms: a few magnetised steel dipoles in the floor and ceiling
//! slabs of a square room plus a uniform background, sampled on the paper's
//! BCO lattice, and smooth walks through the room recorded in a gravity
//! frame offset by a known transform. Exact ground truth and fast to make:
//! the building blocks of the tests' scenarios
//! ([`testkit`](crate::testkit)), of `maght bench`'s synthetic maps and of
//! the library's example.

use crate::map::{MagneticMap, bco_lattice};
use crate::sim::field::{Dipole, DipoleField};
use crate::trajectory::{StampedPose, Trajectory};
use crate::transform::GravityTransform;
use nalgebra::{UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// A field over the box `[0, size] × [0, size] × [0, 3]` with `n` dipoles of
/// 100–600 A·m² in the floor (z = −0.3) and ceiling (z = 3.3) slabs, and
/// Earth's field (19, 2, −44) µT as background.
pub fn dipole_field(seed: u64, size: f64, n: usize) -> DipoleField {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dipoles = slab_dipoles(&mut rng, size, n);
    DipoleField {
        background: Vector3::new(19.0, 2.0, -44.0),
        dipoles,
    }
}

/// `n` dipoles of 100–600 A·m², random direction, uniformly placed over
/// `[0, size]²` in the floor (z = −0.3) or ceiling (z = 3.3) slab: the
/// steel of the fixtures and of `maght bench`'s synthetic rooms.
pub fn slab_dipoles(rng: &mut ChaCha8Rng, size: f64, n: usize) -> Vec<Dipole> {
    (0..n)
        .map(|_| {
            let z = if rng.random_bool(0.5) { -0.3 } else { 3.3 };
            let dir = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize();
            Dipole {
                position: Vector3::new(rng.random_range(0.0..size), rng.random_range(0.0..size), z),
                moment: dir * rng.random_range(100.0..600.0),
            }
        })
        .collect()
}

/// The field sampled on the BCO lattice of step `lambda` over the box
/// `[0, size]² × [z0, z1]`.
pub fn lattice_map(field: &DipoleField, size: f64, z: (f64, f64), lambda: f64) -> MagneticMap {
    let nodes = bco_lattice(
        Vector3::new(0.0, 0.0, z.0),
        Vector3::new(size, size, z.1),
        lambda,
    );
    let fields = nodes.iter().map(|p| field.field_at(p)).collect();
    MagneticMap {
        meta: crate::map::MapMeta::lattice(lambda),
        ..MagneticMap::new(nodes, fields)
    }
}

/// A smooth closed walk at about 1.2 m/s, 1.2 m above the floor, inside
/// `[margin, size − margin]²`, with a head-held sensor swaying in yaw, pitch
/// and roll. Sampled at `rate` Hz for `seconds`.
pub fn walk(seed: u64, size: f64, seconds: f64, rate: f64) -> Trajectory {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let (p1, p2, p3) = (
        rng.random_range(0.0..2.0 * PI),
        rng.random_range(0.0..2.0 * PI),
        rng.random_range(0.0..2.0 * PI),
    );
    let amp = size * 0.35;
    let c = size / 2.0;
    // A Lissajous-like curve; its speed is normalised below by re-timing.
    let curve = |u: f64| {
        Vector3::new(
            c + amp * (u + p1).sin() + 0.1 * amp * (3.0 * u + p3).sin(),
            c + amp * (2.0 * u + p2).sin(),
            1.2 + 0.03 * (5.0 * u).sin(),
        )
    };
    // Re-parametrise by arc length for a constant walking speed.
    let speed = 1.2;
    let fine = 20000;
    let mut arc = vec![0.0];
    let mut pts = vec![curve(0.0)];
    for i in 1..=fine {
        let p = curve(2.0 * PI * i as f64 / fine as f64);
        arc.push(arc[i - 1] + (p - pts[i - 1]).norm());
        pts.push(p);
    }
    let loop_len = arc[fine];
    let n = (seconds * rate) as usize;
    let at_arc = |s: f64| {
        let s = s.rem_euclid(loop_len);
        let k = arc.partition_point(|&a| a <= s).clamp(1, fine);
        let u = (s - arc[k - 1]) / (arc[k] - arc[k - 1]).max(1e-12);
        pts[k - 1].lerp(&pts[k], u)
    };
    let poses = (0..n)
        .map(|i| {
            let t = i as f64 / rate;
            let s = speed * t;
            let p = at_arc(s);
            let ahead = at_arc(s + 0.3) - p;
            let heading = ahead.y.atan2(ahead.x);
            let yaw = heading + 0.3 * (0.7 * t).sin();
            let pitch = 0.15 * (1.3 * t + 0.4).sin();
            let roll = 0.1 * (1.9 * t + 1.0).sin();
            StampedPose {
                t,
                position: p,
                rotation: UnitQuaternion::from_euler_angles(roll, pitch, yaw),
            }
        })
        .collect();
    Trajectory::new(poses)
}

/// Re-expresses body poses given in w in the frame a of `map_from_odom`.
pub fn to_odometry(ground_truth: &Trajectory, map_from_odom: &GravityTransform) -> Trajectory {
    let odom_from_map = map_from_odom.inverse();
    let r = odom_from_map.rotation();
    Trajectory::new(
        ground_truth
            .poses
            .iter()
            .map(|p| StampedPose {
                t: p.t,
                position: odom_from_map.apply(p.position),
                rotation: r * p.rotation,
            })
            .collect(),
    )
}

/// A random gravity transform with a translation of up to `reach` metres.
pub fn random_transform(seed: u64, reach: f64) -> GravityTransform {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7f4a);
    GravityTransform::new(
        rng.random_range(-reach..reach),
        rng.random_range(-reach..reach),
        rng.random_range(-reach / 10.0..reach / 10.0),
        rng.random_range(-PI..PI),
    )
}
