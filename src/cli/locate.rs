//! `maght locate`: every window of one recording against one map.

use super::common::{
    DEFAULT_MAG_BIAS, Method, ParamArgs, PfArgs, Ui, correct_mag, parse_mag_bias, parse_quaternion,
    set_jobs,
};
use anyhow::Result;
use clap::Args;
use maght::io::{mag_csv, map_csv, results, tum};
use maght::mag_bias::MagBias;
use maght::pf::ParticleFilter;
use maght::recording::Recording;
use maght::trajectory::StampedPose;
use maght::{Backend, Localizer, WindowResult};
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
    #[arg(long, required_unless_present = "bag")]
    pub odometry: Option<PathBuf>,
    /// Magnetometer CSV (t,mx,my,mz in the body frame).
    #[arg(long, required_unless_present = "bag")]
    pub mag: Option<PathBuf>,
    /// A ROS 2 bag instead of --odometry and --mag: an MCAP file or a
    /// rosbag2 folder (see the README's ROS 2 section).
    #[arg(long, conflicts_with_all = ["odometry", "mag"])]
    pub bag: Option<PathBuf>,
    #[command(flatten)]
    pub bag_topics: super::bag::BagArgs,
    /// Results CSV to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write found windows as TUM poses in w for evo: the body at the
    /// odometry pose nearest to the window's first sample (maght) or to its
    /// last (pf, where the filter makes its estimate), at that pose's
    /// timestamp.
    #[arg(long)]
    pub tum_out: Option<PathBuf>,
    /// Also write a ROS 2 bag (MCAP) for Foxglove or RViz: the found poses
    /// (geometry_msgs/msg/PoseStamped on /maght/pose, as --tum-out), each
    /// found window's path (nav_msgs/msg/Path on /maght/path) and the map
    /// (sensor_msgs/msg/PointCloud2 on /maght/map), in frame `map`.
    #[arg(long)]
    pub mcap_out: Option<PathBuf>,
    /// Which method localizes the windows.
    #[arg(long, value_enum, default_value_t = Method::Maght)]
    pub method: Method,
    /// Which implementation runs the localizer (maght only): cpu; gpu (fails
    /// when no GPU adapter can be used); auto (a hardware GPU when there is
    /// one, else the CPU, saying which on stderr). Results are the same on
    /// all three.
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    pub backend: Backend,
    /// Fixed body-from-magnetometer rotation as qx,qy,qz,qw [default: identity].
    #[arg(long, value_parser = parse_quaternion)]
    pub body_from_mag: Option<UnitQuaternion<f64>>,
    /// Magnetometer offset: auto (estimated from the recording itself, then
    /// fitted against the map; a recording that does not determine it is
    /// used as is, with a warning); auto-map-free (the first step only);
    /// none; bx,by,bz (µT, subtracted, in the frame of the samples: the body
    /// frame unless --body-from-mag); or the path of a BIAS.json from `maght
    /// mag-calibrate`. See the README's `--mag-bias` section.
    #[arg(long, default_value = DEFAULT_MAG_BIAS, value_parser = parse_mag_bias)]
    pub mag_bias: MagBias,
    /// Worker threads for the CPU path (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    #[command(flatten)]
    pub params: ParamArgs,
    #[command(flatten)]
    pub pf: PfArgs,
}

