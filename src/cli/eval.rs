//! `maght eval`: recall, precision and errors of a results file.

use super::common::{Ui, flags};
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
    let options = EvalOptions {
        max_translation: args.max_translation,
        max_yaw: args.max_yaw_deg.to_radians(),
        inside_radius: args.inside_radius,
        inside_fraction: args.inside_fraction,
        at: args.error_at,
    };
    options
        .validate()
        .map_err(|e| flags(e, &[("max_yaw", "max-yaw-deg")]))?;
    super::outputs::check(
        &[
            ("results", Some(&args.results)),
            ("ground-truth", Some(&args.ground_truth)),
            ("odometry", Some(&args.odometry)),
            ("map", args.map.as_deref()),
        ],
        &[
            ("json", args.json.as_deref()),
            ("per-window", args.per_window.as_deref()),
        ],
    )?;
    let rows = results::read_results(&args.results)?;
    let gt = tum::read_tum(&args.ground_truth)?;
    let odo = tum::read_tum(&args.odometry)?;
    let map = args.map.as_deref().map(map_csv::read_map).transpose()?;
    let (report, per_window) = evaluate(&rows, &odo, &gt, map.as_ref(), &options);
    if report.evaluated == 0 {
        // Zeros here would read as "the localizer found nothing", when in
        // truth nothing could be scored.
        let span = |t: Option<(f64, f64)>| t.map_or("none".into(), |(a, b)| format!("[{a}, {b}]"));
        let windows = match (rows.first(), rows.last()) {
            (Some(a), Some(b)) => format!("[{}, {}]", a.t_start, b.t_end),
            _ => "none: the file has no windows".into(),
        };
        anyhow::bail!(maght::Error::input(
            &args.results,
            format!(
                "no window can be scored: none lies within the time span {} of the ground truth {} \
                 and {} of the odometry {} (windows: {windows})",
                span(gt.span()),
                args.ground_truth.display(),
                span(odo.span()),
                args.odometry.display()
            ),
        ));
    }
    if !ui.quiet {
        print!("{}", report.table());
    }
    let mut staged = super::outputs::Staged::new();
    if let Some(path) = &args.json {
        super::outputs::json(&mut staged, path, &report)?;
    }
    if let Some(path) = &args.per_window {
        super::outputs::text(&mut staged, path, |w| {
            writeln!(
                w,
                "window,found,inside,correct,translation_error,yaw_error_deg"
            )?;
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
                )?;
            }
            Ok(())
        })?;
    }
    staged.commit()?;
    Ok(())
}
