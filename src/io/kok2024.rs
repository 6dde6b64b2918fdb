//! Handheld walks of Kok & Solin (2024), *Online One-Dimensional Magnetic
//! Field SLAM with Loop-Closure Detection* (IEEE MFI 2024, MIT license):
//! MATLAB v5 files with an iPad's magnetometer and ARKit poses at 10 Hz.
//!
//! # Fields read
//! - `t` (N×1, s);
//! - `m` (N×3): the magnetometer in the **sensor** frame (µT);
//! - `quat` (N×4): ARKit's orientation, **scalar first** `[w x y z]`, mapping
//!   the body frame to a **z-up** navigation frame;
//! - `dPos` (N−1×3): position increments in the navigation frame (m).
//!
//! # Conventions (the data set's README, checked by [`convention_check`])
//! - sensor → body: `m_body = (−m_y, m_x, m_z)`, a +90° turn about z
//!   ([`sensor_to_body`]); the field in the navigation frame is
//!   `R(q) · m_body`;
//! - positions `p = [0; cumsum(dPos)]`, keeping ARKit's few relocalisation
//!   jumps; heights drift by up to about 1 m, so the walks are made planar
//!   (z = 0) by [`Kok2024Walk::poses`];
//! - the published magnetometer still carries a constant device-fixed
//!   hard-iron offset; [`reference_offset`] gives the data set's reference
//!   values (fitted on each whole walk's revisits: a reference, not
//!   something a user has), which are *added* to every body-frame sample.
//!
//! The navigation frame is z-up and gravity aligned, so it serves directly
//! as the map frame `w` of the file contract.
//!
//! # The natural split
//! [`split_index`]: a walk's first loop, up to just before it first comes
//! back within 0.5 m of a place passed more than 5 m of path and 10 s
//! earlier, is the survey; the rest is the query.

use crate::error::{Error, Result};
use crate::recording::MagSample;
use crate::trajectory::StampedPose;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// Largest accepted deviation of a `quat` row's norm from 1: ARKit writes
/// unit quaternions; a larger one means a corrupt file or a wrong field.
const MAX_QUAT_NORM_ERROR: f64 = 1e-3;

/// One walk as published, before any convention is applied.
#[derive(Debug, Clone, PartialEq)]
pub struct Kok2024Walk {
    /// The file it was read from.
    pub source: PathBuf,
    /// Timestamps (s), strictly increasing.
    pub t: Vec<f64>,
    /// Magnetometer samples in the sensor frame (µT), one per timestamp.
    pub mag_sensor: Vec<Vector3<f64>>,
    /// Body → navigation-frame rotations, one per timestamp.
    pub nav_from_body: Vec<UnitQuaternion<f64>>,
    /// Position increments in the navigation frame (m): `dPos`, one fewer
    /// than the timestamps.
    pub increments: Vec<Vector3<f64>>,
}

/// The data set's sensor → body rotation of magnetometer vectors:
/// `m_body = (−m_y, m_x, m_z)`.
pub fn sensor_to_body(m: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(-m.y, m.x, m.z)
}

/// The data set's reference hard-iron offsets (body frame, µT), by walk
/// name (the file stem): to be added to every body-frame sample. These were
/// fitted on the revisits of each whole walk by the data set's curators, so
/// they are a reference for evaluation, not something a user would have.
pub const REFERENCE_OFFSETS: [(&str, [f64; 3]); 3] = [
    ("eight", [-13.5, -0.9, 1.2]),
    ("square", [2.8, 0.8, -4.0]),
    ("library", [-0.4, 0.6, -2.0]),
];

/// The reference hard-iron offset of the walk named `name` (a file stem of
/// [`REFERENCE_OFFSETS`]), `None` for any other walk.
pub fn reference_offset(name: &str) -> Option<Vector3<f64>> {
    REFERENCE_OFFSETS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, v)| Vector3::from(*v))
}

