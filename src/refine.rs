//! Pose refinement: non-linear least squares on the field residuals after
//! the cluster estimate.
//!
//! The cluster centroid averages votes whose positions are lattice nodes, so
//! its error is of the order of a fraction of the lattice step (paper:
//! median 0.16 m, 1.08°); the paper names a non-linear refinement as the way
//! to improve it. Starting from the centroid, Levenberg–Marquardt minimises
//! `Σ ρ(|B_map(T p_i) − Rz(ψ) m_i|)` over the 4-DoF pose `T = (t, ψ)`,
//! with `B_map` the map's local physical field model
//! ([`FieldInterpolator`]), `p_i`, `m_i` the window's measurements and `ρ`
//! the Huber loss, which keeps a few bad measurements (a moved chair, a
//! passing trolley) from pulling the pose.
//!
//! Refinement may only improve the estimate: a result is kept when its
//! robust cost is lower than the centroid's and it stays within the
//! centroid's cluster (a shift of at most 2ε in translation and 2ε/r in
//! yaw); otherwise the centroid stands.

use crate::map::interp::FieldInterpolator;
use crate::transform::GravityTransform;
use nalgebra::{Matrix4, Vector3, Vector4};

/// Settings of the refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineOptions {
    /// Huber threshold on the residual norm (µT).
    pub huber: f64,
    /// Largest accepted translation change from the centroid (m).
    pub max_shift: f64,
    /// Largest accepted yaw change from the centroid (rad).
    pub max_turn: f64,
    /// Iteration limit.
    pub max_iterations: usize,
}

/// The outcome of a refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    /// The refined transform (or the initial one when it was not accepted).
    pub transform: GravityTransform,
    /// Whether the refined pose replaced the initial one.
    pub accepted: bool,
    /// RMS of the field residuals at the returned pose (µT), over the
    /// measurements inside the map.
    pub residual_rms: f64,
    /// Measurements inside the map at the returned pose.
    pub inside: usize,
}

/// Robust cost, RMS residual and number of measurements inside the map.
fn cost(
    interp: &FieldInterpolator,
    points: &[(Vector3<f64>, Vector3<f64>)],
    t: &GravityTransform,
    huber: f64,
) -> (f64, f64, usize) {
    let (mut c, mut sq, mut n) = (0.0, 0.0, 0);
    for (p, m) in points {
        if let Some(b) = interp.field(&t.apply(*p)) {
            let r = (b - t.rotate(*m)).norm();
            c += huber_rho(r, huber);
            sq += r * r;
            n += 1;
        }
    }
    let rms = if n > 0 {
        (sq / n as f64).sqrt()
    } else {
        f64::INFINITY
    };
    (c, rms, n)
}

fn huber_rho(r: f64, k: f64) -> f64 {
    if r <= k {
        0.5 * r * r
    } else {
        k * (r - 0.5 * k)
    }
}

/// Refines `initial` (mapping the measurement positions into the map frame
/// of `interp`). `points` are `(position, field)` pairs of the window's
/// measurements in the same frame the transform starts from.
pub fn refine(
    interp: &FieldInterpolator,
    points: &[(Vector3<f64>, Vector3<f64>)],
    initial: GravityTransform,
    options: &RefineOptions,
) -> Refined {
    let (c0, rms0, n0) = cost(interp, points, &initial, options.huber);
    let keep = Refined {
        transform: initial,
        accepted: false,
        residual_rms: rms0,
        inside: n0,
    };
    // Too few measurements on the map to say anything: keep the centroid.
    if n0 < 4 || n0 * 2 < points.len() {
        return keep;
    }
    let mut t = initial;
    let mut c = c0;
    let mut mu = 1e-3;
    let mut converged = false;
    for _ in 0..options.max_iterations {
        if converged {
            break;
        }
        let (s, co) = t.yaw.sin_cos();
        let mut h = Matrix4::<f64>::zeros();
        let mut g = Vector4::<f64>::zeros();
        for (p, m) in points {
            let q = t.apply(*p);
            let Some(f) = interp.sample(&q) else {
                continue;
            };
            let r = f.field - t.rotate(*m);
            let norm = r.norm();
            // IRLS weight of the Huber loss.
            let w = if norm <= options.huber {
                1.0
            } else {
                options.huber / norm
            };
            // d(Rz p)/dψ and d(Rz m)/dψ.
            let dp = Vector3::new(-s * p.x - co * p.y, co * p.x - s * p.y, 0.0);
            let dm = Vector3::new(-s * m.x - co * m.y, co * m.x - s * m.y, 0.0);
            let dpsi = f.jacobian * dp - dm;
            let mut jac = nalgebra::Matrix3x4::<f64>::zeros();
            jac.fixed_columns_mut::<3>(0).copy_from(&f.jacobian);
            jac.set_column(3, &dpsi);
            h += w * jac.transpose() * jac;
            g += w * jac.transpose() * r;
        }
        let mut improved = false;
        // Levenberg–Marquardt: grow the damping until a step lowers the cost.
        for _ in 0..8 {
            let mut damped = h;
            for k in 0..4 {
                damped[(k, k)] += mu * (h[(k, k)] + 1e-9);
            }
            let Some(step) = damped.cholesky().map(|ch| ch.solve(&(-g))) else {
                mu *= 10.0;
                continue;
            };
            let next =
                GravityTransform::new(t.x + step[0], t.y + step[1], t.z + step[2], t.yaw + step[3]);
            let (cn, _, nn) = cost(interp, points, &next, options.huber);
            if nn * 2 >= points.len() && cn < c {
                converged = step.fixed_rows::<3>(0).norm() < 1e-4 && step[3].abs() < 1e-5;
                t = next;
                c = cn;
                mu = (mu * 0.3).max(1e-7);
                improved = true;
                break;
            }
            mu *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let shift = (t.translation() - initial.translation()).norm();
    let turn = crate::transform::angle_diff(t.yaw, initial.yaw).abs();
    if c < c0 && shift <= options.max_shift && turn <= options.max_turn {
        let (_, rms, n) = cost(interp, points, &t, options.huber);
        Refined {
            transform: t,
            accepted: true,
            residual_rms: rms,
            inside: n,
        }
    } else {
        keep
    }
}
