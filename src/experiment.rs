//! Experiments on simulated buildings: the paper's evaluation, made
//! repeatable. A [`Trial`] simulates a building ([`crate::sim`]); each
//! [`Method`] localizes every window of its query recording at a given
//! window length; [`crate::eval`] scores the results. `maght demo` and
//! `maght campaign` are thin layers over this module.

use crate::error::{Error, Result};
use crate::eval::{ErrorAt, EvalOptions, EvalReport, WindowEval, evaluate};
use crate::io::results::ResultRow;
use crate::localizer::{BatchLocalizer, Candidate, Localizer, PreparedWindow, WindowResult};
use crate::params::Params;
use crate::pf::{ParticleFilter, PfParams};
use crate::plot::{Scale, Series, cdf_chart, line_chart};
use crate::recording::Recording;
use crate::sim::scene::{Mode, SceneKind};
use crate::sim::{SimOptions, Simulation, simulate};
use nalgebra::UnitQuaternion;
use rayon::prelude::*;
use serde::Serialize;
use std::fmt;
use std::path::Path;
use std::str::FromStr;
use std::sync::Mutex;
use std::time::Instant;

/// A localization method under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Method {
    /// MagHT with the refinement (the tool's default).
    Maght,
    /// The paper's MagHT: centroid of the largest cluster, no refinement.
    MaghtPlain,
    /// The bootstrap particle filter with this many particles.
    Pf(usize),
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Method::Maght => write!(f, "maght"),
            Method::MaghtPlain => write!(f, "maght-plain"),
            Method::Pf(n) => write!(f, "pf{n}"),
        }
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "maght" => Ok(Method::Maght),
            "maght-plain" => Ok(Method::MaghtPlain),
            _ => s
                .strip_prefix("pf")
                .and_then(|n| n.parse::<usize>().ok())
                .filter(|&n| n > 0)
                .map(Method::Pf)
                .ok_or_else(|| {
                    format!("'{s}' is not a method: use maght, maght-plain or pfN (e.g. pf1600)")
                }),
        }
    }
}

impl Method {
    /// Where errors are measured: the paper scores the particle filter by
    /// its last pose and MagHT by its transform, at the window's barycentre.
    pub fn error_at(&self) -> ErrorAt {
        match self {
            Method::Pf(_) => ErrorAt::End,
            _ => ErrorAt::Centroid,
        }
    }
}

/// One simulated building and recording.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Trial {
    /// The building.
    pub scene: SceneKind,
    /// The simulation seed.
    pub seed: u64,
    /// What the query meets.
    pub mode: Mode,
    /// Query duration (s); `None` for the scene's default.
    pub duration: Option<f64>,
    /// Map lattice step (m); `None` for the scene's default.
    pub lambda: Option<f64>,
    /// Magnetometer rate (Hz); `None` for the simulator's default.
    pub rate: Option<f64>,
}

impl Trial {
    /// Simulates the trial (without the survey walk, which localization
    /// does not need).
    pub fn simulate(&self) -> Result<Simulation> {
        let mut options = SimOptions::new(self.scene, self.seed);
        options.mode = self.mode;
        options.duration = self.duration;
        if let Some(lambda) = self.lambda {
            options.lambda = lambda;
        }
        if let Some(rate) = self.rate {
            options.rate = rate;
        }
        options.mapping = false;
        simulate(&options)
    }
}

/// The outcome of one method at one window length on one trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Run {
    /// The trial.
    pub trial: Trial,
    /// The method.
    pub method: String,
    /// Window length (m).
    pub length: f64,
    /// Recall, precision and errors.
    pub report: EvalReport,
    /// Mean time per window on one thread (ms).
    pub ms_per_window: f64,
    /// Translation errors of the correct windows (m), for CDFs.
    #[serde(skip)]
    pub translation_errors: Vec<f64>,
    /// Yaw errors of the correct windows (degrees), for CDFs.
    #[serde(skip)]
    pub yaw_errors_deg: Vec<f64>,
}

