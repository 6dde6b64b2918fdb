//! Odometry with realistic drift, in a random gravity frame `a`.
//!
//! The paper's input trajectories come from monocular visual-inertial
//! odometry without loop closure. Such odometry keeps gravity (roll and
//! pitch are observable from the IMU) but drifts in the four unobservable
//! directions: yaw and position, and, for monocular vision, scale. The model
//! integrates the true displacements with those errors:
//!
//! `p̃_k = p̃_{k−1} + s_k · Rz(ψ_k) · (p_k − p_{k−1})`, `R̃_k = Rz(ψ_k) · R_k`
//!
//! with a yaw error `ψ_k` that grows linearly (a gyro bias left over by the
//! estimator) plus a random walk, and a scale `s_k = (1 + e)(1 + random
//! walk)`, then expresses them in `a` and adds white pose jitter. With the
//! defaults (scale error 0.3–0.8 %, yaw drift 0.8–1.6 °/min, a yaw random
//! walk of 0.03 °/√s, 3 mm and 0.05° jitter) the relative pose error over
//! 12 m of path is about (0.04–0.09 m, 0.15–0.3°), the range the paper
//! reports for its 1-, 2- and 4-camera VIO (section V-C-4).

use super::random::{Stream, normal, rng, sign, uniform};
use crate::trajectory::{StampedPose, Trajectory};
use crate::transform::GravityTransform;
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;
use std::f64::consts::PI;

/// Parameters of the odometry drift. `None` draws a value from the stated
/// default range (seeded).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DriftParams {
    /// Scale error e (fraction: 0.005 is 0.5 %); default: ±(0.3–0.8) %.
    pub scale_error: Option<f64>,
    /// Yaw drift rate (degrees per minute); default: ±(0.8–1.6) °/min.
    pub yaw_rate_deg_per_min: Option<f64>,
    /// Yaw random walk (degrees per √s).
    pub yaw_random_walk_deg: f64,
    /// Scale random walk (fraction per √s).
    pub scale_random_walk: f64,
    /// Vertical position random walk (m per √s).
    pub vertical_random_walk: f64,
    /// White position jitter (m, per axis).
    pub position_noise: f64,
    /// White attitude jitter (degrees, per axis).
    pub attitude_noise_deg: f64,
}

impl Default for DriftParams {
    fn default() -> Self {
        Self {
            scale_error: None,
            yaw_rate_deg_per_min: None,
            yaw_random_walk_deg: 0.03,
            scale_random_walk: 0.0001,
            vertical_random_walk: 0.002,
            position_noise: 0.003,
            attitude_noise_deg: 0.05,
        }
    }
}

impl DriftParams {
    /// Perfect odometry: no drift, no noise (the frame `a` is still random).
    pub fn none() -> Self {
        Self {
            scale_error: Some(0.0),
            yaw_rate_deg_per_min: Some(0.0),
            yaw_random_walk_deg: 0.0,
            scale_random_walk: 0.0,
            vertical_random_walk: 0.0,
            position_noise: 0.0,
            attitude_noise_deg: 0.0,
        }
    }
}

/// Relative pose error statistics over a fixed path length (evo's RPE with
/// `--delta` in metres): for pose pairs `(i, j)` that far apart along the
/// true path, the error of the odometry's relative pose `Q_i⁻¹Q_j` against
/// the true `P_i⁻¹P_j`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct RelativePoseError {
    /// Path length between the poses of a pair (m).
    pub delta: f64,
    /// Number of pairs.
    pub pairs: usize,
    /// Median translation error (m).
    pub translation_median: f64,
    /// Mean translation error (m).
    pub translation_mean: f64,
    /// Median rotation error (degrees).
    pub rotation_median_deg: f64,
    /// Mean rotation error (degrees).
    pub rotation_mean_deg: f64,
}

/// The drift a simulated odometry actually has.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DriftRealisation {
    /// The parameters it was drawn with.
    pub params: DriftParams,
    /// Scale error e (fraction).
    pub scale_error: f64,
    /// Yaw drift rate (degrees per minute).
    pub yaw_rate_deg_per_min: f64,
    /// Yaw error at the end of the recording (degrees).
    pub final_yaw_error_deg: f64,
    /// Scale factor at the end of the recording, `s_N`.
    pub final_scale: f64,
    /// Relative pose error over 12 m of path.
    pub rpe_12m: RelativePoseError,
}

