//! Fitting the confidence model and choosing the rejection threshold from
//! labelled windows (`maght calibrate`).
//!
//! Windows come in [`Group`]s — a scene in one mode, or a region of a
//! survey — each with its counts of windows and of windows inside the map,
//! and its windows that had a cluster, labelled correct or not. The model is
//! fitted on the groups that are not held out ([`fit`]); the operating point
//! ([`operating_point`]) is the lowest threshold at which **every** such
//! group meets its goal (a quiet group must not hide a noisy one): windows
//! inside the map at least `min_precision` precise, walks outside it at
//! most `max_unmapped_fp` false positives per window; the held-out groups
//! then say how well both transfer ([`Calibration`]).

use super::{ConfidenceModel, Features, INPUTS, sigmoid};
use serde::Serialize;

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

/// The labelled windows of one group.
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    /// What the windows are (e.g. the scene's name): the curves of
    /// precision against recall are drawn per scene.
    pub scene: String,
    /// Which part of it (e.g. the simulation mode).
    pub mode: String,
    /// Whether the walk is outside the map, where every found window is a
    /// false positive (the goal is then a false-positive rate).
    pub unmapped: bool,
    /// Held out: not fitted on, only checked.
    pub held_out: bool,
    /// Windows in the group.
    pub windows: usize,
    /// Windows inside the map.
    pub inside: usize,
    /// The windows with a cluster: their features and whether their pose
    /// is correct.
    pub labelled: Vec<(Features, bool)>,
}

/// Counts of a set of groups at one threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rates {
    /// The threshold on the probability of being correct.
    pub threshold: f64,
    /// Windows.
    pub windows: usize,
    /// Windows inside the map.
    pub inside: usize,
    /// Windows found (a cluster with a probability at or above the threshold).
    pub found: usize,
    /// Found windows that are correct.
    pub correct: usize,
    /// correct / inside (0 without windows inside).
    pub recall: f64,
    /// correct / found (1 when nothing is found).
    pub precision: f64,
    /// Wrong found windows per window.
    pub false_positive_rate: f64,
}

/// The rates of `groups` pooled, at `threshold`.
pub fn rates(groups: &[&Group], model: &ConfidenceModel, threshold: f64) -> Rates {
    let (mut windows, mut inside, mut found, mut correct) = (0, 0, 0, 0);
    for g in groups {
        windows += g.windows;
        inside += g.inside;
        for (features, ok) in &g.labelled {
            if model.probability(features) >= threshold {
                found += 1;
                correct += *ok as usize;
            }
        }
    }
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    Rates {
        threshold,
        windows,
        inside,
        found,
        correct,
        recall: ratio(correct, inside),
        precision: if found == 0 {
            1.0
        } else {
            ratio(correct, found)
        },
        false_positive_rate: ratio(found - correct, windows),
    }
}

/// What the operating point must achieve in every fitted group.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Goals {
    /// Largest false-positive rate on walks outside the map (per window).
    pub max_unmapped_fp: f64,
    /// Smallest precision inside the map.
    pub min_precision: f64,
}

/// The thresholds tried, 0.00 to 0.99 in steps of 0.01.
fn thresholds() -> impl Iterator<Item = f64> + Clone {
    (0..=99).map(|i| i as f64 / 100.0)
}

/// The lowest threshold (0.00 … 0.99) at which every group of `groups`
/// meets `goals` (0.99 when none does).
pub fn operating_point(groups: &[&Group], model: &ConfidenceModel, goals: &Goals) -> f64 {
    let meets = |t: f64| {
        groups.iter().all(|g| {
            let r = rates(&[g], model, t);
            if g.unmapped {
                r.false_positive_rate <= goals.max_unmapped_fp
            } else {
                r.precision >= goals.min_precision
            }
        })
    };
    thresholds().find(|&t| meets(t)).unwrap_or(0.99)
}

/// One group before and after rejection at the operating point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupReport {
    /// [`Group::scene`].
    pub scene: String,
    /// [`Group::mode`].
    pub mode: String,
    /// [`Group::held_out`].
    pub held_out: bool,
    /// Every cluster kept (threshold 0).
    pub without_rejection: Rates,
    /// At the operating point.
    pub with_rejection: Rates,
}

/// A fitted model, its operating point, and how both do on every group.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The fitted model.
    pub model: ConfidenceModel,
    /// The operating point (`--min-confidence`).
    pub min_confidence: f64,
    /// Every group before and after rejection.
    pub groups: Vec<GroupReport>,
    /// Reliability of the probabilities on the held-out groups (10 bins).
    pub reliability: Vec<ReliabilityBin>,
    /// Per scene, precision and recall over the threshold (every 0.05) on
    /// the held-out groups inside the map.
    pub precision_recall: Vec<(String, Vec<Rates>)>,
}