/// Reads a walk from a MATLAB v5 `.mat` file. Every error names the file
/// and, where it concerns one, the field.
pub fn read_kok2024(path: &Path) -> Result<Kok2024Walk> {
    let file = super::open(path)?;
    let mat = matfile::MatFile::parse(std::io::BufReader::new(file)).map_err(|e| match e {
        matfile::Error::IOError(io) => Error::io(path, io),
        other => Error::input(
            path,
            format!("not a MATLAB v5 .mat file that can be read ({other})"),
        ),
    })?;
    let t = column_vector(&mat, path, "t")?;
    let n = t.len();
    if n < 2 {
        return Err(Error::input(
            path,
            format!("field 't': {n} sample(s), a walk needs at least 2"),
        ));
    }
    for (i, pair) in t.windows(2).enumerate() {
        if pair[1] <= pair[0] {
            return Err(Error::input(
                path,
                format!(
                    "field 't': row {} ({}) is not after row {} ({}): timestamps must strictly increase",
                    i + 2,
                    pair[1],
                    i + 1,
                    pair[0]
                ),
            ));
        }
    }
    let m = matrix(&mat, path, "m", n, 3)?;
    let quat = matrix(&mat, path, "quat", n, 4)?;
    let d_pos = matrix(&mat, path, "dPos", n - 1, 3)?;
    let mut nav_from_body = Vec::with_capacity(n);
    for (i, q) in quat.iter().enumerate() {
        let q = Quaternion::new(q[0], q[1], q[2], q[3]);
        let norm = q.norm();
        if (norm - 1.0).abs() > MAX_QUAT_NORM_ERROR {
            return Err(Error::input(
                path,
                format!(
                    "field 'quat': row {} has norm {norm:.6}, expected a unit quaternion [w x y z]",
                    i + 1
                ),
            ));
        }
        nav_from_body.push(UnitQuaternion::from_quaternion(q));
    }
    let v3 = |r: &Vec<f64>| Vector3::new(r[0], r[1], r[2]);
    Ok(Kok2024Walk {
        source: path.to_path_buf(),
        t,
        mag_sensor: m.iter().map(v3).collect(),
        nav_from_body,
        increments: d_pos.iter().map(v3).collect(),
    })
}

/// The numbers of a numeric array, as `f64`, in MATLAB's column-major order.
fn numbers(mat: &matfile::MatFile, path: &Path, name: &str) -> Result<(Vec<usize>, Vec<f64>)> {
    use matfile::NumericData as D;
    let array = mat
        .find_by_name(name)
        .ok_or_else(|| Error::input(path, format!("no numeric field '{name}'")))?;
    let values: Vec<f64> = match array.data() {
        D::Double { real, imag: None } => real.clone(),
        D::Single { real, imag: None } => real.iter().map(|&v| f64::from(v)).collect(),
        D::Double { imag: Some(_), .. } | D::Single { imag: Some(_), .. } => {
            return Err(Error::input(
                path,
                format!("field '{name}': complex numbers, expected real ones"),
            ));
        }
        _ => {
            return Err(Error::input(
                path,
                format!("field '{name}': integers, expected floating-point numbers"),
            ));
        }
    };
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(Error::input(
            path,
            format!(
                "field '{name}': element {} (column-major) is {}, expected a finite number",
                i + 1,
                values[i]
            ),
        ));
    }
    Ok((array.size().clone(), values))
}

/// A vector field (N×1 or 1×N).
fn column_vector(mat: &matfile::MatFile, path: &Path, name: &str) -> Result<Vec<f64>> {
    let (size, values) = numbers(mat, path, name)?;
    if size.len() != 2 || size.iter().min() != Some(&1) {
        return Err(Error::input(
            path,
            format!("field '{name}': size {size:?}, expected a vector (N×1)"),
        ));
    }
    Ok(values)
}

/// A `rows` × `cols` matrix field, as rows.
fn matrix(
    mat: &matfile::MatFile,
    path: &Path,
    name: &str,
    rows: usize,
    cols: usize,
) -> Result<Vec<Vec<f64>>> {
    let (size, values) = numbers(mat, path, name)?;
    if size != [rows, cols] {
        return Err(Error::input(
            path,
            format!("field '{name}': size {size:?}, expected [{rows}, {cols}]"),
        ));
    }
    Ok((0..rows)
        .map(|r| (0..cols).map(|c| values[c * rows + r]).collect())
        .collect())
}

impl Kok2024Walk {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether the walk has no samples (never, once read).
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The walk's name: the file stem (`eight`, `square`, `library`).
    pub fn name(&self) -> String {
        self.source
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    }

    /// Positions in the navigation frame as published: `[0; cumsum(dPos)]`,
    /// heights included.
    pub fn positions_3d(&self) -> Vec<Vector3<f64>> {
        let mut p = Vector3::zeros();
        let mut out = Vec::with_capacity(self.len());
        out.push(p);
        for d in &self.increments {
            p += d;
            out.push(p);
        }
        out
    }

