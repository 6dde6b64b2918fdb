//! The localizer's last step: from [`Candidate`]s, which hold what a
//! window's cluster says, to decided [`WindowResult`]s, which say whether
//! the pose is reported.
//!
//! A window's decision needs its neighbours along the recording (the
//! [`agreement`](crate::confidence::Features::agreement) feature): up to
//! [`NEIGHBOURS`] windows on either side whose cluster gives the same pose
//! within [`AGREE_M`] and [`AGREE_DEG`] at this window's barycentre. The
//! confidence model then scores the window, and windows below
//! `min_confidence` are reported as `none`. [`Sequencer`] does the same for
//! a recording streamed in chunks, with the same output whatever the
//! chunking.

use super::{Candidate, WindowConfidence, WindowResult};
use crate::confidence::{AGREE_DEG, AGREE_M, ConfidenceModel, NEIGHBOURS};
use crate::transform::{GravityTransform, angle_diff};

/// Decides `candidates`, consecutive windows of one recording in order:
/// adds to every window with a cluster its agreement with its neighbours,
/// scores it with `model`, and reports `none` for those below
/// `min_confidence`. `before` and `after` are up to [`NEIGHBOURS`] windows
/// on either side that are decided elsewhere but count as neighbours (the
/// chunks of a streamed recording). Deterministic: a window's decision
/// depends on its own and its neighbours' clusters only.
pub fn decide(
    candidates: &[Candidate],
    before: &[Candidate],
    after: &[Candidate],
    model: &ConfidenceModel,
    min_confidence: f64,
) -> Vec<WindowResult> {
    let context: Vec<Option<GravityTransform>> = before
        .iter()
        .chain(candidates)
        .chain(after)
        .map(|c| c.cluster.as_ref().map(|p| p.map_from_odom))
        .collect();
    let offset = before.len();
    let yaw_tol = AGREE_DEG.to_radians();
    candidates
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let confidence = c.cluster.as_ref().map(|pose| {
                let k = i + offset;
                let lo = k.saturating_sub(NEIGHBOURS);
                let hi = (k + NEIGHBOURS).min(context.len() - 1);
                let slots = hi - lo;
                let here = pose.map_from_odom;
                let agreeing = (lo..=hi)
                    .filter(|&j| j != k)
                    .filter_map(|j| context[j])
                    .filter(|t| {
                        (t.apply(pose.centre) - here.apply(pose.centre)).norm() <= AGREE_M
                            && angle_diff(t.yaw, here.yaw).abs() <= yaw_tol
                    })
                    .count();
                let mut features = pose.features;
                features.agreement = if slots == 0 {
                    0.0
                } else {
                    agreeing as f64 / slots as f64
                };
                WindowConfidence {
                    score: model.score(&features),
                    probability: model.probability(&features),
                    features,
                    candidate: here,
                }
            });
            WindowResult {
                window: c.window,
                t_start: c.t_start,
                t_end: c.t_end,
                pose: confidence
                    .as_ref()
                    .filter(|conf| conf.probability >= min_confidence)
                    .map(|conf| conf.candidate),
                samples: c.samples,
                votes: c.votes,
                cluster_size: c.cluster_size,
                runner_up: c.runner_up,
                confidence,
            }
        })
        .collect()
}

/// Decides streamed windows of one recording: feed chunks in order with
/// [`Sequencer::push`], which returns the windows whose neighbours are all
/// known, decided; [`Sequencer::finish`] returns the rest. The output is the
/// same as one [`decide`] over the whole recording, whatever the chunking.
pub struct Sequencer {
    model: ConfidenceModel,
    min_confidence: f64,
    /// The last decided windows (context for the next ones).
    history: Vec<Candidate>,
    /// Windows waiting for their neighbours after them.
    pending: Vec<Candidate>,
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
    pub fn push(&mut self, candidates: Vec<Candidate>) -> Vec<WindowResult> {
        self.pending.extend(candidates);
        if self.pending.len() <= NEIGHBOURS {
            return Vec::new();
        }
        let ready = self.pending.len() - NEIGHBOURS;
        let tail = self.pending.split_off(ready);
        let done = std::mem::replace(&mut self.pending, tail);
        let out = decide(
            &done,
            &self.history,
            &self.pending,
            &self.model,
            self.min_confidence,
        );
        self.remember(done);
        out
    }

    /// Decides and returns the remaining windows.
    pub fn finish(self) -> Vec<WindowResult> {
        decide(
            &self.pending,
            &self.history,
            &[],
            &self.model,
            self.min_confidence,
        )
    }

    fn remember(&mut self, decided: Vec<Candidate>) {
        self.history.extend(decided);
        let keep = self.history.len().saturating_sub(NEIGHBOURS);
        self.history.drain(..keep);
    }
}
