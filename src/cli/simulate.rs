//! `maght simulate`: a simulated building, its map, a survey and a query
//! recording with ground truth.

use super::common::{Ui, set_jobs};
use anyhow::Result;
use clap::Args;
use maght::sim::odometry::DriftParams;
use maght::sim::scene::{Mode, SceneKind};
use maght::sim::{SensorParams, SimOptions, simulate};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `maght simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// The building.
    #[arg(long, value_enum)]
    pub scene: SceneKind,
    /// Seed of every random choice (same seed and options: same files).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// What the query meets: the mapped field, an unmapped area, or a field
    /// changed after mapping.
    #[arg(long, value_enum, default_value_t = Mode::Normal)]
    pub mode: Mode,
    /// Query duration (s) [default: corridor 900, atrium 210, offices 420].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Magnetometer rate (Hz).
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Odometry and ground-truth pose rate (Hz).
    #[arg(long, default_value_t = 30.0)]
    pub odometry_rate: f64,
    /// Map lattice step λ (m).
    #[arg(long, default_value_t = 0.5)]
    pub lambda: f64,
    /// Skip the survey walk (mapping/gt.tum, mapping/mag.csv).
    #[arg(long)]
    pub no_mapping: bool,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    #[command(flatten)]
    pub noise: NoiseArgs,
}

/// Noise and drift flags.
#[derive(Args, Debug)]
#[command(next_help_heading = "Noise and drift")]
pub struct NoiseArgs {
    /// Smooth map error, σ per axis (µT).
    #[arg(long, default_value_t = 0.5)]
    pub map_noise: f64,
    /// White map error, σ per axis (µT).
    #[arg(long, default_value_t = 0.3)]
    pub map_white_noise: f64,
    /// Map registration error, σ per axis (m).
    #[arg(long, default_value_t = 0.08)]
    pub map_position_error: f64,
    /// Magnetometer white noise, σ per axis (µT).
    #[arg(long, default_value_t = SensorParams::default().noise)]
    pub sensor_noise: f64,
    /// Magnetometer constant bias, σ per axis (µT).
    #[arg(long, default_value_t = SensorParams::default().bias)]
    pub sensor_bias: f64,
    /// Magnetometer residual soft-iron error, σ of the matrix entries (fraction).
    #[arg(long, default_value_t = SensorParams::default().soft_iron)]
    pub soft_iron: f64,
    /// Odometry scale error (fraction, e.g. 0.005) [default: random ±0.3–0.8 %].
    #[arg(long, allow_negative_numbers = true)]
    pub scale_error: Option<f64>,
    /// Odometry yaw drift (°/min) [default: random ±0.8–1.6].
    #[arg(long, allow_negative_numbers = true)]
    pub yaw_drift: Option<f64>,
    /// Odometry yaw random walk (°/√s).
    #[arg(long, default_value_t = DriftParams::default().yaw_random_walk_deg)]
    pub yaw_random_walk: f64,
    /// Odometry position jitter (m).
    #[arg(long, default_value_t = DriftParams::default().position_noise)]
    pub position_noise: f64,
    /// Perfect odometry: no drift and no jitter (overrides the drift flags).
    #[arg(long)]
    pub no_drift: bool,
}

/// Runs `maght simulate`.
pub fn run(args: SimulateArgs, ui: &Ui) -> Result<()> {
    set_jobs(args.jobs)?;
    let n = &args.noise;
    let drift = if n.no_drift {
        DriftParams::none()
    } else {
        DriftParams {
            scale_error: n.scale_error,
            yaw_rate_deg_per_min: n.yaw_drift,
            yaw_random_walk_deg: n.yaw_random_walk,
            position_noise: n.position_noise,
            ..DriftParams::default()
        }
    };
    let options = SimOptions {
        mode: args.mode,
        duration: args.duration,
        rate: args.rate,
        odometry_rate: args.odometry_rate,
        lambda: args.lambda,
        map_noise_smooth: n.map_noise,
        map_noise_white: n.map_white_noise,
        map_position_error: n.map_position_error,
        sensor: SensorParams {
            noise: n.sensor_noise,
            bias: n.sensor_bias,
            soft_iron: n.soft_iron,
            ..SensorParams::default()
        },
        drift,
        mapping: !args.no_mapping,
        ..SimOptions::new(args.scene, args.seed)
    };
    // The simulator's option names, where the flags differ.
    const FLAGS: &[(&str, &str)] = &[
        ("map_noise_smooth", "map-noise"),
        ("map_noise_white", "map-white-noise"),
        ("sensor.noise", "sensor-noise"),
        ("sensor.bias", "sensor-bias"),
        ("sensor.soft_iron", "soft-iron"),
        ("drift.scale_error", "scale-error"),
        ("drift.yaw_rate_deg_per_min", "yaw-drift"),
        ("drift.yaw_random_walk_deg", "yaw-random-walk"),
        ("drift.position_noise", "position-noise"),
    ];
    options
        .validate()
        .map_err(|e| super::common::flags(e, FLAGS))?;
    let start = Instant::now();
    let sim = simulate(&options)?;
    let sim_s = start.elapsed().as_secs_f64();
    sim.write(&args.out)?;
    let m = &sim.metadata;
    ui.info(format!(
        "{} (seed {}, {:?}): map {} nodes; query {:.0} s, {:.0} m, {} samples; survey {:.0} m, {} samples",
        m.scene,
        m.seed,
        m.mode,
        m.map.nodes,
        m.query.duration,
        m.query.path_length,
        m.query.samples,
        m.mapping.path_length,
        m.mapping.samples,
    ));
    ui.info(format!(
        "field anomaly at map nodes: median {:.1} µT, p90 {:.1} µT; odometry RPE over 12 m: {:.3} m, {:.2}°",
        m.field.anomaly_median,
        m.field.anomaly_p90,
        m.drift.rpe_12m.translation_median,
        m.drift.rpe_12m.rotation_median_deg,
    ));
    ui.info(format!(
        "simulated in {:.2} s, written in {:.2} s to {}",
        sim_s,
        start.elapsed().as_secs_f64() - sim_s,
        args.out.display()
    ));
    Ok(())
}
