//! Multi-map alignment: the 4-DoF transform `a_from_b` between two magnetic
//! maps of the same building, found with MagHT itself (the paper's
//! conclusion names multi-map alignment as future work).
//!
//! The contract's convention holds throughout: `p_A = Rz(yaw) · p_B + (x, y, z)`.
//!
//! # Pipeline
//!
//! 1. **Probes** ([`probe_windows`]): map B is cut into many input
//!    trajectories, like the windows the localizer was designed and tuned
//!    for. Each probe is a smooth random walk through B at a constant
//!    height (that of a random start node), one measurement every λ of
//!    path, `--probe-length` long (by default the localizer's 12 m, capped
//!    at 4/3 of B's smaller horizontal extent: [`probe_length`]). The
//!    heading drifts by at most ±0.25 rad per step and turns away from B's
//!    edge in 45° steps. The measurements are B's own field model
//!    ([`FieldInterpolator`]) at the walk's points: what a walker carrying
//!    a magnetometer through B would have recorded if B is right.
//!    *Walks rather than patches*, because MagHT's parameters — the
//!    adaptive radius δ taken from path neighbours, `min-pts = 8`, `ε = λ`
//!    — and its measured false-positive rate (paper: 1.2 % in unmapped
//!    areas) all belong to 12 m trajectories; a patch has no path order
//!    for δ and casts several times more votes per probe, which merges
//!    clusters. Random walks rather than straight lines, so probes cross
//!    the field at every heading and curve, as people walk. Probes are
//!    prepared by [`Localizer::prepare`], the localizer's own code, and run
//!    as **one batch** through a [`BatchLocalizer`] against
//!    [`PreparedMap::localizer`] (MagHT over A's smoothed nodes, see
//!    there), so the GPU backend accelerates alignment as it does
//!    localization. Every found probe votes for `a_from_b`.
//! 2. **Consensus** ([`consensus`]): the found probes' transforms are clustered
//!    by DBSCAN in the paper's R⁵ embedding `(x, y, z, r cos ψ, r sin ψ)`
//!    (radius `--consensus-eps`, by default λ like the localizer's ε; three
//!    probes for a core point), with the translation taken at B's centroid
//!    rather than at B's origin: that origin can be a hundred metres away,
//!    where a probe's 1° yaw error is metres of translation. The largest
//!    cluster is averaged as the least-squares transform that best
//!    reproduces every member's estimate over the member's own samples
//!    (for probes all at one point this is the paper's R⁵ centroid).
//! 3. **Refinement**: Levenberg–Marquardt ([`crate::refine`], Huber loss)
//!    on the field residuals over the overlap, **symmetric**: B's nodes in
//!    A's field model (`|B_A(T p_j) − Rz(ψ) m_j|`) and A's nodes in B's
//!    model, each in a frame centred on the data's centroid, the overlap
//!    recomputed between passes (three at most). Each one-sided estimate is
//!    biased by the interpolation error of the map it evaluates (2–5 cm in
//!    z near strong sources in the sweep); the two lattices see the same
//!    field from opposite sides, their biases are opposite, and their mean
//!    cancels them to first order (to a few millimetres).
//! 4. **Statistics and decision** (see [`Alignment`], [`Rejection`]): B's nodes inside A
//!    (within 0.8 λ of an A node, just above the BCO lattice's covering
//!    radius of 0.75 λ), the residual between the two maps' field models
//!    there, the field spread, the overlap box, and which probes agree
//!    (within `--consensus-eps` in R⁵, judged at the probe's own
//!    barycentre). The overlap is accepted when all of these hold:
//!    - at least `--min-agreeing` (5) agreeing probes lie inside A (80 % of
//!      their samples covered by A under the final transform);
//!    - a ratio test (which the paper's conclusion proposes on cluster
//!      sizes): the agreeing probes outnumber the largest competing
//!      consensus — DBSCAN over the probes that do not agree — `--ratio`
//!      (2) times;
//!    - of the probes the transform puts inside A, at least
//!      `--min-agreeing-fraction` (0.5) agree: a right transform explains
//!      the probes where it claims an overlap, a chance one explains a few
//!      out of many (in the sweep: ≥ 0.64 against ≤ 0.24);
//!    - at least `--min-overlap-nodes` (30) of B's nodes lie inside A with a
//!      residual below `--inlier-residual` (6 µT);
//!    - the **median** residual is at most `--max-residual-ratio` (0.3)
//!      times the field spread over the overlap, `sqrt((var_A + var_B) / 2)`
//!      of the two maps' field vectors there. Two unrelated fields give a
//!      ratio of about 1.2 whatever the noise (√2 for the RMS), a right
//!      alignment noise over spread (≤ 0.25 at 2 µT of noise in the sweeps,
//!      against ≥ 0.39 for the closest wrong candidate, on the floor above,
//!      whose field shares the sources in the slab between the floors). The
//!      median, not the RMS: next to strong sources the two maps' local
//!      field models disagree by 10–20 µT over a few nodes, which put the RMS
//!      ratio of right atrium alignments at 0.5–0.9 (their median ratio:
//!      ≤ 0.1). Comparing with the field's own variation needs no noise
//!      model; when both maps carry a `std` column the noise-only
//!      expectation of the node residual is reported beside it.
//! 5. **Confidence**: `(1 − e^(−K_in/m)) · K/(K + R) · f · max(0, 1 − ρ/√2)`
//!    with K agreeing probes, K_in of them inside A, m = `--min-agreeing`,
//!    R the competing consensus, f the agreeing fraction inside A and ρ the
//!    residual ratio: it grows with the evidence and falls with ambiguity,
//!    with probes the transform fails to explain, and with a fit no better
//!    than chance (ρ ≈ 1.2–1.4). A score in [0, 1], not a calibrated
//!    probability, computed for the candidate whatever the decision (a
//!    consistent but thin candidate — a sliver of overlap too narrow to
//!    hold five whole probes — scores about 0.2 and is still rejected); the
//!    all-pairs mode weighs its spanning tree with it.
//!
//! The rule is deliberately conservative: a wrong merge corrupts a map,
//! while a missed overlap leaves two maps apart (and the all-pairs mode may
//! still connect them through a third). Overlaps of less than about 10 %
//! of B (in the sweep: 5 % of a 9 m disc, a 4 m sliver) hold too few whole
//! probes and are rejected.
//!
//! The steps live in [`probe`], [`consensus`], [`refine`] and
//! [`decision`]; map merging is in [`merge`], the global arrangement of many
//! maps in [`arrange`]; test scenarios (one building, maps in random frames)
//! are in [`testkit::align_pairs`](crate::testkit::align_pairs) (the
//! `testkit` feature).
//!
//! Determinism: probes come from a seeded ChaCha8 generator; the batch
//! results are in probe order whatever the thread count; everything after
//! the batch runs sequentially in a fixed order.

