//! How sure we are: features of a window's outcome, a calibrated
//! probability that the pose is correct, and the rejection rule.
//!
//! The paper's rule — the largest cluster wins — reports a pose for almost
//! every window of a walk where the map has no data, and the paper names a
//! rejection criterion as future work. A wrong cluster is a coincidence of
//! votes; a right one is a pose at which the whole window's field agrees
//! with the map. So the features are of two kinds:
//!
//! - the votes: how many fall in the winning cluster per measurement, how
//!   large the runner-up is relative to it, how many votes were cast;
//! - the field at the final pose: the fraction of measurements whose 3-D
//!   field (rotated by the estimated yaw) agrees with the map's field model
//!   within [`INLIER_UT`], the RMS of those residuals, and the fraction of
//!   measurements that land on the map at all.
//!
//! A logistic model turns them into the probability that the window is
//! correct (translation error below 1 m and yaw error below 12°). Its
//! coefficients, [`ConfidenceModel::default`], were fitted by
//! `maght calibrate` on simulated buildings (all scenes, normal, unmapped
//! and changed modes) and checked on held-out seeds; see EXPERIMENTS.md.
//! Windows below `--min-confidence` are reported as `none`; the decision
//! itself, which also needs the neighbouring windows, is the localizer's
//! last step ([`localizer::decision`](crate::localizer::decision)).
//! [`calibration`] fits the model and chooses the threshold.

pub mod calibration;

use crate::map::interp::FieldInterpolator;
use crate::transform::GravityTransform;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Number of model inputs.
pub const INPUTS: usize = 8;

/// A measurement agrees with the map when its field residual is below this (µT).
pub const INLIER_UT: f64 = 3.0;

/// The features of one found window.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Features {
    /// Fraction of measurements whose field agrees with the map at the pose.
    pub inlier_fraction: f64,
    /// RMS of the field residuals of the measurements on the map (µT).
    pub residual_rms: f64,
    /// Fraction of measurements that land on the map at the pose.
    pub coverage: f64,
    /// Votes in the selected cluster per measurement.
    pub cluster_per_sample: f64,
    /// Votes in the second largest cluster over votes in the largest.
    pub runner_up_ratio: f64,
    /// ln(votes per measurement).
    pub log_votes_per_sample: f64,
    /// RMS deviation of the window's measured fields from their mean (µT):
    /// how much the field varies along the walk. Agreement with the map
    /// means more where the field varies more: in a flat field every pose
    /// fits.
    pub variation: f64,
    /// Fraction of the neighbouring windows (up to [`NEIGHBOURS`] on each
    /// side along the recording) whose cluster gives the same pose, within
    /// [`AGREE_M`] and [`AGREE_DEG`] at this window's barycentre. Windows a
    /// metre apart share most of their measurements, so a real pose repeats
    /// from window to window while a coincidence of votes does not. Set by
    /// the decision step; 0 for a window judged alone.
    pub agreement: f64,
}

/// Neighbouring windows compared on each side.
pub const NEIGHBOURS: usize = 3;
/// Largest translation difference of agreeing neighbours (m).
pub const AGREE_M: f64 = 1.0;
/// Largest yaw difference of agreeing neighbours (degrees).
pub const AGREE_DEG: f64 = 5.0;

impl Features {
    /// The features of a window with `samples` measurements `(position,
    /// field)` in its re-centred frame, at the pose `map_from_centred`.
    pub fn measure(
        interp: &FieldInterpolator,
        points: &[(Vector3<f64>, Vector3<f64>)],
        map_from_centred: &GravityTransform,
        votes: usize,
        cluster: usize,
        runner_up: usize,
    ) -> Features {
        let n = points.len().max(1) as f64;
        let (mut inside, mut inliers, mut sq) = (0usize, 0usize, 0.0);
        for (p, m) in points {
            if let Some(b) = interp.field(&map_from_centred.apply(*p)) {
                let r = (b - map_from_centred.rotate(*m)).norm();
                inside += 1;
                sq += r * r;
                if r <= INLIER_UT {
                    inliers += 1;
                }
            }
        }
        let mean = points.iter().map(|(_, m)| m).sum::<Vector3<f64>>() / n;
        let variation = (points
            .iter()
            .map(|(_, m)| (m - mean).norm_squared())
            .sum::<f64>()
            / n)
            .sqrt();
        Features {
            variation,
            inlier_fraction: inliers as f64 / n,
            residual_rms: if inside > 0 {
                (sq / inside as f64).sqrt()
            } else {
                0.0
            },
            coverage: inside as f64 / n,
            cluster_per_sample: cluster as f64 / n,
            runner_up_ratio: if cluster > 0 {
                runner_up as f64 / cluster as f64
            } else {
                1.0
            },
            log_votes_per_sample: ((votes.max(1)) as f64 / n).ln(),
            agreement: 0.0,
        }
    }

    /// The model's inputs: the features, clamped and scaled to order one so
    /// that one outlying window cannot dominate a fit.
    pub fn inputs(&self) -> [f64; INPUTS] {
        let rms = self.residual_rms.max(0.5);
        [
            self.agreement,
            (self.variation.max(0.5) / rms).ln().clamp(-3.0, 5.0) / 2.0,
            self.inlier_fraction,
            self.residual_rms.min(20.0) / 10.0,
            self.coverage,
            self.cluster_per_sample.min(40.0) / 10.0,
            self.runner_up_ratio.min(1.0),
            self.log_votes_per_sample.clamp(-5.0, 10.0) / 5.0,
        ]
    }
}

/// A logistic model `P(correct) = σ(bias + w · inputs)` and its operating
/// point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConfidenceModel {
    /// Intercept.
    pub bias: f64,
    /// Weights of [`Features::inputs`].
    pub weights: [f64; INPUTS],
}

impl Default for ConfidenceModel {
    /// The built-in model, fitted by `maght calibrate` (defaults: corridor,
    /// atrium and offices in normal, unmapped and changed modes, seeds 1–2,
    /// 12 m windows; checked on seed 3). See EXPERIMENTS.md.
    fn default() -> Self {
        Self {
            bias: -8.816,
            weights: [2.928, 6.128, 5.123, -0.861, 1.030, 0.125, -1.556, 2.277],
        }
    }
}

impl ConfidenceModel {
    /// The score (log-odds that the window is correct).
    pub fn score(&self, f: &Features) -> f64 {
        let x = f.inputs();
        self.bias + self.weights.iter().zip(x).map(|(w, x)| w * x).sum::<f64>()
    }

    /// The probability that the window is correct.
    pub fn probability(&self, f: &Features) -> f64 {
        sigmoid(self.score(f))
    }
}

pub(crate) fn sigmoid(s: f64) -> f64 {
    1.0 / (1.0 + (-s).exp())
}
