//! `maght map build`: a magnetic map from a mapping recording (body poses in
//! `w` and body-frame magnetometer samples), by the reduced-rank GP of
//! `maght::map::gp` on tiles, sampled on the BCO lattice.

use super::common::{Ui, parse_quaternion, set_jobs};
use anyhow::Result;
use clap::{Args, Subcommand};
use indicatif::ProgressBar;
use maght::io::{mag_csv, map_csv, tum};
use maght::map::build::{BuildParams, DEFAULT_MAX_STD, Progress, build_map};
use maght::map::fit::{FitOptions, fit_hyper};
use maght::map::gp::Hyper;
use maght::recording::Recording;
use maght::{Error, Params};
use nalgebra::{UnitQuaternion, Vector3};
use std::path::PathBuf;
use std::time::Instant;

/// Fewest placed magnetometer samples a map is built from: below this the
/// recording is almost certainly truncated or misaligned in time.
const MIN_SAMPLES: usize = 10;

/// Arguments of `maght map`.
#[derive(Args, Debug)]
pub struct MapArgs {
    #[command(subcommand)]
    command: MapCommand,
}

#[derive(Subcommand, Debug)]
enum MapCommand {
    /// Build a lattice map (x,y,z,mx,my,mz,std) from a mapping recording.
    Build(BuildArgs),
}

/// Arguments of `maght map build`.
#[derive(Args, Debug)]
pub struct BuildArgs {
    /// Body poses in the map frame w, TUM format (e.g. ground truth).
    #[arg(long)]
    pub poses: PathBuf,
    /// Magnetometer CSV (t,mx,my,mz in the body frame).
    #[arg(long)]
    pub mag: PathBuf,
    /// Map CSV to write.
    #[arg(long)]
    pub out: PathBuf,
    /// BCO lattice step λ (m); nodes sit at multiples of λ from the origin of w.
    #[arg(long, default_value_t = Params::default().lambda)]
    pub lambda: f64,
    /// Keep only nodes whose posterior std (RMS over the 3 components, µT)
    /// is below this: where the mapping walk gave information. `inf` keeps
    /// every predicted node.
    #[arg(long, default_value_t = DEFAULT_MAX_STD)]
    pub max_std: f64,
    /// Fixed body-from-magnetometer rotation as qx,qy,qz,qw [default: identity].
    #[arg(long, value_parser = parse_quaternion)]
    pub body_from_mag: Option<UnitQuaternion<f64>>,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    #[command(flatten)]
    pub method: super::map_kernel::KernelArgs,
    #[command(flatten)]
    pub gp: GpArgs,
    #[command(flatten)]
    pub fit: FitArgs,
}

/// The GP model and its tiling.
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "GP model (paper defaults)")]
pub struct GpArgs {
    /// σ²_lin: prior variance of the constant field, per component (µT²).
    #[arg(long, default_value_t = Hyper::default().sigma2_lin)]
    pub sigma2_lin: f64,
    /// σ²_SE: magnitude of the squared-exponential potential kernel (µT²).
    #[arg(long = "sigma2-se", default_value_t = Hyper::default().sigma2_se)]
    pub sigma2_se: f64,
    /// σ²_noise: magnetometer noise variance, per component (µT²).
    #[arg(long, default_value_t = Hyper::default().sigma2_noise)]
    pub sigma2_noise: f64,
    /// l²_SE: squared length scale of the SE kernel (m²).
    #[arg(long, default_value_t = Hyper::default().l2)]
    pub l2: f64,
    /// Basis functions per domain (tile).
    #[arg(long, default_value_t = BuildParams::default().basis)]
    pub basis: usize,
    /// Core size of a domain (tile) as x,y,z (m); tiles are aligned to the origin of w.
    #[arg(long, value_parser = parse_triple, default_value = "5,5,2")]
    pub domain: Vector3<f64>,
    /// Data reach of a tile beyond its core as x,y,z (m); tiles blend over this width.
    #[arg(long, value_parser = parse_triple, default_value = "1,1,0.5")]
    pub overlap: Vector3<f64>,
    /// Margin from a tile's data to its Dirichlet boundary (m) [default: 1.5 l].
    #[arg(long)]
    pub margin: Option<f64>,
}

/// The optional hyperparameter fit.
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "Hyperparameter fit")]
pub struct FitArgs {
    /// Fit σ²_SE, l² and σ²_noise by marginal likelihood (Nelder–Mead on a
    /// subsample) before building, starting from the values above.
    #[arg(long)]
    pub fit: bool,
    /// Most samples used by --fit.
    #[arg(long, default_value_t = FitOptions::default().max_samples)]
    pub fit_samples: usize,
    /// Most tiles used by --fit (those with the most samples).
    #[arg(long, default_value_t = FitOptions::default().max_tiles)]
    pub fit_tiles: usize,
}

/// Parses `x,y,z` into a vector.
fn parse_triple(text: &str) -> Result<Vector3<f64>, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("'{text}' is not three comma-separated numbers x,y,z"))?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("'{text}' is not three finite numbers x,y,z"));
    }
    Ok(Vector3::new(v[0], v[1], v[2]))
}

