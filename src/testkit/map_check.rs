//! Checks of a map against the truth, shared by the map-building tests and
//! `examples/map_build_report.rs`: held-out points, RMS errors, the simple
//! interpolators a map builder must beat (nearest sample, inverse-distance
//! weighting, local linear regression), and the exact Gaussian process on a
//! small case, against which the reduced-rank approximation is measured.

use super::{Survey, survey};
use crate::map::gp::{Basis, Domain, Hyper, NormalEquations};
use crate::recording::PlacedSample;
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Random held-out points near the walk: at random times, offset by up to
/// `reach` m horizontally and 5 cm vertically.
pub fn held_out(s: &Survey, n: usize, reach: f64, seed: u64) -> Vec<Vector3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (t0, t1) = s.poses.span().expect("test data");
    (0..n)
        .map(|_| {
            let p = s
                .poses
                .interpolate(rng.random_range(t0..t1))
                .expect("test data")
                .position;
            p + Vector3::new(
                rng.random_range(-reach..reach),
                rng.random_range(-reach..reach),
                rng.random_range(-0.05..0.05),
            )
        })
        .collect()
}

/// RMS over points and components of `predict − truth`.
pub fn rmse(
    points: &[Vector3<f64>],
    predict: impl Fn(&Vector3<f64>) -> Vector3<f64>,
    s: &Survey,
) -> f64 {
    let sum: f64 = points
        .iter()
        .map(|p| (predict(p) - s.field.field_at(p)).norm_squared())
        .sum();
    (sum / (3.0 * points.len() as f64)).sqrt()
}

/// The field of the nearest sample (the nearest-neighbour baseline).
pub fn nearest(samples: &[PlacedSample], p: &Vector3<f64>) -> Vector3<f64> {
    samples
        .iter()
        .min_by(|a, b| {
            (a.position - p)
                .norm_squared()
                .total_cmp(&(b.position - p).norm_squared())
        })
        .expect("test data")
        .field
}

/// Minimum distance from `p` to any sample.
pub fn distance_to_data(samples: &[PlacedSample], p: &Vector3<f64>) -> f64 {
    samples
        .iter()
        .map(|s| (s.position - p).norm())
        .fold(f64::INFINITY, f64::min)
}

/// A short noisy walk, and the exact GP posterior (full curl-free kernel
/// σ²_lin I + ∇∇ᵀ k_SE, no basis, no boundary) at 20 points up to 1 m from it.
pub struct ExactCase {
    /// The walk's samples.
    pub data: Vec<PlacedSample>,
    /// Where the posterior is compared.
    pub points: Vec<Vector3<f64>>,
    /// The exact posterior mean and std (µT, per component) at `points`.
    pub exact: Vec<(Vector3<f64>, f64)>,
    /// The samples' bounding box, lower corner.
    pub lo: Vector3<f64>,
    /// The samples' bounding box, upper corner.
    pub hi: Vector3<f64>,
}

/// [`ExactCase`] for `hyper`.
pub fn exact_case(hyper: &Hyper) -> ExactCase {
    let s = survey(2, 6.0, 4, 6.0, 25.0, 2f64.sqrt());
    let data = s.samples.clone();
    let (lo, hi) = data.iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(&p.position), hi.sup(&p.position)),
    );
    let n = 3 * data.len();
    let mut k = nalgebra::DMatrix::zeros(n, n);
    let mut y = nalgebra::DVector::zeros(n);
    for (i, a) in data.iter().enumerate() {
        for d in 0..3 {
            y[3 * i + d] = a.field[d];
        }
        for (j, b) in data.iter().enumerate() {
            let c = hyper.field_covariance(&a.position, &b.position);
            k.view_mut((3 * i, 3 * j), (3, 3)).copy_from(&c);
        }
    }
    for i in 0..n {
        k[(i, i)] += hyper.sigma2_noise;
    }
    let chol = k.cholesky().expect("test data");
    let alpha = chol.solve(&y);
    let points = held_out(&s, 20, 1.0, 8);
    let exact = points
        .iter()
        .map(|x| {
            let mut ks = nalgebra::DMatrix::zeros(n, 3);
            for (i, a) in data.iter().enumerate() {
                ks.view_mut((3 * i, 0), (3, 3))
                    .copy_from(&hyper.field_covariance(&a.position, x));
            }
            let mean = ks.transpose() * &alpha;
            let cov = hyper.field_covariance(x, x) - ks.transpose() * chol.solve(&ks);
            (
                Vector3::new(mean[0], mean[1], mean[2]),
                (cov.trace() / 3.0).sqrt(),
            )
        })
        .collect();
    ExactCase {
        data,
        points,
        exact,
        lo,
        hi,
    }
}

/// Largest mean difference (µT) and relative std difference of the
/// reduced-rank posterior on `domain` with `m` functions against the exact GP.
pub fn versus_exact(case: &ExactCase, hyper: &Hyper, domain: Domain, m: usize) -> (f64, f64) {
    let mut normal = NormalEquations::new(Basis::new(domain, m).expect("test data"));
    for p in &case.data {
        normal.push(&p.position, &p.field);
    }
    let post = normal.finish().posterior(hyper).expect("test data");
    let (mut worst_mean, mut worst_std) = (0.0f64, 0.0f64);
    for (x, (mean, std)) in case.points.iter().zip(&case.exact) {
        let p = post.predict(x);
        worst_mean = worst_mean.max((p.mean - mean).amax());
        worst_std = worst_std.max((p.std() - std).abs() / std);
    }
    (worst_mean, worst_std)
}

/// Inverse-distance weighting (power 2) of the `k` nearest samples.
pub fn idw(samples: &[PlacedSample], p: &Vector3<f64>, k: usize) -> Vector3<f64> {
    let near = k_nearest(samples, p, k);
    let (mut sum, mut wsum) = (Vector3::zeros(), 0.0);
    for (d2, s) in near {
        let w = 1.0 / d2.max(1e-12);
        sum += s.field * w;
        wsum += w;
    }
    sum / wsum
}

/// Local linear regression: the affine field `a + G (x − p)` fitted by least
/// squares to the `k` nearest samples, evaluated at `p`.
pub fn local_linear(samples: &[PlacedSample], p: &Vector3<f64>, k: usize) -> Vector3<f64> {
    let near = k_nearest(samples, p, k);
    let mut ata = nalgebra::Matrix4::<f64>::zeros();
    let mut atb = nalgebra::Matrix4x3::<f64>::zeros();
    for (_, s) in &near {
        let d = s.position - p;
        let row = nalgebra::Vector4::new(1.0, d.x, d.y, d.z);
        ata += row * row.transpose();
        atb += row * s.field.transpose();
    }
    // A little ridge: samples along a line leave the gradient across it unknown.
    ata +=
        nalgebra::Matrix4::from_diagonal(&nalgebra::Vector4::new(0.0, 1e-3, 1e-3, 1e-3)) * k as f64;
    let sol = ata.try_inverse().map(|inv| inv * atb).expect("test data");
    Vector3::new(sol[(0, 0)], sol[(0, 1)], sol[(0, 2)])
}

/// The `k` nearest samples to `p` with their squared distances.
pub fn k_nearest<'a>(
    samples: &'a [PlacedSample],
    p: &Vector3<f64>,
    k: usize,
) -> Vec<(f64, &'a PlacedSample)> {
    let mut all: Vec<(f64, &PlacedSample)> = samples
        .iter()
        .map(|s| ((s.position - p).norm_squared(), s))
        .collect();
    let k = k.min(all.len());
    all.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
    all.truncate(k);
    all
}
