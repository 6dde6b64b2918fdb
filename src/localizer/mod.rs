//! The MagHT localizer: matching, voting, clustering and estimation for each
//! window, then the decision; on the CPU reference backend (the GPU backend,
//! in `gpu/`, takes the same prepared windows and gives the same
//! candidates).
//!
//! # One entry point
//!
//! [`BatchLocalizer::locate_recording`] takes a [`Recording`] and returns
//! one **decided** [`WindowResult`] per window: the pose when the window is
//! reported, `None` otherwise, and the confidence. It runs, for chunks of
//! windows, [`Localizer::prepare`] (features, headings, δ), the backend's
//! [`BatchLocalizer::candidates`] (votes, DBSCAN, the largest cluster's
//! centroid, the refinement: a [`Candidate`], which has no pose field — a
//! candidate cannot be mistaken for a decision), and the [`decision`] step
//! (agreement with the neighbouring windows, the confidence model,
//! `min_confidence`). The CPU [`Localizer`] and the GPU backend both
//! implement [`BatchLocalizer`], so every caller — the command line, bulk
//! relocalization, benchmarks, experiments — goes through the same code.
//!
//! The crate's front page shows it in fifteen lines.

pub mod decision;

use crate::cluster::{Dbscan, DbscanParams};
use crate::confidence::Features;
use crate::error::{Error, Result};
use crate::estimate::{ClusterEstimate, estimate};
use crate::features::{FeatureIndex, NodeSet, adaptive_radius, feature, heading};
use crate::layout::{MapNode, Sample, Vote};
use crate::map::MagneticMap;
use crate::map::interp::FieldInterpolator;
use crate::params::Params;
use crate::recording::{Recording, Window};
use crate::refine::{RefineOptions, refine};
use crate::transform::GravityTransform;
use crate::vote::cast_votes;
use decision::Sequencer;
use nalgebra::Vector3;
use rayon::prelude::*;
use std::time::Instant;

/// Fewest measurements a window needs: the adaptive radius needs a neighbour.
pub const MIN_WINDOW_MEASUREMENTS: usize = 2;

/// A window turned into matchable samples (features, headings, δ).
#[derive(Debug, Clone, PartialEq)]
pub struct PreparedWindow {
    /// Window index k.
    pub index: usize,
    /// Timestamp of the first magnetometer sample.
    pub t_start: f64,
    /// Timestamp of the last magnetometer sample.
    pub t_end: f64,
    /// The window's barycentre in `a` (origin of the sample positions).
    pub origin: Vector3<f64>,
    /// The samples; empty when the window has too few measurements.
    pub samples: Vec<Sample>,
}

/// What a window's largest cluster says, before the decision: the pose it
/// gives and the features the decision scores. It has no `pose` field on
/// purpose: only [`decision`] turns it into a reported pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Window index k.
    pub window: usize,
    /// Timestamp of the first magnetometer sample.
    pub t_start: f64,
    /// Timestamp of the last magnetometer sample.
    pub t_end: f64,
    /// Number of measurements used.
    pub samples: usize,
    /// Number of votes cast.
    pub votes: usize,
    /// Votes in the selected cluster (0 when none).
    pub cluster_size: usize,
    /// Votes in the second largest cluster (0 when none).
    pub runner_up: usize,
    /// The cluster's pose and features; `None` when the votes formed no
    /// cluster.
    pub cluster: Option<ClusterPose>,
}

/// The pose a cluster gives and how well the window fits the map there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClusterPose {
    /// `T_wa` relative to the original odometry frame: the cluster's
    /// centroid, refined unless refinement is off.
    pub map_from_odom: GravityTransform,
    /// The window's barycentre in `a`, where neighbouring windows' poses
    /// are compared.
    pub centre: Vector3<f64>,
    /// The features at that pose, without the neighbour agreement (which
    /// the decision adds).
    pub features: Features,
}

/// The decided outcome for one window, in the contract's terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowResult {
    /// Window index k.
    pub window: usize,
    /// Timestamp of the first magnetometer sample.
    pub t_start: f64,
    /// Timestamp of the last magnetometer sample.
    pub t_end: f64,
    /// `T_wa` relative to the original odometry frame, or `None` (no
    /// cluster, or rejected).
    pub pose: Option<GravityTransform>,
    /// Number of measurements used.
    pub samples: usize,
    /// Number of votes cast.
    pub votes: usize,
    /// Votes in the selected cluster (0 when none).
    pub cluster_size: usize,
    /// Votes in the second largest cluster (0 when none).
    pub runner_up: usize,
    /// How sure the localizer is, for windows that had a cluster (also
    /// those rejected by `min_confidence`, whose `pose` is `None`).
    pub confidence: Option<WindowConfidence>,
}

