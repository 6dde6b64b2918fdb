//! Bulk relocalization: many recordings against one map, streamed in
//! chunks of windows so memory does not grow with the dataset, written
//! atomically per recording so that an interrupted run can resume.
//!
//! The manifest is a CSV with header `name,odometry,mag,ground_truth`
//! (`ground_truth` may be empty), or `name,bag` (a ROS 2 bag per row, MCAP
//! file or rosbag2 folder, see [`crate::io::bag`]; then optional columns
//! `ground_truth`, `mag_topic`, `odom_topic` and `odom_frames`
//! (`PARENT CHILD`) anywhere after it), and an optional `body_from_mag` column
//! (`qx qy qz qw`, space-separated) and an optional `mag_bias` column
//! (`none`, `auto`, `bx,by,bz` in µT or the path of a BIAS.json, as
//! `--mag-bias`; empty: the run's [`BatchOptions::mag_bias`]). Relative paths are relative to the
//! manifest's folder. Each recording's results go to `DIR/<name>.csv` in the
//! contract's results format — byte for byte what `maght locate` writes for
//! the same recording — and one summary row per recording to
//! `DIR/summary.csv` and `DIR/summary.json`.

use crate::error::{Error, Result};
use crate::eval::{EvalOptions, Stats, evaluate};
use crate::io::{mag_csv, results, tum, write_atomic, write_json};
use crate::localizer::{BatchLocalizer, Localizer};
use crate::mag_bias::{BiasOptions, BiasReport, MagBias};
use crate::map::MagneticMap;
use crate::params::Params;
use crate::recording::Recording;
use crate::trajectory::Trajectory;
use nalgebra::{Quaternion, UnitQuaternion};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A manifest row's ROS 2 bag and its topic choices.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct BagSource {
    /// The bag (MCAP file or rosbag2 folder).
    pub path: PathBuf,
    /// The magnetometer topic, when the bag has several.
    pub mag_topic: Option<String>,
    /// The odometry topic, when the bag has several.
    pub odom_topic: Option<String>,
    /// A tf chain (parent, child) as the odometry.
    pub odom_frames: Option<(String, String)>,
}

/// One recording of a manifest.
#[derive(Debug, Clone, PartialEq)]
pub struct ManifestEntry {
    /// The recording's name: its results file is `<name>.csv`.
    pub name: String,
    /// Odometry (TUM); for a bag row, the bag.
    pub odometry: PathBuf,
    /// Magnetometer CSV; for a bag row, the bag.
    pub mag: PathBuf,
    /// The bag of a `name,bag` manifest's row (`odometry` and `mag` are
    /// then its path).
    pub bag: Option<BagSource>,
    /// Ground truth (TUM), when known.
    pub ground_truth: Option<PathBuf>,
    /// Body-from-magnetometer rotation (identity unless given; for a bag
    /// row without one, the bag's `/tf_static`).
    pub body_from_mag: UnitQuaternion<f64>,
    /// Whether the row gives `body_from_mag`.
    pub body_from_mag_given: bool,
    /// This recording's `mag_bias` (`None`: the run's).
    pub mag_bias: Option<MagBias>,
    /// The manifest line it came from.
    pub line: u64,
}

impl ManifestEntry {
    /// The files this row reads, each with its manifest column: odometry
    /// and magnetometer (for a bag row, the bag, twice), ground truth and
    /// the row's BIAS.json when given. No output of a batch may be one of
    /// them.
    pub fn input_files(&self) -> impl Iterator<Item = (&'static str, &Path)> {
        [
            Some(("odometry", self.odometry.as_path())),
            Some(("mag", self.mag.as_path())),
            self.ground_truth.as_deref().map(|p| ("ground_truth", p)),
            self.mag_bias
                .as_ref()
                .and_then(MagBias::source_file)
                .map(|p| ("mag_bias", p)),
        ]
        .into_iter()
        .flatten()
    }
}

