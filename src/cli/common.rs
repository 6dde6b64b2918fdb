//! Pieces shared by the subcommands: parameter flags, input loading,
//! progress bars.

use anyhow::Result;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use maght::Params;
use maght::pf::{Likelihood, PfParams};
use nalgebra::{Quaternion, UnitQuaternion};
use std::path::Path;

/// How chatty the command line is.
pub struct Ui {
    /// Print nothing but errors.
    pub quiet: bool,
}

impl Ui {
    /// Prints a status line on stderr unless quiet.
    pub fn info(&self, msg: impl AsRef<str>) {
        if !self.quiet {
            eprintln!("{}", msg.as_ref());
        }
    }

    /// A progress bar on stderr, hidden when quiet or not a terminal.
    pub fn progress(&self, len: u64, what: &str) -> ProgressBar {
        if self.quiet {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::new(len);
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} ({per_sec}, eta {eta})")
                .expect("static template")
                .progress_chars("=> "),
        );
        bar.set_message(what.to_string());
        bar
    }
}

/// The algorithm's parameters as flags, with the paper's defaults.
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "Algorithm parameters (paper defaults)")]
pub struct ParamArgs {
    /// Map lattice step and input down-sampling step λ (m) [default: the
    /// map's (its metadata line, or detected from its nodes), else 0.5].
    #[arg(long)]
    pub lambda: Option<f64>,
    /// r, metres per radian of yaw in the vote distance [default: 10 λ,
    /// the paper's 5 at λ = 0.5].
    #[arg(long)]
    pub yaw_scale: Option<f64>,
    /// DBSCAN radius in the vote space [default: = lambda].
    #[arg(long)]
    pub eps: Option<f64>,
    /// DBSCAN minimum points (the point itself included).
    #[arg(long, default_value_t = Params::default().min_pts)]
    pub min_pts: usize,
    /// Adaptive matching radius factor α.
    #[arg(long, default_value_t = Params::default().alpha)]
    pub alpha: f64,
    /// Largest matching radius in feature space δmax (µT).
    #[arg(long, default_value_t = Params::default().delta_max)]
    pub delta_max: f64,
    /// Window length along the travelled path (m).
    #[arg(long, default_value_t = Params::default().length)]
    pub length: f64,
    /// Path length between window starts (m).
    #[arg(long, default_value_t = Params::default().stride)]
    pub stride: f64,
    /// Refinement of the cluster estimate on the field residuals (off: the
    /// paper's plain centroid).
    #[arg(long, value_enum, default_value_t = Switch::On)]
    pub refine: Switch,
    /// Huber threshold of the refinement's robust loss (µT).
    #[arg(long, default_value_t = Params::default().huber)]
    pub huber: f64,
    /// Report `none` for windows whose probability of being correct is below
    /// this (0: keep every cluster, as the paper does).
    #[arg(long, default_value_t = Params::default().min_confidence)]
    pub min_confidence: f64,
    /// A confidence model (JSON from `maght calibrate`) [default: built in].
    #[arg(long)]
    pub confidence_model: Option<std::path::PathBuf>,
}

/// Which method localizes the windows.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// The Magnetic Hough Transform.
    Maght,
    /// The particle-filter baseline (Solin et al. 2016, paper section IV-C).
    Pf,
}

/// The particle filter's flags (used with `--method pf`).
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "Particle filter (--method pf)")]
pub struct PfArgs {
    /// Number of particles (paper: 1600 or 6400).
    #[arg(long, default_value_t = PfParams::default().particles)]
    pub particles: usize,
    /// Seed of the filter's random streams (window k uses stream k).
    #[arg(long, default_value_t = PfParams::default().seed)]
    pub seed: u64,
    /// What the likelihood compares: the 3-D field rotated by the particle's
    /// yaw, or the yaw-invariant features (|m_xy|, m_z).
    #[arg(long, value_enum, default_value_t = PfParams::default().likelihood)]
    pub pf_likelihood: Likelihood,
    /// Measurement noise σ per field component (µT).
    #[arg(long, default_value_t = PfParams::default().sigma)]
    pub pf_sigma: f64,
    /// Likelihood floor, as a residual in units of σ (outside the map too).
    #[arg(long, default_value_t = PfParams::default().floor)]
    pub pf_floor: f64,
    /// Path length between measurement updates (m; rounded to λ steps).
    #[arg(long, default_value_t = PfParams::default().update_step)]
    pub pf_step: f64,
    /// Position process noise (m per √m travelled).
    #[arg(long, default_value_t = PfParams::default().pos_noise)]
    pub pf_pos_noise: f64,
    /// Yaw process noise (rad per √m travelled).
    #[arg(long, default_value_t = PfParams::default().yaw_noise)]
    pub pf_yaw_noise: f64,
    /// Walking height in the map frame (m) [default: the middle of the map's
    /// largest storey].
    #[arg(long)]
    pub pf_height: Option<f64>,
}