/// Runs `maght locate`.
pub fn run(args: LocateArgs, ui: &Ui) -> Result<()> {
    set_jobs(args.jobs)?;
    super::outputs::check(
        &[
            ("map", Some(&args.map)),
            ("odometry", args.odometry.as_deref()),
            ("mag", args.mag.as_deref()),
            ("bag", args.bag.as_deref()),
            ("confidence-model", args.params.confidence_model.as_deref()),
            ("mag-bias", args.mag_bias.source_file()),
        ],
        &[
            ("out", Some(&args.out)),
            ("tum-out", args.tum_out.as_deref()),
            ("mcap-out", args.mcap_out.as_deref()),
        ],
    )?;
    // Bad flags fail before any file is read.
    args.params.params()?;
    if args.method == Method::Pf {
        args.pf.params()?;
    }
    let start = Instant::now();
    let map = map_csv::read_map(&args.map)?;
    let params = args.params.params_for_map(&map, ui)?;
    let t_input = Instant::now();
    let input = read_input(&args, ui)?;
    let t_read = t_input.elapsed().as_secs_f64();
    let (odometry, odometry_path, mag_path) = (input.odometry, input.odometry_path, input.mag_path);
    let body_from_mag = input.body_from_mag;
    // Built before the offset correction: `auto`'s map step localizes on it,
    // and the field models it fits there serve the run's own windows. The
    // particle filter needs it for that step only.
    let localizer = (args.method == Method::Maght || args.mag_bias == MagBias::Auto)
        .then(|| Localizer::new(&map, &params))
        .transpose()?;
    let t_bias = Instant::now();
    let (mag, _) = correct_mag(
        &args.mag_bias,
        localizer.as_ref(),
        &odometry,
        &input.mag,
        &body_from_mag,
        &mag_path,
        ui,
    )?;
    // The offset estimate is its own line item: under the default `auto`
    // it is most of the command's time at 100 Hz (BENCHMARKS.md 4.2).
    let bias = match args.mag_bias {
        MagBias::Auto | MagBias::AutoMapFree => format!(
            "magnetometer offset {:.3} s, ",
            t_bias.elapsed().as_secs_f64()
        ),
        _ => String::new(),
    };
    let recording = Recording::from_files(
        &odometry,
        &odometry_path,
        &mag,
        &mag_path,
        &body_from_mag,
        params.lambda,
    )?;
    let n = recording.require_windows(&params.windows())?;
    if args.method == Method::Pf {
        return run_pf(&args, ui, &map, &odometry, &recording, &params, start);
    }
    let localizer = match localizer {
        Some(l) => l,
        // Not reached (MagHT builds it above); keeps this function total.
        None => Localizer::new(&map, &params)?,
    };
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
    let t_locate = Instant::now();
    let bar = ui.progress(n as u64, "locate");
    let mut out = Vec::with_capacity(n);
    // Chunks keep the progress bar moving; the GPU backend chunks further
    // by its device limits.
    backend.localizer.locate_recording_chunked(
        &recording,
        maght::localizer::CHUNK_WINDOWS,
        &mut |decided| {
            bar.inc(decided.len() as u64);
            out.extend(decided);
            Ok(())
        },
    )?;
    bar.finish_and_clear();
    let locate_s = t_locate.elapsed().as_secs_f64();
    write_outputs(&args, &out, &map, &odometry, || {
        results::found_poses_in_map(&out, &odometry)
    })?;
    let found = out.iter().filter(|r| r.pose.is_some()).count();
    ui.info(format!(
        "found {found} of {n} windows; reading the recording {t_read:.3} s, {bias}\
         localization {:.3} s ({:.0} windows/s), total {:.3} s; wrote {}",
        locate_s,
        n as f64 / locate_s.max(1e-9),
        start.elapsed().as_secs_f64(),
        args.out.display()
    ));
    Ok(())
}

/// `maght locate --method pf`: the particle filter on every window, with
/// the same windows and outputs as MagHT.
fn run_pf(
    args: &LocateArgs,
    ui: &Ui,
    map: &maght::MagneticMap,
    odometry: &maght::trajectory::Trajectory,
    recording: &Recording,
    params: &maght::Params,
    start: Instant,
) -> Result<()> {
    let pf_params = args.pf.params()?;
    let n = recording.window_count(&params.windows());
    let filter = ParticleFilter::new(map, params, pf_params)?;
    ui.info(format!(
        "map: {} nodes ({:.0} m² at walking height {:.2} m); recording: {} samples, {:.1} m of \
         path, {n} windows; particle filter: {} particles, {:?} likelihood, seed {}",
        map.len(),
        filter.prior_area(),
        filter.height(),
        recording.samples.len(),
        recording.path_length(),
        pf_params.particles,
        pf_params.likelihood,
        pf_params.seed,
    ));
    let t_locate = Instant::now();
    let bar = ui.progress(n as u64, "pf");
    // Chunks keep the progress bar moving; each window's random stream
    // depends on its index only, so chunking changes nothing.
    let mut windows = Vec::with_capacity(n);
    for first in (0..n).step_by(64) {
        let last = (first + 64).min(n);
        windows.extend(filter.locate_range(recording, first..last));
        bar.inc((last - first) as u64);
    }
    bar.finish_and_clear();
    let locate_s = t_locate.elapsed().as_secs_f64();
    let out: Vec<WindowResult> = windows.iter().map(|w| w.result).collect();
    write_outputs(args, &out, map, odometry, || poses_at_end(&out, odometry))?;
    let found = out.iter().filter(|r| r.pose.is_some()).count();
    let per_window_ms =
        windows.iter().map(|w| w.elapsed.as_secs_f64()).sum::<f64>() * 1e3 / n.max(1) as f64;
    let map_calls = windows.iter().map(|w| w.map_calls).sum::<usize>() as f64 / n.max(1) as f64;
    ui.info(format!(
        "found {found} of {n} windows; {per_window_ms:.3} ms/window on one thread \
         ({map_calls:.0} map calls/window); localization {locate_s:.3} s on {} threads, \
         total {:.3} s; wrote {}",
        rayon::current_num_threads(),
        start.elapsed().as_secs_f64(),
        args.out.display()
    ));
    Ok(())
}