/// The confidence of a window with a cluster.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct WindowConfidence {
    /// Log-odds that the window is correct.
    pub score: f64,
    /// Calibrated probability that the window is correct.
    pub probability: f64,
    /// The features the score is based on, neighbour agreement included.
    pub features: Features,
    /// The pose the cluster gave, `T_wa`, whether or not it is reported.
    pub candidate: GravityTransform,
}

/// Time spent in each stage of the CPU path, in seconds of CPU time.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct CpuStageTimes {
    /// Feature range search ([`FeatureIndex`]).
    pub matching: f64,
    /// Casting the votes.
    pub voting: f64,
    /// DBSCAN.
    pub clustering: f64,
    /// Cluster centroid and refinement.
    pub estimation: f64,
    /// Windows timed.
    pub windows: usize,
    /// Votes cast.
    pub votes: usize,
}

impl CpuStageTimes {
    /// Adds `other` to `self`.
    pub fn add(&mut self, other: &CpuStageTimes) {
        self.matching += other.matching;
        self.voting += other.voting;
        self.clustering += other.clustering;
        self.estimation += other.estimation;
        self.windows += other.windows;
        self.votes += other.votes;
    }
}

/// The map prepared for localization: nodes in GPU layout, their feature
/// index, and the parameters.
pub struct Localizer {
    params: Params,
    /// Node positions are stored relative to this point (see [`MapNode`]).
    origin: Vector3<f64>,
    nodes: Vec<MapNode>,
    index: FeatureIndex,
    /// The map's local field models, for refinement and confidence.
    interp: FieldInterpolator,
}

/// Reusable buffers for one thread.
#[derive(Default)]
struct Scratch {
    set: NodeSet,
    offsets: Vec<u32>,
    matched: Vec<u32>,
    votes: Vec<Vote>,
    dbscan: Dbscan,
}

/// The [`Scratch`] buffers of one batch, lent to rayon's jobs and given
/// back when a job ends, so that a job reuses what an earlier one grew
/// (at 10⁶ nodes a fresh set grows to 438 k votes: tens of MB of page
/// faults and copies) and the batch can be cut into one job per window,
/// which keeps every core busy to the end; the buffers are freed with the
/// batch.
#[derive(Default)]
struct ScratchPool(std::sync::Mutex<Vec<Scratch>>);

/// A [`Scratch`] lent by a [`ScratchPool`], given back on drop.
struct Lent<'a> {
    scratch: Scratch,
    pool: &'a ScratchPool,
}

impl ScratchPool {
    fn lend(&self) -> Lent<'_> {
        // A poisoned pool (a panic in another job) lends fresh buffers.
        let scratch = self.0.lock().ok().and_then(|mut v| v.pop());
        Lent {
            scratch: scratch.unwrap_or_default(),
            pool: self,
        }
    }
}

impl Drop for Lent<'_> {
    /// Also after a panic in a window: each window resets the buffers it
    /// uses, and the batch ends with the panic anyway.
    fn drop(&mut self) {
        if let Ok(mut v) = self.pool.0.lock() {
            v.push(std::mem::take(&mut self.scratch));
        }
    }
}

impl Localizer {
    /// Prepares `map` for localization. Nodes whose field is vertical have no
    /// heading and cannot vote; they are left out.
    pub fn new(map: &MagneticMap, params: &Params) -> Result<Localizer> {
        params.validate()?;
        let (lo, hi) = map.bounds().ok_or(Error::EmptyMap)?;
        if map.len() >= u32::MAX as usize {
            return Err(Error::param(
                "map",
                format!("has {} nodes; at most 2^32 - 1 are supported", map.len()),
            ));
        }
        // Rounded so that map-local coordinates are easy to read when debugging.
        let origin = ((lo + hi) / 2.0).map(|v| v.round());
        let nodes: Vec<MapNode> = map
            .positions
            .iter()
            .zip(&map.fields)
            .filter_map(|(p, m)| {
                let h = heading(m)?;
                let f = feature(m);
                let p = p - origin;
                Some(MapNode {
                    px: p.x as f32,
                    py: p.y as f32,
                    pz: p.z as f32,
                    hx: h[0] as f32,
                    hy: h[1] as f32,
                    fxy: f[0] as f32,
                    fz: f[1] as f32,
                    pad: 0.0,
                })
            })
            .collect();
        let index = FeatureIndex::build(&nodes);
        let interp = FieldInterpolator::new(map, params.lambda);
        Ok(Localizer {
            params: *params,
            origin,
            nodes,
            index,
            interp,
        })
    }

