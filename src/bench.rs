//! Throughput benchmarks behind `maght bench`: synthetic maps from 10³ to
//! 10⁶ nodes, batches from 1 to 10⁶ windows, the CPU path on one thread and
//! on all cores, and the GPU backend, on the same windows, with the time of
//! each stage.
//!
//! The maps are square rooms of the size that gives the requested node
//! count on the paper's BCO lattice (λ = 0.5, heights 0.75–1.75 m: about
//! 10.3 nodes per m²), with magnetised steel in the floor and ceiling slabs
//! (one dipole of 100–600 A·m² per 10 m², evaluated with the simulator's fast
//! field); the windows come from a walk through the room, cut with a 0.1 m
//! stride and repeated cyclically when a batch asks for more windows than
//! the walk has.

use crate::error::{Error, Result};
#[cfg(feature = "gpu")]
use crate::gpu::{GpuLocalizer, StageTimes};
use crate::localizer::{BatchLocalizer, Candidate, CpuStageTimes, Localizer, PreparedWindow};
use crate::map::{MagneticMap, bco_lattice};
use crate::params::Params;
use crate::recording::Recording;
use crate::sim::field::{DEFAULT_NEAR_RADIUS, SourceField};
use crate::sim::room::{random_transform, slab_dipoles, to_odometry, walk};
use crate::sim::sensor::{Magnetometer, sample_poses};
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

/// A synthetic benchmark map and the windows of a walk through it.
pub struct BenchScene {
    /// The map.
    pub map: MagneticMap,
    /// Side of the square room (m).
    pub size: f64,
    /// The walk's windows, prepared for this map.
    pub windows: Vec<PreparedWindow>,
    /// The localizer of the map.
    pub localizer: Localizer,
}

/// Nodes per m² of floor on the BCO lattice at λ = 0.5 over 0.75–1.75 m.
const NODES_PER_M2: f64 = 10.3;

/// Builds a room whose map has about `nodes` nodes, and `windows_wanted`
/// distinct windows of a walk through it (fewer if the walk is short).
pub fn scene(
    nodes: usize,
    seed: u64,
    params: &Params,
    windows_wanted: usize,
) -> Result<BenchScene> {
    let size = (nodes as f64 / NODES_PER_M2).sqrt().max(4.0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n_dipoles = (size * size / 10.0).round() as usize;
    let dipoles = slab_dipoles(&mut rng, size, n_dipoles);
    let field = SourceField::new(
        Vector3::new(19.0, 2.0, -44.0),
        dipoles,
        Vec::new(),
        DEFAULT_NEAR_RADIUS,
    );
    let positions = bco_lattice(
        Vector3::new(0.0, 0.0, 0.75),
        Vector3::new(size, size, 1.75),
        0.5,
    );
    let fields = field.field_at_many(&positions);
    let map = MagneticMap::new(positions, fields);

    // A walk long enough for the windows wanted at a 0.1 m stride (capped
    // at 20 minutes), sampled at 100 Hz.
    let stride = 0.1;
    let seconds =
        ((params.length + stride * windows_wanted as f64) / 1.2 + 5.0).clamp(20.0, 1200.0);
    let gt = walk(seed, size.min(60.0), seconds, 30.0);
    let odometry = to_odometry(&gt, &random_transform(seed, 50.0));
    let mag = Magnetometer::ideal().record(&sample_poses(&gt, 100.0), &field, 100.0, &mut rng);
    let p = Params { stride, ..*params };
    let rec = Recording::new(
        &odometry,
        &mag,
        &UnitQuaternion::identity(),
        p.lambda,
        Path::new("bench walk"),
    )?;
    let localizer = Localizer::new(&map, params)?;
    // Per-window costs of the steady state: no first-use model fits.
    localizer.fit_field_models();
    let spec = p.windows();
    let n = rec.window_count(&spec).min(windows_wanted.max(1));
    let windows = (0..n)
        .map(|k| localizer.prepare(&rec.window(k, &spec)))
        .collect();
    Ok(BenchScene {
        map,
        size,
        windows,
        localizer,
    })
}

/// `count` windows: the scene's, repeated cyclically (indices renumbered).
pub fn batch(scene: &BenchScene, count: usize) -> Vec<PreparedWindow> {
    (0..count)
        .map(|i| {
            let mut w = scene.windows[i % scene.windows.len()].clone();
            w.index = i;
            w
        })
        .collect()
}

/// Per-stage times of one measurement, in seconds (CPU stages are summed
/// over threads).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Stages {
    /// The CPU path.
    Cpu(CpuStageTimes),
    /// The GPU backend.
    #[cfg(feature = "gpu")]
    Gpu(StageTimes),
}