/// The CPU path with every window localized on one thread and timed (the
/// windows spread over all cores), so that MagHT and the particle filter
/// are compared on equal terms whatever the number of cores.
struct OneThreadEach<'a> {
    localizer: &'a Localizer,
    /// Sum of the per-window times (s).
    seconds: Mutex<f64>,
}

impl<'a> OneThreadEach<'a> {
    fn new(localizer: &'a Localizer) -> Self {
        Self {
            localizer,
            seconds: Mutex::new(0.0),
        }
    }

    /// Mean time per window over `n` windows (ms).
    fn ms_per_window(&self, n: usize) -> f64 {
        let total = self.seconds.lock().map_or(f64::NAN, |s| *s);
        1e3 * total / n.max(1) as f64
    }
}

impl BatchLocalizer for OneThreadEach<'_> {
    fn localizer(&self) -> &Localizer {
        self.localizer
    }

    fn candidates(&self, windows: &[PreparedWindow]) -> Result<Vec<Candidate>> {
        let timed: Vec<(Candidate, f64)> = windows
            .par_iter()
            .map(|w| {
                let t = Instant::now();
                let c = self.localizer.candidate(w);
                (c, t.elapsed().as_secs_f64())
            })
            .collect();
        let mut seconds = self
            .seconds
            .lock()
            .map_err(|_| Error::Internal("poisoned lock".into()))?;
        *seconds += timed.iter().map(|t| t.1).sum::<f64>();
        Ok(timed.into_iter().map(|t| t.0).collect())
    }

    fn describe(&self) -> String {
        "cpu (one thread per window)".into()
    }
}

/// Localizes every window of the simulation's query with `method`.
///
/// Timing: every window is localized on one thread, and the mean of the
/// per-window times is reported, so MagHT and the particle filter are
/// compared on equal terms whatever the number of cores; the windows are
/// spread over all cores to finish sooner.
pub fn localize(
    sim: &Simulation,
    method: Method,
    params: &Params,
) -> Result<(Vec<WindowResult>, f64)> {
    let params = &params_for_map(&sim.map, params)?;
    let recording = sim.query_recording(params.lambda)?;
    // No window (a length beyond the walk) is a result; millions are not.
    let n = recording.bounded_window_count(&params.windows())?;
    match method {
        Method::Maght | Method::MaghtPlain => {
            // The paper's method keeps every cluster.
            let params = Params {
                refine: method == Method::Maght,
                min_confidence: if method == Method::Maght {
                    params.min_confidence
                } else {
                    0.0
                },
                ..*params
            };
            let localizer = Localizer::new(&sim.map, &params)?;
            // The runtime column is the steady state per window, as the
            // particle filter's (whose models are all fitted up front).
            localizer.fit_field_models();
            let timed = OneThreadEach::new(&localizer);
            let results = timed.locate_recording(&recording)?;
            Ok((results, timed.ms_per_window(n)))
        }
        Method::Pf(particles) => {
            // The particle filter is a 2-D method at a fixed walking height.
            // It is given the true height of each window (the mean of its
            // ground truth, to 5 cm), an advantage MagHT does not get: one
            // filter per height, each window run by the filter of its own.
            let height_of = |k: usize| {
                let w = recording.window(k, &params.windows());
                let zs: Vec<f64> = sim
                    .query
                    .ground_truth
                    .between(w.t_start, w.t_end)
                    .iter()
                    .map(|p| p.position.z)
                    .collect();
                let z = zs.iter().sum::<f64>() / zs.len().max(1) as f64;
                (z / 0.05).round() as i64
            };
            let heights: Vec<i64> = (0..n).into_par_iter().map(height_of).collect();
            let mut distinct = heights.clone();
            distinct.sort_unstable();
            distinct.dedup();
            let mut slots: Vec<Option<crate::pf::PfWindow>> = vec![None; n];
            for h in distinct {
                let pf = PfParams {
                    particles,
                    height: Some(h as f64 * 0.05),
                    ..PfParams::default()
                };
                let filter = ParticleFilter::new(&sim.map, params, pf)?;
                let ks: Vec<usize> = (0..n).filter(|&k| heights[k] == h).collect();
                let done: Vec<_> = ks
                    .par_iter()
                    .map(|&k| filter.locate_window(&recording, k))
                    .collect();
                for (k, w) in ks.into_iter().zip(done) {
                    slots[k] = Some(w);
                }
            }
            let windows: Vec<crate::pf::PfWindow> = slots.into_iter().flatten().collect();
            let ms = 1e3 * windows.iter().map(|w| w.elapsed.as_secs_f64()).sum::<f64>()
                / n.max(1) as f64;
            Ok((windows.into_iter().map(|w| w.result).collect(), ms))
        }
    }
}

