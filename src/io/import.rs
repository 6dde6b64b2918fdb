//! Conversion of a Kok & Solin (2024) walk ([`super::kok2024`]) into the
//! file contract (`maght import kok2024`): a survey, a map and a query.
//!
//! # Output folder
//! - `mapping/gt.tum`, `mapping/mag.csv`: the survey part (the walk's first
//!   loop, [`super::kok2024::split_index`]): body poses in `w` (the walk's
//!   navigation frame, planar) and the body-frame magnetometer with the
//!   hard-iron offset added; `mapping/mag_raw.csv` without it (the field as
//!   published, turned into the body frame);
//! - `map.csv`: the kernel-regression map of the survey
//!   ([`crate::map::kernel`]), built from the files just written exactly as
//!   `maght map build --method kernel --poses mapping/gt.tum --mag
//!   mapping/mag.csv` builds it;
//! - `odo.tum`: the query poses in a gravity frame `a` of a seeded random
//!   yaw and translation (`p_w = T_wa · p_a`); `gt.tum`: the same poses in
//!   `w`; `mag.csv` and `mag_raw.csv`: the query magnetometer, with and
//!   without the offset;
//! - `walk.json`: the split, `T_wa`, the offset, the map's parameters, the
//!   counts and the data set's convention checks ([`ImportSummary`]).
//!
//! The same input, seed and parameters give the same files byte for byte.

use super::kok2024::{
    ConventionCheck, Kok2024Walk, SplitRule, convention_check, path_lengths, reference_offset,
    split_index,
};
use super::{mag_csv, map_csv, tum, write_atomic, write_err};
use crate::error::{Error, Result};
use crate::map::kernel::{KernelParams, build_kernel_map};
use crate::recording::{MagSample, Recording};
use crate::trajectory::StampedPose;
use crate::transform::GravityTransform;
use nalgebra::{UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use std::path::Path;

/// Fewest samples each part of the split must hold.
const MIN_PART_SAMPLES: usize = 10;

/// Reach of the random `T_wa`: x and y uniform in ±this (m), z in ±a tenth
/// of it, yaw uniform in [−π, π).
pub const FRAME_REACH: f64 = 100.0;

/// Where the hard-iron offset came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OffsetSource {
    /// The data set's reference value for this walk ([`reference_offset`]).
    Reference,
    /// Given by the user.
    Given,
    /// None known: zero.
    None,
}

/// How to convert a walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImportOptions {
    /// Seed of the random frame `a`.
    pub seed: u64,
    /// The map's parameters (its lattice step included).
    pub kernel: KernelParams,
    /// Hard-iron offset to add (body frame, µT); `None`: the reference value
    /// of the walk's name, or zero for an unknown walk.
    pub offset: Option<Vector3<f64>>,
    /// Where the survey ends.
    pub split: SplitRule,
}

impl Default for ImportOptions {
    fn default() -> Self {
        Self {
            seed: 0,
            kernel: KernelParams::new(0.2),
            offset: None,
            split: SplitRule::default(),
        }
    }
}

/// A walk cut and re-expressed, ready to be written.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The input's file name.
    pub source: String,
    /// Index of the first query sample.
    pub split: usize,
    /// The random `T_wa` of the query odometry.
    pub map_from_odom: GravityTransform,
    /// The hard-iron offset added to `*_mag` (body frame, µT).
    pub offset: Vector3<f64>,
    /// Where it came from.
    pub offset_source: OffsetSource,
    /// Survey body poses in `w`.
    pub survey_poses: Vec<StampedPose>,
    /// Survey magnetometer, offset added.
    pub survey_mag: Vec<MagSample>,
    /// Survey magnetometer as published (body frame).
    pub survey_mag_raw: Vec<MagSample>,
    /// Query body poses in `w`.
    pub query_truth: Vec<StampedPose>,
    /// Query body poses in `a`.
    pub query_odometry: Vec<StampedPose>,
    /// Query magnetometer, offset added.
    pub query_mag: Vec<MagSample>,
    /// Query magnetometer as published (body frame).
    pub query_mag_raw: Vec<MagSample>,
    /// The data set's convention checks on the whole walk, with the offset.
    pub check: ConventionCheck,
}

/// The random gravity transform `T_wa` of `seed`: see [`FRAME_REACH`].
pub fn random_frame(seed: u64) -> GravityTransform {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x006b_6f6b_3230_3234);
    GravityTransform::new(
        rng.random_range(-FRAME_REACH..FRAME_REACH),
        rng.random_range(-FRAME_REACH..FRAME_REACH),
        rng.random_range(-FRAME_REACH / 10.0..FRAME_REACH / 10.0),
        rng.random_range(-PI..PI),
    )
}