/// The odometry of `ground_truth` (body poses in `w`): drifted body poses in
/// a random gravity frame `a`, the true `T_wa` at the start (the transform
/// that maps the first odometry pose onto the first true pose, jitter
/// aside), and the drift drawn.
pub(crate) fn odometry(
    ground_truth: &Trajectory,
    params: &DriftParams,
    seed: u64,
) -> (Trajectory, GravityTransform, DriftRealisation) {
    let mut r = rng(seed, Stream::Odometry);
    let map_from_odom = GravityTransform::new(
        uniform(&mut r, -50.0, 50.0),
        uniform(&mut r, -50.0, 50.0),
        uniform(&mut r, -3.0, 3.0),
        uniform(&mut r, -PI, PI),
    );
    let scale_error = params
        .scale_error
        .unwrap_or_else(|| sign(&mut r) * uniform(&mut r, 0.003, 0.008));
    let yaw_rate = params
        .yaw_rate_deg_per_min
        .unwrap_or_else(|| sign(&mut r) * uniform(&mut r, 0.8, 1.6));
    let odom_from_map = map_from_odom.inverse();
    let rot_am = odom_from_map.rotation();
    let mut poses = Vec::with_capacity(ground_truth.poses.len());
    let (mut yaw_rw, mut scale_rw) = (0.0, 0.0);
    let mut integrated = Vector3::zeros();
    let mut prev: Option<(StampedPose, f64)> = None;
    for p in &ground_truth.poses {
        let yaw_err = match prev {
            None => {
                integrated = p.position;
                0.0
            }
            Some((q, prev_yaw)) => {
                let dt = (p.t - q.t).max(0.0);
                yaw_rw += normal(&mut r) * params.yaw_random_walk_deg.to_radians() * dt.sqrt();
                scale_rw += normal(&mut r) * params.scale_random_walk * dt.sqrt();
                let dz = normal(&mut r) * params.vertical_random_walk * dt.sqrt();
                let yaw_err =
                    yaw_rate.to_radians() / 60.0 * (p.t - ground_truth.poses[0].t) + yaw_rw;
                let scale = (1.0 + scale_error) * (1.0 + scale_rw);
                // Rotate the displacement by the mean yaw error over the step.
                let step = GravityTransform::new(0.0, 0.0, 0.0, 0.5 * (yaw_err + prev_yaw))
                    .rotate(p.position - q.position);
                integrated += step * scale + Vector3::new(0.0, 0.0, dz);
                yaw_err
            }
        };
        let jitter =
            Vector3::new(normal(&mut r), normal(&mut r), normal(&mut r)) * params.position_noise;
        let att = Vector3::new(normal(&mut r), normal(&mut r), normal(&mut r))
            * params.attitude_noise_deg.to_radians();
        let rotation = rot_am
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_err)
            * p.rotation
            * UnitQuaternion::from_scaled_axis(att);
        poses.push(StampedPose {
            t: p.t,
            position: odom_from_map.apply(integrated) + jitter,
            rotation,
        });
        prev = Some((*p, yaw_err));
    }
    let odometry = Trajectory::new(poses);
    let final_yaw = prev.map_or(0.0, |(_, y)| y);
    let realisation = DriftRealisation {
        params: *params,
        scale_error,
        yaw_rate_deg_per_min: yaw_rate,
        final_yaw_error_deg: final_yaw.to_degrees(),
        final_scale: (1.0 + scale_error) * (1.0 + scale_rw),
        rpe_12m: relative_pose_error(ground_truth, &odometry, 12.0),
    };
    (odometry, map_from_odom, realisation)
}