/// One measurement.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Measurement {
    /// Map nodes.
    pub nodes: usize,
    /// Windows in the batch.
    pub windows: usize,
    /// `cpu-1` (one thread), `cpu` (all cores) or `gpu`.
    pub backend: String,
    /// Threads of the CPU path (0 for the GPU).
    pub threads: usize,
    /// Wall time of the batch (s), preparation of the windows excluded.
    pub seconds: f64,
    /// windows / seconds.
    pub windows_per_s: f64,
    /// Mean votes per window.
    pub votes_per_window: f64,
    /// Windows found (decided: a cluster whose confidence passes
    /// `min_confidence`).
    pub found: usize,
    /// Stage times.
    pub stages: Stages,
}

/// A backend that keeps the stage times of the windows it localized, so
/// that benchmarks time the library's entry point itself.
struct Timed<'a, B, T> {
    backend: &'a B,
    times: Mutex<Option<T>>,
}

impl<'a, B, T> Timed<'a, B, T> {
    fn new(backend: &'a B) -> Self {
        Self {
            backend,
            times: Mutex::new(None),
        }
    }

    fn times(self) -> Result<T> {
        self.times
            .into_inner()
            .ok()
            .flatten()
            .ok_or_else(|| Error::Internal("the benchmark timed no batch".into()))
    }
}

impl BatchLocalizer for Timed<'_, Localizer, CpuStageTimes> {
    fn localizer(&self) -> &Localizer {
        self.backend
    }

    fn candidates(&self, windows: &[PreparedWindow]) -> Result<Vec<Candidate>> {
        let (candidates, times) = self.backend.candidate_batch_timed(windows);
        *self
            .times
            .lock()
            .map_err(|_| Error::Internal("poisoned lock".into()))? = Some(times);
        Ok(candidates)
    }

    fn describe(&self) -> String {
        self.backend.describe()
    }
}

#[cfg(feature = "gpu")]
impl BatchLocalizer for Timed<'_, GpuLocalizer<'_>, StageTimes> {
    fn localizer(&self) -> &Localizer {
        self.backend.localizer()
    }

    fn candidates(&self, windows: &[PreparedWindow]) -> Result<Vec<Candidate>> {
        let (candidates, times) = self.backend.candidates_timed(windows)?;
        *self
            .times
            .lock()
            .map_err(|_| Error::Internal("poisoned lock".into()))? = Some(times);
        Ok(candidates)
    }

    fn describe(&self) -> String {
        self.backend.describe()
    }
}

/// Times the CPU path on `threads` threads (0: all cores): the windows
/// localized and decided through [`BatchLocalizer::locate_windows`].
pub fn time_cpu(
    scene: &BenchScene,
    windows: &[PreparedWindow],
    threads: usize,
) -> Result<Measurement> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::Internal(format!("cannot start {threads} threads: {e}")))?;
    let timed = Timed::new(&scene.localizer);
    let t = Instant::now();
    let results = pool.install(|| timed.locate_windows(windows))?;
    let seconds = t.elapsed().as_secs_f64();
    let stages = timed.times()?;
    Ok(Measurement {
        nodes: scene.map.len(),
        windows: windows.len(),
        backend: if threads == 1 {
            "cpu-1".into()
        } else {
            "cpu".into()
        },
        threads: pool.current_num_threads(),
        seconds,
        windows_per_s: windows.len() as f64 / seconds.max(1e-12),
        votes_per_window: stages.votes as f64 / windows.len().max(1) as f64,
        found: results.iter().filter(|r| r.pose.is_some()).count(),
        stages: Stages::Cpu(stages),
    })
}

/// Times the GPU backend, like [`time_cpu`], after one untimed run of the
/// same batch.
#[cfg(feature = "gpu")]
pub fn time_gpu(
    scene: &BenchScene,
    gpu: &GpuLocalizer,
    windows: &[PreparedWindow],
) -> Result<Measurement> {
    // An untimed warm-up on the same batch: pipelines, pooled buffers and
    // driver caches exist before the clock starts, so the timed run's
    // counts (`stages.submits`, `buffers_created`, `bind_groups_created`)
    // are those of the steady state.
    gpu.candidates(windows)?;
    let timed = Timed::new(gpu);
    let t = Instant::now();
    let results = timed.locate_windows(windows)?;
    let seconds = t.elapsed().as_secs_f64();
    let stages = timed.times()?;
    Ok(Measurement {
        nodes: scene.map.len(),
        windows: windows.len(),
        backend: "gpu".into(),
        threads: 0,
        seconds,
        windows_per_s: windows.len() as f64 / seconds.max(1e-12),
        votes_per_window: stages.votes as f64 / windows.len().max(1) as f64,
        found: results.iter().filter(|r| r.pose.is_some()).count(),
        stages: Stages::Gpu(stages),
    })
}
