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
//!    path, `--probe-length` long (the localizer's 12 m by default). The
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
//! 2. **Consensus** ([`solve`]): the found probes' transforms are clustered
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
//! 4. **Statistics and decision** (see [`Alignment`]): B's nodes inside A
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
//! Map merging is in [`merge`], the global arrangement of many maps in
//! [`arrange`], and test scenarios (one building, maps in random frames) in
//! [`fixtures`].
//!
//! Determinism: probes come from a seeded ChaCha8 generator; the batch
//! results are in probe order whatever the thread count; everything after
//! the batch runs sequentially in a fixed order.

pub mod arrange;
pub mod fixtures;
pub mod merge;

use crate::cluster::{NOISE, dbscan_points};
use crate::error::{Error, Result};
use crate::localizer::{BatchLocalizer, Localizer, PreparedWindow, WindowResult};
use crate::map::MagneticMap;
use crate::map::interp::FieldInterpolator;
use crate::params::Params;
use crate::recording::{Measurement, Window};
use crate::refine::{RefineOptions, refine};
use crate::transform::{GravityTransform, angle_diff};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Serialize, Serializer};
use std::f64::consts::PI;

/// A point is covered by a map when a node lies within this many λ: just
/// above the covering radius of the BCO lattice (0.75 λ, the deep hole at
/// the centre of four columns, a quarter step up), so every point inside
/// the lattice's hull is covered and a point one cell outside is not.
pub const COVER_RADIUS: f64 = 0.8;

/// Fewest members of a DBSCAN core point in the consensus step (itself
/// included): a transform seen by three probes is a candidate.
pub const CONSENSUS_MIN_PTS: usize = 3;

/// Largest heading change of a probe walk per λ step (rad): curves of a
/// few metres' radius, like a person walking.
const PROBE_MAX_TURN: f64 = 0.25;

/// Longest accepted probe walk (m): far beyond the localizer's 12 m windows.
pub const MAX_PROBE_LENGTH: f64 = 1000.0;

/// Mixed into the user's seed so that seed 0 does not start ChaCha at zero.
const PROBE_SEED_SALT: u64 = 0xA11C_4E55_9E37_79B9;

