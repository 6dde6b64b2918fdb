//! `maght batch`: many recordings against one map (`--shard K/N`: one
//! task's share; `maght batch merge`: the shares joined).

use super::common::{DEFAULT_MAG_BIAS, ParamArgs, Ui, parse_mag_bias, set_jobs};
use anyhow::Result;
use clap::{Args, Subcommand};
use indicatif::ProgressBar;
use maght::batch::{BatchOptions, Progress, read_manifest, run_batch};
use maght::eval::EvalOptions;
use maght::io::{map_csv, tum};
use maght::mag_bias::{BiasOptions, MagBias};
use maght::{Backend, Localizer};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `maght batch` (the flags are required unless a
/// subcommand is given; clap enforces it).
#[derive(Args, Debug)]
pub struct BatchArgs {
    /// `merge`: join the folders of `--shard` runs.
    #[command(subcommand)]
    pub command: Option<BatchCommand>,
    /// Magnetic map CSV.
    #[arg(long, required = true)]
    pub map: Option<PathBuf>,
    /// Manifest CSV: `name,odometry,mag,ground_truth[,body_from_mag][,mag_bias]`,
    /// or `name,bag[,ground_truth]...` with a ROS 2 bag per row.
    #[arg(long, required = true)]
    pub manifest: Option<PathBuf>,
    /// Output folder: `<name>.csv` per recording, `summary.csv`, `summary.json`
    /// (with `--shard`, also `shard.json`).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Run only shard K of N (1 ≤ K ≤ N): the rows dealt in manifest order to
    /// the shard with the fewest input bytes so far, so appending rows moves
    /// none; join the N folders with `maght batch merge`.
    #[arg(long, value_name = "K/N", conflicts_with = "fail_fast")]
    pub shard: Option<maght::shard::Shard>,
    /// Which implementation runs the localizer.
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    pub backend: Backend,
    /// Worker threads for the CPU path (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Windows per chunk; memory use is bounded by this.
    #[arg(long, default_value_t = 4096)]
    pub chunk_windows: usize,
    /// Skip recordings whose results are already in the output folder.
    #[arg(long)]
    pub resume: bool,
    /// Stop at the first recording that fails.
    #[arg(long)]
    pub fail_fast: bool,
    /// Magnetometer offset of recordings whose manifest row has no
    /// `mag_bias`: auto, auto-map-free, none, bx,by,bz (µT) or a BIAS.json
    /// (as `locate`).
    #[arg(long, default_value = DEFAULT_MAG_BIAS, value_parser = parse_mag_bias)]
    pub mag_bias: MagBias,
    /// Also write one ROS 2 bag (MCAP) of every recording that succeeded:
    /// the map on /maght/map and each recording's found poses and paths on
    /// /maght/<name>/pose and /maght/<name>/path (as `locate --mcap-out`).
    #[arg(long)]
    pub mcap_out: Option<PathBuf>,
    #[command(flatten)]
    pub params: ParamArgs,
}

struct Bar(ProgressBar);

impl Progress for Bar {
    fn windows_done(&self, windows: usize) {
        self.0.inc(windows as u64);
    }
    fn recording(&self, name: &str, index: usize, total: usize) {
        self.0
            .set_message(format!("[{}/{total}] {name}", index + 1));
    }
}

/// Subcommands of `maght batch`.
#[derive(Subcommand, Debug)]
pub enum BatchCommand {
    /// Join the folders of the N `maght batch --shard K/N` runs of one
    /// manifest into the folder one batch would have written.
    Merge(super::batch_merge::MergeArgs),
}

/// Runs `maght batch`. Exit code 0 when every recording succeeded, 3 when
/// some failed (they are listed in the summary), 2 for bad input as a whole.
pub fn run(args: BatchArgs, ui: &Ui) -> Result<std::process::ExitCode> {
    if let Some(BatchCommand::Merge(merge)) = args.command {
        return super::batch_merge::run(merge, ui);
    }
    let (Some(map_path), Some(manifest), Some(out)) = (&args.map, &args.manifest, &args.out) else {
        anyhow::bail!("--map, --manifest and --out are required");
    };
    set_jobs(args.jobs)?;
    // Bad flags fail before any file is read.
    args.params.params()?;
    let start = Instant::now();
    let all = read_manifest(manifest)?;
    let plan = match args.shard {
        Some(shard) => Some(maght::shard::plan(manifest, &all, shard)?),
        None => None,
    };
    let entries = match &plan {
        Some(plan) => plan.entries(&all),
        None => all.clone(),
    };
    let run_bias = args.mag_bias.source_file();
    maght::batch::check_outputs(out, map_path, manifest, run_bias, &entries)?;
    if plan.is_some() {
        maght::shard::check_record_output(out, map_path, manifest, run_bias, &entries)?;
    }
    if let Some(mcap_out) = &args.mcap_out {
        let mut inputs = vec![
            ("map", Some(map_path.as_path())),
            ("manifest", Some(manifest.as_path())),
            ("mag-bias", run_bias),
        ];
        for e in &entries {
            inputs.extend(e.input_files().map(|(_, p)| ("manifest's files", Some(p))));
        }
        super::outputs::check(&inputs, &[("mcap-out", Some(mcap_out.as_path()))])?;
        if mcap_out.starts_with(out) {
            anyhow::bail!("--mcap-out {} must not be inside --out", mcap_out.display());
        }
    }
    let map = map_csv::read_map(map_path)?;
    let params = args.params.params_for_map(&map, ui)?;
    let localizer = Localizer::new(&map, &params)?;
    let backend = super::common::open_backend(args.backend, &localizer, ui)?;
    // An estimate of the number of windows, from the odometry alone, for the
    // progress bar's ETA; unreadable files are left to fail in the run.
    let estimate: u64 = entries
        .iter()
        .filter_map(|e| tum::read_tum(&e.odometry).ok())
        .map(|t| {
            let path: f64 = t
                .poses
                .windows(2)
                .map(|w| (w[1].position - w[0].position).norm())
                .sum();
            if path < params.length {
                0
            } else {
                ((path - params.length) / params.stride) as u64 + 1
            }
        })
        .sum();
    let bar = Bar(ui.progress(estimate, "batch"));
    let options = BatchOptions {
        out_dir: out.clone(),
        chunk_windows: args.chunk_windows,
        resume: args.resume,
        fail_fast: args.fail_fast,
        eval: EvalOptions::default(),
        mag_bias: args.mag_bias.clone(),
        bias_options: BiasOptions {
            soft_iron: true,
            ..Default::default()
        },
    };
    let summaries = run_batch(
        backend.localizer.as_ref(),
        &map,
        map_path,
        &entries,
        &options,
        &bar,
    )?;
    bar.0.finish_and_clear();
    if let Some(mcap_out) = &args.mcap_out {
        write_mcap(mcap_out, out, &map, &entries, &summaries)?;
    }
    let failed: Vec<_> = summaries.iter().filter(|s| s.status == "failed").collect();
    let windows: usize = summaries.iter().map(|s| s.windows).sum();
    let found: usize = summaries.iter().map(|s| s.found).sum();
    ui.info(format!(
        "{} recordings ({} failed), {windows} windows, {found} found, {:.1} s; wrote {}",
        summaries.len(),
        failed.len(),
        start.elapsed().as_secs_f64(),
        out.join("summary.csv").display()
    ));
    if let Some(plan) = &plan {
        let record = maght::shard::write_record(out, plan, &all, &summaries)?;
        let (own, whole) = plan.bytes();
        ui.info(format!(
            "shard {}: {} of {} recordings, {own} of {whole} input bytes; wrote {}",
            plan.shard(),
            record.rows.len(),
            record.manifest_rows,
            out.join(maght::shard::RECORD_FILE).display()
        ));
    }
    for s in &summaries {
        if let Some(b) = &s.mag_bias {
            if b.status != "none" {
                ui.info(format!("{}: {}", s.name, b.describe()));
            }
        }
    }
    for f in &failed {
        ui.info(format!(
            "failed: {}: {}",
            f.name,
            f.error.as_deref().unwrap_or("")
        ));
    }
    Ok(if failed.is_empty() {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::from(3)
    })
}

/// `--mcap-out`: the recordings that succeeded, from their results files
/// as written.
fn write_mcap(
    path: &std::path::Path,
    out: &std::path::Path,
    map: &maght::MagneticMap,
    entries: &[maght::batch::ManifestEntry],
    summaries: &[maght::batch::RecordingSummary],
) -> Result<()> {
    let mut read = Vec::new();
    for e in entries {
        if summaries
            .iter()
            .any(|s| s.name == e.name && s.status == "ok")
        {
            let rows = maght::io::results::read_results(&out.join(format!("{}.csv", e.name)))?;
            let odometry = maght::batch::read_recording(e)?.0;
            read.push((e.name.as_str(), rows, odometry));
        }
    }
    let runs = read
        .iter()
        .map(|(name, rows, odometry)| maght::io::bag::RunResults {
            name: Some(name),
            rows: rows.clone(),
            odometry,
            poses: maght::io::results::found_row_poses_in_map(rows, odometry),
        })
        .collect();
    maght::io::bag::write_results_bag(path, &maght::io::bag::ResultsBag { map, runs })?;
    Ok(())
}
