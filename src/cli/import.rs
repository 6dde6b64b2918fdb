//! `maght import`: recordings of public data sets into the file contract.

use super::common::Ui;
use anyhow::Result;
use clap::{Args, Subcommand};
use maght::io::import::{ImportOptions, OffsetSource, convert_kok2024, write_imported};
use maght::io::kok2024::read_kok2024;
use maght::map::kernel::KernelParams;
use nalgebra::Vector3;
use std::path::PathBuf;

/// Arguments of `maght import`.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct ImportArgs {
    #[command(subcommand)]
    command: Option<ImportCommand>,
    /// A ROS 2 bag (MCAP file or rosbag2 folder) to write as odo.tum and
    /// mag.csv in --out.
    #[arg(long, requires = "out")]
    bag: Option<PathBuf>,
    /// Output folder of --bag.
    #[arg(long, requires = "bag")]
    out: Option<PathBuf>,
    #[command(flatten)]
    topics: super::bag::BagArgs,
    /// Fixed body-from-magnetometer rotation as qx,qy,qz,qw [default: the
    /// bag's /tf_static, else identity]; mag.csv is written in the body
    /// frame.
    #[arg(long, value_parser = super::common::parse_quaternion)]
    body_from_mag: Option<nalgebra::UnitQuaternion<f64>>,
}

#[derive(Subcommand, Debug)]
enum ImportCommand {
    /// A handheld walk of Kok & Solin (2024) (.mat): its first loop as the
    /// survey and map, the rest as a query in a random frame.
    #[command(allow_negative_numbers = true)]
    Kok2024(Kok2024Args),
}

/// Arguments of `maght import kok2024`.
#[derive(Args, Debug)]
pub struct Kok2024Args {
    /// The walk (MATLAB v5 .mat with t, m, quat, dPos).
    pub file: PathBuf,
    /// Output folder (mapping/gt.tum, mapping/mag.csv, map.csv, odo.tum,
    /// gt.tum, mag.csv, walk.json, ...).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the random frame of the query odometry.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Lattice step λ of the map (m).
    #[arg(long, default_value_t = 0.2)]
    pub lambda: f64,
    /// Kernel bandwidth of the map (m) [default: = lambda].
    #[arg(long)]
    pub bandwidth: Option<f64>,
    /// Largest horizontal distance from a map node to a survey sample (m)
    /// [default: 1.5 × bandwidth].
    #[arg(long)]
    pub max_distance: Option<f64>,
    /// Largest vertical distance from a map node to that sample (m)
    /// [default: lambda / 2].
    #[arg(long)]
    pub height_band: Option<f64>,
    /// Hard-iron offset added to the body-frame magnetometer, as x,y,z (µT)
    /// [default: the data set's reference value for eight, square and
    /// library; zero for any other walk].
    #[arg(long, value_parser = parse_offset)]
    pub offset: Option<Vector3<f64>>,
}

fn parse_offset(text: &str) -> Result<Vector3<f64>, String> {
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

/// Runs `maght import ...`.
pub fn run(args: ImportArgs, ui: &Ui) -> Result<()> {
    match (args.command, &args.bag, &args.out) {
        (Some(ImportCommand::Kok2024(args)), _, _) => kok2024(args, ui),
        (None, Some(bag), Some(out)) => import_bag(bag, out, &args.topics, args.body_from_mag, ui),
        _ => anyhow::bail!("give a subcommand (kok2024) or --bag BAG --out DIR"),
    }
}

/// `maght import --bag`: the bag's odometry and magnetometer as the
/// contract's `odo.tum` and `mag.csv` (the field turned into the body
/// frame), both or neither.
fn import_bag(
    bag: &std::path::Path,
    out: &std::path::Path,
    topics: &super::bag::BagArgs,
    body_from_mag: Option<nalgebra::UnitQuaternion<f64>>,
    ui: &Ui,
) -> Result<()> {
    // No folder is left behind when the import fails.
    super::outputs::in_new_folder(out, || {
        let odo_path = out.join("odo.tum");
        let mag_path = out.join("mag.csv");
        super::outputs::check(
            &[("bag", Some(bag))],
            &[("out", Some(&odo_path)), ("out", Some(&mag_path))],
        )?;
        let input = super::bag::read(bag, topics, body_from_mag, ui)?;
        let mag: Vec<maght::recording::MagSample> = input
            .mag
            .iter()
            .map(|m| maght::recording::MagSample {
                t: m.t,
                field: input.body_from_mag * m.field,
            })
            .collect();
        let mut staged = super::outputs::Staged::new();
        super::outputs::text(&mut staged, &odo_path, |w| {
            maght::io::tum::write_tum_to(w, &input.odometry.poses)
        })?;
        super::outputs::text(&mut staged, &mag_path, |w| {
            maght::io::mag_csv::write_mag_to(w, &mag)
        })?;
        staged.commit()?;
        ui.info(format!(
            "wrote {} ({} poses) and {} ({} samples)",
            odo_path.display(),
            input.odometry.poses.len(),
            mag_path.display(),
            mag.len()
        ));
        Ok(())
    })
}

fn kok2024(args: Kok2024Args, ui: &Ui) -> Result<()> {
    let options = ImportOptions {
        seed: args.seed,
        kernel: KernelParams {
            bandwidth: args.bandwidth,
            max_distance: args.max_distance,
            height_band: args.height_band,
            ..KernelParams::new(args.lambda)
        },
        offset: args.offset,
        ..ImportOptions::default()
    };
    options.kernel.validate()?;
    let walk = read_kok2024(&args.file)?;
    let imported = convert_kok2024(&walk, &options)?;
    if imported.offset_source == OffsetSource::None {
        ui.info(format!(
            "warning: no reference hard-iron offset for '{}': mag.csv carries the field as \
             published (give one with --offset)",
            walk.name()
        ));
    }
    let summary = write_imported(&args.out, &args.file, &imported, &options)?;
    let c = &summary.checks;
    ui.info(format!(
        "{}: {} samples; survey {} ({:.1} m, to t = {}), query {} ({:.1} m); map {} nodes",
        summary.source,
        summary.samples,
        summary.survey_samples,
        summary.survey_path,
        summary.split_time,
        summary.query_samples,
        summary.query_path,
        summary.map.nodes
    ));
    ui.info(format!(
        "checks: |m| change {:.2e} µT; vertical {:.1} ± {:.1} µT; horizontal {:.1} µT; \
         revisits ({} pairs, median) {:.2} -> {:.2} µT with the offset",
        c.max_norm_change,
        c.vertical_mean,
        c.vertical_std,
        c.horizontal_mean,
        c.revisits_raw.pairs,
        c.revisits_raw.median,
        c.revisits_offset.median
    ));
    ui.info(format!("wrote {}", args.out.display()));
    Ok(())
}
