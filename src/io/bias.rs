//! `BIAS.json`: a magnetometer calibration written by `maght mag-calibrate`
//! and read back by `--mag-bias PATH` (issue [R3]).
//!
//! The file holds the correction — the field is `soft_iron · (y − offset)`,
//! in the frame of the magnetometer samples it was estimated from (the body
//! frame unless `--body-from-mag` was given) — and how well the recording
//! determined it. Only `offset` (three numbers, µT) and `soft_iron` (absent,
//! `null` or three rows of three numbers) are read back; everything else is
//! for people.

use crate::error::{Error, Result};
use crate::io::write_json;
use crate::mag_bias::{BiasEstimate, Correction, MagBias, SoftIron};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The format name in every `BIAS.json`.
pub const FORMAT: &str = "maght-mag-bias 1";

/// A weak direction as written to `BIAS.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WeakDirectionJson {
    /// Unit direction in the frame of the samples.
    pub direction: [f64; 3],
    /// Its rotation diversity.
    pub diversity: f64,
    /// The joint fit's offset along it (µT): not applied, for information.
    pub estimate: f64,
    /// Its σ (µT).
    pub sigma: f64,
}

/// The content of a `BIAS.json` as written.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BiasFile {
    /// Always [`FORMAT`].
    pub format: &'static str,
    /// The frame of `offset` and `soft_iron`, in words.
    pub frame: &'static str,
    /// The offset `b` (µT) to subtract; weak axes' components held at 0.
    pub offset: [f64; 3],
    /// σ per axis (µT).
    pub sigma: [f64; 3],
    /// Per axis: `observed`, `weak` or `unobserved`.
    pub observability: [&'static str; 3],
    /// The soft-iron matrix `C` (rows), or `null` when not fitted.
    pub soft_iron: Option<[[f64; 3]; 3]>,
    /// `fitted`, `not requested`, or why the data do not support it.
    pub soft_iron_check: String,
    /// Covariance of `offset` (µT², rows).
    pub covariance: [[f64; 3]; 3],
    /// Directions whose offset is not determined by the recording.
    pub weak: Vec<WeakDirectionJson>,
    /// Rotation diversities of the offset's directions, ascending.
    pub diversity: [f64; 3],
    /// Samples used.
    pub samples: usize,
    /// Path bins.
    pub bins: usize,
    /// Samples and bins down-weighted by the robust fit.
    pub outliers: usize,
    /// Residual χ² per degree of freedom.
    pub residual_scale: f64,
    /// The odometry file it was estimated from.
    pub odometry: String,
    /// The magnetometer file it was estimated from.
    pub mag: String,
}

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[(i, j)]))
}

impl BiasFile {
    /// The file's content for `estimate`, made from `odometry` and `mag`.
    pub fn new(estimate: &BiasEstimate, odometry: &Path, mag: &Path) -> Self {
        let (soft_iron, soft_iron_check) = match &estimate.soft_iron {
            SoftIron::Fitted { matrix } => (Some(rows(matrix)), "fitted".to_string()),
            SoftIron::NotRequested => (None, "not requested".to_string()),
            SoftIron::NotSupported { reason } => (None, format!("not supported: {reason}")),
        };
        let name = |o| match o {
            crate::mag_bias::Observability::Observed => "observed",
            crate::mag_bias::Observability::Weak => "weak",
            crate::mag_bias::Observability::Unobserved => "unobserved",
        };
        BiasFile {
            format: FORMAT,
            frame: "magnetometer samples (the body frame unless --body-from-mag was given); \
                    field = soft_iron · (y − offset)",
            offset: estimate.offset.into(),
            sigma: estimate.sigma().into(),
            observability: estimate.axes.map(|a| name(a.observability)),
            soft_iron,
            soft_iron_check,
            covariance: rows(&estimate.covariance),
            weak: estimate
                .weak
                .iter()
                .map(|w| WeakDirectionJson {
                    direction: w.direction.into(),
                    diversity: w.diversity,
                    estimate: w.estimate,
                    sigma: w.sigma,
                })
                .collect(),
            diversity: estimate.diversity,
            samples: estimate.samples,
            bins: estimate.bins,
            outliers: estimate.outliers,
            residual_scale: estimate.residual_scale,
            odometry: odometry.display().to_string(),
            mag: mag.display().to_string(),
        }
    }
}

/// Writes `file` to `path` atomically.
pub fn write_bias(path: &Path, file: &BiasFile) -> Result<()> {
    write_json(path, file)
}

/// What is read back from a `BIAS.json`.
#[derive(Deserialize)]
struct BiasFileIn {
    offset: [f64; 3],
    #[serde(default)]
    soft_iron: Option<[[f64; 3]; 3]>,
}

/// Reads the correction of a `BIAS.json`. Errors name the file and line.
pub fn read_bias(path: &Path) -> Result<Correction> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let file: BiasFileIn = serde_json::from_str(&text).map_err(|e| {
        Error::parse(
            path,
            e.line() as u64,
            format!("not a BIAS.json written by maght mag-calibrate: {e}"),
        )
    })?;
    let finite = file.offset.iter().all(|v| v.is_finite())
        && file
            .soft_iron
            .iter()
            .flatten()
            .flatten()
            .all(|v| v.is_finite());
    if !finite {
        return Err(Error::input(path, "offset or soft_iron is not finite"));
    }
    let matrix = file.soft_iron.map(|r| Matrix3::from_fn(|i, j| r[i][j]));
    if let Some(m) = &matrix {
        if m.determinant().abs() < 1e-6 {
            return Err(Error::input(path, "soft_iron is singular"));
        }
    }
    Ok(Correction {
        offset: Vector3::from(file.offset),
        matrix,
    })
}

/// Parses a `--mag-bias` value or a manifest's `mag_bias` field: `none`,
/// `auto`, `bx,by,bz` (µT), or the path of a `BIAS.json` (relative to
/// `base`), which is read here.
pub fn parse_mag_bias(text: &str, base: &Path) -> Result<MagBias, String> {
    if let Some(parsed) = MagBias::parse_words(text) {
        return parsed;
    }
    let text = text.trim();
    let path = {
        let p = Path::new(text);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            base.join(p)
        }
    };
    if !path.is_file() {
        return Err(format!(
            "'{text}' is not none, auto, three numbers bx,by,bz (µT) or the path of a \
             BIAS.json file"
        ));
    }
    let correction = read_bias(&path).map_err(|e| e.to_string())?;
    Ok(MagBias::Given {
        correction,
        source: Some(path.display().to_string()),
    })
}