/// Outer passes of the overlap refinement (the overlap set is recomputed
/// between passes).
const REFINE_PASSES: usize = 3;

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
    /// Checks every option's range; the error names the flag.
    pub fn validate(&self) -> Result<()> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::Param(format!(
                    "--{name} must be a positive number, got {v}"
                )))
            }
        };
        positive("consensus-eps", self.consensus_eps)?;
        positive("ratio", self.ratio)?;
        if !(self.min_agreeing_fraction.is_finite()
            && (0.0..=1.0).contains(&self.min_agreeing_fraction))
        {
            return Err(Error::Param(format!(
                "--min-agreeing-fraction must be between 0 and 1, got {}",
                self.min_agreeing_fraction
            )));
        }
        positive("max-residual-ratio", self.max_residual_ratio)?;
        positive("inlier-residual", self.inlier_residual)?;
        if let Some(l) = self.probe_length {
            positive("probe-length", l)?;
            // A walk is stopped only by B's edges, so an absurd length
            // would loop for ever inside B.
            if l > MAX_PROBE_LENGTH {
                return Err(Error::Param(format!(
                    "--probe-length must be at most {MAX_PROBE_LENGTH} m, got {l}"
                )));
            }
        }
        if self.probes == 0 {
            return Err(Error::Param("--probes must be at least 1".into()));
        }
        if self.min_agreeing == 0 {
            return Err(Error::Param("--min-agreeing must be at least 1".into()));
        }
        if self.max_refine_points < 4 {
            return Err(Error::Param(
                "--max-refine-points must be at least 4".into(),
            ));
        }
        Ok(())
    }
}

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
    /// Fits the field model of `map`, whose lattice step is `lambda`.
    pub fn new(map: MagneticMap, lambda: f64) -> Result<PreparedMap> {
        if map.is_empty() {
            return Err(Error::Param("the map has no nodes".into()));
        }
        if !(lambda.is_finite() && lambda > 0.0) {
            return Err(Error::Param(format!(
                "--lambda must be a positive number, got {lambda}"
            )));
        }
        let pts: Vec<[f64; 3]> = map.positions.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = ImmutableKdTree::<f64, 3>::new_from_slice(&pts)
            .map_err(|e| Error::Param(format!("cannot index the map: {e:?}")))?;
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

/// Cuts map B into probe walks (see the module documentation), in
/// deterministic order. Each window's measurements are relative to its
/// barycentre `origin`, in B's frame; `t_start` is 0 and `t_end` the walk's
/// length in metres (probes have no clock). Walks that B's edges stop
/// before half the probe length are dropped, so fewer than
/// `options.probes` windows may come back.
pub fn probe_windows(b: &PreparedMap, params: &Params, options: &AlignOptions) -> Vec<Window> {
    let lambda = params.lambda;
    let length = options.probe_length.unwrap_or(params.length);
    let steps = ((length / lambda).round() as usize).max(1);
    let n = b.map.len();
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed ^ PROBE_SEED_SALT);
    let mut windows = Vec::with_capacity(options.probes);
    for _ in 0..options.probes {
        let start = b.map.positions[rng.random_range(0..n)];
        let mut heading: f64 = rng.random_range(-PI..PI);
        let mut points = vec![start];
        let mut p = start;
        for _ in 0..steps {
            heading += rng.random_range(-PROBE_MAX_TURN..PROBE_MAX_TURN);
            // Which way to try first when the edge is ahead; drawn every
            // step so the stream does not depend on where edges are.
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let next = (0..=4)
                .flat_map(|k| {
                    let turn = k as f64 * PI / 4.0;
                    [side * turn, -side * turn]
                })
                .map(|turn| heading + turn)
                .map(|h| (h, p + lambda * Vector3::new(h.cos(), h.sin(), 0.0)))
                .find(|(_, q)| b.covers(q));
            match next {
                Some((h, q)) => {
                    heading = h;
                    p = q;
                    points.push(q);
                }
                None => break,
            }
        }
        if points.len() * 2 < steps + 1 {
            continue;
        }
        let measurements: Vec<Measurement> = points
            .iter()
            .filter_map(|q| {
                b.interp.field(q).map(|field| Measurement {
                    position: *q,
                    field,
                })
            })
            .collect();
        if measurements.is_empty() {
            continue;
        }
        let origin = measurements
            .iter()
            .map(|m| m.position)
            .sum::<Vector3<f64>>()
            / measurements.len() as f64;
        let travelled = (points.len() - 1) as f64 * lambda;
        windows.push(Window {
            index: windows.len(),
            t_start: 0.0,
            t_end: travelled,
            origin,
            measurements: measurements
                .into_iter()
                .map(|m| Measurement {
                    position: m.position - origin,
                    field: m.field,
                })
                .collect(),
        });
    }
    windows
}

