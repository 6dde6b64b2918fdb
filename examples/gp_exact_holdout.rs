//! Could any Gaussian process beat the kernel regression on a walk's
//! held-out passes? Issue R2 asks for a GP map whose held-out RMSE is at most
//! the kernel regression's on every real walk; this answers it with the
//! **exact** GP (no basis, no tiles: the surveys are small enough), so that
//! neither the reduced-rank approximation nor the tiling can be the reason.
//!
//! ```sh
//! cargo run --release --example gp_exact_holdout -- SURVEY_DIR QUERY_DIR LAMBDA
//! ```
//!
//! `SURVEY_DIR` and `QUERY_DIR` as for `gp_holdout` (survey and later walk,
//! `gt.tum` + `mag.csv` each); every fifth query sample inside the kernel
//! map's support (1.5 λ horizontally, λ/2 vertically of a survey sample) is
//! predicted at its reference position from the survey alone. Printed:
//! the kernel regression of `maght map build --method kernel` (bandwidth λ),
//! then GPs whose hyperparameters maximise the exact log marginal likelihood
//! (a coordinate search in log space, deterministic) under four priors:
//!
//! - `curl-free`: the field is `−∇φ` with `φ` linear + SE, as in
//!   `maght map build` ([`maght::map::gp`]): per SE term `(ξ, l)`, the field
//!   covariance `ξ exp(−r²/2l²) (I − r rᵀ / l²)`;
//! - `curl-free, two SE terms`: the same with a second, independent
//!   `(ξ₂, l₂)` (a building's slow field beside its near-source steel);
//! - `independent`: each field component its own SE process,
//!   `ξ exp(−r²/2l²) I` (no physics; what a kernel smoother assumes);
//! - `independent, two SE terms`.
//!
//! Every prior has the constant field of variance 650 µT² per component and
//! white noise. Then, for the fitted curl-free GP: the same with l set to
//! 0.3 … 2 m, and with the noise variance multiplied by 2 … 16.
//!
//! With `--squares SIDE` it instead fits the curl-free GP alone to each of
//! the three most-sampled `SIDE` × `SIDE` m squares of the survey (no
//! held-out scoring): the length scale the data of a patch of that size
//! ask for, without the box and basis of `maght map build`'s fit.
//!
//! Each row prints the log marginal likelihood (up to the constant) and the
//! held-out RMSE (µT per component, against the measured field: it includes
//! the query's own noise).
use maght::map::kernel::{KernelRegression, Support};
use maght::recording::PlacedSample;
use maght::testkit::placed_at_ground_truth;
use nalgebra::{Cholesky, DMatrix, DVector, Dyn, Matrix3, Vector3};
use std::path::Path;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// Prior variance of each constant-field component (µT², as `maght map build`).
const SIGMA2_LIN: f64 = 650.0;

/// A prior: SE terms `(ξ µT², l m)`, the noise variance (µT²), and whether
/// the field is curl-free (the gradient of an SE potential) or has
/// independent components.
#[derive(Debug, Clone)]
struct Prior {
    terms: Vec<(f64, f64)>,
    noise: f64,
    curl_free: bool,
}

impl Prior {
    /// The field's prior covariance between `x` and `y`.
    fn covariance(&self, x: &Vector3<f64>, y: &Vector3<f64>) -> Matrix3<f64> {
        let r = x - y;
        let mut c = Matrix3::identity() * SIGMA2_LIN;
        for &(xi, l) in &self.terms {
            let l2 = l * l;
            let k = xi * (-r.norm_squared() / (2.0 * l2)).exp();
            c += if self.curl_free {
                (Matrix3::identity() - r * r.transpose() / l2) * k
            } else {
                Matrix3::identity() * k
            };
        }
        c
    }

    /// The Cholesky factor of the noisy observations' covariance, and the
    /// observations stacked (three per sample).
    fn factor(&self, survey: &[PlacedSample]) -> Option<(Cholesky<f64, Dyn>, DVector<f64>)> {
        let n = 3 * survey.len();
        let mut k = DMatrix::zeros(n, n);
        let mut y = DVector::zeros(n);
        for (i, a) in survey.iter().enumerate() {
            y.fixed_rows_mut::<3>(3 * i).copy_from(&a.field);
            for (j, b) in survey.iter().enumerate().take(i + 1) {
                let c = self.covariance(&a.position, &b.position);
                k.fixed_view_mut::<3, 3>(3 * i, 3 * j).copy_from(&c);
                k.fixed_view_mut::<3, 3>(3 * j, 3 * i)
                    .copy_from(&c.transpose());
            }
            for d in 0..3 {
                k[(3 * i + d, 3 * i + d)] += self.noise;
            }
        }
        Some((k.cholesky()?, y))
    }

