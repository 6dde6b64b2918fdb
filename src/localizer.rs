//! The MagHT localizer: matching, voting, clustering and estimation for each
//! window, on the CPU reference backend (the GPU backend lives in `gpu/`).

use crate::cluster::{DbscanParams, dbscan};
use crate::confidence::Features;
use crate::error::{Error, Result};
use crate::estimate::{ClusterEstimate, estimate};
use crate::features::{FeatureIndex, adaptive_radius, feature, heading};
use crate::layout::{MapNode, Sample, Vote};
use crate::map::MagneticMap;
use crate::map::interp::FieldInterpolator;
use crate::params::Params;
use crate::recording::Window;
use crate::refine::{RefineOptions, refine};
use crate::transform::GravityTransform;
use crate::vote::cast_votes;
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

/// The outcome for one window, in the contract's terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowResult {
    /// Window index k.
    pub window: usize,
    /// Timestamp of the first magnetometer sample.
    pub t_start: f64,
    /// Timestamp of the last magnetometer sample.
    pub t_end: f64,
    /// `T_wa` relative to the original odometry frame, or `None`.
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
    /// those rejected by `--min-confidence`, whose `pose` is `None`).
    pub confidence: Option<WindowConfidence>,
}

/// The confidence of a window with a cluster.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct WindowConfidence {
    /// Log-odds that the window is correct.
    pub score: f64,
    /// Calibrated probability that the window is correct.
    pub probability: f64,
    /// The features the score is based on.
    pub features: Features,
    /// The pose the cluster gave, `T_wa`, whether or not it is reported.
    pub candidate: GravityTransform,
    /// The window's barycentre in `a`, where neighbouring windows' poses
    /// are compared.
    #[serde(skip)]
    pub centre: Vector3<f64>,
}

/// Time spent in each stage of the CPU path, in seconds of CPU time.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct CpuStageTimes {
    /// Feature range search in the k-d tree.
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

/// Which implementation runs the localizer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The CPU reference path (all cores).
    Cpu,
    /// The GPU batch path (wgpu compute shaders).
    Gpu,
    /// The GPU when an adapter exists, otherwise the CPU.
    #[default]
    Auto,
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
    offsets: Vec<u32>,
    matched: Vec<u32>,
    votes: Vec<Vote>,
}