/// Scores results of `method` on the simulation.
pub fn score(
    sim: &Simulation,
    results: &[WindowResult],
    method: Method,
) -> (EvalReport, Vec<WindowEval>) {
    let rows: Vec<ResultRow> = results.iter().map(ResultRow::from).collect();
    let options = EvalOptions {
        at: method.error_at(),
        ..EvalOptions::default()
    };
    evaluate(
        &rows,
        &sim.query.odometry,
        &sim.query.ground_truth,
        Some(&sim.map),
        &options,
    )
}

/// Runs `methods` at every window length on one simulated trial.
pub fn run_trial(
    trial: &Trial,
    sim: &Simulation,
    methods: &[Method],
    lengths: &[f64],
    params: &Params,
) -> Result<Vec<Run>> {
    let mut runs = Vec::new();
    for &length in lengths {
        let p = Params { length, ..*params };
        p.validate()?;
        for &method in methods {
            let (results, ms) = localize(sim, method, &p)?;
            let (report, evals) = score(sim, &results, method);
            let correct: Vec<&WindowEval> = evals.iter().filter(|e| e.correct).collect();
            runs.push(Run {
                trial: *trial,
                method: method.to_string(),
                length,
                translation_errors: correct.iter().filter_map(|e| e.translation_error).collect(),
                yaw_errors_deg: correct
                    .iter()
                    .filter_map(|e| e.yaw_error.map(f64::to_degrees))
                    .collect(),
                report,
                ms_per_window: ms,
            });
        }
    }
    Ok(runs)
}

/// Runs pooled over trials: the statistics of one (method, length) over
/// all trials, counting windows, not averaging ratios.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pooled {
    /// The method.
    pub method: String,
    /// Window length (m).
    pub length: f64,
    /// Windows over all trials.
    pub windows: usize,
    /// Windows inside the map.
    pub inside: usize,
    /// Windows found.
    pub found: usize,
    /// Correct windows.
    pub correct: usize,
    /// correct / inside.
    pub recall: f64,
    /// correct / found.
    pub precision: f64,
    /// Found windows outside the map over all windows outside the map.
    pub false_positive_rate_outside: Option<f64>,
    /// Median translation error of the correct windows (m).
    pub median_translation: f64,
    /// Median yaw error of the correct windows (degrees).
    pub median_yaw_deg: f64,
    /// Mean time per window on one thread (ms).
    pub ms_per_window: f64,
}

