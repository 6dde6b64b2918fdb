//! Evaluation of results against ground truth, as the contract defines it.
//!
//! The true `T_wa` of a window is the 4-DoF least-squares alignment of the
//! window's odometry positions to the ground-truth positions at the same
//! timestamps (the odometry poses inside `[t_start, t_end]`, plus both ends).
//! Errors are measured by default at the window's barycentre: the translation
//! error is `|T̂(c) − T(c)|` for the odometry centroid `c`, which is the
//! translation error in the paper's re-centred frame and does not grow with
//! the distance between the window and the odometry's arbitrary origin.
//! [`ErrorAt::End`] measures it at the odometry position of the window's last
//! sample instead, where a filter makes its estimate (the paper scores its
//! particle filter by the last sensor pose). A window is
//! correct when that error is below 1 m and its yaw error below 12°;
//! precision = correct / found and recall = correct / windows inside the map.

pub mod metrics;

use crate::io::results::ResultRow;
use crate::map::MagneticMap;
use crate::trajectory::Trajectory;
use crate::transform::{GravityTransform, angle_diff};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::Serialize;

pub use metrics::Stats;

/// Where along the window the translation error is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum ErrorAt {
    /// At the odometry centroid of the window (MagHT's re-centred frame).
    #[default]
    Centroid,
    /// At the odometry position of the window's last sample (`t_end`): the
    /// error of the last sensor position, as the paper scores its particle
    /// filter. With drift-free odometry this is the distance to the
    /// ground-truth position at `t_end`.
    End,
}

/// Thresholds and the definition of "inside the map".
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EvalOptions {
    /// Largest translation error of a correct window (m). Contract: 1.
    pub max_translation: f64,
    /// Largest yaw error of a correct window (rad). Contract: 12°.
    pub max_yaw: f64,
    /// A ground-truth position is covered by the map when a node lies within
    /// this distance (m).
    pub inside_radius: f64,
    /// A window is inside the map when at least this fraction of its
    /// ground-truth positions is covered.
    pub inside_fraction: f64,
    /// Where the translation error is measured.
    pub at: ErrorAt,
}

impl EvalOptions {
    /// Checks every option: thresholds and radius positive and finite, the
    /// fraction within [0, 1] (a NaN threshold would silently score every
    /// window wrong).
    pub fn validate(&self) -> crate::error::Result<()> {
        for (field, v) in [
            ("max_translation", self.max_translation),
            ("max_yaw", self.max_yaw),
            ("inside_radius", self.inside_radius),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(crate::error::Error::param(
                    field,
                    format!("must be a positive number, got {v}"),
                ));
            }
        }
        if !(0.0..=1.0).contains(&self.inside_fraction) {
            return Err(crate::error::Error::param(
                "inside_fraction",
                format!("must be within [0, 1], got {}", self.inside_fraction),
            ));
        }
        Ok(())
    }
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            max_translation: 1.0,
            max_yaw: 12f64.to_radians(),
            inside_radius: 1.0,
            inside_fraction: 0.5,
            at: ErrorAt::Centroid,
        }
    }
}

/// The evaluation of one window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindowEval {
    /// Window index.
    pub window: usize,
    /// Whether the localizer reported a pose.
    pub found: bool,
    /// Whether ground truth covers the window (otherwise it is not scored).
    pub has_truth: bool,
    /// Whether the window lies inside the map.
    pub inside: bool,
    /// Whether the reported pose is correct.
    pub correct: bool,
    /// Translation error at the point [`EvalOptions::at`] names (m), when
    /// found.
    pub translation_error: Option<f64>,
    /// Absolute yaw error (rad), when found.
    pub yaw_error: Option<f64>,
    /// The true `T_wa`.
    pub truth: Option<GravityTransform>,
}

