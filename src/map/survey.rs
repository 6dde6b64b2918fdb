//! Mapping surveys with exact truth, shared by the map-building tests, the
//! benchmark and the measurements in `docs/map_build_results.md`: a
//! [`crate::fixtures`] dipole field, a walk through it (body poses in `w`),
//! and noisy body-frame magnetometer samples along the walk.

use crate::fixtures;
use crate::recording::{MagSample, PlacedSample, Recording};
use crate::sim::field::DipoleField;
use crate::trajectory::Trajectory;
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::path::Path;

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
/// ([`fixtures::dipole_field`]): a `seconds`-long walk ([`fixtures::walk`],
/// poses at 30 Hz) with a magnetometer at `rate` Hz whose samples carry
/// white Gaussian noise of std `noise` µT on each component.
pub fn survey(seed: u64, size: f64, dipoles: usize, seconds: f64, rate: f64, noise: f64) -> Survey {
    let field = fixtures::dipole_field(seed, size, dipoles);
    let poses = fixtures::walk(seed, size, seconds, 30.0);
    let mut mag = fixtures::magnetometer(&field, &poses, rate);
    if let Ok(normal) = Normal::new(0.0, noise) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x006e_015e);
        for m in &mut mag {
            m.field += Vector3::from_fn(|_, _| normal.sample(&mut rng));
        }
    }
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
