//! GPU-vs-CPU throughput of the batch backends on the same windows.
//!
//! ```text
//! cargo run --release --example gpu_bench -- --windows 100000
//! ```
//!
//! Builds an analytic scenario (a square room of `--size` metres whose map,
//! on the paper's BCO lattice, has about 11 000 nodes at the default 33 m),
//! cuts its recording into windows with a fine stride, repeats them up to
//! `--windows`, localizes them with the CPU path (all cores) and with the GPU
//! backend, checks that the results agree, and prints one JSON line: the
//! windows/s of each backend, the GPU stage times
//! ([`maght::gpu::StageTimes`]) and the parity summary. Exit code 1 when the
//! backends disagree or no GPU adapter exists.

use clap::Parser;
use maght::gpu::GpuLocalizer;
use maght::recording::Recording;
use maght::sim::room::{dipole_field, lattice_map, random_transform, to_odometry, walk};
use maght::sim::sensor::ideal_magnetometer;
use maght::transform::angle_diff;
use maght::{Localizer, Params, PreparedWindow};
use nalgebra::UnitQuaternion;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Windows to localize (the scenario's windows, repeated).
    #[arg(long, default_value_t = 100_000)]
    windows: usize,
    /// Of those, how many the CPU path localizes (0: all); the CPU rate is
    /// measured on them and parity checked on them.
    #[arg(long, default_value_t = 0)]
    cpu_windows: usize,
    /// Side of the square room (m).
    #[arg(long, default_value_t = 33.0)]
    size: f64,
    /// Distance between window starts (m).
    #[arg(long, default_value_t = 0.1)]
    stride: f64,
    /// Scenario seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

fn run(args: &Args) -> maght::Result<bool> {
    let t = Instant::now();
    let params = Params {
        stride: args.stride,
        ..Params::default()
    };
    // The oracle's room, scaled: dipoles in proportion to the floor area.
    let n_dipoles = (40.0 * (args.size / 20.0).powi(2)).round() as usize;
    let field = dipole_field(args.seed, args.size, n_dipoles);
    let map = lattice_map(&field, args.size, (0.75, 1.75), params.lambda);
    let truth = walk(args.seed, args.size, 120.0, 30.0);
    let odometry = to_odometry(&truth, &random_transform(args.seed, 50.0));
    let mag = ideal_magnetometer(&field, &truth, 100.0);
    let recording = Recording::new(
        &odometry,
        &mag,
        &UnitQuaternion::identity(),
        params.lambda,
        std::path::Path::new("scenario"),
    )?;
    let localizer = Localizer::new(&map, &params)?;
    let unique: Vec<PreparedWindow> = recording
        .windows(&params.windows())
        .iter()
        .map(|w| localizer.prepare(w))
        .collect();
    if unique.is_empty() {
        return Err(maght::Error::Internal("the scenario has no window".into()));
    }
    let windows: Vec<PreparedWindow> = (0..args.windows)
        .map(|k| PreparedWindow {
            index: k,
            ..unique[k % unique.len()].clone()
        })
        .collect();
    let setup_s = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let gpu = GpuLocalizer::new(&localizer)?;
    let gpu_init_s = t.elapsed().as_secs_f64();
    // An untimed warm-up with the same batch, as `maght bench` does: driver
    // start-up is not in the timing, and the buffer pool and its bind
    // groups have their full size, so the timed run's counters
    // (`buffers_created`, `bind_groups_created`) show the steady state.
    gpu.candidates_timed(&windows)?;
    let (gpu_results, times) = gpu.candidates_timed(&windows)?;

    let n_cpu = if args.cpu_windows == 0 {
        windows.len()
    } else {
        args.cpu_windows.min(windows.len())
    };
    let t = Instant::now();
    let cpu_results = localizer.candidate_batch(&windows[..n_cpu]);
    let cpu_s = t.elapsed().as_secs_f64();

    let (mut status, mut counts, mut max_dt, mut max_dyaw) = (0usize, 0usize, 0f64, 0f64);
    for (g, c) in gpu_results.iter().zip(&cpu_results) {
        if (g.votes, g.cluster_size, g.runner_up) != (c.votes, c.cluster_size, c.runner_up) {
            counts += 1;
        }
        match (
            g.cluster.map(|p| p.map_from_odom),
            c.cluster.map(|p| p.map_from_odom),
        ) {
            (Some(a), Some(b)) => {
                max_dt = max_dt.max((a.translation() - b.translation()).norm());
                max_dyaw = max_dyaw.max(angle_diff(a.yaw, b.yaw).abs());
            }
            (None, None) => {}
            _ => status += 1,
        }
    }
    let agree = status == 0 && counts == 0 && max_dt <= 1e-3 && max_dyaw <= 1e-4;
    let found = cpu_results.iter().filter(|r| r.cluster.is_some()).count();
    let line = serde_json::json!({
        "windows": windows.len(),
        "unique_windows": unique.len(),
        "map_nodes": localizer.nodes().len(),
        "cpu_threads": rayon::current_num_threads(),
        "setup_s": setup_s,
        "gpu_init_s": gpu_init_s,
        "cpu": {
            "windows": n_cpu,
            "total_s": cpu_s,
            "windows_per_s": n_cpu as f64 / cpu_s.max(1e-12),
            "clusters": found,
        },
        "gpu": times,
        "speedup": (times.windows_per_s) / (n_cpu as f64 / cpu_s.max(1e-12)),
        "parity": {
            "compared": n_cpu,
            "status_mismatches": status,
            "count_mismatches": counts,
            "max_translation_diff_m": max_dt,
            "max_yaw_diff_rad": max_dyaw,
            "agree": agree,
        },
    });
    println!("{line}");
    Ok(agree)
}