/// Pools runs by (method, length), in first-seen order.
pub fn pool(runs: &[Run]) -> Vec<Pooled> {
    let mut keys: Vec<(String, f64)> = Vec::new();
    for r in runs {
        if !keys.iter().any(|(m, l)| *m == r.method && *l == r.length) {
            keys.push((r.method.clone(), r.length));
        }
    }
    keys.into_iter()
        .map(|(method, length)| {
            let rs: Vec<&Run> = runs
                .iter()
                .filter(|r| r.method == method && r.length == length)
                .collect();
            let sum =
                |f: &dyn Fn(&EvalReport) -> usize| rs.iter().map(|r| f(&r.report)).sum::<usize>();
            let (windows, inside, found, correct) = (
                sum(&|r| r.evaluated),
                sum(&|r| r.inside),
                sum(&|r| r.found),
                sum(&|r| r.correct),
            );
            let outside = windows - inside;
            let found_outside = sum(&|r| r.found_outside);
            let median = |v: Vec<f64>| crate::eval::Stats::of(&v).median;
            let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
            let n_windows: usize = rs.iter().map(|r| r.report.evaluated).sum();
            Pooled {
                method,
                length,
                windows,
                inside,
                found,
                correct,
                recall: ratio(correct, inside),
                precision: ratio(correct, found),
                false_positive_rate_outside: (outside > 0).then(|| ratio(found_outside, outside)),
                median_translation: median(
                    rs.iter()
                        .flat_map(|r| r.translation_errors.iter().copied())
                        .collect(),
                ),
                median_yaw_deg: median(
                    rs.iter()
                        .flat_map(|r| r.yaw_errors_deg.iter().copied())
                        .collect(),
                ),
                ms_per_window: rs
                    .iter()
                    .map(|r| r.ms_per_window * r.report.evaluated as f64)
                    .sum::<f64>()
                    / n_windows.max(1) as f64,
            }
        })
        .collect()
}

/// A markdown table of pooled results.
pub fn markdown_table(pooled: &[Pooled]) -> String {
    let mut s = String::from(
        "| method | length (m) | windows | inside | found | recall | precision | FP rate outside | median error (m) | median yaw (°) | ms/window |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for p in pooled {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.3} | {:.3} | {} | {:.3} | {:.2} | {:.3} |\n",
            p.method,
            p.length,
            p.windows,
            p.inside,
            p.found,
            p.recall,
            p.precision,
            p.false_positive_rate_outside
                .map_or("–".into(), |v| format!("{:.3}", v)),
            p.median_translation,
            p.median_yaw_deg,
            p.ms_per_window
        ));
    }
    s
}

/// Writes the paper-style figures of pooled results into `dir`: recall,
/// precision, median error and runtime against window length, and the
/// error CDF at each length of `cdf_length`.
pub fn write_figures(
    dir: &Path,
    pooled: &[Pooled],
    runs: &[Run],
    cdf_length: Option<f64>,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut methods: Vec<String> = Vec::new();
    for p in pooled {
        if !methods.contains(&p.method) {
            methods.push(p.method.clone());
        }
    }
    let series = |f: &dyn Fn(&Pooled) -> f64| -> Vec<Series> {
        methods
            .iter()
            .map(|m| Series {
                name: m.clone(),
                points: pooled
                    .iter()
                    .filter(|p| &p.method == m)
                    .map(|p| (p.length, f(p)))
                    .collect(),
            })
            .collect()
    };
    let lin = (Scale::Linear, Scale::Linear);
    line_chart(
        &dir.join("recall.png"),
        "Recall",
        "window length (m)",
        "recall",
        &series(&|p| p.recall),
        lin,
        Some((0.0, 1.02)),
    )?;
    line_chart(
        &dir.join("precision.png"),
        "Precision",
        "window length (m)",
        "precision",
        &series(&|p| p.precision),
        lin,
        Some((0.0, 1.02)),
    )?;
    line_chart(
        &dir.join("median_error.png"),
        "Median translation error of correct windows",
        "window length (m)",
        "median error (m)",
        &series(&|p| p.median_translation),
        lin,
        None,
    )?;
    line_chart(
        &dir.join("runtime.png"),
        "Runtime per window (one thread)",
        "window length (m)",
        "ms per window",
        &series(&|p| p.ms_per_window.max(1e-4)),
        (Scale::Linear, Scale::Log),
        None,
    )?;
    if let Some(len) = cdf_length {
        let data: Vec<(String, Vec<f64>)> = methods
            .iter()
            .map(|m| {
                let v: Vec<f64> = runs
                    .iter()
                    .filter(|r| &r.method == m && r.length == len)
                    .flat_map(|r| r.translation_errors.iter().copied())
                    .collect();
                (m.clone(), v)
            })
            .collect();
        cdf_chart(
            &dir.join("error_cdf.png"),
            &format!("Translation error of correct windows, {len} m"),
            "error (m)",
            &data,
        )?;
        let data: Vec<(String, Vec<f64>)> = methods
            .iter()
            .map(|m| {
                let v: Vec<f64> = runs
                    .iter()
                    .filter(|r| &r.method == m && r.length == len)
                    .flat_map(|r| r.yaw_errors_deg.iter().copied())
                    .collect();
                (m.clone(), v)
            })
            .collect();
        cdf_chart(
            &dir.join("yaw_cdf.png"),
            &format!("Yaw error of correct windows, {len} m"),
            "error (°)",
            &data,
        )?;
    }
    Ok(())
}

