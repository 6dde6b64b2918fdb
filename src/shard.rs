//! A batch split over the tasks of a cluster job ([`plan`]), and the
//! shards' folders joined into the folder one batch would have written
//! ([`merge`]).
//!
//! # Which rows a shard runs
//!
//! Rows are dealt in manifest order, each to the shard with the least input
//! so far (the lowest-numbered one on a tie), a row weighing the bytes of
//! its odometry and magnetometer files plus one (so that rows whose files
//! are missing or empty still spread). Hence:
//!
//! - every row is in exactly one of the `N` shards, and every task that
//!   reads the same manifest and files computes the same split;
//! - a row's shard depends only on the rows above it, so **appending rows
//!   never moves a row**: after appending, re-running every shard with
//!   `--resume` localizes only the new rows (reordering, removing or
//!   resizing an earlier row may move the rows after it, which `--resume`
//!   then localizes again in their new shard);
//! - the shards' loads differ by at most the heaviest row: greedy dealing
//!   keeps `max − min ≤ max weight` after every row (the row goes to the
//!   lightest shard, which cannot pass the heaviest by more than its own
//!   weight), so the slowest task takes at most the mean plus one row.
//!
//! Sorting the rows by size first would balance better, but a row appended
//! to the manifest could then move every other, and a requeued task would
//! find its finished rows in another task's folder.
//!
//! # What a shard leaves, and what merging checks
//!
//! A shard's folder holds what a batch of its rows writes (`<name>.csv`,
//! `summary.csv`, `summary.json`, `batch.json`) and `shard.json`, a
//! [`ShardRecord`] written last: the shard's place in the split, the
//! manifest's and the sizes' hashes, and a hash of every file it wrote.
//! [`merge`] refuses (an input error, naming the shard folder, the row and
//! what differs) when a shard is missing or given twice, a row is in two
//! shards or in none, the shards were made from other manifests, saw other
//! file sizes, or ran with another map (its content hash, as `--resume`
//! compares it), other parameters or another `--mag-bias`, or when a file of
//! a shard folder changed after its shard finished (an interrupted re-run).
//! Otherwise it writes every `<name>.csv`, `summary.csv`, `summary.json`
//! and `batch.json` in manifest order, byte for byte what one
//! `maght batch` over the whole manifest writes (same map path given), so a
//! merged folder can also be resumed by one batch.

use crate::batch::{BatchConfig, ManifestEntry, OWN_FILES, RecordingSummary, file_hash};
use crate::error::{Error, Result};
use crate::io::guard::{Staged, check_output, same_file};
use crate::io::{json_writer, write_json};
use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::fmt;
use std::path::{Path, PathBuf};

/// The name of the shard record in a shard's folder.
pub const RECORD_FILE: &str = "shard.json";

/// The rule [`assign`] implements, recorded in each [`ShardRecord`] so that
/// shards split by another rule are never merged.
pub const ASSIGNMENT_RULE: &str = "manifest-order greedy by input bytes, v1";

/// The largest number of shards (Slurm's default `MaxArraySize` is 1001).
pub const MAX_SHARDS: usize = 100_000;

/// Shard `K` of `N` (`1 ≤ K ≤ N`), as `--shard K/N` writes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Shard {
    index: usize,
    count: usize,
}

impl Shard {
    /// Shard `index` of `count`, 1-based.
    pub fn new(index: usize, count: usize) -> Result<Shard> {
        if count == 0 || count > MAX_SHARDS || index == 0 || index > count {
            return Err(Error::param(
                "shard",
                format!("must be K/N with 1 ≤ K ≤ N ≤ {MAX_SHARDS}, got {index}/{count}"),
            ));
        }
        Ok(Shard { index, count })
    }

    /// `K`, 1-based.
    pub fn index(&self) -> usize {
        self.index
    }