    /// Fits every map node's field model now, on all cores, instead of when
    /// a window's refinement first needs it: for timings of the steady
    /// state. Results do not change.
    pub fn fit_field_models(&self) {
        self.interp.fit_all();
    }

    /// The map's local field models, which the refinement and the
    /// confidence query.
    pub(crate) fn field_model(&self) -> &FieldInterpolator {
        &self.interp
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The map nodes in GPU layout.
    #[doc(hidden)]
    pub fn nodes(&self) -> &[MapNode] {
        &self.nodes
    }

    /// The point the node positions are relative to.
    pub fn origin(&self) -> Vector3<f64> {
        self.origin
    }

    /// The feature index over the nodes.
    #[doc(hidden)]
    pub fn index(&self) -> &FeatureIndex {
        &self.index
    }

    /// The DBSCAN parameters derived from [`Params`].
    pub fn dbscan_params(&self) -> DbscanParams {
        DbscanParams {
            eps: self.params.eps(),
            min_pts: self.params.min_pts,
            yaw_scale: self.params.yaw_scale,
        }
    }

    /// Turns a window's measurements into samples: features, headings and the
    /// adaptive matching radius. A window with fewer than
    /// [`MIN_WINDOW_MEASUREMENTS`] measurements gets no samples (and will be
    /// `none`). Measurements with a vertical field have no heading and are
    /// dropped after δ is computed over the full sequence.
    pub fn prepare(&self, window: &Window) -> PreparedWindow {
        let fields: Vec<Vector3<f64>> = window.measurements.iter().map(|m| m.field).collect();
        let samples = if fields.len() < MIN_WINDOW_MEASUREMENTS {
            Vec::new()
        } else {
            let delta = adaptive_radius(&fields, self.params.alpha, self.params.delta_max);
            window
                .measurements
                .iter()
                .zip(delta)
                .filter_map(|(m, d)| {
                    let h = heading(&m.field)?;
                    let f = feature(&m.field);
                    Some(Sample {
                        px: m.position.x as f32,
                        py: m.position.y as f32,
                        pz: m.position.z as f32,
                        hx: h[0] as f32,
                        hy: h[1] as f32,
                        fxy: f[0] as f32,
                        fz: f[1] as f32,
                        delta: d as f32,
                    })
                })
                .collect()
        };
        PreparedWindow {
            index: window.index,
            t_start: window.t_start,
            t_end: window.t_end,
            origin: window.origin,
            samples,
        }
    }

    /// All votes of a prepared window, in canonical order.
    pub fn votes(&self, window: &PreparedWindow) -> Vec<Vote> {
        let mut scratch = Scratch::default();
        self.cast(window, &mut scratch);
        scratch.votes
    }

    fn cast(&self, window: &PreparedWindow, scratch: &mut Scratch) {
        self.match_samples(window, scratch);
        self.cast_matched(window, scratch);
    }

    /// The matched nodes of every sample (the paper's range search), in
    /// CSR form in `scratch.offsets` / `scratch.matched`.
    fn match_samples(&self, window: &PreparedWindow, scratch: &mut Scratch) {
        scratch.offsets.clear();
        scratch.matched.clear();
        scratch.offsets.push(0);
        for s in &window.samples {
            self.index
                .matches(s, &self.nodes, &mut scratch.set, &mut scratch.matched);
            scratch.offsets.push(scratch.matched.len() as u32);
        }
    }

    /// One vote per matched pair, into `scratch.votes`.
    fn cast_matched(&self, window: &PreparedWindow, scratch: &mut Scratch) {
        scratch.votes.clear();
        cast_votes(
            &window.samples,
            &self.nodes,
            &scratch.offsets,
            &scratch.matched,
            &mut scratch.votes,
        );
    }

    /// The candidate of one prepared window, on the calling thread.
    pub fn candidate(&self, window: &PreparedWindow) -> Candidate {
        self.candidate_with(window, &mut Scratch::default())
    }

    /// The candidate of one prepared window, in `scratch`'s buffers.
    fn candidate_with(&self, window: &PreparedWindow, scratch: &mut Scratch) -> Candidate {
        // The stage times cost five clock reads (about 0.1 µs; a window
        // takes 0.3 ms or more): one code path, timed or not.
        self.candidate_timed(window, scratch, &mut CpuStageTimes::default())
    }

    /// The candidate of one prepared window, in `scratch`'s buffers, with
    /// the time of each stage added to `times`.
    fn candidate_timed(
        &self,
        window: &PreparedWindow,
        scratch: &mut Scratch,
        times: &mut CpuStageTimes,
    ) -> Candidate {
        let t0 = Instant::now();
        self.match_samples(window, scratch);
        let t1 = Instant::now();
        self.cast_matched(window, scratch);
        let t2 = Instant::now();
        let clustering = scratch.dbscan.votes(&scratch.votes, &self.dbscan_params());
        let t3 = Instant::now();
        let est = estimate(&scratch.votes, clustering);
        let result = self.candidate_from(window, scratch.votes.len(), est);
        let t4 = Instant::now();
        times.matching += (t1 - t0).as_secs_f64();
        times.voting += (t2 - t1).as_secs_f64();
        times.clustering += (t3 - t2).as_secs_f64();
        times.estimation += (t4 - t3).as_secs_f64();
        times.windows += 1;
        times.votes += scratch.votes.len();
        result
    }

    /// Like [`Localizer::candidate_batch`], also returning the time spent in
    /// each stage (summed over threads, so they add up to CPU time, not to
    /// wall time). The candidates are the same.
    pub fn candidate_batch_timed(
        &self,
        windows: &[PreparedWindow],
    ) -> (Vec<Candidate>, CpuStageTimes) {
        let pool = ScratchPool::default();
        let parts: Vec<(Candidate, CpuStageTimes)> = windows
            .par_iter()
            .with_max_len(1)
            .map_init(
                || pool.lend(),
                |scratch, w| {
                    let mut t = CpuStageTimes::default();
                    let r = self.candidate_timed(w, &mut scratch.scratch, &mut t);
                    (r, t)
                },
            )
            .collect();
        let mut total = CpuStageTimes::default();
        let candidates = parts
            .into_iter()
            .map(|(r, t)| {
                total.add(&t);
                r
            })
            .collect();
        (candidates, total)
    }

    /// The candidates of many prepared windows on all cores (rayon); the
    /// output is in window order and independent of the number of threads.
    pub fn candidate_batch(&self, windows: &[PreparedWindow]) -> Vec<Candidate> {
        let pool = ScratchPool::default();
        windows
            .par_iter()
            .with_max_len(1)
            .map_init(
                || pool.lend(),
                |lent, w| self.candidate_with(w, &mut lent.scratch),
            )
            .collect()
    }

    /// Refines `map_from_centred` on the window's field residuals.
    fn refine(
        &self,
        points: &[(Vector3<f64>, Vector3<f64>)],
        map_from_centred: GravityTransform,
    ) -> GravityTransform {
        let eps = self.params.eps();
        let options = RefineOptions {
            huber: self.params.huber,
            max_shift: 2.0 * eps,
            max_turn: 2.0 * eps / self.params.yaw_scale,
            max_iterations: 20,
        };
        refine(&self.interp, points, map_from_centred, &options).transform
    }

    /// Turns a cluster estimate, made in the map-origin frame from samples
    /// relative to the window barycentre, into the candidate `T_wa` for the
    /// original `a`: `T_wa = T_w,origin · T̂ · T_barycentre,a`, refined and
    /// with its features. The GPU backend ends each window here too.
    pub(crate) fn candidate_from(
        &self,
        window: &PreparedWindow,
        votes: usize,
        est: Option<ClusterEstimate>,
    ) -> Candidate {
        let mut candidate = Candidate {
            window: window.index,
            t_start: window.t_start,
            t_end: window.t_end,
            samples: window.samples.len(),
            votes,
            cluster_size: 0,
            runner_up: 0,
            cluster: None,
        };
        let Some(e) = est else {
            return candidate;
        };
        // The measurements in the re-centred frame, fields rebuilt from
        // their features and headings.
        let points: Vec<(Vector3<f64>, Vector3<f64>)> = window
            .samples
            .iter()
            .map(|s| {
                let p = Vector3::new(s.px as f64, s.py as f64, s.pz as f64);
                let (fxy, fz) = (s.fxy as f64, s.fz as f64);
                (p, Vector3::new(fxy * s.hx as f64, fxy * s.hy as f64, fz))
            })
            .collect();
        let map_from_local = GravityTransform::from_translation(self.origin);
        let centred_from_a = GravityTransform::from_translation(-window.origin);
        let mut map_from_centred = map_from_local.compose(&e.transform);
        if self.params.refine {
            map_from_centred = self.refine(&points, map_from_centred);
        }
        let features = Features::measure(
            &self.interp,
            &points,
            &map_from_centred,
            votes,
            e.size,
            e.runner_up,
        );
        candidate.cluster_size = e.size;
        candidate.runner_up = e.runner_up;
        candidate.cluster = Some(ClusterPose {
            map_from_odom: map_from_centred.compose(&centred_from_a),
            centre: window.origin,
            features,
        });
        candidate
    }
}

/// Windows localized per chunk by [`BatchLocalizer::locate_recording`]:
/// enough to keep every core (or the GPU) busy, few enough that the
/// prepared windows of a chunk take little memory.
pub const CHUNK_WINDOWS: usize = 8192;

/// Anything that turns prepared windows into candidates — the CPU
/// [`Localizer`] and the GPU backend — and, through its provided methods,
/// the one entry point that localizes a recording and returns decided
/// results. Implementors provide [`localizer`](Self::localizer),
/// [`candidates`](Self::candidates) and [`describe`](Self::describe) only.
pub trait BatchLocalizer: Send + Sync {
    /// The map and parameters the candidates are made against (its
    /// [`Localizer::prepare`] prepares the windows, its parameters decide).
    fn localizer(&self) -> &Localizer;

