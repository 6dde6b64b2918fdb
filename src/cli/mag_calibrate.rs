//! `maght mag-calibrate`: the magnetometer's offset (and soft iron, when the
//! data support it) from one recording, written as a BIAS.json that
//! `--mag-bias PATH` reads back.

use super::common::{Ui, parse_quaternion};
use anyhow::Result;
use clap::Args;
use maght::io::bias::{BiasFile, write_bias};
use maght::io::{mag_csv, tum};
use maght::mag_bias::{BiasOptions, SoftIron, estimate};
use nalgebra::UnitQuaternion;
use std::path::{Path, PathBuf};

/// Arguments of `maght mag-calibrate`.
#[derive(Args, Debug)]
pub struct MagCalibrateArgs {
    /// Odometry trajectory, TUM format (its rotations and relative positions
    /// are what is used; no ground truth, no map).
    #[arg(long)]
    pub odometry: PathBuf,
    /// Magnetometer CSV as recorded (t,mx,my,mz), offset still in.
    #[arg(long)]
    pub mag: PathBuf,
    /// BIAS.json to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Fixed body-from-magnetometer rotation as qx,qy,qz,qw [default: identity].
    #[arg(long, value_parser = parse_quaternion)]
    pub body_from_mag: Option<UnitQuaternion<f64>>,
    /// Fit the offset only, never a soft-iron matrix.
    #[arg(long)]
    pub no_soft_iron: bool,
}

/// Whether `a` and `b` name the same existing file.
fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// Runs `maght mag-calibrate`. A recording that does not determine the
/// offset is an error (exit code 2) that says why; nothing is written.
pub fn run(args: MagCalibrateArgs, ui: &Ui) -> Result<()> {
    for input in [&args.odometry, &args.mag] {
        if same_file(&args.out, input) {
            return Err(maght::Error::param(
                "--out",
                format!("{} is an input of this command", args.out.display()),
            )
            .into());
        }
    }
    if args.out.exists() && !args.out.is_file() {
        return Err(maght::Error::param(
            "--out",
            format!("{} exists and is not a regular file", args.out.display()),
        )
        .into());
    }
    let odometry = tum::read_tum(&args.odometry)?;
    let mag = mag_csv::read_mag(&args.mag)?;
    let body_from_mag = args.body_from_mag.unwrap_or_else(UnitQuaternion::identity);
    let options = BiasOptions {
        soft_iron: !args.no_soft_iron,
        ..Default::default()
    };
    let outcome = estimate(&odometry, &mag, &body_from_mag, &options).map_err(|e| match e {
        maght::Error::Param { field, reason } if field == "mag" => {
            maght::Error::input(&args.mag, reason)
        }
        other => other,
    })?;
    let e = outcome.into_result(&args.mag)?;
    let sigma = e.sigma();
    for (i, axis) in ["x", "y", "z"].iter().enumerate() {
        ui.info(format!(
            "offset {axis}: {:+8.2} ± {:.2} µT ({:?}{})",
            e.offset[i],
            sigma[i],
            e.axes[i].observability,
            if e.axes[i].weak_fraction > 0.1 {
                format!(
                    ", {:.0} % along weakly observed directions: held at 0",
                    100.0 * e.axes[i].weak_fraction
                )
            } else {
                String::new()
            }
        ));
    }
    for w in &e.weak {
        ui.info(format!(
            "weak direction ({:.2}, {:.2}, {:.2}): rotation diversity {:.4}; the recording \
             alone suggests {:+.2} ± {:.2} µT along it (not applied)",
            w.direction.x, w.direction.y, w.direction.z, w.diversity, w.estimate, w.sigma
        ));
    }
    match &e.soft_iron {
        SoftIron::Fitted { matrix } => ui.info(format!("soft iron: fitted, C = {matrix}")),
        SoftIron::NotRequested => ui.info("soft iron: not requested (--no-soft-iron)"),
        SoftIron::NotSupported { reason } => ui.info(format!(
            "soft iron: not fitted, the data do not support it: {reason}"
        )),
    }
    ui.info(format!(
        "{} samples in {} path bins, {} down-weighted, residual scale {:.2}",
        e.samples, e.bins, e.outliers, e.residual_scale
    ));
    write_bias(&args.out, &BiasFile::new(&e, &args.odometry, &args.mag))?;
    ui.info(format!("wrote {}", args.out.display()));
    Ok(())
}