/// Reads a manifest. A malformed manifest (header, duplicate or unsafe
/// names, bad rotation) is an error naming its line; missing recording
/// files are not checked here: they fail that recording only.
pub fn read_manifest(path: &Path) -> Result<Vec<ManifestEntry>> {
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    const REQUIRED: [&str; 4] = ["name", "odometry", "mag", "ground_truth"];
    const BAG: [&str; 2] = ["name", "bag"];
    let (names, records) = crate::io::named_records(path, &["name"], "manifest")?;
    let bags = names.get(1).is_some_and(|n| n == "bag");
    if !bags && (names.len() < REQUIRED.len() || names[..REQUIRED.len()] != REQUIRED) {
        return Err(Error::parse(
            path,
            1,
            format!(
                "wrong header: expected it to start with '{}' or '{}'",
                REQUIRED.join(","),
                BAG.join(",")
            ),
        ));
    }
    let column = |name: &str| names.iter().position(|n| n == name);
    let gt_col = if bags {
        column("ground_truth")
    } else {
        Some(3)
    };
    let extrinsic_col = names.iter().position(|n| n == "body_from_mag");
    let bias_col = names.iter().position(|n| n == "mag_bias");
    let resolve = |s: &str| {
        let p = PathBuf::from(s.trim());
        if p.is_absolute() { p } else { base.join(p) }
    };
    let mut entries: Vec<ManifestEntry> = Vec::new();
    for record in records {
        let record = record.map_err(|e| crate::io::record_error(path, e))?;
        let line = record.position().map_or(0, |p| p.line());
        if record.len() == 1 && record[0].trim().is_empty() {
            continue;
        }
        let least = if bags { 2 } else { 3 };
        if record.len() < least {
            return Err(Error::parse(
                path,
                line,
                format!(
                    "expected at least {least} fields ({}), found {}",
                    if bags {
                        "name,bag"
                    } else {
                        "name,odometry,mag"
                    },
                    record.len()
                ),
            ));
        }
        let name = record[0].trim().to_string();
        let safe = !name.is_empty()
            && !name.starts_with('.')
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
        if !safe {
            return Err(Error::parse(
                path,
                line,
                format!(
                    "field 'name': '{name}' must be letters, digits, '-', '_' or '.' (it names the results file)"
                ),
            ));
        }
        if name == "summary" || name == "batch" {
            return Err(Error::parse(
                path,
                line,
                format!("field 'name': '{name}' is reserved"),
            ));
        }
        if let Some(prev) = entries.iter().find(|e| e.name == name) {
            return Err(Error::parse(
                path,
                line,
                format!("field 'name': '{name}' already used on line {}", prev.line),
            ));
        }
        let file_columns: &[(usize, &str)] = if bags {
            &[(1, "bag")]
        } else {
            &[(1, "odometry"), (2, "mag")]
        };
        for &(i, col) in file_columns {
            if record[i].trim().is_empty() {
                return Err(Error::parse(path, line, format!("field '{col}' is empty")));
            }
        }
        let text = |col: Option<usize>| {
            col.and_then(|c| record.get(c))
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(str::to_string)
        };
        let bag = if bags {
            let odom_frames = match text(column("odom_frames")) {
                None => None,
                Some(t) => match t.split_whitespace().collect::<Vec<_>>()[..] {
                    [parent, child] => Some((parent.to_string(), child.to_string())),
                    _ => {
                        return Err(Error::parse(
                            path,
                            line,
                            format!("field 'odom_frames': '{t}' is not 'PARENT CHILD'"),
                        ));
                    }
                },
            };
            Some(BagSource {
                path: resolve(&record[1]),
                mag_topic: text(column("mag_topic")),
                odom_topic: text(column("odom_topic")),
                odom_frames,
            })
        } else {
            None
        };
        let ground_truth = gt_col
            .and_then(|c| record.get(c))
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(resolve);
        let body_from_mag = match extrinsic_col.and_then(|c| record.get(c)).map(str::trim) {
            None | Some("") => UnitQuaternion::identity(),
            Some(text) => parse_rotation(text)
                .map_err(|m| Error::parse(path, line, format!("field 'body_from_mag': {m}")))?,
        };
        let mag_bias = match bias_col.and_then(|c| record.get(c)).map(str::trim) {
            None | Some("") => None,
            Some(text) => Some(
                crate::io::bias::parse_mag_bias(text, &base)
                    .map_err(|m| Error::parse(path, line, format!("field 'mag_bias': {m}")))?,
            ),
        };
        let (odometry, mag) = match &bag {
            Some(b) => (b.path.clone(), b.path.clone()),
            None => (resolve(&record[1]), resolve(&record[2])),
        };
        entries.push(ManifestEntry {
            name,
            odometry,
            mag,
            bag,
            ground_truth,
            body_from_mag_given: extrinsic_col
                .and_then(|c| record.get(c))
                .is_some_and(|t| !t.trim().is_empty()),
            body_from_mag,
            mag_bias,
            line,
        });
    }
    if entries.is_empty() {
        return Err(Error::input(path, "the manifest lists no recordings"));
    }
    Ok(entries)
}