/// The particle filter's parameter names and their flags.
const PF_FLAGS: &[(&str, &str)] = &[
    ("sigma", "pf-sigma"),
    ("floor", "pf-floor"),
    ("update_step", "pf-step"),
    ("pos_noise", "pf-pos-noise"),
    ("yaw_noise", "pf-yaw-noise"),
    ("height", "pf-height"),
    ("resample_ess", "pf-ess"),
    ("converge_std", "pf-converge-std"),
];

impl PfArgs {
    /// The validated filter parameters.
    pub fn params(&self) -> Result<PfParams> {
        let p = PfParams {
            particles: self.particles,
            seed: self.seed,
            likelihood: self.pf_likelihood,
            sigma: self.pf_sigma,
            floor: self.pf_floor,
            update_step: self.pf_step,
            pos_noise: self.pf_pos_noise,
            yaw_noise: self.pf_yaw_noise,
            height: self.pf_height,
            ..PfParams::default()
        };
        p.validate().map_err(|e| flags(e, PF_FLAGS))?;
        Ok(p)
    }
}

/// An on/off flag value.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Switch {
    /// Enabled.
    On,
    /// Disabled.
    Off,
}

impl ParamArgs {
    /// The validated parameters for localizing in `map`: λ is the map's
    /// lattice step (an explicit `--lambda` that contradicts it is an
    /// error); what was chosen is said on stderr.
    pub fn params_for_map(&self, map: &maght::MagneticMap, ui: &Ui) -> Result<Params> {
        let (lambda, why) =
            maght::map::lattice::resolve_step(map, self.lambda, Params::default().lambda)?;
        ui.info(why);
        self.with_lambda(lambda)
    }

    /// The validated parameters where no map fixes λ (simulated buildings,
    /// benchmarks): `--lambda`, or the paper's 0.5.
    pub fn params(&self) -> Result<Params> {
        self.with_lambda(self.lambda.unwrap_or(Params::default().lambda))
    }

    fn with_lambda(&self, lambda: f64) -> Result<Params> {
        let p = Params {
            lambda,
            yaw_scale: self
                .yaw_scale
                .unwrap_or(maght::params::YAW_SCALE_PER_LAMBDA * lambda),
            eps: self.eps,
            min_pts: self.min_pts,
            alpha: self.alpha,
            delta_max: self.delta_max,
            length: self.length,
            stride: self.stride,
            refine: self.refine == Switch::On,
            huber: self.huber,
            min_confidence: self.min_confidence,
            confidence_model: match &self.confidence_model {
                None => maght::confidence::ConfidenceModel::default(),
                Some(path) => {
                    let text =
                        std::fs::read_to_string(path).map_err(|e| maght::Error::io(path, e))?;
                    serde_json::from_str(&text).map_err(|e| {
                        maght::Error::parse(
                            path,
                            e.line() as u64,
                            format!("not a confidence model: {e}"),
                        )
                    })?
                }
            },
        };
        p.validate()?;
        Ok(p)
    }
}

/// Parses `qx,qy,qz,qw` into a rotation.
pub fn parse_quaternion(text: &str) -> Result<UnitQuaternion<f64>, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("'{text}' is not four comma-separated numbers qx,qy,qz,qw"))?;
    if v.len() != 4 || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("'{text}' is not four finite numbers qx,qy,qz,qw"));
    }
    let q = Quaternion::new(v[3], v[0], v[1], v[2]);
    if q.norm() < 1e-6 {
        return Err("the rotation quaternion is zero".into());
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// The most worker threads `--jobs` may ask for: four per core, and at
/// least 256 (more only wait on each other, and spawning tens of thousands
/// takes the system's limits and minutes).
pub fn max_jobs() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (4 * cores).max(256)
}

/// Sets the number of worker threads for rayon (0: all cores); a number
/// beyond [`max_jobs`], or one the system cannot spawn, is an error of the
/// flag `--jobs`.
pub fn set_jobs(jobs: usize) -> Result<()> {
    let max = max_jobs();
    if jobs > max {
        anyhow::bail!(maght::Error::param(
            "jobs",
            format!("must be at most {max} (4 threads per core, at least 256), got {jobs}"),
        ));
    }
    if jobs > 0 {
        match rayon::ThreadPoolBuilder::new()
            .num_threads(jobs)
            .build_global()
        {
            Ok(()) => {}
            // A pool that already exists (tests calling twice) is kept;
            // a pool that cannot start is the flag's fault.
            Err(e) if e.to_string().contains("already been initialized") => {}
            Err(e) => anyhow::bail!(maght::Error::param(
                "jobs",
                format!("{jobs} worker threads cannot be started: {e}"),
            )),
        }
    }
    Ok(())
}

