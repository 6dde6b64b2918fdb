//! Small analytic scenarios with exact ground truth, shared by the tests and
//! the benchmarks: a field of a few dipoles plus a uniform background,
//! sampled on the paper's BCO lattice, and a walk through it recorded by
//! odometry in a gravity frame offset by a known transform.

use crate::map::{MagneticMap, bco_lattice};
use crate::recording::MagSample;
use crate::sim::field::{Dipole, DipoleField};
use crate::trajectory::{StampedPose, Trajectory};
use crate::transform::GravityTransform;
use nalgebra::{UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// A map, a recording and the truth that links them.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The field the map and the recording were sampled from.
    pub field: DipoleField,
    /// The map (frame w).
    pub map: MagneticMap,
    /// Body poses in w.
    pub ground_truth: Trajectory,
    /// Body poses in the odometry frame a.
    pub odometry: Trajectory,
    /// Body-frame magnetometer samples.
    pub mag: Vec<MagSample>,
    /// The true `T_wa`.
    pub map_from_odom: GravityTransform,
}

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
    MagneticMap::new(nodes, fields)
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

/// Body-frame magnetometer samples of `field` along `ground_truth` at `rate` Hz.
pub fn magnetometer(field: &DipoleField, ground_truth: &Trajectory, rate: f64) -> Vec<MagSample> {
    let Some((t0, t1)) = ground_truth.span() else {
        return Vec::new();
    };
    let n = ((t1 - t0) * rate).floor() as usize + 1;
    (0..n)
        .filter_map(|i| {
            let t = t0 + i as f64 / rate;
            let pose = ground_truth.interpolate(t)?;
            let b = field.field_at(&pose.position);
            Some(MagSample {
                t,
                field: pose.rotation.inverse() * b,
            })
        })
        .collect()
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

/// The oracle scenario: a 20 m × 20 m room (see [`room`]).
pub fn oracle(seed: u64, map_from_odom: GravityTransform) -> Scenario {
    room(seed, 20.0, 60.0, map_from_odom)
}

/// A square room of side `size` whose floor and ceiling slabs hold one
/// dipole of 100–600 A·m² per 10 m² (anomalies of several µT at walking
/// height, as near reinforced concrete), its map on the BCO lattice
/// (λ = 0.5, z from 0.75 to 1.75 m around the walking height), and a walk of
/// `seconds` recorded in the frame a of `map_from_odom`: odometry at 30 Hz,
/// magnetometer at 100 Hz. A 32 m room has a map of about 11 000 nodes,
/// the size of the paper's corridor map.
pub fn room(seed: u64, size: f64, seconds: f64, map_from_odom: GravityTransform) -> Scenario {
    room_walk(seed, seed, size, seconds, map_from_odom)
}

/// Like [`room`], with the walk drawn from its own seed: several walks
/// through one room share one map.
pub fn room_walk(
    field_seed: u64,
    walk_seed: u64,
    size: f64,
    seconds: f64,
    map_from_odom: GravityTransform,
) -> Scenario {
    let field = dipole_field(field_seed, size, (size * size / 10.0).round() as usize);
    let map = lattice_map(&field, size, (0.75, 1.75), 0.5);
    let ground_truth = walk(walk_seed, size, seconds, 30.0);
    let odometry = to_odometry(&ground_truth, &map_from_odom);
    let mag = magnetometer(&field, &ground_truth, 100.0);
    Scenario {
        field,
        map,
        ground_truth,
        odometry,
        mag,
        map_from_odom,
    }
}

/// Paths of a scenario written to disk by [`write_files`].
#[derive(Debug, Clone)]
pub struct ScenarioFiles {
    /// The map CSV.
    pub map: std::path::PathBuf,
    /// The odometry (TUM, frame a).
    pub odometry: std::path::PathBuf,
    /// The magnetometer CSV (body frame).
    pub mag: std::path::PathBuf,
    /// The ground truth (TUM, frame w).
    pub ground_truth: std::path::PathBuf,
}

/// Writes a scenario in the contract's formats into `dir`
/// (`map.csv`, `odo.tum`, `mag.csv`, `gt.tum`).
pub fn write_files(scenario: &Scenario, dir: &std::path::Path) -> crate::Result<ScenarioFiles> {
    use crate::io::{mag_csv, map_csv, tum};
    let files = ScenarioFiles {
        map: dir.join("map.csv"),
        odometry: dir.join("odo.tum"),
        mag: dir.join("mag.csv"),
        ground_truth: dir.join("gt.tum"),
    };
    map_csv::write_map(&files.map, &scenario.map)?;
    tum::write_tum(&files.odometry, &scenario.odometry.poses)?;
    mag_csv::write_mag(&files.mag, &scenario.mag)?;
    tum::write_tum(&files.ground_truth, &scenario.ground_truth.poses)?;
    Ok(files)
}