fn parse_rotation(text: &str) -> std::result::Result<UnitQuaternion<f64>, String> {
    let v: Vec<f64> = text
        .split_whitespace()
        .map(str::parse::<f64>)
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("'{text}' is not four numbers 'qx qy qz qw'"))?;
    if v.len() != 4 || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("'{text}' is not four finite numbers 'qx qy qz qw'"));
    }
    let q = Quaternion::new(v[3], v[0], v[1], v[2]);
    if q.norm() < 1e-6 {
        return Err("the quaternion is zero".into());
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// Settings of a batch run.
#[derive(Debug, Clone)]
pub struct BatchOptions {
    /// Output folder.
    pub out_dir: PathBuf,
    /// Windows localized per chunk: memory is bounded by this, not by the
    /// length of the recordings.
    pub chunk_windows: usize,
    /// Skip recordings whose results file already exists.
    pub resume: bool,
    /// Stop at the first recording that fails.
    pub fail_fast: bool,
    /// The evaluation settings for recordings with ground truth.
    pub eval: EvalOptions,
    /// What to do about the magnetometer offset of a recording whose
    /// manifest row gives no `mag_bias`.
    pub mag_bias: MagBias,
    /// The settings of `auto`'s estimate.
    pub bias_options: BiasOptions,
}

/// Error statistics of one recording, when it has ground truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordingEval {
    /// Windows inside the map.
    pub inside: usize,
    /// Correct windows.
    pub correct: usize,
    /// correct / inside.
    pub recall: f64,
    /// correct / found.
    pub precision: f64,
    /// Translation error of correct windows (m).
    pub translation: Stats,
    /// Yaw error of correct windows (degrees).
    pub yaw_deg: Stats,
}

/// One row of the summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordingSummary {
    /// The recording's name.
    pub name: String,
    /// `ok` or `failed`.
    pub status: &'static str,
    /// Why it failed.
    pub error: Option<String>,
    /// Windows localized.
    pub windows: usize,
    /// Windows found.
    pub found: usize,
    /// Evaluation against ground truth, when the manifest gives one.
    pub eval: Option<RecordingEval>,
    /// What was done about the magnetometer offset (absent when the
    /// recording failed before that).
    pub mag_bias: Option<BiasReport>,
}

/// Progress of a batch, reported after every chunk.
pub trait Progress: Sync {
    /// `windows` more windows are done.
    fn windows_done(&self, windows: usize);
    /// A recording starts.
    fn recording(&self, name: &str, index: usize, total: usize);
}

/// A [`Progress`] that reports nothing.
pub struct Silent;

impl Progress for Silent {
    fn windows_done(&self, _: usize) {}
    fn recording(&self, _: &str, _: usize, _: usize) {}
}

/// The configuration recorded in `DIR/batch.json`, compared on `--resume`
/// so that results made with another map or other parameters are never
/// mixed into a run. The map is known by a hash of its content (not its
/// path or size: the same map by another path resumes, a replaced map of
/// equal size does not), and each finished recording by a hash of the map,
/// the parameters and its own input files ([`recording_key`]).
/// [`crate::shard`]'s merge compares and joins these.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub(crate) struct BatchConfig {
    /// The map's path, for the reader (not compared).
    pub(crate) map: String,
    /// xxh3-128 of the map file's bytes, in hex.
    pub(crate) map_hash: String,
    pub(crate) params: Params,
    /// The run's `--mag-bias` (`none`, `auto` or the offset given).
    #[serde(default)]
    pub(crate) mag_bias: String,
    /// The key of each recording whose results file is complete.
    #[serde(default)]
    pub(crate) recordings: std::collections::BTreeMap<String, String>,
}