/// The probes of map B prepared for matching by `localizer` (only its
/// parameters matter: any localizer with the same [`Params`] prepares the
/// same probes).
pub fn probes(
    localizer: &Localizer,
    b: &PreparedMap,
    options: &AlignOptions,
) -> Vec<PreparedWindow> {
    probe_windows(b, localizer.params(), options)
        .iter()
        .map(|w| localizer.prepare(w))
        .collect()
}

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Aabb {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

/// The outcome of aligning map B to map A.
#[derive(Debug, Clone, PartialEq)]
pub struct Alignment {
    /// Whether the evidence supports an overlap (the decision rule of the
    /// module documentation).
    pub overlap: bool,
    /// Why there is no overlap (`None` when there is one).
    pub reason: Option<String>,
    /// The consensus transform after refinement, whether or not accepted.
    pub candidate: Option<GravityTransform>,
    /// The confidence score in [0, 1].
    pub confidence: f64,
    /// Probes run.
    pub probes: usize,
    /// Probes the localizer found a pose for.
    pub found: usize,
    /// Probes agreeing with the final transform.
    pub agreeing: usize,
    /// Size of the largest consensus among the probes that do not agree.
    pub competing: usize,
    /// Probes the final transform puts inside A (at least 80 % of their
    /// samples covered by A): those a right transform should have found.
    pub probes_inside: usize,
    /// Of those, the probes agreeing with the final transform.
    pub agreeing_inside: usize,
    /// Nodes of B that land inside A.
    pub inside_nodes: usize,
    /// Nodes of B inside A with a residual below the inlier threshold.
    pub overlap_nodes: usize,
    /// `overlap_nodes` over B's node count.
    pub overlap_fraction_b: f64,
    /// A's nodes covered by B (at the candidate) over A's node count.
    pub overlap_fraction_a: f64,
    /// RMS over the nodes of B inside A of the difference between the two
    /// maps' field models there, `|B_A(T p_j) − Rz(ψ) B_B(p_j)|` (µT).
    pub residual_rms: Option<f64>,
    /// Median over the same nodes of that difference (µT): unlike the RMS,
    /// not dominated by the few nodes next to strong sources where the two
    /// maps' local field models disagree most.
    pub residual_median: Option<f64>,
    /// The same with B's raw node values, `|B_A(T p_j) − Rz(ψ) m_j|` (µT):
    /// the quantity `expected_residual_rms` predicts.
    pub node_residual_rms: Option<f64>,
    /// The field spread over the overlap, `sqrt((var_A + var_B) / 2)` (µT).
    pub field_spread: Option<f64>,
    /// The node residual RMS expected from the maps' `std` columns alone
    /// (µT), when both maps carry one.
    pub expected_residual_rms: Option<f64>,
    /// Bounding box in A's frame of B's inlier nodes.
    pub overlap_box: Option<Aabb>,
    /// Whether the refinement moved the consensus transform.
    pub refined: bool,
}

impl Alignment {
    /// The accepted transform `a_from_b`, `None` without an overlap.
    pub fn a_from_b(&self) -> Option<GravityTransform> {
        if self.overlap { self.candidate } else { None }
    }

    /// `agreeing_inside / probes_inside`; `None` when no probe lies inside.
    pub fn agreeing_fraction(&self) -> Option<f64> {
        (self.probes_inside > 0).then(|| self.agreeing_inside as f64 / self.probes_inside as f64)
    }

    /// `residual_median / field_spread`, the fit quality the decision uses.
    pub fn residual_ratio(&self) -> Option<f64> {
        match (self.residual_median, self.field_spread) {
            (Some(r), Some(s)) if s > 0.0 => Some(r / s),
            _ => None,
        }
    }

    fn rejected(probes: usize, found: usize, reason: String) -> Alignment {
        Alignment {
            overlap: false,
            reason: Some(reason),
            candidate: None,
            confidence: 0.0,
            probes,
            found,
            agreeing: 0,
            competing: 0,
            probes_inside: 0,
            agreeing_inside: 0,
            inside_nodes: 0,
            overlap_nodes: 0,
            overlap_fraction_b: 0.0,
            overlap_fraction_a: 0.0,
            residual_rms: None,
            residual_median: None,
            node_residual_rms: None,
            field_spread: None,
            expected_residual_rms: None,
            overlap_box: None,
            refined: false,
        }
    }
}

/// The JSON layout of `ALIGN.json`: the contract's keys first
/// (`overlap, x, y, z, yaw, confidence, probes, agreeing`; the pose null
/// without an overlap), then diagnostics.
impl Serialize for Alignment {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Pose {
            x: f64,
            y: f64,
            z: f64,
            yaw: f64,
            yaw_deg: f64,
        }
        #[derive(Serialize)]
        struct Json<'a> {
            overlap: bool,
            x: Option<f64>,
            y: Option<f64>,
            z: Option<f64>,
            yaw: Option<f64>,
            confidence: f64,
            probes: usize,
            agreeing: usize,
            found: usize,
            competing: usize,
            probes_inside: usize,
            agreeing_inside: usize,
            agreeing_fraction: Option<f64>,
            reason: Option<&'a str>,
            candidate: Option<Pose>,
            refined: bool,
            residual_rms: Option<f64>,
            residual_median: Option<f64>,
            field_spread: Option<f64>,
            residual_ratio: Option<f64>,
            node_residual_rms: Option<f64>,
            expected_residual_rms: Option<f64>,
            inside_nodes: usize,
            overlap_nodes: usize,
            overlap_fraction_b: f64,
            overlap_fraction_a: f64,
            overlap_box: Option<Aabb>,
        }
        let pose = self.a_from_b();
        Json {
            overlap: self.overlap,
            x: pose.map(|t| t.x),
            y: pose.map(|t| t.y),
            z: pose.map(|t| t.z),
            yaw: pose.map(|t| t.yaw),
            confidence: self.confidence,
            probes: self.probes,
            agreeing: self.agreeing,
            found: self.found,
            competing: self.competing,
            probes_inside: self.probes_inside,
            agreeing_inside: self.agreeing_inside,
            agreeing_fraction: self.agreeing_fraction(),
            reason: self.reason.as_deref(),
            candidate: self.candidate.map(|t| Pose {
                x: t.x,
                y: t.y,
                z: t.z,
                yaw: t.yaw,
                yaw_deg: t.yaw.to_degrees(),
            }),
            refined: self.refined,
            residual_rms: self.residual_rms,
            residual_median: self.residual_median,
            field_spread: self.field_spread,
            residual_ratio: self.residual_ratio(),
            node_residual_rms: self.node_residual_rms,
            expected_residual_rms: self.expected_residual_rms,
            inside_nodes: self.inside_nodes,
            overlap_nodes: self.overlap_nodes,
            overlap_fraction_b: self.overlap_fraction_b,
            overlap_fraction_a: self.overlap_fraction_a,
            overlap_box: self.overlap_box,
        }
        .serialize(s)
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
    let results = backend.locate_batch(&windows)?;
    Ok(solve(a, b, &windows, &results, localizer.params(), options))
}