/// The relative pose error of `estimate` against `truth` (same timestamps)
/// over `delta` metres of true path, for pairs starting at every pose.
pub fn relative_pose_error(
    truth: &Trajectory,
    estimate: &Trajectory,
    delta: f64,
) -> RelativePoseError {
    let (p, q) = (&truth.poses, &estimate.poses);
    let n = p.len().min(q.len());
    let mut path = vec![0.0; n];
    for k in 1..n {
        path[k] = path[k - 1] + (p[k].position - p[k - 1].position).norm();
    }
    let (mut trans, mut rot) = (Vec::new(), Vec::new());
    let mut j = 0;
    for i in 0..n {
        while j < n && path[j] - path[i] < delta {
            j += 1;
        }
        if j >= n {
            break;
        }
        let dt = p[i].rotation.inverse() * (p[j].position - p[i].position);
        let de = q[i].rotation.inverse() * (q[j].position - q[i].position);
        let rt = p[i].rotation.inverse() * p[j].rotation;
        let re = q[i].rotation.inverse() * q[j].rotation;
        trans.push((de - dt).norm());
        rot.push((rt.inverse() * re).angle().to_degrees());
    }
    let median = |v: &mut Vec<f64>| {
        if v.is_empty() {
            return 0.0;
        }
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mean = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    RelativePoseError {
        delta,
        pairs: trans.len(),
        translation_mean: mean(&trans),
        rotation_mean_deg: mean(&rot),
        translation_median: median(&mut trans),
        rotation_median_deg: median(&mut rot),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_walk() -> Trajectory {
        // 100 m around a 25 m square at 1.25 m/s, 30 Hz, facing forward.
        let n = 80 * 30;
        Trajectory::new(
            (0..n)
                .map(|k| {
                    let t = k as f64 / 30.0;
                    let s = 1.25 * t;
                    let side = ((s / 25.0) as usize) % 4;
                    let u = s % 25.0;
                    let (x, y, yaw) = match side {
                        0 => (u, 0.0, 0.0),
                        1 => (25.0, u, PI / 2.0),
                        2 => (25.0 - u, 25.0, PI),
                        _ => (0.0, 25.0 - u, -PI / 2.0),
                    };
                    StampedPose {
                        t,
                        position: Vector3::new(x, y, 1.6),
                        rotation: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
                    }
                })
                .collect(),
        )
    }

    #[test]
    fn perfect_odometry_is_a_rigid_copy() {
        let gt = square_walk();
        let (odo, t_wa, drift) = odometry(&gt, &DriftParams::none(), 3);
        for (o, g) in odo.poses.iter().zip(&gt.poses) {
            assert!((t_wa.apply(o.position) - g.position).norm() < 1e-9);
            let r = t_wa.rotation() * o.rotation;
            assert!(r.angle_to(&g.rotation) < 1e-9);
        }
        assert!(drift.rpe_12m.translation_median < 1e-9);
    }

    #[test]
    fn drift_has_the_stated_scale_and_yaw_rate() {
        let gt = square_walk();
        let params = DriftParams {
            scale_error: Some(0.01),
            yaw_rate_deg_per_min: Some(1.5),
            ..DriftParams::none()
        };
        let (odo, t_wa, drift) = odometry(&gt, &params, 3);
        // Path lengths differ by the scale error.
        let len = |t: &Trajectory| -> f64 {
            t.poses
                .windows(2)
                .map(|w| (w[1].position - w[0].position).norm())
                .sum()
        };
        assert!((len(&odo) / len(&gt) - 1.01).abs() < 1e-6);
        // The final yaw error is rate × duration.
        let duration_min = gt.poses.last().unwrap().t / 60.0;
        assert!((drift.final_yaw_error_deg - 1.5 * duration_min).abs() < 1e-9);
        let last = odo.poses.last().unwrap();
        let yaw_err = crate::transform::yaw_of(&(t_wa.rotation() * last.rotation))
            - crate::transform::yaw_of(&gt.poses.last().unwrap().rotation);
        assert!((yaw_err.to_degrees() - drift.final_yaw_error_deg).abs() < 1e-6);
        // RPE over 12 m: about 1 % of 12 m plus the yaw drift's lever arm.
        assert!(
            (0.1..0.2).contains(&drift.rpe_12m.translation_median),
            "{:?}",
            drift.rpe_12m
        );
    }
}