    /// The candidates of the windows, one per window, in order.
    fn candidates(&self, windows: &[PreparedWindow]) -> Result<Vec<Candidate>>;

    /// A one-line description of the backend (e.g. the adapter's name).
    fn describe(&self) -> String;

    /// Localizes every window of `recording` and decides each one: the
    /// library's entry point. Results are in window order, and the same on
    /// every backend and for any number of threads.
    fn locate_recording(&self, recording: &Recording) -> Result<Vec<WindowResult>> {
        let mut out = Vec::new();
        self.locate_recording_chunked(recording, CHUNK_WINDOWS, &mut |chunk| {
            out.extend(chunk);
            Ok(())
        })?;
        Ok(out)
    }

    /// [`locate_recording`](Self::locate_recording) streamed: windows are
    /// prepared and localized `chunk_windows` at a time, and `sink` gets
    /// the decided results in order as soon as their neighbours are known,
    /// so memory is bounded by the chunk, not by the recording. Returns the
    /// number of windows. The results are the same for any chunk size.
    fn locate_recording_chunked(
        &self,
        recording: &Recording,
        chunk_windows: usize,
        sink: &mut dyn FnMut(Vec<WindowResult>) -> Result<()>,
    ) -> Result<usize> {
        let localizer = self.localizer();
        let params = localizer.params();
        if recording.lambda() != params.lambda {
            return Err(Error::param(
                "lambda",
                format!(
                    "is {} in the localizer but the recording was down-sampled at {}",
                    params.lambda,
                    recording.lambda()
                ),
            ));
        }
        let spec = params.windows();
        let n = recording.window_count(&spec);
        let chunk = chunk_windows.max(1);
        let mut sequencer = Sequencer::new(params.confidence_model, params.min_confidence);
        for start in (0..n).step_by(chunk) {
            let end = (start + chunk).min(n);
            let windows: Vec<PreparedWindow> = (start..end)
                .into_par_iter()
                .map(|k| localizer.prepare(&recording.window(k, &spec)))
                .collect();
            sink(sequencer.push(self.candidates(&windows)?))?;
        }
        sink(sequencer.finish())?;
        Ok(n)
    }