/// The summary `maght eval` prints and writes as JSON.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// Windows in the results file.
    pub windows: usize,
    /// Windows covered by ground truth (the others are not scored).
    pub evaluated: usize,
    /// Evaluated windows inside the map.
    pub inside: usize,
    /// Evaluated windows with status `found`.
    pub found: usize,
    /// Found windows that are correct.
    pub correct: usize,
    /// Found windows that are wrong (false positives).
    pub false_positives: usize,
    /// Found windows outside the map (all of them false positives).
    pub found_outside: usize,
    /// correct / inside.
    pub recall: f64,
    /// correct / found.
    pub precision: f64,
    /// Translation error of correct windows (m).
    pub translation: Stats,
    /// Yaw error of correct windows (degrees).
    pub yaw_deg: Stats,
    /// Translation error of all found windows (m).
    pub translation_all_found: Stats,
    /// Yaw error of all found windows (degrees).
    pub yaw_deg_all_found: Stats,
    /// The options used.
    pub options: EvalOptions,
}

/// The true `T_wa` of the window `[t_start, t_end]` and the odometry
/// centroid, or `None` when ground truth does not cover it.
pub fn true_transform(
    odometry: &Trajectory,
    ground_truth: &Trajectory,
    t_start: f64,
    t_end: f64,
) -> Option<(GravityTransform, Vector3<f64>)> {
    align_window(odometry, ground_truth, t_start, t_end, |i| {
        position_pair(odometry, ground_truth, odometry.poses[i].t)
    })
}

/// The odometry and ground-truth positions at time `t`, when both cover it.
fn position_pair(
    odometry: &Trajectory,
    ground_truth: &Trajectory,
    t: f64,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    Some((
        odometry.interpolate(t)?.position,
        ground_truth.interpolate(t)?.position,
    ))
}

/// [`true_transform`] with the pairs at the odometry's own poses given by
/// `pair_at(pose index)`: computed on the spot for one window, looked up in
/// a [`Tables`] shared by the windows of a recording (they overlap by
/// `length − stride`, so each pose is in about `length / stride` windows).
/// Both ends are interpolated here, as they are no odometry pose.
fn align_window(
    odometry: &Trajectory,
    ground_truth: &Trajectory,
    t_start: f64,
    t_end: f64,
    pair_at: impl Fn(usize) -> Option<(Vector3<f64>, Vector3<f64>)>,
) -> Option<(GravityTransform, Vector3<f64>)> {
    let lo = odometry.poses.partition_point(|p| p.t < t_start);
    let hi = odometry.poses.partition_point(|p| p.t <= t_end).max(lo);
    let inner = (lo..hi).filter(|&i| {
        let t = odometry.poses[i].t;
        t > t_start && t < t_end
    });
    let mut times = 1;
    let mut from = Vec::with_capacity(hi - lo + 2);
    let mut to = Vec::with_capacity(hi - lo + 2);
    let mut push = |pair: Option<(Vector3<f64>, Vector3<f64>)>| {
        if let Some((o, g)) = pair {
            from.push(o);
            to.push(g);
        }
    };
    push(position_pair(odometry, ground_truth, t_start));
    for i in inner {
        times += 1;
        push(pair_at(i));
    }
    if t_end > t_start {
        times += 1;
        push(position_pair(odometry, ground_truth, t_end));
    }
    // Require ground truth over most of the window, not a sliver of it.
    if from.len() < 2 || from.len() * 10 < times * 9 {
        return None;
    }
    let centroid = from.iter().sum::<Vector3<f64>>() / from.len() as f64;
    Some((GravityTransform::align(&from, &to)?, centroid))
}

/// What the windows of one recording share, computed once: the position
/// pairs at every odometry pose, and how many ground-truth poses up to each
/// one lie within the inside radius of the map (a prefix count, so a
/// window's count is one subtraction instead of a tree query per pose).
struct Tables {
    pairs: Vec<Option<(Vector3<f64>, Vector3<f64>)>>,
    inside_before: Option<Vec<u32>>,
}

