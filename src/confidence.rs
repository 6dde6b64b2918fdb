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
//! Windows below `--min-confidence` are reported as `none`.

use crate::localizer::WindowResult;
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
    /// [`decide`]; 0 for a window judged alone.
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

fn sigmoid(s: f64) -> f64 {
    1.0 / (1.0 + (-s).exp())
}

/// Adds to every window with a cluster its agreement with its neighbours,
/// scores it with `model`, and reports `none` for those below
/// `min_confidence`. `results` are consecutive windows of one recording in
/// order; `before` and `after` are up to [`NEIGHBOURS`] windows on either
/// side of them that are judged elsewhere but count as neighbours (the
/// chunks of a streamed recording). Deterministic: a window's decision
/// depends on its own and its neighbours' clusters only.
pub fn decide(
    results: &mut [WindowResult],
    before: &[WindowResult],
    after: &[WindowResult],
    model: &ConfidenceModel,
    min_confidence: f64,
) {
    let context: Vec<Option<(GravityTransform, bool)>> = before
        .iter()
        .chain(results.iter())
        .chain(after)
        .map(|r| r.confidence.map(|c| (c.candidate, true)))
        .collect();
    let offset = before.len();
    let yaw_tol = AGREE_DEG.to_radians();
    for (i, r) in results.iter_mut().enumerate() {
        let Some(c) = r.confidence.as_mut() else {
            r.pose = None;
            continue;
        };
        let k = i + offset;
        let lo = k.saturating_sub(NEIGHBOURS);
        let hi = (k + NEIGHBOURS).min(context.len() - 1);
        let slots = hi - lo;
        let agreeing = (lo..=hi)
            .filter(|&j| j != k)
            .filter_map(|j| context[j])
            .filter(|(t, _)| {
                (t.apply(c.centre) - c.candidate.apply(c.centre)).norm() <= AGREE_M
                    && crate::transform::angle_diff(t.yaw, c.candidate.yaw).abs() <= yaw_tol
            })
            .count();
        c.features.agreement = if slots == 0 {
            0.0
        } else {
            agreeing as f64 / slots as f64
        };
        c.score = model.score(&c.features);
        c.probability = model.probability(&c.features);
        r.pose = (c.probability >= min_confidence).then_some(c.candidate);
    }
}

/// Decides streamed windows of one recording: feed chunks in order with
/// [`Sequencer::push`], which returns the windows whose neighbours are all
/// known, decided; [`Sequencer::finish`] returns the rest. The output is the
/// same as one [`decide`] over the whole recording, whatever the chunking.
pub struct Sequencer {
    model: ConfidenceModel,
    min_confidence: f64,
    /// The last decided windows (context for the next ones).
    history: Vec<WindowResult>,
    /// Windows waiting for their neighbours after them.
    pending: Vec<WindowResult>,
}

impl Sequencer {
    /// A sequencer applying `model` and `min_confidence`.
    pub fn new(model: ConfidenceModel, min_confidence: f64) -> Self {
        Self {
            model,
            min_confidence,
            history: Vec::new(),
            pending: Vec::new(),
        }
    }

    /// Adds the next windows; returns those now decided, in order.
    pub fn push(&mut self, results: Vec<WindowResult>) -> Vec<WindowResult> {
        self.pending.extend(results);
        if self.pending.len() <= NEIGHBOURS {
            return Vec::new();
        }
        let ready = self.pending.len() - NEIGHBOURS;
        let (done, after) = self.pending.split_at_mut(ready);
        decide(done, &self.history, after, &self.model, self.min_confidence);
        let tail = self.pending.split_off(ready);
        let out = std::mem::replace(&mut self.pending, tail);
        self.remember(&out);
        out
    }

    /// Decides and returns the remaining windows.
    pub fn finish(mut self) -> Vec<WindowResult> {
        let mut rest = std::mem::take(&mut self.pending);
        decide(
            &mut rest,
            &self.history,
            &[],
            &self.model,
            self.min_confidence,
        );
        rest
    }

