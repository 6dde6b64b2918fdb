//! The simulated magnetometer: body-frame samples of a [`Field`] along a
//! walk's poses, with the errors of a real sensor — white noise, a constant
//! hard-iron bias that drifts slowly, a soft-iron matrix — or without them.
//! The simulator's survey and query recordings, the analytic rooms of
//! [`room`](super::room) and the benchmarks all record through
//! [`Magnetometer::record`].

use super::field::Field;
use super::random::{normal, normal3};
use crate::recording::MagSample;
use crate::trajectory::{StampedPose, Trajectory};
use nalgebra::{Matrix3, Vector3};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Magnetometer noise model of the simulator's recordings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SensorParams {
    /// White noise (µT per axis, per sample).
    pub noise: f64,
    /// Constant bias, drawn once per recording (µT per axis, σ): the
    /// residual of a hard-iron calibration.
    pub bias: f64,
    /// Bias random walk (µT per axis per √s): temperature drift.
    pub bias_drift: f64,
    /// Residual soft-iron error: σ of the entries of the symmetric matrix
    /// `E` in `(I + E)·B` (fraction), drawn once per recording. A spherical
    /// calibration leaves 0.5–1 %, i.e. 0.2–0.5 µT that turn with the head.
    pub soft_iron: f64,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            noise: 0.4,
            bias: 0.3,
            bias_drift: 0.005,
            soft_iron: 0.005,
        }
    }
}

/// One magnetometer's errors, drawn or chosen: each part is either present
/// (and then draws from the noise stream as it records) or absent.
#[derive(Debug, Clone, PartialEq)]
pub struct Magnetometer {
    /// White noise σ per axis (µT).
    noise: Option<f64>,
    /// Initial bias (µT, body frame) and its random walk (µT per √s).
    bias: Option<(Vector3<f64>, f64)>,
    /// The soft-iron matrix applied to the true body-frame field.
    soft_iron: Option<Matrix3<f64>>,
}

impl Magnetometer {
    /// A perfect sensor: the true field in the body frame.
    pub fn ideal() -> Self {
        Self {
            noise: None,
            bias: None,
            soft_iron: None,
        }
    }

    /// A sensor with white noise of σ `noise` µT per axis only.
    pub fn white_noise(noise: f64) -> Self {
        Self {
            noise: Some(noise),
            ..Self::ideal()
        }
    }

    /// A sensor whose constant errors are drawn from `params` with `rng`
    /// (the bias, then the soft-iron matrix); [`record`](Self::record) then
    /// adds the bias drift and the white noise from the same stream.
    pub fn draw(params: &SensorParams, rng: &mut ChaCha8Rng) -> Self {
        let bias = normal3(rng, params.bias);
        let e = Matrix3::from_fn(|_, _| normal(rng) * params.soft_iron);
        Self {
            noise: Some(params.noise),
            bias: Some((bias, params.bias_drift)),
            soft_iron: Some(Matrix3::identity() + (e + e.transpose()) * 0.5),
        }
    }

    /// The bias at the start of a recording (zero without one).
    pub fn initial_bias(&self) -> Vector3<f64> {
        self.bias.map_or_else(Vector3::zeros, |(b, _)| b)
    }

    /// Body-frame samples of `field` at `poses` (in time order, `rate` Hz
    /// apart for the bias drift), drawing the random parts from `rng`.
    pub fn record(
        &self,
        poses: &[StampedPose],
        field: &impl Field,
        rate: f64,
        rng: &mut ChaCha8Rng,
    ) -> Vec<MagSample> {
        let positions: Vec<Vector3<f64>> = poses.iter().map(|p| p.position).collect();
        let fields = field.field_at_many(&positions);
        let mut bias = self.initial_bias();
        let dt_sqrt = (1.0 / rate).sqrt();
        poses
            .iter()
            .zip(fields)
            .map(|(p, b)| {
                let mut m = p.rotation.inverse() * b;
                if let Some(s) = &self.soft_iron {
                    m = s * m;
                }
                if let Some((_, drift)) = self.bias {
                    bias += normal3(rng, drift * dt_sqrt);
                    m += bias;
                }
                if let Some(noise) = self.noise {
                    m += normal3(rng, noise);
                }
                MagSample { t: p.t, field: m }
            })
            .collect()
    }
}

/// The poses of `trajectory` every `1 / rate` s from its first timestamp
/// to its last (interpolated), the times at which a magnetometer at `rate`
/// Hz samples.
pub fn sample_poses(trajectory: &Trajectory, rate: f64) -> Vec<StampedPose> {
    let Some((t0, t1)) = trajectory.span() else {
        return Vec::new();
    };
    let n = ((t1 - t0) * rate).floor() as usize + 1;
    (0..n)
        .filter_map(|i| trajectory.interpolate(t0 + i as f64 / rate))
        .collect()
}

/// Noise-free body-frame samples of `field` along `trajectory` at `rate` Hz.
pub fn ideal_magnetometer(
    field: &impl Field,
    trajectory: &Trajectory,
    rate: f64,
) -> Vec<MagSample> {
    let poses = sample_poses(trajectory, rate);
    // An ideal sensor draws nothing: any generator will do.
    let mut unused = rand::SeedableRng::seed_from_u64(0);
    Magnetometer::ideal().record(&poses, field, rate, &mut unused)
}