impl Tables {
    fn new(
        odometry: &Trajectory,
        ground_truth: &Trajectory,
        map: Option<&MagneticMap>,
        r2: f64,
    ) -> Self {
        let pairs = odometry
            .poses
            .par_iter()
            .map(|p| position_pair(odometry, ground_truth, p.t))
            .collect();
        let inside_before = map.map(|m| {
            let pts: Vec<[f64; 3]> = m.positions.iter().map(|p| [p.x, p.y, p.z]).collect();
            let tree =
                ImmutableKdTree::<f64, 3>::new_from_slice(&pts).expect("map size checked on read");
            let inside: Vec<bool> = ground_truth
                .poses
                .par_iter()
                .map(|p| {
                    let q = p.position;
                    tree.query(&[q.x, q.y, q.z])
                        .nearest_one::<SquaredEuclidean<f64>>()
                        .execute()
                        .distance
                        <= r2
                })
                .collect();
            std::iter::once(0)
                .chain(inside.iter().scan(0u32, |n, &b| {
                    *n += u32::from(b);
                    Some(*n)
                }))
                .collect()
        });
        Tables {
            pairs,
            inside_before,
        }
    }
}

/// Evaluates results against ground truth. Without a map every evaluated
/// window counts as inside.
pub fn evaluate(
    results: &[ResultRow],
    odometry: &Trajectory,
    ground_truth: &Trajectory,
    map: Option<&MagneticMap>,
    options: &EvalOptions,
) -> (EvalReport, Vec<WindowEval>) {
    let r2 = options.inside_radius * options.inside_radius;
    let tables = Tables::new(odometry, ground_truth, map, r2);
    // Windows are scored independently; `par_iter().collect()` keeps their
    // order, so the report does not depend on the thread count.
    let evals: Vec<WindowEval> = results
        .par_iter()
        .map(|r| {
            // The point the error is measured at rides along with the truth;
            // a window whose last sample the odometry does not cover cannot
            // be scored at its end.
            let truth = align_window(odometry, ground_truth, r.t_start, r.t_end, |i| {
                tables.pairs[i]
            })
            .and_then(|(t, c)| match options.at {
                ErrorAt::Centroid => Some((t, c)),
                ErrorAt::End => odometry.interpolate(r.t_end).map(|p| (t, p.position)),
            });
            let inside = match (&tables.inside_before, &truth) {
                (_, None) => false,
                (None, Some(_)) => true,
                (Some(before), Some(_)) => {
                    let lo = ground_truth.poses.partition_point(|p| p.t < r.t_start);
                    let hi = ground_truth
                        .poses
                        .partition_point(|p| p.t <= r.t_end)
                        .max(lo);
                    let covered = (before[hi] - before[lo]) as usize;
                    hi > lo && covered as f64 >= options.inside_fraction * (hi - lo) as f64
                }
            };
            let (mut te, mut ye, mut correct) = (None, None, false);
            if let (Some(est), Some((t, c))) = (r.pose, truth) {
                let e_t = (est.apply(c) - t.apply(c)).norm();
                let e_y = angle_diff(est.yaw, t.yaw).abs();
                correct = e_t < options.max_translation && e_y < options.max_yaw;
                te = Some(e_t);
                ye = Some(e_y);
            }
            WindowEval {
                window: r.window,
                found: r.pose.is_some(),
                has_truth: truth.is_some(),
                inside,
                correct,
                translation_error: te,
                yaw_error: ye,
                truth: truth.map(|(t, _)| t),
            }
        })
        .collect();
    (summarize(&evals, results.len(), options), evals)
}

