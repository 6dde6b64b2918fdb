//! `maght map build`: a magnetic map from a mapping recording (body poses in
//! `w` and body-frame magnetometer samples), by the reduced-rank GP of
//! `maght::map::gp` on tiles, sampled on the BCO lattice.

use super::common::{Ui, parse_quaternion, set_jobs};
use anyhow::Result;
use clap::{Args, Subcommand};
use indicatif::ProgressBar;
use maght::io::{mag_csv, map_csv, tum};
use maght::map::build::{BuildParams, Progress, build_map};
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
    /// every predicted node [default: the prior std of the field's
    /// variation, σ_SE / l].
    #[arg(long)]
    pub max_std: Option<f64>,
    /// Predict only nodes within this horizontal distance of a survey sample
    /// (m) [default: GP the larger of 1.5 λ and 3 l; kernel 1.5 × bandwidth].
    #[arg(long)]
    pub max_distance: Option<f64>,
    /// ... and within this vertical distance of that sample (m): a survey at
    /// one height maps a band around it, not the space above [default: λ/2].
    #[arg(long)]
    pub height_band: Option<f64>,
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
#[command(next_help_heading = "GP model (fitted unless given)")]
pub struct GpArgs {
    /// σ²_lin: prior variance of the constant field, per component (µT²)
    /// [default: 650, the paper's; never fitted].
    #[arg(long)]
    pub sigma2_lin: Option<f64>,
    /// σ²_SE: magnitude of the squared-exponential potential kernel (µT²·m²)
    /// [default: fitted; paper 200].
    #[arg(long = "sigma2-se")]
    pub sigma2_se: Option<f64>,
    /// σ²_noise: magnetometer noise variance, per component (µT²)
    /// [default: fitted; paper 2].
    #[arg(long)]
    pub sigma2_noise: Option<f64>,
    /// l²_SE: squared length scale of the SE kernel (m²) [default: fitted;
    /// paper 1.69].
    #[arg(long)]
    pub l2: Option<f64>,
    /// Basis functions per domain (tile) [default: enough for the length
    /// scale, frequencies up to 3.5 / l, at least 300 and at most 2000].
    #[arg(long)]
    pub basis: Option<usize>,
    /// Core size of a domain (tile) as x,y,z (m); tiles are aligned to the
    /// origin of w [default: 2 l on each axis; paper 5,5,2].
    #[arg(long, value_parser = parse_triple)]
    pub domain: Option<Vector3<f64>>,
    /// Data reach of a tile beyond its core as x,y,z (m); tiles blend over
    /// this width [default: 0.8 l on each axis].
    #[arg(long, value_parser = parse_triple)]
    pub overlap: Option<Vector3<f64>>,
    /// Margin from a tile's data to its Dirichlet boundary (m) [default: 1.5 l].
    #[arg(long)]
    pub margin: Option<f64>,
}

impl GpArgs {
    /// Whether any of the fitted hyperparameters was given.
    fn any_given(&self) -> bool {
        self.sigma2_se.is_some() || self.sigma2_noise.is_some() || self.l2.is_some()
    }

    /// The given hyperparameters, the paper's for the others.
    fn hyper(&self) -> Hyper {
        let paper = Hyper::default();
        Hyper {
            sigma2_lin: self.sigma2_lin.unwrap_or(paper.sigma2_lin),
            sigma2_se: self.sigma2_se.unwrap_or(paper.sigma2_se),
            l2: self.l2.unwrap_or(paper.l2),
            sigma2_noise: self.sigma2_noise.unwrap_or(paper.sigma2_noise),
        }
    }
}