/// The R⁵ image of `a_from_b` evaluated at `pivot` (in B), relative to
/// `offset` (in A) so that f32 keeps millimetres far from the origin.
/// The median of `values` (sorted in place), `None` when empty.
fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_unstable_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    })
}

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

/// Every node of B inside A at `t`: `(index, field of A there)`.
fn inside(a: &PreparedMap, b: &PreparedMap, t: &GravityTransform) -> Vec<(usize, Vector3<f64>)> {
    b.map
        .positions
        .iter()
        .enumerate()
        .filter_map(|(j, p)| {
            let q = t.apply(*p);
            if !a.covers(&q) {
                return None;
            }
            a.interp.field(&q).map(|f| (j, f))
        })
        .collect()
}

/// Refines `model_from_data` on the field residuals of `data`'s nodes that
/// land inside `model`, in `model`'s field model; `None` when the
/// refinement had too little overlap or was not accepted.
fn refine_one_sided(
    model: &PreparedMap,
    data: &PreparedMap,
    model_from_data: GravityTransform,
    params: &Params,
    options: &AlignOptions,
) -> Option<GravityTransform> {
    // Work in the data's frame re-centred at its centroid: the yaw then
    // turns about the overlap, not about an origin that may lie far away,
    // and the refinement's step bounds mean what they say.
    let c = data.centroid();
    let mut centred = model_from_data.compose(&GravityTransform::from_translation(c));
    let start = centred;
    let bound = 2.0 * options.consensus_eps;
    let refine_options = RefineOptions {
        huber: params.huber,
        max_shift: bound,
        max_turn: bound / params.yaw_scale,
        max_iterations: 30,
    };
    let mut accepted = false;
    for _ in 0..REFINE_PASSES {
        let current = centred.compose(&GravityTransform::from_translation(-c));
        let nodes = inside(model, data, &current);
        if nodes.len() < 4 {
            break;
        }
        let stride = nodes.len().div_ceil(options.max_refine_points);
        let points: Vec<(Vector3<f64>, Vector3<f64>)> = nodes
            .iter()
            .step_by(stride)
            .map(|&(j, _)| (data.map.positions[j] - c, data.map.fields[j]))
            .collect();
        let refined = refine(&model.interp, &points, centred, &refine_options);
        if !refined.accepted {
            break;
        }
        // Bound the total change too, not only each pass's.
        let total = (refined.transform.translation() - start.translation()).norm();
        let turn = angle_diff(refined.transform.yaw, start.yaw).abs();
        if total > bound || turn > bound / params.yaw_scale {
            break;
        }
        let step = (refined.transform.translation() - centred.translation()).norm()
            + params.yaw_scale * angle_diff(refined.transform.yaw, centred.yaw).abs();
        centred = refined.transform;
        accepted = true;
        if step < 1e-4 {
            break;
        }
    }
    accepted.then(|| centred.compose(&GravityTransform::from_translation(-c)))
}