impl Localizer {
    /// Prepares `map` for localization. Nodes whose field is vertical have no
    /// heading and cannot vote; they are left out.
    pub fn new(map: &MagneticMap, params: &Params) -> Result<Localizer> {
        params.validate()?;
        let (lo, hi) = map
            .bounds()
            .ok_or_else(|| Error::Param("the map has no nodes".into()))?;
        if map.len() >= u32::MAX as usize {
            return Err(Error::Param("maps are limited to 2^32 - 1 nodes".into()));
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

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The map nodes in GPU layout.
    pub fn nodes(&self) -> &[MapNode] {
        &self.nodes
    }

    /// The point the node positions are relative to.
    pub fn origin(&self) -> Vector3<f64> {
        self.origin
    }

    /// The feature index over the nodes.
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
        scratch.offsets.clear();
        scratch.matched.clear();
        scratch.votes.clear();
        scratch.offsets.push(0);
        for s in &window.samples {
            self.index.matches(s, &self.nodes, &mut scratch.matched);
            scratch.offsets.push(scratch.matched.len() as u32);
        }
        cast_votes(
            &window.samples,
            &self.nodes,
            &scratch.offsets,
            &scratch.matched,
            &mut scratch.votes,
        );
    }

    /// Localizes one window on the CPU.
    pub fn locate(&self, window: &Window) -> WindowResult {
        self.locate_one(&self.prepare(window))
    }

    /// Localizes one prepared window on the calling thread.
    pub fn locate_one(&self, window: &PreparedWindow) -> WindowResult {
        self.locate_prepared(window, &mut Scratch::default())
    }

    fn locate_prepared(&self, window: &PreparedWindow, scratch: &mut Scratch) -> WindowResult {
        self.cast(window, scratch);
        let clustering = dbscan(&scratch.votes, &self.dbscan_params());
        let est = estimate(&scratch.votes, &clustering);
        self.finish(window, scratch.votes.len(), est)
    }

    /// [`Localizer::locate_prepared`] with the time of each stage added to
    /// `times`.
    fn locate_timed(
        &self,
        window: &PreparedWindow,
        scratch: &mut Scratch,
        times: &mut CpuStageTimes,
    ) -> WindowResult {
        let t0 = Instant::now();
        scratch.offsets.clear();
        scratch.matched.clear();
        scratch.votes.clear();
        scratch.offsets.push(0);
        for s in &window.samples {
            self.index.matches(s, &self.nodes, &mut scratch.matched);
            scratch.offsets.push(scratch.matched.len() as u32);
        }
        let t1 = Instant::now();
        cast_votes(
            &window.samples,
            &self.nodes,
            &scratch.offsets,
            &scratch.matched,
            &mut scratch.votes,
        );
        let t2 = Instant::now();
        let clustering = dbscan(&scratch.votes, &self.dbscan_params());
        let t3 = Instant::now();
        let est = estimate(&scratch.votes, &clustering);
        let result = self.finish(window, scratch.votes.len(), est);
        let t4 = Instant::now();
        times.matching += (t1 - t0).as_secs_f64();
        times.voting += (t2 - t1).as_secs_f64();
        times.clustering += (t3 - t2).as_secs_f64();
        times.estimation += (t4 - t3).as_secs_f64();
        times.windows += 1;
        times.votes += scratch.votes.len();
        result
    }

    /// Like [`Localizer::locate_batch`], also returning the time spent in
    /// each stage (summed over threads, so they add up to CPU time, not to
    /// wall time). The results are the same.
    pub fn locate_batch_timed(
        &self,
        windows: &[PreparedWindow],
    ) -> (Vec<WindowResult>, CpuStageTimes) {
        let parts: Vec<(WindowResult, CpuStageTimes)> = windows
            .par_iter()
            .map_init(Scratch::default, |scratch, w| {
                let mut t = CpuStageTimes::default();
                let r = self.locate_timed(w, scratch, &mut t);
                (r, t)
            })
            .collect();
        let mut total = CpuStageTimes::default();
        let results = parts
            .into_iter()
            .map(|(r, t)| {
                total.add(&t);
                r
            })
            .collect();
        (results, total)
    }

    /// Localizes many prepared windows on all cores (rayon); the output is in
    /// window order and independent of the number of threads.
    pub fn locate_batch(&self, windows: &[PreparedWindow]) -> Vec<WindowResult> {
        windows
            .par_iter()
            .map_init(Scratch::default, |scratch, w| {
                self.locate_prepared(w, scratch)
            })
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
    /// relative to the window barycentre, into `T_wa` for the original `a`:
    /// `T_wa = T_w,origin · T̂ · T_barycentre,a`.
    pub fn finish(
        &self,
        window: &PreparedWindow,
        votes: usize,
        est: Option<ClusterEstimate>,
    ) -> WindowResult {
        let Some(e) = est else {
            return WindowResult {
                window: window.index,
                t_start: window.t_start,
                t_end: window.t_end,
                pose: None,
                samples: window.samples.len(),
                votes,
                cluster_size: 0,
                runner_up: 0,
                confidence: None,
            };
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
        let model = &self.params.confidence_model;
        let candidate = map_from_centred.compose(&centred_from_a);
        // Scored here without neighbours; `confidence::decide` adds the
        // agreement with the neighbouring windows and makes the decision.
        let confidence = WindowConfidence {
            score: model.score(&features),
            probability: model.probability(&features),
            features,
            candidate,
            centre: window.origin,
        };
        WindowResult {
            window: window.index,
            t_start: window.t_start,
            t_end: window.t_end,
            pose: Some(candidate),
            samples: window.samples.len(),
            votes,
            cluster_size: e.size,
            runner_up: e.runner_up,
            confidence: Some(confidence),
        }
    }
}

/// Anything that localizes batches of prepared windows: the CPU
/// [`Localizer`] and the GPU backend. Results come in window order.
pub trait BatchLocalizer: Send + Sync {
    /// Localizes the windows, returning one result per window, in order.
    fn locate_batch(&self, windows: &[PreparedWindow]) -> Result<Vec<WindowResult>>;
    /// A one-line description of the backend (e.g. the adapter's name).
    fn describe(&self) -> String;
}

impl BatchLocalizer for Localizer {
    fn locate_batch(&self, windows: &[PreparedWindow]) -> Result<Vec<WindowResult>> {
        Ok(Localizer::locate_batch(self, windows))
    }

    fn describe(&self) -> String {
        format!("cpu ({} threads)", rayon::current_num_threads())
    }
}
