//! `maght eval`: recall, precision and errors of a results file.

use super::common::{Ui, write_json};
use anyhow::Result;
use clap::Args;
use maght::eval::{ErrorAt, EvalOptions, evaluate};
use maght::io::{map_csv, results, tum};
use std::path::PathBuf;

/// Arguments of `maght eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Results CSV written by `maght locate`.
    #[arg(long)]
    pub results: PathBuf,
    /// Ground-truth trajectory (TUM, body poses in w).
    #[arg(long)]
    pub ground_truth: PathBuf,
    /// The odometry the results were computed from (TUM, frame a).
    #[arg(long)]
    pub odometry: PathBuf,
    /// The map, to tell which windows lie inside it [default: all inside].
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Write the report as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write per-window errors as CSV.
    #[arg(long)]
    pub per_window: Option<PathBuf>,
    /// Largest translation error of a correct window (m).
    #[arg(long, default_value_t = 1.0)]
    pub max_translation: f64,
    /// Largest yaw error of a correct window (degrees).
    #[arg(long, default_value_t = 12.0)]
    pub max_yaw_deg: f64,
    /// A position is inside the map when a node lies this close (m).
    #[arg(long, default_value_t = EvalOptions::default().inside_radius)]
    pub inside_radius: f64,
    /// A window is inside the map when this fraction of it is.
    #[arg(long, default_value_t = EvalOptions::default().inside_fraction)]
    pub inside_fraction: f64,
    /// Where the translation error is measured: the window's odometry
    /// centroid, or its last sample (how the paper scores the particle
    /// filter; use it for `locate --method pf`).
    #[arg(long, value_enum, default_value_t = ErrorAt::Centroid)]
    pub error_at: ErrorAt,
}

/// Runs `maght eval`.
pub fn run(args: EvalArgs, ui: &Ui) -> Result<()> {
    let rows = results::read_results(&args.results)?;
    let gt = tum::read_tum(&args.ground_truth)?;
    let odo = tum::read_tum(&args.odometry)?;
    let map = args.map.as_deref().map(map_csv::read_map).transpose()?;
    let options = EvalOptions {
        max_translation: args.max_translation,
        max_yaw: args.max_yaw_deg.to_radians(),
        inside_radius: args.inside_radius,
        inside_fraction: args.inside_fraction,
        at: args.error_at,
    };
    let (report, per_window) = evaluate(&rows, &odo, &gt, map.as_ref(), &options);
    if !ui.quiet {
        print!("{}", report.table());
    }
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    if let Some(path) = &args.per_window {
        maght::io::write_atomic(path, |w| {
            let io = |e| maght::Error::io(path, e);
            writeln!(
                w,
                "window,found,inside,correct,translation_error,yaw_error_deg"
            )
            .map_err(io)?;
            for e in &per_window {
                let f = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6}"));
                writeln!(
                    w,
                    "{},{},{},{},{},{}",
                    e.window,
                    e.found,
                    e.inside,
                    e.correct,
                    f(e.translation_error),
                    f(e.yaw_error.map(f64::to_degrees))
                )
                .map_err(io)?;
            }
            Ok(())
        })?;
    }
    Ok(())
}