    /// Planar positions: [`Self::positions_3d`] with z = 0.
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.positions_3d()
            .into_iter()
            .map(|p| Vector3::new(p.x, p.y, 0.0))
            .collect()
    }

    /// Body poses in the navigation frame (= `w`), planar positions.
    pub fn poses(&self) -> Vec<StampedPose> {
        self.positions()
            .into_iter()
            .zip(&self.t)
            .zip(&self.nav_from_body)
            .map(|((position, &t), &rotation)| StampedPose {
                t,
                position,
                rotation,
            })
            .collect()
    }

    /// Body-frame magnetometer samples with `offset` (body frame, µT) added.
    pub fn mag_body(&self, offset: &Vector3<f64>) -> Vec<MagSample> {
        self.t
            .iter()
            .zip(&self.mag_sensor)
            .map(|(&t, m)| MagSample {
                t,
                field: sensor_to_body(m) + offset,
            })
            .collect()
    }

    /// The field in the navigation frame, `R(q) · (m_body + offset)`.
    pub fn world_fields(&self, offset: &Vector3<f64>) -> Vec<Vector3<f64>> {
        self.mag_sensor
            .iter()
            .zip(&self.nav_from_body)
            .map(|(m, q)| q * (sensor_to_body(m) + offset))
            .collect()
    }

    /// Travelled path length of the planar positions at each sample (m).
    pub fn path_lengths(&self) -> Vec<f64> {
        path_lengths(&self.positions())
    }
}

/// Cumulative path length along `positions` (m), from 0.
pub fn path_lengths(positions: &[Vector3<f64>]) -> Vec<f64> {
    let mut s = 0.0;
    let mut out = Vec::with_capacity(positions.len());
    for (i, p) in positions.iter().enumerate() {
        if i > 0 {
            s += (p - positions[i - 1]).norm();
        }
        out.push(s);
    }
    out
}

/// The rule that ends a walk's survey part: the first return within
/// `radius` of a place passed more than `min_path` of path and more than
/// `min_time` earlier.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplitRule {
    /// Distance of a return (m). Default 0.5.
    pub radius: f64,
    /// Path travelled since the place was passed (m). Default 5.
    pub min_path: f64,
    /// Time since the place was passed (s). Default 10.
    pub min_time: f64,
}

impl Default for SplitRule {
    fn default() -> Self {
        Self {
            radius: 0.5,
            min_path: 5.0,
            min_time: 10.0,
        }
    }
}

/// The index of the first sample of the query: the first sample `i` that
/// lies within `rule.radius` of an earlier sample `j` with
/// `s_i − s_j > rule.min_path` and `t_i − t_j > rule.min_time` (`s` the path
/// length along `positions`). Samples `0..i` are the survey. `None` when the
/// walk never comes back.
pub fn split_index(positions: &[Vector3<f64>], t: &[f64], rule: &SplitRule) -> Option<usize> {
    let s = path_lengths(positions);
    let r2 = rule.radius * rule.radius;
    (0..positions.len().min(t.len())).find(|&i| {
        (0..i).any(|j| {
            s[i] - s[j] > rule.min_path
                && t[i] - t[j] > rule.min_time
                && (positions[i] - positions[j]).norm_squared() < r2
        })
    })
}

/// Agreement of the world-frame field at revisits: sample pairs closer than
/// a distance in the plane and further apart than a time.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Revisits {
    /// Number of sample pairs.
    pub pairs: usize,
    /// Median norm of the field difference over the pairs (µT): the data
    /// set README's measure (eight: about 3.4 µT as published, 1.2 µT with
    /// the reference offset).
    pub median: f64,
    /// Mean norm of the field difference over the pairs (µT).
    pub mean: f64,
    /// RMS norm of the field difference over the pairs (µT).
    pub rms: f64,
}

