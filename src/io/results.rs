//! The results CSV: header `window,t_start,t_end,status,x,y,z,yaw` followed
//! by diagnostic columns, one line per window in window order.

use super::{parse_number, write_err};
use crate::error::{Error, Result};
use crate::localizer::WindowResult;
use crate::trajectory::StampedPose;
use crate::transform::GravityTransform;
use std::io::Write;
use std::path::Path;

/// The contract's required columns.
pub const REQUIRED: &[&str] = &["window", "t_start", "t_end", "status", "x", "y", "z", "yaw"];

/// The diagnostic columns maght adds after the required ones.
pub const EXTRA: &[&str] = &[
    "samples",
    "votes",
    "cluster_size",
    "runner_up",
    "score",
    "confidence",
    "inlier_fraction",
    "residual_rms",
    "coverage",
];

/// One line of a results file, as `eval` reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResultRow {
    /// Window index k.
    pub window: usize,
    /// First magnetometer timestamp of the window.
    pub t_start: f64,
    /// Last magnetometer timestamp of the window.
    pub t_end: f64,
    /// `T_wa` when found.
    pub pose: Option<GravityTransform>,
}

impl From<&WindowResult> for ResultRow {
    fn from(r: &WindowResult) -> Self {
        ResultRow {
            window: r.window,
            t_start: r.t_start,
            t_end: r.t_end,
            pose: r.pose,
        }
    }
}

/// Writes the results CSV atomically.
pub fn write_results(path: &Path, results: &[WindowResult]) -> Result<()> {
    super::write_atomic(path, |w| {
        write_results_to(w, results).map_err(write_err(path))
    })
}

/// Writes a whole results CSV (header and rows) to any writer.
pub fn write_results_to(w: &mut dyn Write, results: &[WindowResult]) -> std::io::Result<()> {
    write_header(w)?;
    for r in results {
        write_row(w, r)?;
    }
    Ok(())
}

/// Writes the header line.
pub fn write_header(w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(w, "{},{}", REQUIRED.join(","), EXTRA.join(","))
}

/// Writes one result line, with every column of the header: the pose only
/// when found, the confidence columns whenever the window had a cluster
/// (also when it was rejected), empty fields otherwise. Numbers have fixed
/// decimals (µm, µrad) so that the same result always prints the same text.
pub fn write_row(w: &mut dyn Write, r: &WindowResult) -> std::io::Result<()> {
    write!(w, "{},{},{},", r.window, r.t_start, r.t_end)?;
    match &r.pose {
        Some(p) => write!(w, "found,{:.6},{:.6},{:.6},{:.6}", p.x, p.y, p.z, p.yaw)?,
        None => write!(w, "none,,,,")?,
    }
    write!(
        w,
        ",{},{},{},{}",
        r.samples, r.votes, r.cluster_size, r.runner_up
    )?;
    match &r.confidence {
        Some(c) => writeln!(
            w,
            ",{:.4},{:.6},{:.4},{:.4},{:.4}",
            c.score,
            c.probability,
            c.features.inlier_fraction,
            c.features.residual_rms,
            c.features.coverage
        ),
        None => writeln!(w, ",,,,,"),
    }
}

/// Reads a results CSV (extra columns are ignored, but every line must have
/// every column of the header, as the contract says). Windows must come in
/// increasing order, each once (the contract's "one line per window, in
/// window order"): a repeated row would otherwise be counted twice.
pub fn read_results(path: &Path) -> Result<Vec<ResultRow>> {
    let (names, records) = super::named_records(path, REQUIRED, "file")?;
    let mut rows = Vec::new();
    let mut lines: Vec<u64> = Vec::new();
    for record in records {
        let record = record.map_err(|e| super::record_error(path, e))?;
        let line = record.position().map_or(0, |p| p.line());
        // The contract: every line has every column of the header.
        super::check_width(path, line, &record, &names)?;
        let window = record[0].trim().parse::<usize>().map_err(|_| {
            Error::parse(
                path,
                line,
                format!("field 'window': '{}' is not an index", &record[0]),
            )
        })?;
        let t_start = parse_number(path, line, "t_start", &record[1])?;
        let t_end = parse_number(path, line, "t_end", &record[2])?;
        let pose = match record[3].trim() {
            "found" => {
                let v: Vec<f64> = (4..8)
                    .map(|i| parse_number(path, line, REQUIRED[i], &record[i]))
                    .collect::<Result<_>>()?;
                for (i, &value) in v[..3].iter().enumerate() {
                    if value.abs() > super::MAX_COORDINATE {
                        return Err(Error::parse(
                            path,
                            line,
                            format!(
                                "field '{}': {value} m is beyond the physically plausible limit \
                                 of ±{:e} m",
                                REQUIRED[4 + i],
                                super::MAX_COORDINATE
                            ),
                        ));
                    }
                }
                Some(GravityTransform::new(v[0], v[1], v[2], v[3]))
            }
            "none" => None,
            other => {
                return Err(Error::parse(
                    path,
                    line,
                    format!("field 'status': '{other}' is neither 'found' nor 'none'"),
                ));
            }
        };
        if let Some(prev) = rows.last().map(|r: &ResultRow| r.window) {
            if window <= prev {
                let what = match rows.iter().position(|r| r.window == window) {
                    Some(i) => format!("window {window} already appears on line {}", lines[i]),
                    None => format!(
                        "window {window} comes after window {prev}: windows must be in increasing order"
                    ),
                };
                return Err(Error::parse(path, line, what));
            }
        }
        lines.push(line);
        rows.push(ResultRow {
            window,
            t_start,
            t_end,
            pose,
        });
    }
    Ok(rows)
}

/// The poses in `w` of the body at each found window's first sample, for
/// `--tum-out`: `T_wa` applied to the recorded odometry pose nearest to
/// `t_start`, at that pose's timestamp (so that `evo` matches them with a
/// ground truth recorded on the odometry's clock ticks).
pub fn found_poses_in_map(
    results: &[WindowResult],
    odometry: &crate::trajectory::Trajectory,
) -> Vec<StampedPose> {
    let rows: Vec<ResultRow> = results.iter().map(ResultRow::from).collect();
    found_row_poses_in_map(&rows, odometry)
}

/// [`found_poses_in_map`] for results read back from a file.
pub fn found_row_poses_in_map(
    results: &[ResultRow],
    odometry: &crate::trajectory::Trajectory,
) -> Vec<StampedPose> {
    results
        .iter()
        .filter_map(|r| {
            let map_from_odom = r.pose?;
            let body = odometry.nearest(r.t_start)?;
            Some(StampedPose {
                t: body.t,
                position: map_from_odom.apply(body.position),
                rotation: map_from_odom.rotation() * body.rotation,
            })
        })
        .collect()
}