/// The localizer backend for `kind` (see [`maght::backend::open`]), with
/// its notice printed.
pub fn open_backend<'a>(
    kind: maght::Backend,
    localizer: &'a maght::Localizer,
    ui: &Ui,
) -> Result<maght::backend::OpenedBackend<'a>> {
    let backend = maght::backend::open(kind, localizer)?;
    if let Some(notice) = &backend.notice {
        ui.info(notice);
    }
    Ok(backend)
}

/// Writes a JSON value to a file, atomically.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    Ok(maght::io::write_json(path, value)?)
}

/// Renames the parameter of an [`maght::Error::Param`] to its flag where
/// the flag is not the parameter's name (`table`: parameter, flag);
/// [`describe`] turns the other names into flags by the usual rule.
pub fn flags(e: maght::Error, table: &[(&str, &str)]) -> maght::Error {
    match e {
        maght::Error::Param { field, reason } => {
            let flag = table
                .iter()
                .find(|(name, _)| *name == field)
                .map_or(field, |(_, flag)| format!("--{flag}"));
            maght::Error::Param {
                field: flag,
                reason,
            }
        }
        other => other,
    }
}

/// The flag of a library parameter name: `--` and the name with `_` and `.`
/// turned into `-` (`yaw_scale` → `--yaw-scale`); names already given as a
/// flag by [`flags`] are kept.
fn flag_of(field: &str) -> String {
    if field.starts_with("--") {
        field.to_string()
    } else {
        format!("--{}", field.replace(['_', '.'], "-"))
    }
}

/// The message of an error and of what caused it, as `maght` prints it:
/// like anyhow's `{:#}`, with the library's parameter names shown as flags,
/// and without repeating a cause that the message before it already ends
/// with (`file: Is a directory (os error 21)`, not twice).
pub fn describe(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let text = match cause.downcast_ref::<maght::Error>() {
            Some(maght::Error::Param { field, reason }) => {
                format!("invalid parameter: {} {reason}", flag_of(field))
            }
            _ => cause.to_string(),
        };
        if parts.last().is_some_and(|prev| prev.ends_with(&text)) {
            continue;
        }
        parts.push(text);
    }
    parts.join(": ")
}

/// Parses `--mag-bias`: `none`, `auto`, `bx,by,bz` (µT) or the path of a
/// BIAS.json written by `maght mag-calibrate`.
pub fn parse_mag_bias(text: &str) -> Result<maght::mag_bias::MagBias, String> {
    maght::io::bias::parse_mag_bias(text, Path::new(""))
}

/// The default of `--mag-bias` (see the README's `--mag-bias` section for
/// the measurements behind it).
pub const DEFAULT_MAG_BIAS: &str = "auto";

/// Applies `spec` to one recording's magnetometer samples and says what was
/// done on stderr; `auto`'s map step runs on `localizer`, which only `auto`
/// needs (without one, `auto` stops at the map-free estimate).
pub fn correct_mag(
    spec: &maght::mag_bias::MagBias,
    localizer: Option<&maght::Localizer>,
    odometry: &maght::trajectory::Trajectory,
    mag: &[maght::recording::MagSample],
    body_from_mag: &UnitQuaternion<f64>,
    mag_path: &Path,
    ui: &Ui,
) -> Result<(
    Vec<maght::recording::MagSample>,
    maght::mag_bias::BiasReport,
)> {
    let options = maght::mag_bias::BiasOptions {
        soft_iron: true,
        ..Default::default()
    };
    let resolved = match localizer {
        Some(localizer) => maght::bias_refine::resolve_with_map(
            spec,
            localizer,
            odometry,
            mag,
            body_from_mag,
            mag_path,
            &options,
        ),
        None => maght::mag_bias::resolve(spec, odometry, mag, body_from_mag, &options),
    };
    let (mag, report) = resolved.map_err(|e| match e {
        maght::Error::Param { field, reason } if field == "mag" => {
            maght::Error::input(mag_path, reason)
        }
        other => other,
    })?;
    ui.info(format!("{}: {}", mag_path.display(), report.describe()));
    Ok((mag, report))
}
