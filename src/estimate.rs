//! Pose estimation from the clusters (paper, section III-D).
//!
//! The estimate is the centroid of the largest cluster, projected back from
//! R⁵ into the vote space: the mean translation and the circular mean of the
//! yaw, `ψ = atan2(Σ sin ψ_i, Σ cos ψ_i)`. "Largest" counts core and border
//! members; ties go to the lowest-numbered cluster (the one whose smallest
//! core vote comes first), so the choice is deterministic.

use crate::cluster::{Clustering, NOISE};
use crate::layout::Vote;
use crate::transform::GravityTransform;

/// The estimate of one window, in the frame the votes were cast in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClusterEstimate {
    /// Centroid of the selected cluster.
    pub transform: GravityTransform,
    /// Number of votes in the selected cluster.
    pub size: usize,
    /// Number of votes in the second largest cluster (0 if there is none).
    pub runner_up: usize,
    /// Number of clusters.
    pub n_clusters: usize,
}

/// The centroid of the largest cluster, or `None` when there is no cluster.
pub fn estimate(votes: &[Vote], clustering: &Clustering) -> Option<ClusterEstimate> {
    let sizes = clustering.sizes();
    // max_by_key returns the last maximum; iterate in reverse so that ties
    // resolve to the lowest cluster id.
    let (best, &size) = sizes.iter().enumerate().rev().max_by_key(|&(_, s)| *s)?;
    let runner_up = sizes
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != best)
        .map(|(_, &s)| s)
        .max()
        .unwrap_or(0);
    // Sums in f64, in vote order: the same on every backend.
    let (mut t, mut c, mut s) = ([0.0f64; 3], 0.0f64, 0.0f64);
    for (v, &l) in votes.iter().zip(&clustering.labels) {
        if l == best as u32 && l != NOISE {
            t[0] += v.x as f64;
            t[1] += v.y as f64;
            t[2] += v.z as f64;
            c += v.c as f64;
            s += v.s as f64;
        }
    }
    let n = size as f64;
    Some(ClusterEstimate {
        transform: GravityTransform::new(t[0] / n, t[1] / n, t[2] / n, s.atan2(c)),
        size,
        runner_up,
        n_clusters: clustering.n_clusters,
    })
}