    /// Localizes and decides prepared windows that follow each other along
    /// one walk (each window's neighbours are the windows beside it in
    /// `windows`), for callers that make their windows themselves.
    fn locate_windows(&self, windows: &[PreparedWindow]) -> Result<Vec<WindowResult>> {
        let params = self.localizer().params();
        Ok(decision::decide(
            &self.candidates(windows)?,
            &[],
            &[],
            &params.confidence_model,
            params.min_confidence,
        ))
    }
}

impl BatchLocalizer for Localizer {
    fn localizer(&self) -> &Localizer {
        self
    }

    fn candidates(&self, windows: &[PreparedWindow]) -> Result<Vec<Candidate>> {
        Ok(self.candidate_batch(windows))
    }

    fn describe(&self) -> String {
        format!("cpu ({} threads)", rayon::current_num_threads())
    }
}

/// A reference to a backend is a backend (so `&Localizer` can be boxed as
/// the CPU path of [`crate::backend::OpenedBackend`]).
impl<T: BatchLocalizer + ?Sized> BatchLocalizer for &T {
    fn localizer(&self) -> &Localizer {
        (**self).localizer()
    }

    fn candidates(&self, windows: &[PreparedWindow]) -> Result<Vec<Candidate>> {
        (**self).candidates(windows)
    }

    fn describe(&self) -> String {
        (**self).describe()
    }
}