pub mod arrange;
pub mod consensus;
pub mod decision;
pub mod merge;
pub mod probe;
pub mod refine;

pub use consensus::ProbeEvidence;
pub use decision::{Aabb, Alignment, OverlapFit, Rejection};
pub use probe::{probe_length, probe_windows, probes};

use crate::error::{Error, Result};
use crate::localizer::{BatchLocalizer, Candidate, Localizer, PreparedWindow};
use crate::map::MagneticMap;
use crate::map::interp::FieldInterpolator;
use crate::params::Params;
use crate::validate::{at_least, fraction, positive, within};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Vector3;
use serde::Serialize;

/// A point is covered by a map when a node lies within this many λ: just
/// above the covering radius of the BCO lattice (0.75 λ, the deep hole at
/// the centre of four columns, a quarter step up), so every point inside
/// the lattice's hull is covered and a point one cell outside is not.
pub const COVER_RADIUS: f64 = 0.8;

/// Fewest members of a DBSCAN core point in the consensus step (itself
/// included): a transform seen by three probes is a candidate.
pub const CONSENSUS_MIN_PTS: usize = 3;

/// Longest accepted probe walk (m): far beyond the localizer's 12 m windows.
pub const MAX_PROBE_LENGTH: f64 = 1000.0;

/// Settings of the alignment search beyond the localizer's [`Params`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AlignOptions {
    /// Number of probes cut from map B.
    pub probes: usize,
    /// Length of each probe walk (m); `None`: the localizer's window length.
    pub probe_length: Option<f64>,
    /// Seed of the probe generator.
    pub seed: u64,
    /// Radius in R⁵ (m, yaw scaled by r) within which probes agree.
    pub consensus_eps: f64,
    /// Fewest agreeing probes inside A for an overlap.
    pub min_agreeing: usize,
    /// Agreeing probes must outnumber the best competing consensus by this.
    pub ratio: f64,
    /// Fewest agreeing probes, among those the transform puts inside A,
    /// per probe put inside A.
    pub min_agreeing_fraction: f64,
    /// Largest accepted median residual over the field spread.
    pub max_residual_ratio: f64,
    /// A node of B inside A is an inlier below this residual (µT).
    pub inlier_residual: f64,
    /// Fewest inlier nodes of B for an overlap.
    pub min_overlap_nodes: usize,
    /// Most nodes entering the refinement (a deterministic stride subset).
    pub max_refine_points: usize,
}