    /// `log p(y)` up to its constant; −∞ where the covariance is singular.
    fn log_likelihood(&self, survey: &[PlacedSample]) -> f64 {
        let Some((chol, y)) = self.factor(survey) else {
            return f64::NEG_INFINITY;
        };
        -0.5 * (y.dot(&chol.solve(&y)) + chol.ln_determinant())
    }

    /// The posterior mean of the field at `points`.
    fn predict(&self, survey: &[PlacedSample], points: &[Vector3<f64>]) -> Res<Vec<Vector3<f64>>> {
        let (chol, y) = self
            .factor(survey)
            .ok_or("covariance not positive definite")?;
        let alpha = chol.solve(&y);
        Ok(points
            .iter()
            .map(|x| {
                survey
                    .iter()
                    .enumerate()
                    .map(|(i, b)| self.covariance(x, &b.position) * alpha.fixed_rows::<3>(3 * i))
                    .sum()
            })
            .collect())
    }
}

/// Maximises the log likelihood by coordinate search on the logarithms of
/// every ξ, l and the noise (steps e^±0.7 halved five times; ξ in
/// [0.09, 3600] µT², l in [0.1, 8] m, noise in [0.01, 25] µT²).
fn fit(mut prior: Prior, survey: &[PlacedSample]) -> (Prior, f64) {
    let mut best = prior.log_likelihood(survey);
    let mut step = 0.7f64;
    let dims = 2 * prior.terms.len() + 1;
    for _ in 0..6 {
        let mut improved = true;
        while improved {
            improved = false;
            for p in 0..dims {
                for sign in [1.0, -1.0] {
                    let mut t = prior.clone();
                    let f = (sign * step).exp();
                    if p == dims - 1 {
                        t.noise = (t.noise * f).clamp(0.01, 25.0);
                    } else if p % 2 == 0 {
                        t.terms[p / 2].0 = (t.terms[p / 2].0 * f).clamp(0.09, 3600.0);
                    } else {
                        t.terms[p / 2].1 = (t.terms[p / 2].1 * f).clamp(0.1, 8.0);
                    }
                    let v = t.log_likelihood(survey);
                    if v > best + 1e-6 {
                        (best, prior, improved) = (v, t, true);
                    }
                }
            }
        }
        step *= 0.5;
    }
    (prior, best)
}

fn rmse(pred: &[Vector3<f64>], truth: &[Vector3<f64>]) -> f64 {
    let e: f64 = pred
        .iter()
        .zip(truth)
        .map(|(a, b)| (a - b).norm_squared())
        .sum();
    (e / (3 * pred.len().max(1)) as f64).sqrt()
}

fn describe(p: &Prior) -> String {
    let terms: Vec<String> = p
        .terms
        .iter()
        .map(|(xi, l)| format!("√ξ {:.2} µT, l {:.2} m", xi.sqrt(), l))
        .collect();
    format!("{}; noise {:.2} µT", terms.join(" + "), p.noise.sqrt())
}

/// The samples' variance about their mean, per component (µT²): where
/// every fit starts.
fn variance(samples: &[PlacedSample]) -> f64 {
    let n = samples.len().max(1) as f64;
    let mean: Vector3<f64> = samples.iter().map(|s| s.field).sum::<Vector3<f64>>() / n;
    samples
        .iter()
        .map(|s| (s.field - mean).norm_squared())
        .sum::<f64>()
        / (3.0 * n)
}

