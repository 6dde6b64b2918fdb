//! A dataset on disk in the contract's formats: a map, a query recording
//! (odometry in its frame `a`, body-frame magnetometer, ground truth in `w`)
//! and optionally a mapping survey. The simulator, the tests' scenarios and
//! the examples all write datasets through [`write_dataset`].

use super::{mag_csv, map_csv, tum};
use crate::error::{Error, Result};
use crate::map::MagneticMap;
use crate::recording::MagSample;
use crate::trajectory::Trajectory;
use std::path::{Path, PathBuf};

/// The parts of a dataset, borrowed.
#[derive(Debug, Clone, Copy)]
pub struct Dataset<'a> {
    /// The map (frame `w`).
    pub map: &'a MagneticMap,
    /// The query's body poses in its odometry frame `a`.
    pub odometry: &'a Trajectory,
    /// The query's body-frame magnetometer samples.
    pub mag: &'a [MagSample],
    /// The query's true body poses in `w`.
    pub ground_truth: &'a Trajectory,
    /// A mapping survey: true body poses in `w` and body-frame magnetometer
    /// samples (written to `mapping/`, the input of `maght map build`).
    pub mapping: Option<(&'a Trajectory, &'a [MagSample])>,
}

/// Where [`write_dataset`] put each file.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetFiles {
    /// `map.csv`.
    pub map: PathBuf,
    /// `odo.tum`.
    pub odometry: PathBuf,
    /// `mag.csv`.
    pub mag: PathBuf,
    /// `gt.tum`.
    pub ground_truth: PathBuf,
    /// `mapping/gt.tum` and `mapping/mag.csv`, with a survey.
    pub mapping: Option<(PathBuf, PathBuf)>,
}

/// Writes `dir/map.csv`, `dir/odo.tum`, `dir/mag.csv`, `dir/gt.tum` and,
/// with a survey, `dir/mapping/gt.tum` and `dir/mapping/mag.csv` (each
/// atomically), creating the folders as needed.
pub fn write_dataset(dir: &Path, data: &Dataset) -> Result<DatasetFiles> {
    let files = DatasetFiles {
        map: dir.join("map.csv"),
        odometry: dir.join("odo.tum"),
        mag: dir.join("mag.csv"),
        ground_truth: dir.join("gt.tum"),
        mapping: data
            .mapping
            .map(|_| (dir.join("mapping/gt.tum"), dir.join("mapping/mag.csv"))),
    };
    // Every file readable back, or none written (not even the folder).
    map_csv::check_writable(&files.map, data.map)?;
    tum::check_writable(&files.odometry, &data.odometry.poses)?;
    mag_csv::check_writable(&files.mag, data.mag)?;
    tum::check_writable(&files.ground_truth, &data.ground_truth.poses)?;
    if let (Some((poses, mag)), Some((gt_path, mag_path))) = (data.mapping, &files.mapping) {
        tum::check_writable(gt_path, &poses.poses)?;
        mag_csv::check_writable(mag_path, mag)?;
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    map_csv::write_map(&files.map, data.map)?;
    tum::write_tum(&files.odometry, &data.odometry.poses)?;
    mag_csv::write_mag(&files.mag, data.mag)?;
    tum::write_tum(&files.ground_truth, &data.ground_truth.poses)?;
    if let (Some((poses, mag)), Some((gt_path, mag_path))) = (data.mapping, &files.mapping) {
        let m = dir.join("mapping");
        std::fs::create_dir_all(&m).map_err(|e| Error::io(&m, e))?;
        tum::write_tum(gt_path, &poses.poses)?;
        mag_csv::write_mag(mag_path, mag)?;
    }
    Ok(files)
}