impl Calibration {
    /// Fits the model on the groups that are not held out (ridge penalty
    /// `ridge`), chooses the operating point for `goals`, and checks both on
    /// every group.
    pub fn run(groups: &[Group], goals: &Goals, ridge: f64) -> Calibration {
        let train: Vec<(Features, bool)> = groups
            .iter()
            .filter(|g| !g.held_out)
            .flat_map(|g| g.labelled.iter().copied())
            .collect();
        let model = fit(&train, ridge);
        let fitted: Vec<&Group> = groups.iter().filter(|g| !g.held_out).collect();
        let min_confidence = operating_point(&fitted, &model, goals);
        let reports = groups
            .iter()
            .map(|g| GroupReport {
                scene: g.scene.clone(),
                mode: g.mode.clone(),
                held_out: g.held_out,
                without_rejection: rates(&[g], &model, 0.0),
                with_rejection: rates(&[g], &model, min_confidence),
            })
            .collect();
        let held_out: Vec<(f64, bool)> = groups
            .iter()
            .filter(|g| g.held_out)
            .flat_map(|g| g.labelled.iter().map(|(f, ok)| (model.probability(f), *ok)))
            .collect();
        let mut scenes: Vec<&str> = Vec::new();
        for g in groups {
            if !scenes.contains(&g.scene.as_str()) {
                scenes.push(&g.scene);
            }
        }
        // Only scenes with held-out mapped groups: a scene (or folder) that
        // was only fitted on has nothing to report here, and its empty rates
        // would read as recall 0 at precision 1.
        let precision_recall = scenes
            .iter()
            .filter_map(|&scene| {
                let gs: Vec<&Group> = groups
                    .iter()
                    .filter(|g| g.held_out && g.scene == scene && !g.unmapped)
                    .collect();
                if gs.is_empty() {
                    return None;
                }
                let points = thresholds()
                    .step_by(5)
                    .map(|t| rates(&gs, &model, t))
                    .collect();
                Some((scene.to_string(), points))
            })
            .collect();
        Calibration {
            model,
            min_confidence,
            groups: reports,
            reliability: reliability(&held_out, 10),
            precision_recall,
        }
    }

    /// The report as markdown: the operating point, every group before and
    /// after rejection, the reliability table and the precision-recall
    /// points, under an HTML comment holding `command`.
    pub fn markdown(&self, command: &str) -> String {
        let threshold = self.min_confidence;
        let mut md = format!(
            "<!-- {command} -->\n\nOperating point: `--min-confidence {threshold:.2}`.\n\n"
        );
        md.push_str("| scene | mode | seeds | windows | inside | recall before → after | precision before → after | FP rate before → after |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n");
        for r in &self.groups {
            let (a, b) = (&r.without_rejection, &r.with_rejection);
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {:.3} → {:.3} | {:.3} → {:.3} | {:.4} → {:.4} |\n",
                r.scene,
                r.mode,
                if r.held_out { "held out" } else { "fit" },
                a.windows,
                a.inside,
                a.recall,
                b.recall,
                a.precision,
                b.precision,
                a.false_positive_rate,
                b.false_positive_rate
            ));
        }
        md.push_str("\nReliability (held-out seeds):\n\n| predicted | windows | mean predicted | observed |\n| --- | --- | --- | --- |\n");
        for b in &self.reliability {
            md.push_str(&format!(
                "| {:.1}–{:.1} | {} | {:.3} | {:.3} |\n",
                b.lo, b.hi, b.count, b.predicted, b.observed
            ));
        }
        md.push_str("\nPrecision–recall over the threshold (held-out seeds, mapped modes):\n\n| scene | threshold | recall | precision |\n| --- | --- | --- | --- |\n");
        for (scene, points) in &self.precision_recall {
            for r in points.iter().step_by(2) {
                md.push_str(&format!(
                    "| {scene} | {:.2} | {:.3} | {:.3} |\n",
                    r.threshold, r.recall, r.precision
                ));
            }
        }
        md
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::confidence::Features;

    #[test]
    fn logistic_fit_recovers_a_known_model() {
        // Windows whose correctness depends on the relative inliers only.
        let truth = ConfidenceModel {
            bias: -5.0,
            weights: [0.0, 0.0, 10.0, 0.0, 0.0, 0.0],
        };
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut data = Vec::new();
        for i in 0..4000 {
            let u: f64 = rng.random();
            let f = Features {
                relative_inliers: (i % 100) as f64 / 100.0,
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

    /// The precision–recall table lists only scenes with held-out mapped
    /// windows: a scene that was only fitted on has no row (it used to read
    /// recall 0 at precision 1 at every threshold).
    #[test]
    fn precision_recall_skips_scenes_that_were_only_fitted() {
        let labelled: Vec<(Features, bool)> = (0..200)
            .map(|i| {
                let f = Features {
                    relative_inliers: (i % 20) as f64 / 20.0,
                    coverage: 1.0,
                    ..Features::default()
                };
                (f, i % 20 >= 8)
            })
            .collect();
        let group = |scene: &str, held_out| Group {
            scene: scene.into(),
            mode: "normal".into(),
            unmapped: false,
            held_out,
            windows: labelled.len(),
            inside: labelled.len(),
            labelled: labelled.clone(),
        };
        let goals = Goals {
            max_unmapped_fp: 0.01,
            min_precision: 0.95,
        };
        let c = Calibration::run(
            &[
                group("run1", false),
                group("run2", false),
                group("run3", true),
            ],
            &goals,
            1e-3,
        );
        let scenes: Vec<&str> = c.precision_recall.iter().map(|(s, _)| s.as_str()).collect();
        assert_eq!(scenes, ["run3"]);
        assert!(
            c.precision_recall[0].1[0].recall > 0.5,
            "{:?}",
            c.precision_recall[0].1[0]
        );
        assert!(!c.markdown("test").contains("| run1 | 0."));
    }
}