impl Default for AlignOptions {
    fn default() -> Self {
        Self {
            probes: 256,
            probe_length: None,
            seed: 0,
            consensus_eps: 0.5,
            min_agreeing: 5,
            ratio: 2.0,
            min_agreeing_fraction: 0.5,
            max_residual_ratio: 0.3,
            inlier_residual: 6.0,
            min_overlap_nodes: 30,
            max_refine_points: 4000,
        }
    }
}

impl AlignOptions {
    /// Checks every option's range; the error names the option.
    pub fn validate(&self) -> Result<()> {
        positive("consensus_eps", self.consensus_eps)?;
        positive("ratio", self.ratio)?;
        fraction("min_agreeing_fraction", self.min_agreeing_fraction)?;
        positive("max_residual_ratio", self.max_residual_ratio)?;
        positive("inlier_residual", self.inlier_residual)?;
        if let Some(l) = self.probe_length {
            positive("probe_length", l)?;
            // A walk is stopped only by B's edges, so an absurd length
            // would loop for ever inside B.
            within("probe_length", l, 0.0, MAX_PROBE_LENGTH)?;
        }
        at_least("probes", self.probes, 1)?;
        if self.probes > MAX_PROBES {
            // Each probe is a walk with its own windows and votes: far
            // more than this is an allocation failure, not an alignment.
            return Err(Error::param(
                "probes",
                format!("must be at most {MAX_PROBES}, got {}", self.probes),
            ));
        }
        at_least("min_agreeing", self.min_agreeing, 1)?;
        at_least("max_refine_points", self.max_refine_points, 4)
    }
}

/// The most probes one alignment cuts from map B.
pub const MAX_PROBES: usize = 100_000;

/// A map ready to be aligned: its field model and a nearest-node index.
pub struct PreparedMap {
    /// The map itself.
    pub map: MagneticMap,
    /// The map's local field models (curl- and divergence-free).
    pub interp: FieldInterpolator,
    tree: ImmutableKdTree<f64, 3>,
    lambda: f64,
    centroid: Vector3<f64>,
}

impl PreparedMap {
    /// Prepares the field model of `map`, whose lattice step is `lambda`
    /// (each node's model is fitted when first needed).
    pub fn new(map: MagneticMap, lambda: f64) -> Result<PreparedMap> {
        if map.is_empty() {
            return Err(Error::EmptyMap);
        }
        positive("lambda", lambda)?;
        let pts: Vec<[f64; 3]> = map.positions.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = ImmutableKdTree::<f64, 3>::new_from_slice(&pts)
            .map_err(|e| Error::Internal(format!("cannot index the map: {e:?}")))?;
        let centroid = map.positions.iter().sum::<Vector3<f64>>() / map.len() as f64;
        let interp = FieldInterpolator::new(&map, lambda);
        Ok(PreparedMap {
            map,
            interp,
            tree,
            lambda,
            centroid,
        })
    }

    /// The map with every node's field replaced by the map's field model
    /// at the node: a physical (curl- and divergence-free) smoother over
    /// about two lattice steps.
    pub fn smoothed(&self) -> MagneticMap {
        // Every node is queried: fit all models at once, on all cores.
        self.interp.fit_all();
        MagneticMap {
            positions: self.map.positions.clone(),
            fields: self
                .map
                .positions
                .iter()
                .zip(&self.map.fields)
                .map(|(p, m)| self.interp.field(p).unwrap_or(*m))
                .collect(),
            std: self.map.std.clone(),
            meta: self.map.meta.clone(),
        }
    }

