//! Step 2 of alignment: the found probes' transforms clustered in the
//! paper's R⁵ embedding, the largest cluster averaged into one transform,
//! and which probes agree with the final one (see the
//! [module documentation](super)).

use super::{CONSENSUS_MIN_PTS, PreparedMap};
use crate::cluster::{NOISE, dbscan_points};
use crate::localizer::PreparedWindow;
use crate::transform::GravityTransform;
use nalgebra::Vector3;
use serde::Serialize;

/// The R⁵ image of `a_from_b` evaluated at `pivot` (in B), relative to
/// `offset` (in A) so that f32 keeps millimetres far from the origin.
fn embed_at(t: &GravityTransform, pivot: &Vector3<f64>, offset: &Vector3<f64>, r: f64) -> [f32; 5] {
    let q = t.apply(*pivot) - offset;
    [
        q.x as f32,
        q.y as f32,
        q.z as f32,
        (r * t.yaw.cos()) as f32,
        (r * t.yaw.sin()) as f32,
    ]
}

/// Members of the largest DBSCAN cluster of `points` (ties: the lowest
/// cluster id), empty when there is no cluster.
fn largest_cluster(points: &[[f32; 5]], eps: f64) -> Vec<usize> {
    let clustering = dbscan_points(points, eps, CONSENSUS_MIN_PTS);
    let sizes = clustering.sizes();
    let Some((best, _)) = sizes.iter().enumerate().rev().max_by_key(|&(_, s)| *s) else {
        return Vec::new();
    };
    clustering
        .labels
        .iter()
        .enumerate()
        .filter(|&(_, &l)| l != NOISE && l as usize == best)
        .map(|(i, _)| i)
        .collect()
}

/// The distance in R⁵ between two transforms of B's frame, at point `p` of B.
fn distance_at(s: &GravityTransform, t: &GravityTransform, p: &Vector3<f64>, r: f64) -> f64 {
    let dt = (s.apply(*p) - t.apply(*p)).norm_squared();
    let dpsi = 2.0 - 2.0 * (s.yaw - t.yaw).cos();
    (dt + r * r * dpsi).sqrt()
}

/// The found probes: their index among the probes and the transform each gave.
pub(super) type Found = Vec<(usize, GravityTransform)>;

/// The consensus of the found probes: the least-squares transform that best
/// reproduces every member of the largest cluster (in R⁵ at B's centroid,
/// radius `eps`) over that member's own samples; `None` without a cluster.
pub(super) fn consensus(
    found: &Found,
    windows: &[PreparedWindow],
    a: &PreparedMap,
    b: &PreparedMap,
    r: f64,
    eps: f64,
) -> Option<GravityTransform> {
    let pivot = b.centroid();
    let offset = a.centroid();
    let embedded: Vec<[f32; 5]> = found
        .iter()
        .map(|(_, t)| embed_at(t, &pivot, &offset, r))
        .collect();
    let members = largest_cluster(&embedded, eps);
    if members.is_empty() {
        return None;
    }
    let (mut from, mut to) = (Vec::new(), Vec::new());
    for &m in &members {
        let (w, t) = &found[m];
        let window = &windows[*w];
        for s in &window.samples {
            let p = window.origin + Vector3::new(s.px as f64, s.py as f64, s.pz as f64);
            from.push(p);
            to.push(t.apply(p));
        }
    }
    // Members without samples cannot have been found; keep the first
    // member's estimate rather than fail.
    Some(GravityTransform::align(&from, &to).unwrap_or(found[members[0]].1))
}

/// What the probes say about a transform.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProbeEvidence {
    /// Probes run.
    pub probes: usize,
    /// Probes agreeing with the transform (within the consensus radius in
    /// R⁵, each judged at its own barycentre).
    pub agreeing: usize,
    /// Probes the localizer found a pose for.
    pub found: usize,
    /// Size of the largest consensus among the probes that do not agree.
    pub competing: usize,
    /// Probes the transform puts inside A (at least 80 % of their samples
    /// covered by A): those a right transform should have found.
    pub probes_inside: usize,
    /// Of those, the probes agreeing with the transform.
    pub agreeing_inside: usize,
    /// `agreeing_inside / probes_inside`; `None` when no probe lies inside.
    pub agreeing_fraction: Option<f64>,
}

impl ProbeEvidence {
    /// The evidence of probes of which none agrees (`found` were found).
    pub(super) fn none(probes: usize, found: usize) -> ProbeEvidence {
        ProbeEvidence {
            probes,
            agreeing: 0,
            found,
            competing: 0,
            probes_inside: 0,
            agreeing_inside: 0,
            agreeing_fraction: None,
        }
    }

    /// The evidence for the final transform `t`.
    pub(super) fn measure(
        found: &Found,
        windows: &[PreparedWindow],
        a: &PreparedMap,
        b: &PreparedMap,
        t: &GravityTransform,
        r: f64,
        eps: f64,
    ) -> ProbeEvidence {
        let agrees: Vec<bool> = found
            .iter()
            .map(|(w, s)| distance_at(s, t, &windows[*w].origin, r) <= eps)
            .collect();
        let agreeing = agrees.iter().filter(|&&x| x).count();
        let inside_probe: Vec<bool> = windows
            .iter()
            .map(|w| {
                let covered = w
                    .samples
                    .iter()
                    .filter(|s| {
                        let p = w.origin + Vector3::new(s.px as f64, s.py as f64, s.pz as f64);
                        a.covers(&t.apply(p))
                    })
                    .count();
                !w.samples.is_empty() && covered * 5 >= w.samples.len() * 4
            })
            .collect();
        let probes_inside = inside_probe.iter().filter(|&&x| x).count();
        let agreeing_inside = found
            .iter()
            .zip(&agrees)
            .filter(|&(&(w, _), &ok)| ok && inside_probe[w])
            .count();
        let (pivot, offset) = (b.centroid(), a.centroid());
        let others: Vec<[f32; 5]> = found
            .iter()
            .zip(&agrees)
            .filter(|&(_, &ok)| !ok)
            .map(|((_, s), _)| embed_at(s, &pivot, &offset, r))
            .collect();
        ProbeEvidence {
            probes: windows.len(),
            agreeing,
            found: found.len(),
            competing: largest_cluster(&others, eps).len(),
            probes_inside,
            agreeing_inside,
            agreeing_fraction: (probes_inside > 0)
                .then(|| agreeing_inside as f64 / probes_inside as f64),
        }
    }
}