/// Reports build progress on an indicatif bar.
struct Bar(ProgressBar);

impl Progress for Bar {
    fn start(&self, total: u64) {
        self.0.set_length(total);
    }
    fn advance(&self, n: u64) {
        self.0.inc(n);
    }
}

/// Runs `maght map ...`.
pub fn run(args: MapArgs, ui: &Ui) -> Result<()> {
    match args.command {
        MapCommand::Build(args) => build(args, ui),
    }
}

fn build(args: BuildArgs, ui: &Ui) -> Result<()> {
    set_jobs(args.jobs)?;
    super::outputs::check(
        &[("poses", Some(&args.poses)), ("mag", Some(&args.mag))],
        &[("out", Some(&args.out))],
    )?;
    let start = Instant::now();
    let mut params = BuildParams {
        hyper: Hyper {
            sigma2_lin: args.gp.sigma2_lin,
            sigma2_se: args.gp.sigma2_se,
            l2: args.gp.l2,
            sigma2_noise: args.gp.sigma2_noise,
        },
        basis: args.gp.basis,
        core: args.gp.domain,
        overlap: args.gp.overlap,
        margin: args.gp.margin,
        lambda: args.lambda,
        max_std: args.max_std,
    };
    params
        .validate()
        .map_err(|e| super::common::flags(e, &[("core", "domain")]))?;
    let poses = tum::read_tum(&args.poses)?;
    let mag = mag_csv::read_mag(&args.mag)?;
    let body_from_mag = args.body_from_mag.unwrap_or_else(UnitQuaternion::identity);
    // With poses in w, the placed samples (positions and fields) are in w.
    let recording = Recording::from_files(
        &poses,
        &args.poses,
        &mag,
        &args.mag,
        &body_from_mag,
        params.lambda,
    )?;
    let samples = &recording.samples;
    if samples.len() < MIN_SAMPLES {
        anyhow::bail!(Error::input(
            &args.mag,
            format!(
                "only {} magnetometer sample(s) lie within the time span of {}; \
                 map building needs at least {MIN_SAMPLES}",
                samples.len(),
                args.poses.display()
            ),
        ));
    }
    ui.info(format!(
        "mapping recording: {} samples, {:.1} m of path (read in {:.2} s)",
        samples.len(),
        recording.path_length(),
        start.elapsed().as_secs_f64()
    ));
    if args.method.method == super::map_kernel::Method::Kernel {
        return super::map_kernel::build(&args.method, args.lambda, samples, &args.out, ui, start);
    }
    if args.fit.fit {
        let options = FitOptions {
            max_samples: args.fit.fit_samples,
            max_tiles: args.fit.fit_tiles,
            ..FitOptions::default()
        };
        let report = fit_hyper(samples, &params, &options)?;
        let h = report.hyper;
        ui.info(format!(
            "fit ({} samples, {} tiles, {} evaluations): sigma2-se {:.4} l2 {:.4} sigma2-noise {:.4}; \
             log-likelihood {:.1} -> {:.1}",
            report.samples,
            report.tiles,
            report.evaluations,
            h.sigma2_se,
            h.l2,
            h.sigma2_noise,
            report.initial_log_likelihood,
            report.log_likelihood
        ));
        if report.l2_at_bound() {
            ui.info(format!(
                "warning: the fitted l2 sits at the bound of its range [{:.3}, {:.3}] m²; \
                 at the lower bound, more --basis functions (or a smaller --domain) would \
                 let it go shorter",
                report.l2_range.0, report.l2_range.1
            ));
        }
        params.hyper = h;
    }
    let t_build = Instant::now();
    let bar = Bar(ui.progress(0, "map build"));
    let built = build_map(samples, &params, &bar)?;
    bar.0.finish_and_clear();
    let build_s = t_build.elapsed().as_secs_f64();
    if built.map.is_empty() {
        anyhow::bail!(Error::param(
            "max_std",
            format!(
                "{} µT keeps no lattice node ({} nodes predicted); raise it",
                params.max_std, built.predicted
            ),
        ));
    }
    if let Some(i) = built
        .map
        .fields
        .iter()
        .position(|f| !f.iter().all(|v| v.is_finite()))
    {
        // Never write a NaN into a map: later commands would read it as
        // valid and every search would come back empty.
        anyhow::bail!(Error::Internal(format!(
            "the GP predicted a non-finite field at node {i} ({:?}); nothing written",
            built.map.positions[i]
        )));
    }
    map_csv::write_map(&args.out, &built.map)?;
    ui.info(format!(
        "{} tiles solved; kept {} of {} nodes (std < {} µT); GP {:.2} s, total {:.2} s; wrote {}",
        built.tiles,
        built.map.len(),
        built.predicted,
        params.max_std,
        build_s,
        start.elapsed().as_secs_f64(),
        args.out.display()
    ));
    Ok(())
}
