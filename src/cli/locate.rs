//! `maght locate`: every window of one recording against one map.

use super::common::{ParamArgs, Ui, parse_quaternion, set_jobs};
use anyhow::Result;
use clap::Args;
use maght::io::{mag_csv, map_csv, results, tum};
use maght::recording::Recording;
use maght::{Backend, Localizer};
use nalgebra::UnitQuaternion;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `maght locate`.
#[derive(Args, Debug)]
pub struct LocateArgs {
    /// Magnetic map CSV (x,y,z,mx,my,mz in frame w).
    #[arg(long)]
    pub map: PathBuf,
    /// Odometry trajectory, TUM format, in its own gravity frame a.
    #[arg(long)]
    pub odometry: PathBuf,
    /// Magnetometer CSV (t,mx,my,mz in the body frame).
    #[arg(long)]
    pub mag: PathBuf,
    /// Results CSV to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write found windows as TUM poses (first sample, in w) for evo.
    #[arg(long)]
    pub tum_out: Option<PathBuf>,
    /// Which implementation runs the localizer: cpu; gpu (fails when no GPU
    /// adapter can be used); auto (a hardware GPU when there is one, else
    /// the CPU, saying which on stderr). Results are the same on all three.
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    pub backend: Backend,
    /// Fixed body-from-magnetometer rotation as qx,qy,qz,qw [default: identity].
    #[arg(long, value_parser = parse_quaternion)]
    pub body_from_mag: Option<UnitQuaternion<f64>>,
    /// Worker threads for the CPU path (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    #[command(flatten)]
    pub params: ParamArgs,
}

/// Runs `maght locate`.
pub fn run(args: LocateArgs, ui: &Ui) -> Result<()> {
    set_jobs(args.jobs)?;
    let params = args.params.params()?;
    let start = Instant::now();
    let map = map_csv::read_map(&args.map)?;
    let odometry = tum::read_tum(&args.odometry)?;
    let mag = mag_csv::read_mag(&args.mag)?;
    let body_from_mag = args.body_from_mag.unwrap_or_else(UnitQuaternion::identity);
    let recording = Recording::new(&odometry, &mag, &body_from_mag, params.lambda, &args.mag)?;
    let n = recording.require_windows(&params)?;
    let localizer = Localizer::new(&map, &params)?;
    // `gpu` fails here (exit code 1) when there is no usable adapter; `auto`
    // falls back to the CPU and says why.
    let backend = super::common::open_backend(args.backend, &localizer, ui)?;
    ui.info(format!(
        "map: {} nodes; recording: {} samples, {:.1} m of path, {n} windows; backend: {}",
        map.len(),
        recording.samples.len(),
        recording.path_length(),
        backend.localizer.describe()
    ));
    let windows: Vec<_> = (0..n)
        .map(|k| localizer.prepare(&recording.window(k, &params)))
        .collect();
    let t_locate = Instant::now();
    let bar = ui.progress(n as u64, "locate");
    let mut out = Vec::with_capacity(n);
    // Chunks keep the progress bar moving; the GPU backend chunks further
    // by its device limits.
    for chunk in windows.chunks(8192) {
        out.extend(backend.localizer.locate_batch(chunk)?);
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    let locate_s = t_locate.elapsed().as_secs_f64();
    results::write_results(&args.out, &out)?;
    if let Some(path) = &args.tum_out {
        tum::write_tum(path, &results::found_poses_in_map(&out, &odometry))?;
    }
    let found = out.iter().filter(|r| r.pose.is_some()).count();
    ui.info(format!(
        "found {found} of {n} windows; localization {:.3} s ({:.0} windows/s), total {:.3} s; wrote {}",
        locate_s,
        n as f64 / locate_s.max(1e-9),
        start.elapsed().as_secs_f64(),
        args.out.display()
    ));
    Ok(())
}