/// [`Revisits`] of `fields` at `positions`: pairs within `radius` (m) and
/// more than `min_time` (s) apart.
pub fn revisits(
    positions: &[Vector3<f64>],
    t: &[f64],
    fields: &[Vector3<f64>],
    radius: f64,
    min_time: f64,
) -> Revisits {
    let mut d = Vec::new();
    let n = positions.len().min(t.len()).min(fields.len());
    for i in 0..n {
        for j in i + 1..n {
            if t[j] - t[i] > min_time && (positions[i] - positions[j]).norm() < radius {
                d.push((fields[i] - fields[j]).norm());
            }
        }
    }
    let k = d.len().max(1) as f64;
    let mean = d.iter().sum::<f64>() / k;
    let rms = (d.iter().map(|v| v * v).sum::<f64>() / k).sqrt();
    d.sort_by(f64::total_cmp);
    let median = match d.len() {
        0 => 0.0,
        m if m % 2 == 1 => d[m / 2],
        m => 0.5 * (d[m / 2 - 1] + d[m / 2]),
    };
    Revisits {
        pairs: d.len(),
        median,
        mean,
        rms,
    }
}

/// The data set README's three checks of the conventions, for one walk.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ConventionCheck {
    /// Largest change of `|m|` from the sensor frame to the world frame (µT):
    /// zero up to rounding for a rotation.
    pub max_norm_change: f64,
    /// Mean of the world-frame vertical component (µT): the README's
    /// −42…−51 are the walks' means (eight −42.0, square −51.3).
    pub vertical_mean: f64,
    /// Standard deviation of the vertical component (µT).
    pub vertical_std: f64,
    /// Smallest and largest vertical component (µT).
    pub vertical_range: (f64, f64),
    /// Mean horizontal magnitude (µT); the README says 13.5–15.
    pub horizontal_mean: f64,
    /// Revisit agreement (0.3 m, 10 s) of the published field.
    pub revisits_raw: Revisits,
    /// Revisit agreement with the hard-iron offset added.
    pub revisits_offset: Revisits,
}

/// The README's checks: `|m|` unchanged by the rotations, the vertical and
/// horizontal world components with `offset` added, and the revisit
/// agreement (pairs within 0.3 m in the plane, more than 10 s apart) without
/// and with `offset`.
pub fn convention_check(walk: &Kok2024Walk, offset: &Vector3<f64>) -> ConventionCheck {
    let raw = walk.world_fields(&Vector3::zeros());
    let fields = walk.world_fields(offset);
    let max_norm_change = walk
        .mag_sensor
        .iter()
        .zip(&raw)
        .map(|(m, w)| (m.norm() - w.norm()).abs())
        .fold(0.0, f64::max);
    let n = fields.len().max(1) as f64;
    let vertical_mean = fields.iter().map(|f| f.z).sum::<f64>() / n;
    let vertical_std = (fields
        .iter()
        .map(|f| (f.z - vertical_mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let vertical_range = fields
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), f| {
            (lo.min(f.z), hi.max(f.z))
        });
    let horizontal_mean = fields.iter().map(|f| f.xy().norm()).sum::<f64>() / n;
    let positions = walk.positions();
    ConventionCheck {
        max_norm_change,
        vertical_mean,
        vertical_std,
        vertical_range,
        horizontal_mean,
        revisits_raw: revisits(&positions, &walk.t, &raw, 0.3, 10.0),
        revisits_offset: revisits(&positions, &walk.t, &fields, 0.3, 10.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_to_body_is_a_quarter_turn_about_z() {
        let m = Vector3::new(1.0, 2.0, 3.0);
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        assert!((sensor_to_body(&m) - q * m).norm() < 1e-12);
    }

    #[test]
    fn split_finds_the_first_return() {
        // A unit-speed walk round a square of side 2 m (8 m loop), 1 sample/s.
        let mut p = Vec::new();
        for k in 0..20 {
            let s = (k % 8) as f64;
            p.push(match s as i64 {
                0..=1 => Vector3::new(s, 0.0, 0.0),
                2..=3 => Vector3::new(2.0, s - 2.0, 0.0),
                4..=5 => Vector3::new(6.0 - s, 2.0, 0.0),
                _ => Vector3::new(0.0, 8.0 - s, 0.0),
            });
        }
        let t: Vec<f64> = (0..20).map(f64::from).collect();
        let rule = SplitRule {
            min_time: 5.0,
            ..SplitRule::default()
        };
        // Back at the start after 8 m and 8 s.
        assert_eq!(split_index(&p, &t, &rule), Some(8));
        let slow = SplitRule {
            min_time: 8.5,
            ..rule
        };
        // Each place recurs 8 s later: the second return, at 16 s, is the first one late enough.
        assert_eq!(split_index(&p, &t, &slow), Some(16));
        let never = SplitRule {
            min_path: 100.0,
            ..rule
        };
        assert_eq!(split_index(&p, &t, &never), None);
    }
}