/// The files of one batch output folder that are not a recording's.
pub(crate) const OWN_FILES: [&str; 3] = ["batch.json", "summary.csv", "summary.json"];

/// Checks, before any work, that no output of the batch in `dir` is one of
/// its inputs (the map, the manifest, the run's BIAS.json `run_bias`, a
/// recording's files): a recording named so that `DIR/<name>.csv` is an
/// input file is an error naming its manifest line. Every output must be a
/// regular file or absent; `dir` must be a folder or absent, in a folder
/// that exists.
pub fn check_outputs(
    dir: &Path,
    map_path: &Path,
    manifest: &Path,
    run_bias: Option<&Path>,
    entries: &[ManifestEntry],
) -> Result<()> {
    use crate::io::guard::{check_output, same_file};
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => return Err(Error::input(dir, "output folder is not a folder")),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            // Made by the run; its own folder must exist and be writable.
            check_output(dir)?;
        }
        Err(e) => return Err(Error::io(dir, e)),
    }
    let mut inputs: Vec<(String, &Path)> = vec![
        ("the map".into(), map_path),
        ("the manifest".into(), manifest),
    ];
    if let Some(bias) = run_bias {
        inputs.push(("the --mag-bias file".into(), bias));
    }
    for e in entries {
        for (col, path) in e.input_files() {
            inputs.push((format!("the {col} of '{}' (line {})", e.name, e.line), path));
        }
    }
    let dir_exists = dir.is_dir();
    let outputs = OWN_FILES.iter().map(|f| (None, dir.join(f))).chain(
        entries
            .iter()
            .map(|e| (Some(e), dir.join(format!("{}.csv", e.name)))),
    );
    for (entry, out) in outputs {
        for (what, input) in &inputs {
            if same_file(&out, input) {
                let message = format!(
                    "the output {} would be {what}; refusing to overwrite an input",
                    out.display()
                );
                return Err(match entry {
                    Some(e) => Error::parse(manifest, e.line, message),
                    None => Error::input(&out, message),
                });
            }
        }
        if dir_exists {
            check_output(&out)?;
        }
    }
    Ok(())
}

/// The hash of a file's bytes (xxh3-128, hex).
pub(crate) fn file_hash(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    Ok(format!("{:032x}", xxhash_rust::xxh3::xxh3_128(&bytes)))
}

