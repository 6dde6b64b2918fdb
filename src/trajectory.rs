//! Timestamped 6-DoF poses and their interpolation (linear in position, slerp
//! in rotation), as the contract asks for odometry at magnetometer times.

use nalgebra::{UnitQuaternion, Vector3};

/// The pose of the sensor body at one instant: `p_frame = rotation · p_body + position`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedPose {
    /// Timestamp (s).
    pub t: f64,
    /// Body origin in the trajectory's frame (m).
    pub position: Vector3<f64>,
    /// Body-to-frame rotation.
    pub rotation: UnitQuaternion<f64>,
}

/// A trajectory: poses with strictly increasing timestamps.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    /// The poses, in time order.
    pub poses: Vec<StampedPose>,
}

impl Trajectory {
    /// A trajectory from poses in strictly increasing time order.
    pub fn new(poses: Vec<StampedPose>) -> Self {
        debug_assert!(poses.windows(2).all(|w| w[0].t < w[1].t));
        Self { poses }
    }

    /// First and last timestamp, `None` when empty.
    pub fn span(&self) -> Option<(f64, f64)> {
        Some((self.poses.first()?.t, self.poses.last()?.t))
    }

    /// The poses with `t0 <= t <= t1`, found by binary search (the poses
    /// are in time order), so that scoring a million windows stays linear.
    pub fn between(&self, t0: f64, t1: f64) -> &[StampedPose] {
        let lo = self.poses.partition_point(|p| p.t < t0);
        let hi = self.poses.partition_point(|p| p.t <= t1);
        &self.poses[lo..hi.max(lo)]
    }

    /// The pose at time `t`, interpolated linearly in position and by slerp
    /// in rotation between the two surrounding poses; `None` outside the span.
    pub fn interpolate(&self, t: f64) -> Option<StampedPose> {
        let (t0, t1) = self.span()?;
        if !(t >= t0 && t <= t1) {
            return None;
        }
        // Index of the first pose with timestamp > t.
        let hi = self.poses.partition_point(|p| p.t <= t);
        if hi == 0 {
            return Some(self.poses[0]);
        }
        if hi == self.poses.len() {
            return Some(*self.poses.last()?);
        }
        let (a, b) = (&self.poses[hi - 1], &self.poses[hi]);
        let u = (t - a.t) / (b.t - a.t);
        // try_slerp fails only for antipodal quaternions 180° apart, which no
        // odometry produces between consecutive poses; nlerp is a safe fallback.
        let rotation = a
            .rotation
            .try_slerp(&b.rotation, u, 1e-9)
            .unwrap_or_else(|| a.rotation.nlerp(&b.rotation, u));
        Some(StampedPose {
            t,
            position: a.position.lerp(&b.position, u),
            rotation,
        })
    }

    /// The recorded pose whose timestamp is nearest to `t` (the earlier on a
    /// tie); `None` outside the span. Poses written at these timestamps
    /// match another trajectory recorded on the same clock ticks exactly
    /// (`evo` associates timestamps within 0.01 s by default).
    pub fn nearest(&self, t: f64) -> Option<StampedPose> {
        let (t0, t1) = self.span()?;
        if !(t >= t0 && t <= t1) {
            return None;
        }
        let hi = self.poses.partition_point(|p| p.t <= t);
        let after = self
            .poses
            .get(hi)
            .filter(|b| b.t - t < t - self.poses[hi - 1].t);
        Some(*after.unwrap_or(&self.poses[hi - 1]))
    }

    /// Positions interpolated at each of `times` (skipping times outside the span).
    pub fn positions_at(&self, times: &[f64]) -> Vec<(f64, Vector3<f64>)> {
        times
            .iter()
            .filter_map(|&t| self.interpolate(t).map(|p| (t, p.position)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_is_the_closest_recorded_pose() {
        let traj = Trajectory::new(
            [0.0, 0.1, 0.25]
                .iter()
                .map(|&t| StampedPose {
                    t,
                    position: Vector3::new(t, 0.0, 0.0),
                    rotation: UnitQuaternion::identity(),
                })
                .collect(),
        );
        let at = |t: f64| traj.nearest(t).map(|p| p.t);
        assert_eq!(at(0.0), Some(0.0));
        assert_eq!(at(0.04), Some(0.0));
        assert_eq!(at(0.05), Some(0.0), "a tie goes to the earlier");
        assert_eq!(at(0.06), Some(0.1));
        assert_eq!(at(0.2), Some(0.25));
        assert_eq!(at(0.25), Some(0.25));
        assert_eq!(at(0.26), None);
        assert_eq!(at(-0.01), None);
        assert_eq!(at(f64::NAN), None);
        assert_eq!(Trajectory::default().nearest(0.0), None);
    }

    #[test]
    fn between_equals_a_linear_filter() {
        let poses: Vec<StampedPose> = (0..50)
            .map(|i| StampedPose {
                t: i as f64 * 0.1,
                position: Vector3::new(i as f64, 0.0, 0.0),
                rotation: UnitQuaternion::identity(),
            })
            .collect();
        let traj = Trajectory::new(poses.clone());
        for &(t0, t1) in &[
            (0.0, 4.9),
            (0.1, 0.1),
            (0.15, 1.05),
            (-1.0, 0.3),
            (4.0, 9.0),
            (2.0, 1.0),
            (6.0, 7.0),
        ] {
            let linear: Vec<StampedPose> = poses
                .iter()
                .copied()
                .filter(|p| p.t >= t0 && p.t <= t1)
                .collect();
            assert_eq!(traj.between(t0, t1), &linear[..], "[{t0}, {t1}]");
        }
    }

    #[test]
    fn interpolation_is_linear_and_slerped() {
        let a = StampedPose {
            t: 0.0,
            position: Vector3::zeros(),
            rotation: UnitQuaternion::identity(),
        };
        let b = StampedPose {
            t: 2.0,
            position: Vector3::new(2.0, 4.0, 0.0),
            rotation: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.0),
        };
        let traj = Trajectory::new(vec![a, b]);
        let mid = traj.interpolate(0.5).unwrap();
        assert!((mid.position - Vector3::new(0.5, 1.0, 0.0)).norm() < 1e-12);
        assert!((mid.rotation.angle() - 0.25).abs() < 1e-12);
        assert!(traj.interpolate(-0.1).is_none());
        assert!(traj.interpolate(2.1).is_none());
        assert_eq!(traj.interpolate(2.0).unwrap().position, b.position);
    }
}