    /// `N`.
    pub fn count(&self) -> usize {
        self.count
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl std::str::FromStr for Shard {
    type Err = Error;

    fn from_str(s: &str) -> Result<Shard> {
        let bad = || {
            Error::param(
                "shard",
                format!("must be K/N (two whole numbers, 1 ≤ K ≤ N), got '{s}'"),
            )
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let k = k.trim().parse::<usize>().map_err(|_| bad())?;
        let n = n.trim().parse::<usize>().map_err(|_| bad())?;
        Shard::new(k, n)
    }
}

/// The shard (0-based) of each row of `weights`, dealt in order to the
/// lightest shard so far (the lowest-numbered on a tie); see the module
/// documentation for why this order and what it guarantees.
pub fn assign(weights: &[u64], count: usize) -> Vec<usize> {
    let count = count.max(1);
    // (load, shard), smallest first; u128 cannot overflow on u64 weights.
    let mut loads: BinaryHeap<Reverse<(u128, usize)>> =
        (0..count).map(|k| Reverse((0u128, k))).collect();
    weights
        .iter()
        .map(|&w| {
            let Some(Reverse((load, k))) = loads.pop() else {
                return 0;
            };
            loads.push(Reverse((load + u128::from(w), k)));
            k
        })
        .collect()
}

/// The files a row's weight counts: its odometry and magnetometer.
fn input_files(entry: &ManifestEntry) -> [&Path; 2] {
    [entry.odometry.as_path(), entry.mag.as_path()]
}

/// A row's weight for [`assign`]: the bytes of its input files (a missing
/// one counts 0) plus one.
pub fn row_weight(entry: &ManifestEntry) -> u64 {
    input_files(entry)
        .iter()
        .map(|p| std::fs::metadata(p).map_or(0, |m| m.len()))
        .sum::<u64>()
        + 1
}

/// The rows of one shard, and what its record needs of the whole manifest.
#[derive(Debug, Clone)]
pub struct ShardPlan {
    shard: Shard,
    manifest: PathBuf,
    manifest_hash: String,
    weights: Vec<u64>,
    rows: Vec<usize>,
}

/// The rows of `entries` (read from `manifest`) that `shard` runs.
pub fn plan(manifest: &Path, entries: &[ManifestEntry], shard: Shard) -> Result<ShardPlan> {
    let weights: Vec<u64> = entries.iter().map(row_weight).collect();
    let rows = assign(&weights, shard.count)
        .into_iter()
        .enumerate()
        .filter(|&(_, k)| k + 1 == shard.index)
        .map(|(i, _)| i)
        .collect();
    Ok(ShardPlan {
        shard,
        manifest: manifest.to_path_buf(),
        manifest_hash: file_hash(manifest)?,
        weights,
        rows,
    })
}

impl ShardPlan {
    /// The shard.
    pub fn shard(&self) -> Shard {
        self.shard
    }

    /// The manifest rows (0-based, ascending) this shard runs.
    pub fn rows(&self) -> &[usize] {
        &self.rows
    }

    /// The input bytes of the shard's rows and of the whole manifest.
    pub fn bytes(&self) -> (u64, u64) {
        let own = self.rows.iter().map(|&i| self.weights[i]).sum();
        (own, self.weights.iter().sum())
    }

    /// The shard's rows of `all` (the entries the plan was made from).
    pub fn entries(&self, all: &[ManifestEntry]) -> Vec<ManifestEntry> {
        self.rows
            .iter()
            .filter_map(|&i| all.get(i).cloned())
            .collect()
    }

    fn sizes_hash(&self) -> String {
        let mut h = xxhash_rust::xxh3::Xxh3::new();
        for w in &self.weights {
            h.update(&w.to_le_bytes());
        }
        format!("{:032x}", h.digest128())
    }
}

/// What `maght batch --shard K/N` records in `DIR/shard.json`, last, so
/// that [`merge`] can check the shards against each other and find a
/// folder changed after its shard finished. Hashes are xxh3-128 in hex.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardRecord {
    /// `K`.
    pub shard: usize,
    /// `N`.
    pub shards: usize,
    /// [`ASSIGNMENT_RULE`].
    pub rule: String,
    /// The manifest's path, for the reader (not compared).
    pub manifest: String,
    /// The hash of the manifest's bytes.
    pub manifest_hash: String,
    /// The number of rows in the manifest.
    pub manifest_rows: usize,
    /// The hash of every row's weight, in manifest order: shards that saw
    /// other sizes may have split differently.
    pub sizes_hash: String,
    /// The hash of this folder's `batch.json` as the shard left it.
    pub batch_json: String,
    /// The hash of this folder's `summary.csv`.
    pub summary_csv: String,
    /// The hash of this folder's `summary.json`.
    pub summary_json: String,
    /// Input bytes of the shard's rows (their weights).
    pub input_bytes: u64,
    /// Input bytes of the whole manifest.
    pub manifest_bytes: u64,
    /// Windows localized.
    pub windows: usize,
    /// Windows found.
    pub found: usize,
    /// Recordings that failed.
    pub failed: usize,
    /// The shard's rows, in manifest order.
    pub rows: Vec<ShardRow>,
}

/// One row of a [`ShardRecord`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardRow {
    /// The row's place in the manifest (1-based: the n-th recording).
    pub row: usize,
    /// Its manifest line.
    pub line: u64,
    /// The recording's name.
    pub name: String,
    /// Its weight ([`row_weight`]).
    pub bytes: u64,
    /// `ok` or `failed`.
    pub status: String,
    /// The hash of `<name>.csv` (none when the recording failed).
    pub results: Option<String>,
}

/// Checks, before any work, that `DIR/shard.json` can be written: a
/// regular file or absent, and none of the run's inputs.
pub fn check_record_output(
    dir: &Path,
    map_path: &Path,
    manifest: &Path,
    run_bias: Option<&Path>,
    entries: &[ManifestEntry],
) -> Result<()> {
    let out = dir.join(RECORD_FILE);
    let inputs = [map_path, manifest].into_iter().chain(run_bias).chain(
        entries
            .iter()
            .flat_map(|e| e.input_files().map(|(_, path)| path)),
    );
    for input in inputs {
        if same_file(&out, input) {
            return Err(Error::input(
                &out,
                format!(
                    "the shard record would be the input {}; refusing to overwrite an input",
                    input.display()
                ),
            ));
        }
    }
    if dir.is_dir() {
        check_output(&out)?;
    }
    Ok(())
}

/// Writes `DIR/shard.json` after the batch of the plan's rows finished in
/// `dir` with `summaries` (one per row, in order). Returns the record.
pub fn write_record(
    dir: &Path,
    plan: &ShardPlan,
    all: &[ManifestEntry],
    summaries: &[RecordingSummary],
) -> Result<ShardRecord> {
    if summaries.len() != plan.rows.len() {
        return Err(Error::Internal(format!(
            "shard {}: {} summaries for {} rows",
            plan.shard,
            summaries.len(),
            plan.rows.len()
        )));
    }
    let mut rows = Vec::with_capacity(summaries.len());
    for (&i, s) in plan.rows.iter().zip(summaries) {
        let entry = all
            .get(i)
            .filter(|e| e.name == s.name)
            .ok_or_else(|| Error::Internal(format!("shard {}: row {i} mismatch", plan.shard)))?;
        let results = match s.status {
            "ok" => Some(file_hash(&dir.join(format!("{}.csv", s.name)))?),
            _ => None,
        };
        rows.push(ShardRow {
            row: i + 1,
            line: entry.line,
            name: s.name.clone(),
            bytes: plan.weights[i],
            status: s.status.to_string(),
            results,
        });
    }
    let (input_bytes, manifest_bytes) = plan.bytes();
    let record = ShardRecord {
        shard: plan.shard.index,
        shards: plan.shard.count,
        rule: ASSIGNMENT_RULE.to_string(),
        manifest: plan.manifest.display().to_string(),
        manifest_hash: plan.manifest_hash.clone(),
        manifest_rows: plan.weights.len(),
        sizes_hash: plan.sizes_hash(),
        batch_json: file_hash(&dir.join("batch.json"))?,
        summary_csv: file_hash(&dir.join("summary.csv"))?,
        summary_json: file_hash(&dir.join("summary.json"))?,
        input_bytes,
        manifest_bytes,
        windows: summaries.iter().map(|s| s.windows).sum(),
        found: summaries.iter().map(|s| s.found).sum(),
        failed: summaries.iter().filter(|s| s.status == "failed").count(),
        rows,
    };
    write_json(&dir.join(RECORD_FILE), &record)?;
    Ok(record)
}

/// What [`merge`] joined.
#[derive(Debug, Clone, PartialEq)]
pub struct MergeReport {
    /// Shards joined.
    pub shards: usize,
    /// Recordings (manifest rows).
    pub rows: usize,
    /// Recordings that failed (listed in the merged summary).
    pub failed: usize,
    /// Windows localized.
    pub windows: usize,
    /// Windows found.
    pub found: usize,
}

/// One shard folder, read and checked against its own record.
struct Loaded {
    dir: PathBuf,
    record: ShardRecord,
    config: BatchConfig,
    /// `summary.csv`'s header line and each row's text, by name.
    csv_header: String,
    csv_rows: std::collections::HashMap<String, String>,
    /// `summary.json`'s elements, by name.
    json_rows: std::collections::HashMap<String, Box<RawValue>>,
}

impl Loaded {
    fn label(&self) -> String {
        format!(
            "shard {}/{} ({})",
            self.record.shard,
            self.record.shards,
            self.dir.display()
        )
    }
}

/// Reads a file a shard wrote and checks it against the hash its record
/// gives.
fn read_checked(dir: &Path, name: &str, hash: &str, record: &ShardRecord) -> Result<Vec<u8>> {
    let path = dir.join(name);
    let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    if format!("{:032x}", xxhash_rust::xxh3::xxh3_128(&bytes)) != hash {
        return Err(Error::input(
            &path,
            format!(
                "changed after shard {}/{} finished (an interrupted re-run?); run that shard \
                 again (with --resume) before merging",
                record.shard, record.shards
            ),
        ));
    }
    Ok(bytes)
}

fn load(dir: &Path) -> Result<Loaded> {
    let record_path = dir.join(RECORD_FILE);
    let text = match std::fs::read_to_string(&record_path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(Error::input(
                dir,
                format!(
                    "no {RECORD_FILE}: not the folder of a `maght batch --shard` run, or its \
                     task has not finished"
                ),
            ));
        }
        Err(e) => return Err(Error::io(&record_path, e)),
    };
    let record: ShardRecord = serde_json::from_str(&text).map_err(|e| {
        Error::input(
            &record_path,
            format!("unreadable shard record (or one written by another maght): {e}"),
        )
    })?;
    let config_bytes = read_checked(dir, "batch.json", &record.batch_json, &record)?;
    let config: BatchConfig = serde_json::from_slice(&config_bytes).map_err(|e| {
        Error::input(
            dir.join("batch.json"),
            format!("unreadable batch configuration: {e}"),
        )
    })?;
    let csv_path = dir.join("summary.csv");
    let csv_bytes = read_checked(dir, "summary.csv", &record.summary_csv, &record)?;
    let (csv_header, csv_rows) = split_summary_csv(&csv_path, &csv_bytes)?;
    let json_path = dir.join("summary.json");
    let json_bytes = read_checked(dir, "summary.json", &record.summary_json, &record)?;
    let elements: Vec<Box<RawValue>> = serde_json::from_slice(&json_bytes)
        .map_err(|e| Error::input(&json_path, format!("not a summary: {e}")))?;
    #[derive(Deserialize)]
    struct Named {
        name: String,
    }
    let mut json_rows = std::collections::HashMap::new();
    for raw in elements {
        let named: Named = serde_json::from_str(raw.get())
            .map_err(|e| Error::input(&json_path, format!("a summary row without a name: {e}")))?;
        json_rows.insert(named.name, raw);
    }
    Ok(Loaded {
        dir: dir.to_path_buf(),
        record,
        config,
        csv_header,
        csv_rows,
        json_rows,
    })
}