/// Cuts `walk` at its natural split and re-expresses the query in a random
/// frame `a`.
pub fn convert_kok2024(walk: &Kok2024Walk, options: &ImportOptions) -> Result<Imported> {
    options.kernel.validate()?;
    let name = walk.name();
    let (offset, offset_source) = match (options.offset, reference_offset(&name)) {
        (Some(o), _) => (o, OffsetSource::Given),
        (None, Some(o)) => (o, OffsetSource::Reference),
        (None, None) => (Vector3::zeros(), OffsetSource::None),
    };
    let poses = walk.poses();
    let positions: Vec<Vector3<f64>> = poses.iter().map(|p| p.position).collect();
    let split = split_index(&positions, &walk.t, &options.split).ok_or_else(|| {
        Error::input(
            &walk.source,
            format!(
                "the walk never comes back within {} m of a place passed more than {} m and {} s \
                 earlier: no survey/query split",
                options.split.radius, options.split.min_path, options.split.min_time
            ),
        )
    })?;
    let n = walk.len();
    if split < MIN_PART_SAMPLES || n - split < MIN_PART_SAMPLES {
        return Err(Error::input(
            &walk.source,
            format!(
                "the split at sample {split} of {n} leaves fewer than {MIN_PART_SAMPLES} samples \
                 in the survey or the query"
            ),
        ));
    }
    let mag = walk.mag_body(&offset);
    let mag_raw = walk.mag_body(&Vector3::zeros());
    let map_from_odom = random_frame(options.seed);
    let odom_from_map = map_from_odom.inverse();
    let odom_rotation: UnitQuaternion<f64> = odom_from_map.rotation();
    let query_truth = poses[split..].to_vec();
    let query_odometry = query_truth
        .iter()
        .map(|p| StampedPose {
            t: p.t,
            position: odom_from_map.apply(p.position),
            rotation: odom_rotation * p.rotation,
        })
        .collect();
    Ok(Imported {
        source: walk
            .source
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        split,
        map_from_odom,
        offset,
        offset_source,
        survey_poses: poses[..split].to_vec(),
        survey_mag: mag[..split].to_vec(),
        survey_mag_raw: mag_raw[..split].to_vec(),
        query_truth,
        query_odometry,
        query_mag: mag[split..].to_vec(),
        query_mag_raw: mag_raw[split..].to_vec(),
        check: convention_check(walk, &offset),
    })
}

/// `T_wa` as written in `walk.json`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FrameJson {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
    /// yaw (rad).
    pub yaw: f64,
}

/// The map part of `walk.json`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MapJson {
    /// Always `kernel`.
    pub method: &'static str,
    /// Lattice step λ (m).
    pub lambda: f64,
    /// Kernel bandwidth (m).
    pub bandwidth: f64,
    /// Horizontal reach of a node's covering sample (m).
    pub max_distance: f64,
    /// Vertical reach of a node's covering sample (m).
    pub height_band: f64,
    /// Nodes written.
    pub nodes: usize,
}

/// What `walk.json` holds.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ImportSummary {
    /// The input's file name.
    pub source: String,
    /// Samples in the walk.
    pub samples: usize,
    /// Samples in the survey (`mapping/`).
    pub survey_samples: usize,
    /// Samples in the query.
    pub query_samples: usize,
    /// Timestamp of the first query sample (s): the split.
    pub split_time: f64,
    /// Timestamp of the first survey sample (s).
    pub start_time: f64,
    /// Timestamp of the last query sample (s).
    pub end_time: f64,
    /// Path length of the survey (m, planar).
    pub survey_path: f64,
    /// Path length of the query (m, planar).
    pub query_path: f64,
    /// The split rule.
    pub split_rule: SplitRuleJson,
    /// Seed of the random frame.
    pub seed: u64,
    /// The query odometry's `T_wa`.
    pub map_from_odom: FrameJson,
    /// Hard-iron offset added to `mag.csv` and `mapping/mag.csv` (body, µT).
    pub hard_iron_offset: [f64; 3],
    /// Where it came from.
    pub hard_iron_offset_source: OffsetSource,
    /// The map.
    pub map: MapJson,
    /// The data set's convention checks on the whole walk (offset added).
    pub checks: ConventionCheck,
}

/// The split rule as written in `walk.json`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SplitRuleJson {
    /// Distance of a return (m).
    pub radius: f64,
    /// Path since the place was passed (m).
    pub min_path: f64,
    /// Time since the place was passed (s).
    pub min_time: f64,
}

