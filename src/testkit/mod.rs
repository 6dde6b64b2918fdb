//! Test utilities (the `testkit` feature, on for the crate's own tests,
//! benches and examples): small scenarios with exact ground truth built from
//! the analytic rooms of [`sim::room`](crate::sim::room), mapping surveys for
//! the map-building tests, and pairs of maps for the alignment tests
//! ([`align_pairs`]).

pub mod align_pairs;
pub mod map_check;

use crate::io::dataset::{Dataset, DatasetFiles, write_dataset};
use crate::map::MagneticMap;
use crate::recording::{MagSample, PlacedSample, Recording};
use crate::sim::field::DipoleField;
use crate::sim::room::{dipole_field, lattice_map, to_odometry, walk};
use crate::sim::sensor::{Magnetometer, ideal_magnetometer, sample_poses};
use crate::trajectory::Trajectory;
use crate::transform::GravityTransform;
use nalgebra::UnitQuaternion;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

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
    let mag = ideal_magnetometer(&field, &ground_truth, 100.0);
    Scenario {
        field,
        map,
        ground_truth,
        odometry,
        mag,
        map_from_odom,
    }
}

/// A mapping survey: the truth and what a mapping run would record.
#[derive(Debug, Clone)]
pub struct Survey {
    /// The true field.
    pub field: DipoleField,
    /// Body poses in `w` (as `maght map build --poses` reads them).
    pub poses: Trajectory,
    /// Noisy body-frame magnetometer samples (as `--mag` reads them).
    pub mag: Vec<MagSample>,
    /// The samples placed in `w` (position and field), as the build sees them.
    pub samples: Vec<PlacedSample>,
}

/// A survey of a `size` × `size` m room holding `dipoles` dipoles
/// ([`dipole_field`]): a `seconds`-long walk ([`walk`],
/// poses at 30 Hz) with a magnetometer at `rate` Hz whose samples carry
/// white Gaussian noise of std `noise` µT on each component.
pub fn survey(seed: u64, size: f64, dipoles: usize, seconds: f64, rate: f64, noise: f64) -> Survey {
    let field = dipole_field(seed, size, dipoles);
    let poses = walk(seed, size, seconds, 30.0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x006e_015e);
    let mag = Magnetometer::white_noise(noise).record(
        &sample_poses(&poses, rate),
        &field,
        rate,
        &mut rng,
    );
    let samples = Recording::new(
        &poses,
        &mag,
        &UnitQuaternion::identity(),
        0.5,
        Path::new("survey"),
    )
    .map(|r| r.samples)
    .unwrap_or_default();
    Survey {
        field,
        poses,
        mag,
        samples,
    }
}

/// The samples of a recorded folder placed at their reference poses: `gt.tum`
/// (body poses in `w`) and `mag.csv` (magnetometer = body frame) in `dir`,
/// down-sampled at `lambda` — a survey's `mapping/` folder, or a query's
/// held-out passes, as the map-building examples score them.
pub fn placed_at_ground_truth(dir: &Path, lambda: f64) -> crate::Result<Vec<PlacedSample>> {
    let (poses_path, mag_path) = (dir.join("gt.tum"), dir.join("mag.csv"));
    let poses = crate::io::tum::read_tum(&poses_path)?;
    let mag = crate::io::mag_csv::read_mag(&mag_path)?;
    let recording = Recording::from_files(
        &poses,
        &poses_path,
        &mag,
        &mag_path,
        &UnitQuaternion::identity(),
        lambda,
    )?;
    Ok(recording.samples)
}

/// Writes a scenario in the contract's formats into `dir` (`map.csv`,
/// `odo.tum`, `mag.csv`, `gt.tum`; see [`write_dataset`]).
pub fn write_scenario(scenario: &Scenario, dir: &Path) -> crate::Result<DatasetFiles> {
    write_dataset(
        dir,
        &Dataset {
            map: &scenario.map,
            odometry: &scenario.odometry,
            mag: &scenario.mag,
            ground_truth: &scenario.ground_truth,
            mapping: None,
        },
    )
}