/// The mean of two estimates of one transform of B's frame: the mean of
/// the points they map `pivot` to and the circular mean of their yaws.
fn mean_transform(
    s: &GravityTransform,
    t: &GravityTransform,
    pivot: &Vector3<f64>,
) -> GravityTransform {
    let yaw = s.yaw + angle_diff(t.yaw, s.yaw) / 2.0;
    let q = (s.apply(*pivot) + t.apply(*pivot)) / 2.0;
    let rotated = GravityTransform::new(0.0, 0.0, 0.0, yaw).rotate(*pivot);
    GravityTransform::new(q.x - rotated.x, q.y - rotated.y, q.z - rotated.z, yaw)
}

/// The symmetric refinement of `a_from_b`: B's nodes in A's field model,
/// and A's nodes in B's. Each one-sided estimate is biased by the model
/// error of the map it interpolates (a local quadratic of a 1/r³ source
/// field, a few centimetres near strong sources in the sweep); the two
/// lattices see the same field from opposite sides, so their biases are
/// opposite and cancel to first order in the mean, taken at the overlap's
/// centroid. Returns the transform and whether refinement moved it.
fn refine_symmetric(
    a: &PreparedMap,
    b: &PreparedMap,
    a_from_b: GravityTransform,
    params: &Params,
    options: &AlignOptions,
) -> (GravityTransform, bool) {
    let forward = refine_one_sided(a, b, a_from_b, params, options);
    let backward = refine_one_sided(b, a, a_from_b.inverse(), params, options).map(|t| t.inverse());
    match (forward, backward) {
        (Some(f), Some(g)) => {
            let nodes = inside(a, b, &f);
            let pivot = if nodes.is_empty() {
                b.centroid()
            } else {
                nodes
                    .iter()
                    .map(|&(j, _)| b.map.positions[j])
                    .sum::<Vector3<f64>>()
                    / nodes.len() as f64
            };
            (mean_transform(&f, &g, &pivot), true)
        }
        (Some(t), None) | (None, Some(t)) => (t, true),
        (None, None) => (a_from_b, false),
    }
}