/// The files [`write_imported`] writes, relative to its folder.
pub const OUTPUT_FILES: [&str; 9] = [
    "mapping/gt.tum",
    "mapping/mag.csv",
    "mapping/mag_raw.csv",
    "map.csv",
    "odo.tum",
    "gt.tum",
    "mag.csv",
    "mag_raw.csv",
    "walk.json",
];

/// Writes `imported` into `dir` (created if needed; see the module
/// documentation), building the map with `options.kernel` from the survey
/// files as written. `input` is the converted file, which no output may
/// replace.
pub fn write_imported(
    dir: &Path,
    input: &Path,
    imported: &Imported,
    options: &ImportOptions,
) -> Result<ImportSummary> {
    options.kernel.validate()?;
    let mapping = dir.join("mapping");
    std::fs::create_dir_all(&mapping).map_err(|e| Error::io(&mapping, e))?;
    if let Ok(input) = input.canonicalize() {
        for name in OUTPUT_FILES {
            let out = dir.join(name);
            if out.canonicalize().is_ok_and(|o| o == input) {
                return Err(Error::input(
                    &out,
                    "is the input file: import never writes over its input",
                ));
            }
        }
    }
    let gt_path = mapping.join("gt.tum");
    let mag_path = mapping.join("mag.csv");
    tum::write_tum(&gt_path, &imported.survey_poses)?;
    mag_csv::write_mag(&mag_path, &imported.survey_mag)?;
    mag_csv::write_mag(&mapping.join("mag_raw.csv"), &imported.survey_mag_raw)?;

    // The map from the files as written (rounded as they are), so that
    // `maght map build --method kernel` on them gives the same map.
    let poses = tum::read_tum(&gt_path)?;
    let mag = mag_csv::read_mag(&mag_path)?;
    let recording = Recording::new(
        &poses,
        &mag,
        &UnitQuaternion::identity(),
        options.kernel.lambda,
        &mag_path,
    )?;
    let built = build_kernel_map(&recording.samples, &options.kernel)?;
    if built.map.is_empty() {
        return Err(Error::input(&mag_path, "the kernel map has no nodes"));
    }
    map_csv::write_map(&dir.join("map.csv"), &built.map)?;

    tum::write_tum(&dir.join("odo.tum"), &imported.query_odometry)?;
    tum::write_tum(&dir.join("gt.tum"), &imported.query_truth)?;
    mag_csv::write_mag(&dir.join("mag.csv"), &imported.query_mag)?;
    mag_csv::write_mag(&dir.join("mag_raw.csv"), &imported.query_mag_raw)?;

    let path_of = |poses: &[StampedPose]| {
        let p: Vec<Vector3<f64>> = poses.iter().map(|p| p.position).collect();
        path_lengths(&p).last().copied().unwrap_or(0.0)
    };
    let t = &imported.map_from_odom;
    let k = &options.kernel;
    let summary = ImportSummary {
        source: imported.source.clone(),
        samples: imported.survey_poses.len() + imported.query_truth.len(),
        survey_samples: imported.survey_poses.len(),
        query_samples: imported.query_truth.len(),
        split_time: imported.query_truth.first().map_or(f64::NAN, |p| p.t),
        start_time: imported.survey_poses.first().map_or(f64::NAN, |p| p.t),
        end_time: imported.query_truth.last().map_or(f64::NAN, |p| p.t),
        survey_path: path_of(&imported.survey_poses),
        query_path: path_of(&imported.query_truth),
        split_rule: SplitRuleJson {
            radius: options.split.radius,
            min_path: options.split.min_path,
            min_time: options.split.min_time,
        },
        seed: options.seed,
        map_from_odom: FrameJson {
            x: t.x,
            y: t.y,
            z: t.z,
            yaw: t.yaw,
        },
        hard_iron_offset: imported.offset.into(),
        hard_iron_offset_source: imported.offset_source,
        map: MapJson {
            method: "kernel",
            lambda: k.lambda,
            bandwidth: k.bandwidth(),
            max_distance: k.max_distance(),
            height_band: k.height_band(),
            nodes: built.map.len(),
        },
        checks: imported.check,
    };
    let json_path = dir.join("walk.json");
    write_atomic(&json_path, |w| {
        serde_json::to_writer_pretty(&mut *w, &summary)
            .map_err(|e| Error::io(&json_path, e.into()))?;
        writeln!(w).map_err(write_err(&json_path))
    })?;
    Ok(summary)
}
