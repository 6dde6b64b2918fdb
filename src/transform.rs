//! The 4-DoF gravity transform `T = (x, y, z, yaw)` used everywhere in maght.
//!
//! Both the map frame `w` and every odometry frame `a` are gravity frames
//! (z up), so the transform between them has only a yaw rotation about z and
//! a translation (paper, section III-A). A transform named `map_from_odom`
//! maps a point as `p_map = Rz(yaw) · p_odom + (x, y, z)`, exactly the
//! contract's convention.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Wraps an angle into `[-π, π)`.
pub fn wrap_angle(angle: f64) -> f64 {
    let wrapped = (angle + PI).rem_euclid(2.0 * PI) - PI;
    // rem_euclid may return exactly 2π for tiny negative inputs due to
    // rounding, which would give +π; fold it back to keep the half-open range.
    if wrapped >= PI {
        wrapped - 2.0 * PI
    } else {
        wrapped
    }
}

/// The signed smallest difference `a - b` between two angles, in `[-π, π)`.
pub fn angle_diff(a: f64, b: f64) -> f64 {
    wrap_angle(a - b)
}

/// A gravity-preserving rigid transform: yaw about z, then a translation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GravityTransform {
    /// Translation x (m).
    pub x: f64,
    /// Translation y (m).
    pub y: f64,
    /// Translation z (m).
    pub z: f64,
    /// Rotation about z (rad), kept in `[-π, π)`.
    pub yaw: f64,
}

impl GravityTransform {
    /// The transform with the given translation and yaw (yaw is wrapped).
    pub fn new(x: f64, y: f64, z: f64, yaw: f64) -> Self {
        Self {
            x,
            y,
            z,
            yaw: wrap_angle(yaw),
        }
    }

    /// The identity transform.
    pub fn identity() -> Self {
        Self::new(0.0, 0.0, 0.0, 0.0)
    }

    /// A pure translation.
    pub fn from_translation(t: Vector3<f64>) -> Self {
        Self::new(t.x, t.y, t.z, 0.0)
    }

    /// The translation part.
    pub fn translation(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.z)
    }

    /// Rotates a vector by the yaw only (for directions such as magnetic fields).
    pub fn rotate(&self, v: Vector3<f64>) -> Vector3<f64> {
        let (s, c) = self.yaw.sin_cos();
        Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
    }

    /// Maps a point: `Rz(yaw) · p + t`.
    pub fn apply(&self, p: Vector3<f64>) -> Vector3<f64> {
        self.rotate(p) + self.translation()
    }

    /// `self ∘ rhs`: first `rhs`, then `self` (`a_from_c = a_from_b.compose(&b_from_c)`).
    pub fn compose(&self, rhs: &GravityTransform) -> GravityTransform {
        let t = self.apply(rhs.translation());
        GravityTransform::new(t.x, t.y, t.z, self.yaw + rhs.yaw)
    }

    /// The inverse transform (`b_from_a` from `a_from_b`).
    pub fn inverse(&self) -> GravityTransform {
        let inv_yaw = GravityTransform::new(0.0, 0.0, 0.0, -self.yaw);
        let t = -inv_yaw.rotate(self.translation());
        GravityTransform::new(t.x, t.y, t.z, -self.yaw)
    }

    /// The yaw as a rotation quaternion about z.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw)
    }

    /// The 4-DoF transform that best aligns `from` points onto `to` points in
    /// the least-squares sense (yaw + translation, no scale): the closed-form
    /// solution of `min Σ |Rz(ψ) a_i + t − b_i|²`.
    ///
    /// Returns `None` for empty input or mismatched lengths. With all points
    /// on a vertical line the yaw is unobservable and 0 is returned.
    pub fn align(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> Option<GravityTransform> {
        if from.is_empty() || from.len() != to.len() {
            return None;
        }
        let n = from.len() as f64;
        let ca = from.iter().sum::<Vector3<f64>>() / n;
        let cb = to.iter().sum::<Vector3<f64>>() / n;
        let (mut sin_sum, mut cos_sum) = (0.0, 0.0);
        for (a, b) in from.iter().zip(to) {
            let (a, b) = (a - ca, b - cb);
            cos_sum += a.x * b.x + a.y * b.y;
            sin_sum += a.x * b.y - a.y * b.x;
        }
        let yaw = sin_sum.atan2(cos_sum);
        let rot = GravityTransform::new(0.0, 0.0, 0.0, yaw);
        let t = cb - rot.rotate(ca);
        Some(GravityTransform::new(t.x, t.y, t.z, yaw))
    }
}

impl Default for GravityTransform {
    fn default() -> Self {
        Self::identity()
    }
}

/// The yaw (heading about z) of a full 3-D rotation, in `[-π, π)`: the angle
/// of the rotated x axis projected on the horizontal plane.
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let x = q * Vector3::x();
    wrap_angle(x.y.atan2(x.x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_is_half_open() {
        assert_eq!(wrap_angle(PI), -PI);
        assert_eq!(wrap_angle(-PI), -PI);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!(wrap_angle(-1e-18) < 0.0 || wrap_angle(-1e-18) == 0.0);
    }

    #[test]
    fn compose_matches_sequential_application() {
        let a = GravityTransform::new(1.0, -2.0, 0.5, 0.7);
        let b = GravityTransform::new(-3.0, 0.25, 2.0, 2.9);
        let p = Vector3::new(0.3, -0.4, 1.2);
        let lhs = a.compose(&b).apply(p);
        let rhs = a.apply(b.apply(p));
        assert!((lhs - rhs).norm() < 1e-12);
    }

    #[test]
    fn align_recovers_transform() {
        let truth = GravityTransform::new(4.0, -1.0, 0.3, -2.5);
        let from: Vec<_> = (0..10)
            .map(|i| Vector3::new(i as f64, (i * i) as f64 * 0.1, 0.05 * i as f64))
            .collect();
        let to: Vec<_> = from.iter().map(|p| truth.apply(*p)).collect();
        let est = GravityTransform::align(&from, &to).unwrap();
        assert!((est.translation() - truth.translation()).norm() < 1e-9);
        assert!(angle_diff(est.yaw, truth.yaw).abs() < 1e-12);
    }
}