/// `summary.csv`'s header line and each row's exact text (a quoted error
/// may span lines), by the row's name.
fn split_summary_csv(
    path: &Path,
    bytes: &[u8],
) -> Result<(String, std::collections::HashMap<String, String>)> {
    let text = std::str::from_utf8(bytes).map_err(|_| Error::input(path, "not UTF-8 text"))?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .from_reader(bytes);
    let mut starts = Vec::new();
    let mut names = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| crate::io::record_error(path, e))?;
        let start = record.position().map_or(0, |p| p.byte()) as usize;
        starts.push(start);
        names.push(record.get(0).unwrap_or_default().to_string());
    }
    let header_end = starts.first().copied().unwrap_or(text.len());
    let mut rows = std::collections::HashMap::new();
    for (i, name) in names.into_iter().enumerate() {
        let end = starts.get(i + 1).copied().unwrap_or(text.len());
        let row = text
            .get(starts[i]..end)
            .ok_or_else(|| Error::input(path, "a row does not end on a character boundary"))?;
        rows.insert(name, row.to_string());
    }
    let header = text.get(..header_end).unwrap_or_default().to_string();
    Ok((header, rows))
}

/// The top-level fields in which two JSON values differ, as `field a vs b`.
fn differences(a: &impl Serialize, b: &impl Serialize) -> String {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(a), serde_json::to_value(b))
    else {
        return String::new();
    };
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| {
            let show = |v: Option<&serde_json::Value>| v.map_or("-".into(), |v| v.to_string());
            format!("{k} {} vs {}", show(a.get(k)), show(b.get(k)))
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Checks that `shard` was made from the same split, manifest, sizes, map,
/// parameters and offset correction as `first`.
fn check_agree(first: &Loaded, shard: &Loaded) -> Result<()> {
    let (a, b) = (&first.record, &shard.record);
    let refuse = |what: String| {
        Err(Error::input(
            &shard.dir,
            format!("{} and {} {what}", shard.label(), first.label()),
        ))
    };
    if a.shards != b.shards {
        return refuse(format!(
            "come from different splits ({} vs {} shards)",
            b.shards, a.shards
        ));
    }
    if a.rule != b.rule {
        return refuse(format!(
            "were split by different rules ('{}' vs '{}')",
            b.rule, a.rule
        ));
    }
    if a.manifest_hash != b.manifest_hash || a.manifest_rows != b.manifest_rows {
        return refuse(format!(
            "were made from different manifests ({} rows, hash {} vs {} rows, hash {}); run \
             every shard again (with --resume) on the same manifest",
            b.manifest_rows, b.manifest_hash, a.manifest_rows, a.manifest_hash
        ));
    }
    if a.sizes_hash != b.sizes_hash {
        return refuse(
            "saw different input file sizes (a recording changed while the shards ran), so \
             they may have split the rows differently; run every shard again (with --resume)"
                .into(),
        );
    }
    let (c, d) = (&first.config, &shard.config);
    if c.map_hash != d.map_hash {
        return refuse(format!(
            "were run with different maps (content hash {} vs {})",
            d.map_hash, c.map_hash
        ));
    }
    if c.params != d.params {
        return refuse(format!(
            "were run with different parameters: {}",
            differences(&d.params, &c.params)
        ));
    }
    if c.mag_bias != d.mag_bias {
        return refuse(format!(
            "were run with different --mag-bias ('{}' vs '{}')",
            d.mag_bias, c.mag_bias
        ));
    }
    if first.csv_header != shard.csv_header {
        return refuse("have summaries of different formats (another maght?)".into());
    }
    Ok(())
}

/// Joins the folders of the `N` shards of one batch (`maght batch --shard
/// K/N`, any order) into `out`: every `<name>.csv`, `summary.csv`,
/// `summary.json` and `batch.json` as one batch over the whole manifest
/// writes them. Refuses, writing nothing, as the module documentation
/// lists.
pub fn merge(out: &Path, dirs: &[PathBuf]) -> Result<MergeReport> {
    if dirs.is_empty() {
        return Err(Error::input(out, "no shard folders to merge"));
    }
    let mut shards = dirs.iter().map(|d| load(d)).collect::<Result<Vec<_>>>()?;
    // Stable: of two folders claiming one shard, the first given is named first.
    shards.sort_by_key(|s| s.record.shard);
    let first = &shards[0];
    for s in &shards[1..] {
        check_agree(first, s)?;
    }
    for pair in shards.windows(2) {
        if pair[0].record.shard == pair[1].record.shard {
            return Err(Error::input(
                &pair[1].dir,
                format!(
                    "shard {}/{} is given twice: {} and {}",
                    pair[1].record.shard,
                    pair[1].record.shards,
                    pair[0].dir.display(),
                    pair[1].dir.display()
                ),
            ));
        }
    }
    let count = first.record.shards;
    let missing: Vec<String> = (1..=count)
        .filter(|k| !shards.iter().any(|s| s.record.shard == *k))
        .map(|k| format!("{k}/{count}"))
        .collect();
    if !missing.is_empty() {
        let shown = missing
            .iter()
            .take(10)
            .cloned()
            .collect::<Vec<_>>()
            .join(", ");
        let more = if missing.len() > 10 { ", ..." } else { "" };
        return Err(Error::input(
            out,
            format!(
                "{} of {count} shards missing: {shown}{more} (none of the folders given is \
                 one); their rows would be missing from the merge",
                missing.len()
            ),
        ));
    }

    // Every manifest row in exactly one shard.
    let total = first.record.manifest_rows;
    let mut owner: Vec<Option<(usize, usize)>> = vec![None; total];
    for (si, s) in shards.iter().enumerate() {
        for (ri, row) in s.record.rows.iter().enumerate() {
            let at_shard = |what: &str| {
                Error::input(
                    s.dir.join(RECORD_FILE),
                    format!(
                        "row '{}' (manifest line {}) of {} {what}",
                        row.name,
                        row.line,
                        s.label()
                    ),
                )
            };
            let slot = row
                .row
                .checked_sub(1)
                .and_then(|i| owner.get_mut(i))
                .ok_or_else(|| {
                    at_shard(&format!(
                        "is numbered {}, past the manifest's {total} rows",
                        row.row
                    ))
                })?;
            if let Some((other, _)) = *slot {
                return Err(at_shard(&format!(
                    "is also in {}: present twice",
                    shards[other].label()
                )));
            }
            *slot = Some((si, ri));
            if !s.csv_rows.contains_key(&row.name) || !s.json_rows.contains_key(&row.name) {
                return Err(at_shard("is not in its summary"));
            }
        }
    }
    if let Some(i) = owner.iter().position(Option::is_none) {
        return Err(Error::input(
            out,
            format!(
                "manifest row {} (of {total}) is in none of the {count} shards: missing",
                i + 1
            ),
        ));
    }
    let rows: Vec<(&Loaded, &ShardRow)> = owner
        .iter()
        .flatten()
        .map(|&(si, ri)| (&shards[si], &shards[si].record.rows[ri]))
        .collect();

    // The outputs: never a shard's folder, never over a file it reads.
    for s in &shards {
        if same_file(out, &s.dir) {
            return Err(Error::input(
                out,
                format!(
                    "--out is the folder of {}; merge into a folder of its own",
                    s.label()
                ),
            ));
        }
    }
    let out_exists = match std::fs::metadata(out) {
        Ok(m) if m.is_dir() => true,
        Ok(_) => return Err(Error::input(out, "output folder is not a folder")),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            check_output(out)?;
            false
        }
        Err(e) => return Err(Error::io(out, e)),
    };
    if out_exists {
        for name in OWN_FILES {
            let path = out.join(name);
            for s in &shards {
                for own in OWN_FILES.iter().chain([&RECORD_FILE]) {
                    if same_file(&path, &s.dir.join(own)) {
                        return Err(Error::input(
                            &path,
                            format!("is a file of {}; refusing to overwrite it", s.label()),
                        ));
                    }
                }
            }
            check_output(&path)?;
        }
        for (s, row) in &rows {
            let path = out.join(format!("{}.csv", row.name));
            if same_file(&path, &s.dir.join(format!("{}.csv", row.name))) {
                return Err(Error::input(
                    &path,
                    format!("is a file of {}; refusing to overwrite it", s.label()),
                ));
            }
            check_output(&path)?;
        }
    }

    // The merged configuration: the first shard's map path, every row's key.
    let mut config = first.config.clone();
    config.recordings = rows
        .iter()
        .filter_map(|(s, row)| {
            s.config
                .recordings
                .get(&row.name)
                .map(|k| (row.name.clone(), k.clone()))
        })
        .collect();
    let mut csv = first.csv_header.clone();
    let mut json: Vec<&RawValue> = Vec::with_capacity(rows.len());
    for (s, row) in &rows {
        // Present: checked above.
        if let (Some(c), Some(j)) = (s.csv_rows.get(&row.name), s.json_rows.get(&row.name)) {
            csv.push_str(c);
            json.push(j);
        }
    }

    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let written = (|| {
        let mut staged = Staged::new();
        for (s, row) in &rows {
            let Some(hash) = &row.results else { continue };
            let name = format!("{}.csv", row.name);
            let bytes = read_checked(&s.dir, &name, hash, &s.record)?;
            staged.write(&out.join(&name), |w| {
                w.write_all(&bytes)
                    .map_err(|e| Error::io(out.join(&name), e))
            })?;
        }
        let csv_path = out.join("summary.csv");
        staged.write(&csv_path, |w| {
            w.write_all(csv.as_bytes())
                .map_err(|e| Error::io(&csv_path, e))
        })?;
        let json_path = out.join("summary.json");
        staged.write(&json_path, json_writer(&json_path, &json)?)?;
        let config_path = out.join("batch.json");
        staged.write(&config_path, json_writer(&config_path, &config)?)?;
        staged.commit()
    })();
    if let Err(e) = written {
        if !out_exists {
            // Made above and still empty: a failed merge leaves nothing.
            let _ = std::fs::remove_dir(out);
        }
        return Err(e);
    }
    Ok(MergeReport {
        shards: shards.len(),
        rows: rows.len(),
        failed: rows.iter().filter(|(_, r)| r.status != "ok").count(),
        windows: shards.iter().map(|s| s.record.windows).sum(),
        found: shards.iter().map(|s| s.record.found).sum(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_parses_and_refuses() {
        let s: Shard = "2/5".parse().unwrap();
        assert_eq!((s.index(), s.count()), (2, 5));
        assert_eq!(s.to_string(), "2/5");
        for bad in ["0/3", "4/3", "3", "a/3", "1/0", "-1/3", "1/100001", ""] {
            let e = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(e.contains("shard"), "{bad}: {e}");
        }
    }

    #[test]
    fn assignment_deals_to_the_lightest_shard_in_order() {
        // 10 → 0; 1 → 1; 1 → 2; 5 → 1 (load 1, lower than 2's on the tie);
        // then loads (10, 6, 1): 3 → 2.
        assert_eq!(assign(&[10, 1, 1, 5, 3], 3), vec![0, 1, 2, 1, 2]);
    }
}