/// `params` on `map`'s lattice, as on the command line: λ the map's (its
/// metadata, else detected from its nodes, else `params.lambda`), the yaw
/// scale moved with it ([`Params::with_lattice`]).
fn params_for_map(map: &crate::map::MagneticMap, params: &Params) -> Result<Params> {
    let (lambda, _) = crate::map::lattice::resolve_step(map, None, params.lambda)?;
    Ok(params.with_lattice(lambda))
}

/// One window with a cluster, for calibrating the confidence model: its
/// features and whether it is correct.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Labelled {
    /// Window index in its recording.
    pub window: usize,
    /// Window length (m).
    pub length: f64,
    /// The features.
    pub features: crate::confidence::Features,
    /// Whether the pose is correct.
    pub correct: bool,
    /// Whether the window is inside the map.
    pub inside: bool,
}

/// The labelled windows of one recording, with its counts of evaluated
/// windows and of windows inside the map (for recall and false-positive
/// rates).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LabelledRecording {
    /// The windows that had a cluster, labelled.
    pub windows: Vec<Labelled>,
    /// Windows with ground truth.
    pub evaluated: usize,
    /// Windows inside the map.
    pub inside: usize,
}

/// Every window of a recording with ground truth, localized against `map`
/// with rejection off (`params.min_confidence` is ignored), the lattice step
/// following the map, and scored by
/// [`crate::eval`]'s contract (correct: within 1 m and 12°).
pub fn label_recording(
    map: &crate::map::MagneticMap,
    odometry: &crate::trajectory::Trajectory,
    mag: &[crate::recording::MagSample],
    ground_truth: &crate::trajectory::Trajectory,
    body_from_mag: &UnitQuaternion<f64>,
    params: &Params,
) -> Result<LabelledRecording> {
    let p = Params {
        min_confidence: 0.0,
        ..params_for_map(map, params)?
    };
    let recording = Recording::new(
        odometry,
        mag,
        body_from_mag,
        p.lambda,
        Path::new("labelled recording"),
    )?;
    let localizer = Localizer::new(map, &p)?;
    let results = localizer.locate_recording(&recording)?;
    let rows: Vec<ResultRow> = results.iter().map(ResultRow::from).collect();
    let (report, evals) = evaluate(
        &rows,
        odometry,
        ground_truth,
        Some(map),
        &EvalOptions::default(),
    );
    let windows = results
        .iter()
        .zip(&evals)
        .filter(|(_, e)| e.has_truth)
        .filter_map(|(r, e)| {
            r.confidence.map(|c| Labelled {
                window: r.window,
                length: p.length,
                features: c.features,
                correct: e.correct,
                inside: e.inside,
            })
        })
        .collect();
    Ok(LabelledRecording {
        windows,
        evaluated: report.evaluated,
        inside: report.inside,
    })
}

/// [`label_recording`] on a simulated trial's query at window `length`.
pub fn labelled_windows(
    sim: &Simulation,
    params: &Params,
    length: f64,
) -> Result<LabelledRecording> {
    label_recording(
        &sim.map,
        &sim.query.odometry,
        &sim.query.mag,
        &sim.query.ground_truth,
        &UnitQuaternion::identity(),
        &Params { length, ..*params },
    )
}