/// What a recording's results depend on, hashed: the map (its hash), the
/// parameters, the recording's name, its odometry and magnetometer files'
/// bytes and its rotation. Equal keys mean equal results.
fn recording_key(config: &BatchConfig, entry: &ManifestEntry) -> Result<String> {
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    h.update(config.map_hash.as_bytes());
    let params = serde_json::to_string(&config.params).map_err(|e| Error::Json {
        what: "the parameters".into(),
        source: e,
    })?;
    for part in [params.as_bytes(), entry.name.as_bytes()] {
        h.update(&(part.len() as u64).to_le_bytes());
        h.update(part);
    }
    let files = match &entry.bag {
        Some(bag) => bag_key_files(bag)?,
        None => vec![entry.odometry.clone(), entry.mag.clone()],
    };
    if let Some(bag) = &entry.bag {
        let choice = format!("{:?}", (&bag.mag_topic, &bag.odom_topic, &bag.odom_frames));
        h.update(&(choice.len() as u64).to_le_bytes());
        h.update(choice.as_bytes());
    }
    for path in &files {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        h.update(&(bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    for v in entry.body_from_mag.coords.iter() {
        h.update(&v.to_le_bytes());
    }
    Ok(format!("{:032x}", h.digest128()))
}

/// Runs a batch on `backend`. Returns the summary rows (also written to
/// `summary.csv` and `summary.json`). `map` must be the one `backend`
/// localizes in (read from `map_path`): the evaluation scores against it,
/// and `auto`'s map step runs on the backend's own localizer.
///
/// With `resume`, a recording is skipped only when its results file exists
/// and its key ([`recording_key`]) is the one recorded when that file was
/// written; every other one is localized again. Temporary files left by an
/// interrupted run are removed first.
pub fn run_batch(
    backend: &dyn BatchLocalizer,
    map: &MagneticMap,
    map_path: &Path,
    entries: &[ManifestEntry],
    options: &BatchOptions,
    progress: &dyn Progress,
) -> Result<Vec<RecordingSummary>> {
    let dir = &options.out_dir;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    for name in OWN_FILES
        .iter()
        .map(|f| f.to_string())
        .chain(entries.iter().map(|e| format!("{}.csv", e.name)))
    {
        crate::io::guard::remove_stale_temps(&dir.join(name));
    }
    let params = *backend.localizer().params();
    let mut config = BatchConfig {
        map: map_path.display().to_string(),
        map_hash: file_hash(map_path)?,
        params,
        mag_bias: describe_spec(&options.mag_bias),
        recordings: Default::default(),
    };
    let config_path = dir.join("batch.json");
    if options.resume && config_path.exists() {
        let old: BatchConfig = std::fs::read_to_string(&config_path)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .ok_or_else(|| {
                Error::input(
                    &config_path,
                    "unreadable batch configuration (or one written by an older maght); \
                     run without --resume to start again",
                )
            })?;
        if old.map_hash != config.map_hash
            || old.params != config.params
            || old.mag_bias != config.mag_bias
        {
            return Err(Error::input(
                &config_path,
                "this folder holds results made with another map or other parameters; \
                 use a new --out, or run without --resume to overwrite",
            ));
        }
        config.recordings = old.recordings;
    }
    write_json(&config_path, &config)?;

    let mut summaries = Vec::with_capacity(entries.len());
    for (i, entry) in entries.iter().enumerate() {
        progress.recording(&entry.name, i, entries.len());
        let out = dir.join(format!("{}.csv", entry.name));
        let spec = entry.mag_bias.as_ref().unwrap_or(&options.mag_bias);
        // A resumed recording's correction is computed again (it is
        // deterministic) so that its summary says what its results used.
        let mut report = None;
        let outcome =
            prepare(entry, spec, backend.localizer(), &options.bias_options).and_then(|prepared| {
                report = Some(prepared.report.clone());
                // The row's own correction is part of its key: a changed
                // `mag_bias` column is localized again.
                let key = format!("{}:{}", recording_key(&config, entry)?, describe_spec(spec));
                let done = options.resume
                    && out.exists()
                    && config.recordings.get(&entry.name) == Some(&key);
                if done {
                    return Ok(());
                }
                // Forgotten before the file is replaced, recorded once it is
                // complete: an interruption in between leaves no stale key.
                if config.recordings.remove(&entry.name).is_some() {
                    write_json(&config_path, &config)?;
                }
                locate_prepared(
                    backend,
                    entry,
                    &prepared,
                    &out,
                    options.chunk_windows,
                    progress,
                )?;
                config.recordings.insert(entry.name.clone(), key);
                write_json(&config_path, &config)
            });
        let summary =
            match outcome.and_then(|()| summarize_recording(entry, &out, map, &options.eval)) {
                Ok(mut s) => {
                    s.mag_bias = report;
                    s
                }
                Err(e) => RecordingSummary {
                    name: entry.name.clone(),
                    status: "failed",
                    error: Some(e.to_string()),
                    windows: 0,
                    found: 0,
                    eval: None,
                    mag_bias: report,
                },
            };
        let failed = summary.status == "failed";
        summaries.push(summary);
        if failed && options.fail_fast {
            break;
        }
    }
    write_summary(dir, &summaries)?;
    Ok(summaries)
}

/// The spec as recorded in `batch.json`.
fn describe_spec(spec: &MagBias) -> String {
    match spec {
        MagBias::Given { correction, source } => match source {
            Some(s) => format!("given from {s}"),
            None => format!(
                "given {},{},{}",
                correction.offset.x, correction.offset.y, correction.offset.z
            ),
        },
        other => other.mode().to_string(),
    }
}

/// The files of a bag that its results depend on.
fn bag_key_files(bag: &BagSource) -> Result<Vec<PathBuf>> {
    #[cfg(feature = "ros")]
    {
        crate::io::bag::bag_files(&bag.path)
    }
    #[cfg(not(feature = "ros"))]
    {
        Ok(vec![bag.path.clone()])
    }
}

/// One recording's odometry, magnetometer (its own frame) and
/// body-from-magnetometer rotation, from its files or its bag.
pub fn read_recording(
    entry: &ManifestEntry,
) -> Result<(
    Trajectory,
    Vec<crate::recording::MagSample>,
    UnitQuaternion<f64>,
)> {
    let Some(bag) = &entry.bag else {
        return Ok((
            tum::read_tum(&entry.odometry)?,
            mag_csv::read_mag(&entry.mag)?,
            entry.body_from_mag,
        ));
    };
    #[cfg(feature = "ros")]
    {
        let options = crate::io::bag::BagOptions {
            mag_topic: bag.mag_topic.clone(),
            odom_topic: bag.odom_topic.clone(),
            odom_frames: bag.odom_frames.clone(),
        };
        let read = crate::io::bag::read_bag(&bag.path, &options)?;
        let given = entry.body_from_mag_given.then_some(entry.body_from_mag);
        let body_from_mag = read.body_from_mag(given, &bag.path)?;
        Ok((read.odometry, read.mag, body_from_mag))
    }
    #[cfg(not(feature = "ros"))]
    {
        Err(Error::input(
            &bag.path,
            "this maght was built without ROS 2 bag support (the `ros` feature)",
        ))
    }
}

/// One recording's inputs, read, with its magnetometer corrected.
pub struct Prepared {
    /// The odometry.
    pub odometry: Trajectory,
    /// The magnetometer samples after the correction.
    pub mag: Vec<crate::recording::MagSample>,
    /// The body-from-magnetometer rotation.
    pub body_from_mag: UnitQuaternion<f64>,
    /// What was done about the offset.
    pub report: BiasReport,
}

/// Reads one recording's files and applies `spec` to its magnetometer
/// (see [`crate::bias_refine::resolve_with_map`]; `auto`'s map step runs
/// on `localizer`, the batch's own).
pub fn prepare(
    entry: &ManifestEntry,
    spec: &MagBias,
    localizer: &Localizer,
    options: &BiasOptions,
) -> Result<Prepared> {
    let (odometry, mag, body_from_mag) = read_recording(entry)?;
    let (mag, report) = crate::bias_refine::resolve_with_map(
        spec,
        localizer,
        &odometry,
        &mag,
        &body_from_mag,
        &entry.mag,
        options,
    )
    .map_err(|e| match e {
        Error::Param { field, reason } if field == "mag" => Error::input(&entry.mag, reason),
        other => other,
    })?;
    Ok(Prepared {
        odometry,
        mag,
        body_from_mag,
        report,
    })
}

/// Localizes one recording into `out` with its magnetometer as is (no
/// offset correction), streaming chunks of windows into a temporary file
/// that is renamed into place once complete.
pub fn locate_recording(
    backend: &dyn BatchLocalizer,
    entry: &ManifestEntry,
    out: &Path,
    chunk_windows: usize,
    progress: &dyn Progress,
) -> Result<()> {
    let (odometry, mag, body_from_mag) = read_recording(entry)?;
    let prepared = Prepared {
        odometry,
        mag,
        body_from_mag,
        report: BiasReport::none(MagBias::None.mode()),
    };
    locate_prepared(backend, entry, &prepared, out, chunk_windows, progress)
}

/// Localizes a prepared recording into `out`, streaming chunks of windows
/// into a temporary file that is renamed into place once complete.
pub fn locate_prepared(
    backend: &dyn BatchLocalizer,
    entry: &ManifestEntry,
    prepared: &Prepared,
    out: &Path,
    chunk_windows: usize,
    progress: &dyn Progress,
) -> Result<()> {
    let params = *backend.localizer().params();
    let recording = Recording::from_files(
        &prepared.odometry,
        &entry.odometry,
        &prepared.mag,
        &entry.mag,
        &prepared.body_from_mag,
        params.lambda,
    )?;
    recording.require_windows(&params.windows())?;
    write_atomic(out, |w| {
        results::write_header(w).map_err(|e| Error::io(out, e))?;
        backend.locate_recording_chunked(&recording, chunk_windows, &mut |decided| {
            for r in &decided {
                results::write_row(w, r).map_err(|e| Error::io(out, e))?;
            }
            progress.windows_done(decided.len());
            Ok(())
        })?;
        Ok(())
    })
}

/// The summary row of a finished recording, computed from its results file
/// as written (so a resumed run reports exactly what a fresh one does).
fn summarize_recording(
    entry: &ManifestEntry,
    out: &Path,
    map: &MagneticMap,
    options: &EvalOptions,
) -> Result<RecordingSummary> {
    let rows = results::read_results(out)?;
    let found = rows.iter().filter(|r| r.pose.is_some()).count();
    let eval = match &entry.ground_truth {
        None => None,
        Some(gt) => {
            let gt = tum::read_tum(gt)?;
            let odometry = match entry.bag {
                None => tum::read_tum(&entry.odometry)?,
                Some(_) => read_recording(entry)?.0,
            };
            let (report, _) = evaluate(&rows, &odometry, &gt, Some(map), options);
            Some(RecordingEval {
                inside: report.inside,
                correct: report.correct,
                recall: report.recall,
                precision: report.precision,
                translation: report.translation,
                yaw_deg: report.yaw_deg,
            })
        }
    };
    Ok(RecordingSummary {
        name: entry.name.clone(),
        status: "ok",
        error: None,
        windows: rows.len(),
        found,
        eval,
        mag_bias: None,
    })
}

fn write_summary(dir: &Path, summaries: &[RecordingSummary]) -> Result<()> {
    let csv_path = dir.join("summary.csv");
    let json_path = dir.join("summary.json");
    // Both summaries or neither.
    let mut staged = crate::io::guard::Staged::new();
    staged.write(&csv_path, |w| {
        let io = |e| Error::io(&csv_path, e);
        writeln!(
            w,
            "name,status,windows,found,inside,correct,recall,precision,median_translation,median_yaw_deg,\
             mag_bias,bias_x,bias_y,bias_z,bias_sigma_x,bias_sigma_y,bias_sigma_z,error"
        )
        .map_err(io)?;
        for s in summaries {
            let e = s.eval.as_ref();
            let b = s.mag_bias.as_ref();
            let vec3 = |v: Option<[f64; 3]>| {
                v.map_or(",,".to_string(), |v| {
                    format!("{:.4},{:.4},{:.4}", v[0], v[1], v[2])
                })
            };
            let num = |v: Option<String>| v.unwrap_or_default();
            writeln!(
                w,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                s.name,
                s.status,
                s.windows,
                s.found,
                num(e.map(|e| e.inside.to_string())),
                num(e.map(|e| e.correct.to_string())),
                num(e.map(|e| format!("{:.4}", e.recall))),
                num(e.map(|e| format!("{:.4}", e.precision))),
                num(e.map(|e| format!("{:.4}", e.translation.median))),
                num(e.map(|e| format!("{:.4}", e.yaw_deg.median))),
                b.map_or(String::new(), |b| format!("{}:{}", b.mode, b.status)),
                vec3(b.and_then(|b| b.offset)),
                vec3(b.and_then(|b| b.sigma)),
                csv_quote(s.error.as_deref().unwrap_or("")),
            )
            .map_err(io)?;
        }
        Ok(())
    })?;
    staged.write(&json_path, crate::io::json_writer(&json_path, &summaries)?)?;
    staged.commit()
}

/// Quotes a CSV field when it needs it.
fn csv_quote(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}