/// The hyperparameter fit.
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "Hyperparameter fit")]
pub struct FitArgs {
    /// Fit σ²_SE, l² and σ²_noise by marginal likelihood (L-BFGS with the
    /// analytic gradient, several starts) even though some are given. Without
    /// any of --sigma2-se, --l2, --sigma2-noise the fit runs anyway.
    #[arg(long, conflicts_with = "no_fit")]
    pub fit: bool,
    /// Do not fit: use the given hyperparameters and the paper's for the rest.
    #[arg(long)]
    pub no_fit: bool,
    /// Most samples used by the fit.
    #[arg(long, default_value_t = FitOptions::default().max_samples)]
    pub fit_samples: usize,
    /// Most patches (1.5 × 1.5 m) used by the fit, those with the most samples.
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

/// Shortest given length scale, in lattice steps.
const MIN_L_OVER_LAMBDA: f64 = 0.25;

fn build(args: BuildArgs, ui: &Ui) -> Result<()> {
    set_jobs(args.jobs)?;
    super::outputs::check(
        &[("poses", Some(&args.poses)), ("mag", Some(&args.mag))],
        &[("out", Some(&args.out))],
    )?;
    let start = Instant::now();
    let mut params = BuildParams {
        hyper: args.gp.hyper(),
        basis: args.gp.basis,
        core: args.gp.domain,
        overlap: args.gp.overlap,
        margin: args.gp.margin,
        lambda: args.lambda,
        max_distance: args.max_distance,
        height_band: args.height_band,
        max_std: args.max_std,
    };
    params
        .validate()
        .map_err(|e| super::common::flags(e, &[("core", "domain")]))?;
    // A given length scale far below the lattice step asks for tiles
    // smaller than a lattice cell, each a dense solve of up to
    // MAX_AUTO_BASIS functions (hours), for a map that cannot hold such a
    // field anyway. (A fitted l is bounded by the fit's own basis.)
    if let Some(l2) = args.gp.l2
        && l2.sqrt() < MIN_L_OVER_LAMBDA * args.lambda
    {
        return Err(maght::Error::param(
            "l2",
            format!(
                "{l2} gives a length scale of {:.4} m, below {MIN_L_OVER_LAMBDA} of the lattice \
                 step {} m: the lattice cannot hold a field that varies so fast",
                l2.sqrt(),
                args.lambda
            ),
        )
        .into());
    }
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
        return super::map_kernel::build(
            &args.method,
            args.lambda,
            args.max_distance,
            args.height_band,
            samples,
            &args.out,
            ui,
            start,
        );
    }
    let fit = args.fit.fit || !(args.fit.no_fit || args.gp.any_given());
    let mut fit_note = "none";
    if fit {
        let t_fit = Instant::now();
        let options = FitOptions {
            max_samples: args.fit.fit_samples,
            max_tiles: args.fit.fit_tiles,
            ..FitOptions::default()
        };
        let report = fit_hyper(samples, &params, &options)?;
        let h = report.hyper;
        ui.info(format!(
            "fit ({} samples, {} patches, {} evaluations, {:.2} s): sigma2-se {:.4} l2 {:.4} \
             sigma2-noise {:.4} (l {:.3} m, field variation {:.2} µT, noise {:.2} µT); \
             log-likelihood {:.1} -> {:.1}",
            report.samples,
            report.tiles,
            report.evaluations,
            t_fit.elapsed().as_secs_f64(),
            h.sigma2_se,
            h.l2,
            h.sigma2_noise,
            h.length_scale(),
            (h.sigma2_se / h.l2).sqrt(),
            h.sigma2_noise.sqrt(),
            report.initial_log_likelihood,
            report.log_likelihood
        ));
        if report.l2_at_bound() {
            ui.info(format!(
                "warning: the fitted l2 sits at a bound of its range [{:.3}, {:.3}] m²",
                report.l2_range.0, report.l2_range.1
            ));
        }
        params.hyper = h;
        fit_note = "lbfgs";
    }
    let t_build = Instant::now();
    let bar = Bar(ui.progress(0, "map build"));
    let mut built = build_map(samples, &params, &bar)?;
    bar.0.finish_and_clear();
    built.map.meta = built.map.meta.with("fit", fit_note);
    if built.basis_capped {
        ui.info(format!(
            "warning: l = {:.3} m asks for more than {} basis functions on a {:?} m tile; \
             held there (a smaller --domain would resolve it)",
            params.hyper.length_scale(),
            maght::map::build::MAX_AUTO_BASIS,
            params.core().as_slice()
        ));
    }
    let build_s = t_build.elapsed().as_secs_f64();
    if built.map.is_empty() {
        anyhow::bail!(Error::param(
            "max_std",
            format!(
                "{} µT keeps no lattice node ({} nodes predicted); raise it",
                params.max_std(),
                built.predicted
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
        "{} tiles solved ({} basis functions); kept {} of {} nodes within {:.3} m of the survey \
         and {:.3} m of its heights (std < {:.3} µT); GP {:.2} s, total {:.2} s; wrote {}",
        built.tiles,
        if built.basis.0 == built.basis.1 {
            built.basis.0.to_string()
        } else {
            format!("{}-{}", built.basis.0, built.basis.1)
        },
        built.map.len(),
        built.predicted,
        params.max_distance(),
        params.height_band(),
        params.max_std(),
        build_s,
        start.elapsed().as_secs_f64(),
        args.out.display()
    ));
    Ok(())
}
