//! TUM trajectory files: `timestamp tx ty tz qx qy qz qw` per line, separated
//! by single spaces, `#` comments; the format ORB-SLAM3 writes and `evo` reads.

use super::{TableFormat, check_increasing_time, read_table, write_err};
use crate::error::{Error, Result};
use crate::trajectory::{StampedPose, Trajectory};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::io::Write;
use std::path::Path;

const COLUMNS: &[&str] = &["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];
// Every column fits a row of the table reader.
const _: () = assert!(COLUMNS.len() <= super::MAX_COLUMNS);

/// Reads a TUM trajectory. Quaternions are normalised; one whose norm is far
/// from 1 (below 0.5 or above 1.5) is rejected as a sign of a corrupt line or
/// of columns in the wrong order.
pub fn read_tum(path: &Path) -> Result<Trajectory> {
    let format = TableFormat {
        delimiter: b' ',
        header: None,
        columns: COLUMNS,
        optional: &[],
        comments: true,
    };
    let (rows, _) = read_table(path, &format)?;
    if rows.is_empty() {
        return Err(Error::input(path, "empty trajectory (no poses)"));
    }
    check_increasing_time(path, &rows)?;
    super::check_magnitude(
        path,
        &rows,
        &[(1, "tx"), (2, "ty"), (3, "tz")],
        super::MAX_COORDINATE,
        "m",
    )?;
    let mut poses = Vec::with_capacity(rows.len());
    for row in &rows {
        let v = &row.values;
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        let norm = q.norm();
        if !(0.5..=1.5).contains(&norm) {
            return Err(Error::parse(
                path,
                row.line,
                format!("quaternion (qx qy qz qw) has norm {norm:.4}, expected 1"),
            ));
        }
        poses.push(StampedPose {
            t: v[0],
            position: Vector3::new(v[1], v[2], v[3]),
            rotation: UnitQuaternion::from_quaternion(q),
        });
    }
    Ok(Trajectory::new(poses))
}

/// Writes a TUM trajectory atomically.
pub fn write_tum(path: &Path, poses: &[StampedPose]) -> Result<()> {
    check_writable(path, poses)?;
    super::write_atomic(path, |w| write_tum_to(w, poses).map_err(write_err(path)))
}

/// Whether `poses` can be written to `path` and read back: positions within
/// the reader's limit ([`super::check_writable`]).
pub(crate) fn check_writable(path: &Path, poses: &[StampedPose]) -> Result<()> {
    let positions = poses.iter().enumerate();
    super::check_writable(
        path,
        positions.map(|(i, p)| ("position", i, &p.position)),
        super::MAX_COORDINATE,
        "m",
    )
}

/// Writes TUM lines to any writer (no header: `evo` expects bare lines).
pub fn write_tum_to(w: &mut dyn Write, poses: &[StampedPose]) -> std::io::Result<()> {
    for p in poses {
        let q = p.rotation.quaternion();
        writeln!(
            w,
            "{} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}",
            p.t, p.position.x, p.position.y, p.position.z, q.i, q.j, q.k, q.w
        )?;
    }
    Ok(())
}