/// The report over per-window evaluations.
pub fn summarize(evals: &[WindowEval], windows: usize, options: &EvalOptions) -> EvalReport {
    let scored: Vec<&WindowEval> = evals.iter().filter(|e| e.has_truth).collect();
    let inside = scored.iter().filter(|e| e.inside).count();
    let found = scored.iter().filter(|e| e.found).count();
    let correct = scored.iter().filter(|e| e.correct).count();
    let found_outside = scored.iter().filter(|e| e.found && !e.inside).count();
    let pick = |only_correct: bool, f: &dyn Fn(&WindowEval) -> Option<f64>| -> Vec<f64> {
        scored
            .iter()
            .filter(|e| e.found && (!only_correct || e.correct))
            .filter_map(|e| f(e))
            .collect()
    };
    let trans = |e: &WindowEval| e.translation_error;
    let yaw = |e: &WindowEval| e.yaw_error.map(f64::to_degrees);
    EvalReport {
        windows,
        evaluated: scored.len(),
        inside,
        found,
        correct,
        false_positives: found - correct,
        found_outside,
        recall: ratio(correct, inside),
        precision: ratio(correct, found),
        translation: Stats::of(&pick(true, &trans)),
        yaw_deg: Stats::of(&pick(true, &yaw)),
        translation_all_found: Stats::of(&pick(false, &trans)),
        yaw_deg_all_found: Stats::of(&pick(false, &yaw)),
        options: *options,
    }
}

/// `a / b`, or 0 when `b` is 0 (no windows: nothing recalled, nothing precise).
fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