    /// The localizer the probes of other maps run against: MagHT over the
    /// [`smoothed`](Self::smoothed) map. The probes are samples of their
    /// map's field model, so both sides of the feature matching are then
    /// equally smooth; on raw nodes with 2 µT of noise the adaptive radius
    /// δ (a fraction of the field change between neighbours) misses most
    /// true matches, and three to five times fewer probes are found.
    pub fn localizer(&self, params: &Params) -> Result<Localizer> {
        Localizer::new(&self.smoothed(), params)
    }

    /// The lattice step λ the model was fitted with.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }

    /// The centroid of the nodes.
    pub fn centroid(&self) -> Vector3<f64> {
        self.centroid
    }

    /// The nearest node to `p` and its distance.
    pub fn nearest(&self, p: &Vector3<f64>) -> (usize, f64) {
        let n = self
            .tree
            .query(&[p.x, p.y, p.z])
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        (n.item as usize, n.distance.sqrt())
    }

    /// Whether `p` lies within the map's lattice (a node within
    /// [`COVER_RADIUS`] λ).
    pub fn covers(&self, p: &Vector3<f64>) -> bool {
        self.nearest(p).1 <= COVER_RADIUS * self.lambda
    }
}

/// Aligns map B to map A: probes of B ([`probes`]) run as one batch on
/// `backend` (which must localize against A with `localizer`'s
/// parameters), then [`solve`].
pub fn align(
    localizer: &Localizer,
    backend: &dyn BatchLocalizer,
    a: &PreparedMap,
    b: &PreparedMap,
    options: &AlignOptions,
) -> Result<Alignment> {
    options.validate()?;
    let windows = probes(localizer, b, options);
    let candidates = backend.candidates(&windows)?;
    Ok(solve(
        a,
        b,
        &windows,
        &candidates,
        localizer.params(),
        options,
    ))
}