/// `--squares SIDE`: the curl-free GP fitted alone to each of the three
/// most-sampled squares of a grid of side `SIDE` (at most 500 samples
/// each, by a fixed stride): how the length scale found depends on the
/// size of the data's patch, with no box and no basis.
fn fit_squares(survey: &[PlacedSample], side: f64) -> Res<()> {
    let mut cells: std::collections::BTreeMap<(i64, i64), Vec<PlacedSample>> = Default::default();
    for s in survey {
        let key = (
            (s.position.x / side).floor() as i64,
            (s.position.y / side).floor() as i64,
        );
        cells.entry(key).or_default().push(*s);
    }
    let mut squares: Vec<_> = cells.into_values().collect();
    // Most samples first; the map's key order breaks ties.
    squares.sort_by_key(|c| std::cmp::Reverse(c.len()));
    for square in squares.iter().take(3) {
        let stride = square.len().div_ceil(500);
        let used: Vec<PlacedSample> = square.iter().step_by(stride).copied().collect();
        let start = Prior {
            terms: vec![(variance(&used), 0.5)],
            noise: 1.0,
            curl_free: true,
        };
        let (prior, ll) = fit(start, &used);
        println!(
            "square of {side} m, {} of its {} samples: {}; log likelihood {ll:.1}",
            used.len(),
            square.len(),
            describe(&prior)
        );
    }
    Ok(())
}

fn main() -> Res<()> {
    let args: Vec<String> = std::env::args().collect();
    if !(args.len() == 4 || args.len() == 6 && args[4] == "--squares") {
        return Err("usage: gp_exact_holdout SURVEY_DIR QUERY_DIR LAMBDA [--squares SIDE]".into());
    }
    let lambda: f64 = args[3].parse()?;
    let survey = placed_at_ground_truth(Path::new(&args[1]), lambda)?;
    if let Some(side) = args.get(5).filter(|_| args[4] == "--squares") {
        return fit_squares(&survey, side.parse()?);
    }
    let query: Vec<PlacedSample> = placed_at_ground_truth(Path::new(&args[2]), lambda)?
        .into_iter()
        .step_by(5)
        .collect();
    let kernel = KernelRegression::new(&survey, lambda, 3.0)?;
    let support = Support::new(&survey, lambda, 1.5 * lambda, 0.5 * lambda)?;
    let mut points = Vec::new();
    let mut truth = Vec::new();
    let mut kernel_pred = Vec::new();
    for q in &query {
        if let Some(e) = kernel
            .estimate(&q.position)
            .filter(|_| support.covers(&q.position))
        {
            points.push(q.position);
            truth.push(q.field);
            kernel_pred.push(e.field);
        }
    }
    println!(
        "survey {} samples, {} held-out points",
        survey.len(),
        points.len()
    );
    println!("| model | hyperparameters | log likelihood | held-out RMSE (µT) |");
    println!("| --- | --- | --- | --- |");
    println!(
        "| kernel regression (bandwidth {lambda} m) | – | – | {:.3} |",
        rmse(&kernel_pred, &truth)
    );
    // Start every fit from the survey's variance about its mean.
    let var = variance(&survey);
    let row = |name: &str, prior: &Prior| -> Res<()> {
        let e = rmse(&prior.predict(&survey, &points)?, &truth);
        let ll = prior.log_likelihood(&survey);
        println!("| {name} | {} | {ll:.1} | {e:.3} |", describe(prior));
        Ok(())
    };
    let mut fitted_curl_free = None;
    for (name, curl_free, terms) in [
        ("curl-free", true, vec![(var, 0.5)]),
        (
            "curl-free, two SE terms",
            true,
            vec![(var / 2.0, 0.4), (var / 2.0, 1.5)],
        ),
        ("independent", false, vec![(var, 0.5)]),
        (
            "independent, two SE terms",
            false,
            vec![(var / 2.0, 0.4), (var / 2.0, 1.5)],
        ),
    ] {
        let start = Prior {
            terms,
            noise: 1.0,
            curl_free,
        };
        let (prior, _) = fit(start, &survey);
        row(&format!("{name}, fitted"), &prior)?;
        fitted_curl_free.get_or_insert(prior);
    }
    let fitted = fitted_curl_free.ok_or("no curl-free fit")?;
    for l in [0.3, 0.5, 0.8, 1.2, 2.0] {
        let prior = Prior {
            terms: vec![(fitted.terms[0].0, l)],
            ..fitted.clone()
        };
        row(&format!("curl-free, l = {l} m"), &prior)?;
    }
    for f in [2.0, 4.0, 8.0, 16.0] {
        let prior = Prior {
            noise: fitted.noise * f,
            ..fitted.clone()
        };
        row(&format!("curl-free, noise × {f}"), &prior)?;
    }
    Ok(())
}