impl EvalReport {
    /// A human-readable table.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let line = |s: &mut String, k: &str, v: String| s.push_str(&format!("{k:<28}{v}\n"));
        line(&mut s, "windows", self.windows.to_string());
        line(
            &mut s,
            "evaluated (ground truth)",
            self.evaluated.to_string(),
        );
        line(&mut s, "inside map", self.inside.to_string());
        line(&mut s, "found", self.found.to_string());
        line(&mut s, "correct", self.correct.to_string());
        line(&mut s, "false positives", self.false_positives.to_string());
        line(&mut s, "recall", format!("{:.4}", self.recall));
        line(&mut s, "precision", format!("{:.4}", self.precision));
        s.push_str(
            "\nerrors of correct windows   median     mean     rmse      std      min      max\n",
        );
        for (name, st) in [
            ("translation (m)", &self.translation),
            ("yaw (deg)", &self.yaw_deg),
        ] {
            s.push_str(&format!(
                "  {name:<26}{:>6.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3}\n",
                st.median, st.mean, st.rmse, st.std, st.min, st.max
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::StampedPose;
    use nalgebra::UnitQuaternion;

    /// A straight 10 m walk along x over 10 s, odometry = ground truth.
    fn line() -> Trajectory {
        Trajectory::new(
            (0..=100)
                .map(|i| StampedPose {
                    t: i as f64 * 0.1,
                    position: Vector3::new(i as f64 * 0.1, 0.0, 1.0),
                    rotation: UnitQuaternion::identity(),
                })
                .collect(),
        )
    }

    /// The windows of a recording share [`Tables`]; each window scored on
    /// its own (the contract's definition, written out: a tree query per
    /// ground-truth pose, pairs interpolated per window) must give the same
    /// truth and the same inside decision, bit for bit. Ground truth with a
    /// gap, odometry past its end, a map that covers part of the walk,
    /// windows that overlap, start and end between poses or are empty.
    #[test]
    fn shared_tables_score_every_window_as_the_definition_does() {
        let odo = Trajectory::new(
            (0..=400)
                .map(|i| {
                    let t = i as f64 * 0.1;
                    StampedPose {
                        t,
                        position: Vector3::new(t.cos() * 3.0, t.sin() * 2.0 + 0.05 * t, 1.0),
                        rotation: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3 * t),
                    }
                })
                .collect(),
        );
        let shift = GravityTransform::new(1.5, -2.0, 0.2, 0.7);
        let gt = Trajectory::new(
            odo.poses
                .iter()
                .filter(|p| !(12.0..15.0).contains(&p.t) && p.t < 37.0)
                .map(|p| StampedPose {
                    t: p.t + 0.03,
                    position: shift.apply(p.position),
                    rotation: p.rotation,
                })
                .collect(),
        );
        let nodes: Vec<Vector3<f64>> = gt
            .poses
            .iter()
            .step_by(7)
            .filter(|p| p.position.x > 0.5)
            .map(|p| p.position)
            .collect();
        let map = MagneticMap::new(nodes.clone(), vec![Vector3::zeros(); nodes.len()]);
        let rows: Vec<ResultRow> = (0..90)
            .map(|k| {
                let t_start = k as f64 * 0.43;
                ResultRow {
                    window: k,
                    t_start,
                    t_end: t_start + [0.0, 0.05, 4.1, 9.7][k % 4],
                    pose: Some(shift),
                }
            })
            .collect();
        let options = EvalOptions::default();
        let r2 = options.inside_radius.powi(2);
        let (_, evals) = evaluate(&rows, &odo, &gt, Some(&map), &options);
        let (mut inside, mut scored) = (0, 0);
        for (r, e) in rows.iter().zip(&evals) {
            let truth = true_transform(&odo, &gt, r.t_start, r.t_end);
            assert_eq!(e.truth, truth.map(|(t, _)| t), "window {}", r.window);
            let poses = gt.between(r.t_start, r.t_end);
            let covered = poses
                .iter()
                .filter(|p| nodes.iter().any(|n| (n - p.position).norm_squared() <= r2))
                .count();
            let want = truth.is_some()
                && !poses.is_empty()
                && covered as f64 >= options.inside_fraction * poses.len() as f64;
            assert_eq!(e.inside, want, "window {}", r.window);
            inside += usize::from(want);
            scored += usize::from(truth.is_some());
        }
        // The cases are all there: windows inside, outside, and unscored.
        assert!(
            inside > 5 && scored > inside && scored < rows.len(),
            "{inside} {scored}"
        );
    }

    #[test]
    fn error_at_end_measures_the_last_sample() {
        let odo = line();
        // An estimate exact at the walk's end (10, 0, 1) but turned by δ
        // about it: T̂(p) = Rz(δ)(p − e) + e.
        let delta = 4f64.to_radians();
        let end = Vector3::new(10.0, 0.0, 1.0);
        let turn = GravityTransform::new(0.0, 0.0, 0.0, delta);
        let t = end - turn.rotate(end);
        let est = GravityTransform::new(t.x, t.y, t.z, delta);
        let rows = [ResultRow {
            window: 0,
            t_start: 0.0,
            t_end: 10.0,
            pose: Some(est),
        }];
        let error = |at| {
            let options = EvalOptions {
                at,
                ..EvalOptions::default()
            };
            let (_, evals) = evaluate(&rows, &odo, &odo, None, &options);
            (
                evals[0].translation_error.unwrap(),
                evals[0].yaw_error.unwrap(),
            )
        };
        let (centroid, yaw_c) = error(ErrorAt::Centroid);
        let (at_end, yaw_e) = error(ErrorAt::End);
        // The centroid (5, 0, 1) is 5 m from the pivot: a chord of 2·5·sin(δ/2).
        assert!(
            (centroid - 10.0 * (delta / 2.0).sin()).abs() < 1e-9,
            "{centroid}"
        );
        assert!(at_end < 1e-9, "{at_end}");
        // The yaw error does not depend on where the translation is measured.
        assert!((yaw_c - delta).abs() < 1e-12 && (yaw_e - delta).abs() < 1e-12);
        // Past the odometry's end the last sample cannot be placed: not scored.
        let late = [ResultRow {
            t_end: 12.0,
            ..rows[0]
        }];
        let options = EvalOptions {
            at: ErrorAt::End,
            ..EvalOptions::default()
        };
        let (report, evals) = evaluate(&late, &odo, &odo, None, &options);
        assert!(!evals[0].has_truth && report.evaluated == 0);
    }
}