/// One recording's inputs, from files or a bag, with the paths that
/// errors about them name.
struct Input {
    odometry: maght::trajectory::Trajectory,
    odometry_path: PathBuf,
    mag: Vec<maght::recording::MagSample>,
    mag_path: PathBuf,
    body_from_mag: UnitQuaternion<f64>,
}

fn read_input(args: &LocateArgs, ui: &Ui) -> Result<Input> {
    if let Some(bag) = &args.bag {
        let input = super::bag::read(bag, &args.bag_topics, args.body_from_mag, ui)?;
        return Ok(Input {
            odometry: input.odometry,
            odometry_path: bag.clone(),
            mag: input.mag,
            mag_path: bag.clone(),
            body_from_mag: input.body_from_mag,
        });
    }
    // clap requires both when there is no --bag.
    let (Some(odometry_path), Some(mag_path)) = (&args.odometry, &args.mag) else {
        anyhow::bail!("give --odometry and --mag, or --bag");
    };
    Ok(Input {
        odometry: tum::read_tum(odometry_path)?,
        odometry_path: odometry_path.clone(),
        mag: mag_csv::read_mag(mag_path)?,
        mag_path: mag_path.clone(),
        body_from_mag: args.body_from_mag.unwrap_or_else(UnitQuaternion::identity),
    })
}

/// Writes the results and, with `--tum-out` and `--mcap-out`, the poses
/// and the results bag: all or none.
fn write_outputs(
    args: &LocateArgs,
    out: &[WindowResult],
    map: &maght::MagneticMap,
    odometry: &maght::trajectory::Trajectory,
    poses: impl FnOnce() -> Vec<StampedPose>,
) -> Result<()> {
    let mut staged = super::outputs::Staged::new();
    super::outputs::text(&mut staged, &args.out, |w| {
        results::write_results_to(w, out)
    })?;
    let poses = (args.tum_out.is_some() || args.mcap_out.is_some()).then(poses);
    if let (Some(path), Some(poses)) = (&args.tum_out, &poses) {
        super::outputs::text(&mut staged, path, |w| tum::write_tum_to(w, poses))?;
    }
    if let (Some(path), Some(poses)) = (&args.mcap_out, &poses) {
        let bytes = maght::io::bag::write::results_bag_bytes(
            path,
            &maght::io::bag::ResultsBag {
                map,
                runs: vec![maght::io::bag::RunResults {
                    name: None,
                    rows: out.iter().map(results::ResultRow::from).collect(),
                    odometry,
                    poses: poses.clone(),
                }],
            },
        )?;
        super::outputs::text(&mut staged, path, |w| w.write_all(&bytes))?;
    }
    staged.commit()?;
    Ok(())
}

/// The body poses in `w` at each found window's last sample, where the
/// filter's estimate is made: `T_wa` applied to the recorded odometry pose
/// nearest to `t_end`, at its timestamp (as [`results::found_poses_in_map`]).
fn poses_at_end(
    results: &[WindowResult],
    odometry: &maght::trajectory::Trajectory,
) -> Vec<StampedPose> {
    results
        .iter()
        .filter_map(|r| {
            let map_from_odom = r.pose?;
            let body = odometry.nearest(r.t_end)?;
            Some(StampedPose {
                t: body.t,
                position: map_from_odom.apply(body.position),
                rotation: map_from_odom.rotation() * body.rotation,
            })
        })
        .collect()
}
