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
//!   within [`INLIER_REL`] of the window's own field variation, the ratio
//!   of that variation to the RMS of the residuals, and the fraction of
//!   measurements that land on the map at all.
//!
//! Every model input is scale-free ([`Features::inputs`]): fields are
//! compared with the window's own variation, votes are counted per
//! measurement, so the same model holds for a 0.1 m lab lattice sampled
//! at 100 Hz and a 0.5 m building lattice at 10 Hz, a phone and a fluxgate
//! (EXPERIMENTS.md, section 8, measures that transfer).
//!
//! A logistic model turns them into the probability that the window is
//! correct (translation error below 1 m and yaw error below 12°). Its
//! coefficients, [`ConfidenceModel::default`], were fitted by
//! `maght calibrate` on the simulated buildings and the robot lab (normal,
//! unmapped and changed modes, 6 and 12 m windows) and checked on held-out
//! seeds and on real walks; see EXPERIMENTS.md.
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
pub const INPUTS: usize = 6;

/// The absolute inlier threshold of [`Features::inlier_fraction`] (µT),
/// reported for people reading results; the model uses the relative one.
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
    /// Fraction of the window's votes in the selected cluster.
    #[serde(default)]
    pub vote_share: f64,
    /// Fraction of measurements whose field residual at the pose is below
    /// [`INLIER_REL`] times [`variation`](Self::variation): agreement
    /// measured against how much the field varies, not in µT, so that it
    /// means the same for a steep lab field and a quiet hall, a phone and a
    /// fluxgate.
    #[serde(default)]
    pub relative_inliers: f64,
}

/// A residual below this fraction of the window's field variation counts
/// for [`Features::relative_inliers`].
pub const INLIER_REL: f64 = 0.3;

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
        let mean = points.iter().map(|(_, m)| m).sum::<Vector3<f64>>() / n;
        let variation = (points
            .iter()
            .map(|(_, m)| (m - mean).norm_squared())
            .sum::<f64>()
            / n)
            .sqrt();
        let relative = INLIER_REL * variation;
        let (mut inside, mut inliers, mut rel, mut sq) = (0usize, 0usize, 0usize, 0.0);
        for (p, m) in points {
            if let Some(b) = interp.field(&map_from_centred.apply(*p)) {
                let r = (b - map_from_centred.rotate(*m)).norm();
                inside += 1;
                sq += r * r;
                if r <= INLIER_UT {
                    inliers += 1;
                }
                if r <= relative {
                    rel += 1;
                }
            }
        }
        Features {
            vote_share: if votes > 0 {
                cluster as f64 / votes as f64
            } else {
                0.0
            },
            relative_inliers: rel as f64 / n,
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

    /// The model's inputs: the features that mean the same whatever the
    /// lattice step, window length, sampling rate, sensor or site,
    /// clamped and scaled to order one so that one outlying window cannot
    /// dominate a fit. Fields are compared with the window's own field
    /// variation, never in µT; votes per measurement, never in total (the
    /// total grows with the map). [`residual_rms`](Features::residual_rms),
    /// [`inlier_fraction`](Features::inlier_fraction),
    /// [`vote_share`](Features::vote_share) and
    /// [`log_votes_per_sample`](Features::log_votes_per_sample) are reported
    /// but not used: each depends on the sensor or the map's size, and the
    /// model fitted on them did not transfer (EXPERIMENTS.md, section 8).
    pub fn inputs(&self) -> [f64; INPUTS] {
        let rms = self.residual_rms.max(0.1);
        [
            self.agreement,
            (self.variation.max(0.1) / rms).ln().clamp(-3.0, 5.0) / 2.0,
            self.relative_inliers,
            self.coverage,
            self.cluster_per_sample.min(40.0) / 10.0,
            self.runner_up_ratio.min(1.0),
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
    /// The built-in model, fitted by `maght calibrate --scene
    /// corridor,atrium,offices,lab --lengths 6,12` (the buildings at
    /// λ = 0.5, the robot lab at λ = 0.1; normal, unmapped and changed
    /// modes; seeds 1–2) and checked on seed 3 and on the real walks of
    /// `tests/data/kok2024`, which it never saw. See EXPERIMENTS.md,
    /// section 8, and `docs/results/calibration/`.
    fn default() -> Self {
        Self {
            bias: -8.435,
            weights: [4.090, 7.538, 4.482, 2.679, -1.334, -1.680],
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