/// Combines the probe results into one alignment (consensus, refinement,
/// statistics, decision; see the module documentation). `windows` are the
/// probes given to the backend and `results` its answers, in the same order.
pub fn solve(
    a: &PreparedMap,
    b: &PreparedMap,
    windows: &[PreparedWindow],
    results: &[WindowResult],
    params: &Params,
    options: &AlignOptions,
) -> Alignment {
    let r = params.yaw_scale;
    let eps = options.consensus_eps;
    let found: Vec<(usize, GravityTransform)> = results
        .iter()
        .enumerate()
        .filter_map(|(i, res)| res.pose.map(|p| (i, p)))
        .collect();
    let pivot = b.centroid();
    let offset = a.centroid();
    let embedded: Vec<[f32; 5]> = found
        .iter()
        .map(|(_, t)| embed_at(t, &pivot, &offset, r))
        .collect();
    let members = largest_cluster(&embedded, eps);
    if members.is_empty() {
        return Alignment::rejected(
            windows.len(),
            found.len(),
            format!(
                "no {CONSENSUS_MIN_PTS} of the {} found probes agree on a transform",
                found.len()
            ),
        );
    }

    // The least-squares transform that best reproduces every member's
    // estimate over that member's own samples.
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
    let consensus = match GravityTransform::align(&from, &to) {
        Some(t) => t,
        // Members without samples cannot have been found; keep the first
        // member's estimate rather than fail.
        None => found[members[0]].1,
    };
    let (t, refined) = refine_symmetric(a, b, consensus, params, options);

    // Agreement with the final transform, each probe judged where it was.
    let agrees: Vec<bool> = found
        .iter()
        .map(|(w, s)| distance_at(s, &t, &windows[*w].origin, r) <= eps)
        .collect();
    let agreeing = agrees.iter().filter(|&&x| x).count();
    // The probes the final transform puts inside A (at least 80 % of their
    // samples covered): those a right transform should have found.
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
    let others: Vec<[f32; 5]> = embedded
        .iter()
        .zip(&agrees)
        .filter(|&(_, &ok)| !ok)
        .map(|(e, _)| *e)
        .collect();
    let competing = largest_cluster(&others, eps).len();

    // Field statistics over the overlap.
    let nodes = inside(a, b, &t);
    let mut sq = 0.0;
    let mut overlap_nodes = 0;
    let (mut lo, mut hi) = (
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(f64::NEG_INFINITY),
    );
    let (mut sum_a, mut sum_b) = (Vector3::zeros(), Vector3::zeros());
    let (mut sq_a, mut sq_b) = (0.0, 0.0);
    let (mut expected_sq, mut node_sq) = (0.0, 0.0);
    let mut residuals = Vec::with_capacity(nodes.len());
    for &(j, fa) in &nodes {
        let p = b.map.positions[j];
        // B's field model at its own node, like A's at the point it lands
        // on: the residual then compares the two maps' fields, not one
        // model with one noisy node.
        let fb = t.rotate(b.interp.field(&p).unwrap_or(b.map.fields[j]));
        let res = (fa - fb).norm();
        residuals.push(res);
        sq += res * res;
        node_sq += (fa - t.rotate(b.map.fields[j])).norm_squared();
        sum_a += fa;
        sum_b += fb;
        sq_a += fa.norm_squared();
        sq_b += fb.norm_squared();
        let q = t.apply(p);
        if let (Some(sa), Some(sb)) = (&a.map.std, &b.map.std) {
            let sa = sa[a.nearest(&q).0];
            // Per-component standard deviations: the residual vector has
            // three components.
            expected_sq += 3.0 * (sa * sa + sb[j] * sb[j]);
        }
        if res <= options.inlier_residual {
            overlap_nodes += 1;
            lo = lo.inf(&q);
            hi = hi.sup(&q);
        }
    }
    let n = nodes.len() as f64;
    let (residual_rms, node_residual_rms, field_spread, expected_residual_rms) = if nodes.is_empty()
    {
        (None, None, None, None)
    } else {
        let var_a = (sq_a / n - (sum_a / n).norm_squared()).max(0.0);
        let var_b = (sq_b / n - (sum_b / n).norm_squared()).max(0.0);
        (
            Some((sq / n).sqrt()),
            Some((node_sq / n).sqrt()),
            Some(((var_a + var_b) / 2.0).sqrt()),
            (a.map.std.is_some() && b.map.std.is_some()).then(|| (expected_sq / n).sqrt()),
        )
    };
    let b_from_a = t.inverse();
    let covered_a = a
        .map
        .positions
        .iter()
        .filter(|p| b.covers(&b_from_a.apply(**p)))
        .count();

    let mut alignment = Alignment {
        overlap: false,
        reason: None,
        candidate: Some(t),
        confidence: 0.0,
        probes: windows.len(),
        found: found.len(),
        agreeing,
        competing,
        probes_inside,
        agreeing_inside,
        inside_nodes: nodes.len(),
        overlap_nodes,
        overlap_fraction_b: overlap_nodes as f64 / b.map.len() as f64,
        overlap_fraction_a: covered_a as f64 / a.map.len() as f64,
        residual_rms,
        residual_median: median(&mut residuals),
        node_residual_rms,
        field_spread,
        expected_residual_rms,
        overlap_box: (overlap_nodes > 0).then(|| Aabb {
            min: [lo.x, lo.y, lo.z],
            max: [hi.x, hi.y, hi.z],
        }),
        refined,
    };
    let ratio = alignment.residual_ratio().unwrap_or(f64::INFINITY);
    let fraction = alignment.agreeing_fraction().unwrap_or(0.0);
    let k = agreeing as f64;
    alignment.confidence = if agreeing == 0 {
        0.0
    } else {
        (1.0 - (-(agreeing_inside as f64) / options.min_agreeing as f64).exp())
            * (k / (k + competing as f64))
            * fraction
            * (1.0 - ratio / std::f64::consts::SQRT_2).max(0.0)
    };
    alignment.reason = if agreeing_inside < options.min_agreeing {
        Some(format!(
            "only {agreeing_inside} probes inside A agree with the consensus \
             (--min-agreeing {}; {agreeing} agree in all)",
            options.min_agreeing
        ))
    } else if k < options.ratio * competing as f64 {
        Some(format!(
            "ambiguous: {agreeing} agreeing probes against a competing consensus of \
             {competing} (--ratio {})",
            options.ratio
        ))
    } else if fraction < options.min_agreeing_fraction {
        Some(format!(
            "only {agreeing_inside} of the {probes_inside} probes the consensus puts inside A \
             agree with it (--min-agreeing-fraction {})",
            options.min_agreeing_fraction
        ))
    } else if overlap_nodes < options.min_overlap_nodes {
        Some(format!(
            "only {overlap_nodes} nodes of B land inside A with a residual below {} µT \
             (--min-overlap-nodes {})",
            options.inlier_residual, options.min_overlap_nodes
        ))
    } else if ratio > options.max_residual_ratio {
        Some(format!(
            "the median field residual ({:.2} µT) is {:.2} times the field spread over the \
             overlap (--max-residual-ratio {})",
            alignment.residual_median.unwrap_or(f64::NAN),
            ratio,
            options.max_residual_ratio
        ))
    } else {
        None
    };
    alignment.overlap = alignment.reason.is_none();
    alignment
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::align::fixtures::overlapping_pair;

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
        let results: Vec<WindowResult> = windows
            .iter()
            .map(|w| WindowResult {
                window: w.index,
                t_start: w.t_start,
                t_end: w.t_end,
                pose: None,
                samples: w.samples.len(),
                votes: 0,
                cluster_size: 0,
                runner_up: 0,
                confidence: None,
            })
            .collect();
        let al = solve(&a, &b, &windows, &results, &params, &options);
        assert!(!al.overlap && al.a_from_b().is_none() && al.candidate.is_none());
        assert_eq!((al.found, al.agreeing, al.confidence), (0, 0, 0.0));
        assert!(al.reason.is_some());
    }

    #[test]
    fn mean_transform_averages_at_the_pivot() {
        let pivot = Vector3::new(50.0, -20.0, 1.0);
        let s = GravityTransform::new(1.0, 2.0, 3.0, 3.1);
        let t = GravityTransform::new(1.2, 2.0, 2.8, -3.1);
        let m = mean_transform(&s, &t, &pivot);
        // Across ±π the mean yaw is π, not 0.
        assert!(angle_diff(m.yaw, PI).abs() < 1e-12);
        let q = (s.apply(pivot) + t.apply(pivot)) / 2.0;
        assert!((m.apply(pivot) - q).norm() < 1e-9);
    }
}