/// Combines the probes' candidates into one alignment: consensus,
/// refinement, evidence, decision (see the module documentation).
/// `windows` are the probes given to the backend and `candidates` its
/// answers, in the same order. A probe counts as found when its votes
/// formed a cluster: the consensus, not the localizer's per-window
/// decision, judges the probes.
pub fn solve(
    a: &PreparedMap,
    b: &PreparedMap,
    windows: &[PreparedWindow],
    candidates: &[Candidate],
    params: &Params,
    options: &AlignOptions,
) -> Alignment {
    let r = params.yaw_scale;
    let eps = options.consensus_eps;
    let found: consensus::Found = candidates
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.cluster.map(|p| (i, p.map_from_odom)))
        .collect();
    let Some(start) = consensus::consensus(&found, windows, a, b, r, eps) else {
        return Alignment::no_consensus(windows.len(), found.len());
    };
    let (t, refined) = refine::refine_symmetric(a, b, start, params, options);
    let evidence = ProbeEvidence::measure(&found, windows, a, b, &t, r, eps);
    let fit = OverlapFit::measure(a, b, &t, options.inlier_residual);
    Alignment::decide(t, refined, evidence, fit, options)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testkit::align_pairs::overlapping_pair;
    use crate::transform::{GravityTransform, angle_diff};
    use std::f64::consts::PI;

    /// Probes fit the room: the window length in a large map, 4/3 of the
    /// smaller extent in a small one (a 6 m lab: 8 m), `--probe-length`
    /// whatever the map.
    #[test]
    fn the_probe_length_follows_map_b() {
        let params = Params::default();
        let room = |side: f64| {
            let n = (side / params.lambda) as usize;
            let positions: Vec<_> = (0..=n)
                .flat_map(|i| (0..=n).map(move |j| (i, j)))
                .map(|(i, j)| {
                    nalgebra::Vector3::new(i as f64 * params.lambda, j as f64 * params.lambda, 1.0)
                })
                .collect();
            let fields = positions
                .iter()
                .map(|p| nalgebra::Vector3::new(20.0 + p.x.sin(), p.y.cos(), -40.0))
                .collect();
            PreparedMap::new(MagneticMap::new(positions, fields), params.lambda).unwrap()
        };
        let options = AlignOptions::default();
        assert_eq!(probe_length(&room(40.0), &params, &options), params.length);
        assert!((probe_length(&room(6.0), &params, &options) - 8.0).abs() < 1e-9);
        assert_eq!(
            probe_length(&room(1.0), &params, &options),
            probe::MIN_PROBE_LENGTH
        );
        let given = AlignOptions {
            probe_length: Some(20.0),
            ..options
        };
        assert_eq!(probe_length(&room(6.0), &params, &given), 20.0);
    }

    #[test]
    fn probes_are_seeded_walks_inside_b() {
        let pair = overlapping_pair(5, 1.0, 0.0, false);
        let params = Params::default();
        let b = PreparedMap::new(pair.b, params.lambda).unwrap();
        let options = AlignOptions {
            probes: 40,
            ..AlignOptions::default()
        };
        let walks = probe_windows(&b, &params, &options);
        assert_eq!(walks, probe_windows(&b, &params, &options));
        let other = probe_windows(&b, &params, &AlignOptions { seed: 1, ..options });
        assert_ne!(walks, other);
        // Most walks run their full 12 m; none is shorter than half.
        let full = walks.iter().filter(|w| w.measurements.len() == 25).count();
        assert!(full * 10 >= walks.len() * 8, "{full} of {}", walks.len());
        for w in &walks {
            assert!(w.measurements.len() >= 13);
            let centre: Vector3<f64> = w.measurements.iter().map(|m| m.position).sum();
            assert!(
                centre.norm() < 1e-9,
                "measurements are relative to the barycentre"
            );
            for pair in w.measurements.windows(2) {
                let step = pair[1].position - pair[0].position;
                assert!((step.norm() - params.lambda).abs() < 1e-9);
                assert!(step.z.abs() < 1e-12, "a walk keeps its height");
            }
            for m in &w.measurements {
                let p = w.origin + m.position;
                assert!(b.covers(&p));
                assert_eq!(b.interp.field(&p), Some(m.field));
            }
        }
        // Prepared by the localizer's own code.
        let a = PreparedMap::new(pair.a, params.lambda).unwrap();
        let localizer = a.localizer(&params).unwrap();
        let prepared = probes(&localizer, &b, &options);
        assert_eq!(prepared.len(), walks.len());
        assert_eq!(prepared[3], localizer.prepare(&walks[3]));
    }

    #[test]
    fn no_found_probe_means_no_overlap() {
        let pair = overlapping_pair(6, 1.0, 0.0, false);
        let params = Params::default();
        let a = PreparedMap::new(pair.a, params.lambda).unwrap();
        let b = PreparedMap::new(pair.b, params.lambda).unwrap();
        let options = AlignOptions {
            probes: 8,
            ..AlignOptions::default()
        };
        let localizer = a.localizer(&params).unwrap();
        let windows = probes(&localizer, &b, &options);
        let candidates: Vec<Candidate> = windows
            .iter()
            .map(|w| Candidate {
                window: w.index,
                t_start: w.t_start,
                t_end: w.t_end,
                samples: w.samples.len(),
                votes: 0,
                cluster_size: 0,
                runner_up: 0,
                cluster: None,
            })
            .collect();
        let al = solve(&a, &b, &windows, &candidates, &params, &options);
        assert!(!al.overlap() && al.a_from_b().is_none() && al.candidate.is_none());
        assert_eq!(
            (al.probes.found, al.probes.agreeing, al.confidence),
            (0, 0, 0.0)
        );
        assert_eq!(al.rejection, Some(Rejection::NoConsensus { found: 0 }));
    }

    #[test]
    fn mean_transform_averages_at_the_pivot() {
        let pivot = Vector3::new(50.0, -20.0, 1.0);
        let s = GravityTransform::new(1.0, 2.0, 3.0, 3.1);
        let t = GravityTransform::new(1.2, 2.0, 2.8, -3.1);
        let m = refine::mean_transform(&s, &t, &pivot);
        // Across ±π the mean yaw is π, not 0.
        assert!(angle_diff(m.yaw, PI).abs() < 1e-12);
        let q = (s.apply(pivot) + t.apply(pivot)) / 2.0;
        assert!((m.apply(pivot) - q).norm() < 1e-9);
    }
}