    fn remember(&mut self, decided: &[WindowResult]) {
        self.history.extend_from_slice(decided);
        let keep = self.history.len().saturating_sub(NEIGHBOURS);
        self.history.drain(..keep);
    }
}

/// Fits a logistic model to labelled windows by iteratively reweighted least
/// squares (Newton's method on the log-likelihood) with a small ridge
/// penalty `l2` on the weights (not the bias), which keeps the fit finite
/// when the classes separate.
pub fn fit(data: &[(Features, bool)], l2: f64) -> ConfidenceModel {
    use nalgebra::{SMatrix, SVector};
    const D: usize = INPUTS + 1;
    let rows: Vec<(SVector<f64, D>, f64)> = data
        .iter()
        .map(|(f, y)| {
            let x = f.inputs();
            let mut v = SVector::<f64, D>::zeros();
            v[0] = 1.0;
            for k in 0..INPUTS {
                v[k + 1] = x[k];
            }
            (v, if *y { 1.0 } else { 0.0 })
        })
        .collect();
    let mut beta = SVector::<f64, D>::zeros();
    for _ in 0..50 {
        let mut h = SMatrix::<f64, D, D>::zeros();
        let mut g = SVector::<f64, D>::zeros();
        for (x, y) in &rows {
            let p = sigmoid(beta.dot(x));
            let w = (p * (1.0 - p)).max(1e-9);
            h += w * x * x.transpose();
            g += (y - p) * x;
        }
        for k in 1..D {
            h[(k, k)] += l2;
            g[k] -= l2 * beta[k];
        }
        let Some(step) = h.cholesky().map(|c| c.solve(&g)) else {
            break;
        };
        beta += step;
        if step.norm() < 1e-9 {
            break;
        }
    }
    ConfidenceModel {
        bias: beta[0],
        weights: std::array::from_fn(|k| beta[k + 1]),
    }
}

/// One bin of a reliability diagram.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReliabilityBin {
    /// Lower edge of the predicted probability.
    pub lo: f64,
    /// Upper edge.
    pub hi: f64,
    /// Windows in the bin.
    pub count: usize,
    /// Mean predicted probability.
    pub predicted: f64,
    /// Observed fraction correct.
    pub observed: f64,
}

/// Reliability diagram of predicted probabilities against outcomes, in
/// `bins` equal-width bins (empty bins are left out).
pub fn reliability(pred: &[(f64, bool)], bins: usize) -> Vec<ReliabilityBin> {
    (0..bins)
        .filter_map(|b| {
            let (lo, hi) = (b as f64 / bins as f64, (b + 1) as f64 / bins as f64);
            let inside: Vec<&(f64, bool)> = pred
                .iter()
                .filter(|(p, _)| *p >= lo && (*p < hi || (b + 1 == bins && *p <= hi)))
                .collect();
            (!inside.is_empty()).then(|| ReliabilityBin {
                lo,
                hi,
                count: inside.len(),
                predicted: inside.iter().map(|(p, _)| p).sum::<f64>() / inside.len() as f64,
                observed: inside.iter().filter(|(_, y)| *y).count() as f64 / inside.len() as f64,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logistic_fit_recovers_a_known_model() {
        // Windows whose correctness depends on the inlier fraction only.
        let truth = ConfidenceModel {
            bias: -5.0,
            weights: [0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        };
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut data = Vec::new();
        for i in 0..4000 {
            let u: f64 = rng.random();
            let f = Features {
                inlier_fraction: (i % 100) as f64 / 100.0,
                coverage: 1.0,
                ..Features::default()
            };
            data.push((f, u < truth.probability(&f)));
        }
        let m = fit(&data, 1e-6);
        assert!((m.weights[2] - 10.0).abs() < 1.5, "{m:?}");
        assert!((m.bias - truth.bias).abs() < 1.5, "{m:?}");
        let bins = reliability(
            &data
                .iter()
                .map(|(f, y)| (m.probability(f), *y))
                .collect::<Vec<_>>(),
            10,
        );
        for b in bins.iter().filter(|b| b.count > 200) {
            assert!((b.predicted - b.observed).abs() < 0.08, "{b:?}");
        }
    }
}
