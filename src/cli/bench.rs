//! `maght bench`: throughput of the CPU path (one thread, all cores) and of
//! the GPU backend, over map sizes and batch sizes, on the same windows.

use super::common::{ParamArgs, Ui, write_json};
use anyhow::Result;
use clap::Args;
use maght::bench::{Measurement, batch, scene, time_cpu, time_gpu};
use maght::gpu::GpuLocalizer;
use maght::plot::{Scale, Series, line_chart};
use std::path::PathBuf;
use std::time::Instant;

/// Which backends to time.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Which {
    /// The CPU path on one thread and on all cores.
    Cpu,
    /// The GPU backend.
    Gpu,
    /// Both, on the same windows.
    All,
}

/// Arguments of `maght bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Backends to time.
    #[arg(long, value_enum, default_value_t = Which::All)]
    pub backend: Which,
    /// Map sizes (nodes).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1000,11000,100000,1000000"
    )]
    pub nodes: Vec<usize>,
    /// Batch sizes (windows).
    #[arg(long, value_delimiter = ',', default_value = "1,100,10000,1000000")]
    pub windows: Vec<usize>,
    /// Distinct windows per map (batches repeat them).
    #[arg(long, default_value_t = 2000)]
    pub distinct: usize,
    /// Skip a measurement predicted (from the smaller batches) to take longer than this (s).
    #[arg(long, default_value_t = 60.0)]
    pub budget: f64,
    /// Write all measurements as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write a log-log plot of windows/s against batch size.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Scene seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub params: ParamArgs,
}

/// Largest map `bench` builds (nodes): ten times the largest measured.
const MAX_NODES: usize = 10_000_000;

/// Largest batch `bench` times (windows): ten times the largest measured.
const MAX_WINDOWS: usize = 10_000_000;

/// Runs `maght bench`.
pub fn run(args: BenchArgs, ui: &Ui) -> Result<()> {
    let params = args.params.params()?;
    // Bounded before any work: a size that would not fit in memory is an
    // error giving the number, not an allocation failure.
    for &n in &args.nodes {
        maght::validate::count_within("nodes", n, 1, MAX_NODES)?;
    }
    for &w in &args.windows {
        maght::validate::count_within("windows", w, 1, MAX_WINDOWS)?;
    }
    maght::validate::count_within("distinct", args.distinct, 1, MAX_WINDOWS)?;
    maght::validate::positive("budget", args.budget)?;
    let mut all: Vec<Measurement> = Vec::new();
    let gpu_ctx = if args.backend != Which::Cpu {
        match maght::gpu::Gpu::new() {
            Ok(g) => {
                ui.info(format!("GPU: {}", g.describe()));
                Some(std::sync::Arc::new(g))
            }
            Err(e) if args.backend == Which::Gpu => return Err(e.into()),
            Err(e) => {
                ui.info(format!("no GPU ({e}); timing the CPU path only"));
                None
            }
        }
    } else {
        None
    };
    let mut windows = args.windows.clone();
    windows.sort_unstable();
    let mut nodes = args.nodes.clone();
    nodes.sort_unstable();
    if !ui.quiet {
        println!("| nodes | windows | backend | seconds | windows/s | ms/window | votes/window |");
        println!("| --- | --- | --- | --- | --- | --- | --- |");
    }
    for &n in &nodes {
        let t = Instant::now();
        let sc = scene(n, args.seed, &params, args.distinct)?;
        ui.info(format!(
            "map of {} nodes ({:.0} m room), {} distinct windows, built in {:.1} s",
            sc.map.len(),
            sc.size,
            sc.windows.len(),
            t.elapsed().as_secs_f64()
        ));
        let gpu = match &gpu_ctx {
            Some(g) => Some(GpuLocalizer::with_gpu(
                &sc.localizer,
                g.clone(),
                Default::default(),
            )?),
            None => None,
        };
        let mut backends: Vec<&str> = Vec::new();
        if args.backend != Which::Gpu {
            backends.extend(["cpu-1", "cpu"]);
        }
        if gpu.is_some() {
            backends.push("gpu");
        }
        for backend in backends {
            let mut rate: Option<f64> = None;
            for &w in &windows {
                if let Some(r) = rate
                    && w as f64 / r > args.budget
                {
                    ui.info(format!(
                        "  skipping {backend} at {w} windows: about {:.0} s",
                        w as f64 / r
                    ));
                    continue;
                }
                let b = batch(&sc, w);
                let m = match backend {
                    "cpu-1" => time_cpu(&sc, &b, 1)?,
                    "cpu" => time_cpu(&sc, &b, 0)?,
                    _ => time_gpu(&sc, gpu.as_ref().expect("gpu backend listed"), &b)?,
                };
                // Tiny batches say little about the rate of big ones.
                if w >= 100 || rate.is_none() {
                    rate = Some(m.windows_per_s);
                }
                if !ui.quiet {
                    println!(
                        "| {} | {} | {} | {:.4} | {:.0} | {:.4} | {:.0} |",
                        m.nodes,
                        m.windows,
                        m.backend,
                        m.seconds,
                        m.windows_per_s,
                        1e3 * m.seconds / m.windows.max(1) as f64,
                        m.votes_per_window
                    );
                }
                all.push(m);
            }
        }
    }
    if let Some(path) = &args.json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            command: String,
            machine: String,
            params: maght::Params,
            measurements: &'a [Measurement],
        }
        let machine = format!("{} threads", rayon::current_num_threads());
        write_json(
            path,
            &Out {
                command: std::env::args().collect::<Vec<_>>().join(" "),
                machine,
                params,
                measurements: &all,
            },
        )?;
    }
    if let Some(path) = &args.plot {
        let mut series: Vec<Series> = Vec::new();
        for m in &all {
            let name = format!("{} · {} nodes", m.backend, m.nodes);
            match series.iter_mut().find(|s| s.name == name) {
                Some(s) => s.points.push((m.windows as f64, m.windows_per_s)),
                None => series.push(Series {
                    name,
                    points: vec![(m.windows as f64, m.windows_per_s)],
                }),
            }
        }
        line_chart(
            path,
            "Throughput",
            "windows per batch",
            "windows / s",
            &series,
            (Scale::Log, Scale::Log),
            None,
        )?;
    }
    Ok(())
}
