//! Hyperparameter fit by marginal likelihood (`maght map build --fit`).
//!
//! The paper fixes the hyperparameters by hand; `--fit` instead maximises the
//! log marginal likelihood of the reduced-rank model
//! ([`Gram::log_marginal_likelihood`]) over `θ = (log σ²_SE, log l²,
//! log σ²_noise)`, σ²_lin staying fixed (a constant field is identified by
//! any data; its prior hardly matters).
//!
//! - **Data**: the `max_tiles` tiles holding the most samples, every
//!   `stride`-th of their samples so that at most `max_samples` are used in
//!   all. The objective is the sum of the tiles' log likelihoods (a composite
//!   likelihood: the overlaps count twice, which does not move the optimum
//!   much and keeps every tile's solve independent).
//! - **Cost**: `ΦᵀΦ`, `Φᵀy`, `yᵀy` depend only on the tile's basis, which
//!   depends only on its domain, so they are accumulated once; each
//!   evaluation is then one Cholesky factorisation per tile.
//! - **Optimiser**: Nelder–Mead (standard coefficients 1, 2, ½, ½) from the
//!   given hyperparameters with an initial step of ½ in each log parameter:
//!   derivative-free and robust to the flat, curved valleys of marginal
//!   likelihoods. Bounds are enforced by an infinite objective outside:
//!   σ² in [10⁻⁴, 10⁶]; l at least `2.5 / ω_max` (the highest basis
//!   frequency, so the truncated spectrum still holds the SE kernel's
//!   energy) and at most the tile core's smallest side.
//! - The domain (margin) is that of the starting length scale; the build
//!   that follows re-tiles with the fitted one.

use super::build::{BuildParams, Tiling};
use super::gp::{Basis, Gram, Hyper, NormalEquations};
use crate::error::{Error, Result};
use crate::recording::PlacedSample;
use rayon::prelude::*;

/// Options of the hyperparameter fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Most samples used in all (the rest are skipped by a fixed stride).
    pub max_samples: usize,
    /// Most tiles used (those with the most samples).
    pub max_tiles: usize,
    /// Most objective evaluations of Nelder–Mead.
    pub max_evaluations: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            max_samples: 20_000,
            max_tiles: 4,
            max_evaluations: 200,
        }
    }
}

/// What the fit found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitReport {
    /// The fitted hyperparameters (σ²_lin unchanged).
    pub hyper: Hyper,
    /// Summed log marginal likelihood at the starting hyperparameters.
    pub initial_log_likelihood: f64,
    /// Summed log marginal likelihood at the fitted hyperparameters.
    pub log_likelihood: f64,
    /// Objective evaluations used.
    pub evaluations: usize,
    /// Tiles used.
    pub tiles: usize,
    /// Samples used (summed over tiles).
    pub samples: usize,
    /// The range of l² the fit was allowed (m²): a fit ending at its lower
    /// end asks for more basis functions (`--basis`) or smaller tiles.
    pub l2_range: (f64, f64),
}

impl FitReport {
    /// Whether the fitted l² lies within 1 % of a bound of its range.
    pub fn l2_at_bound(&self) -> bool {
        let (lo, hi) = self.l2_range;
        self.hyper.l2 < lo * 1.01 || self.hyper.l2 > hi * 0.99
    }
}

fn hyper_at(start: &Hyper, theta: &[f64; 3]) -> Hyper {
    Hyper {
        sigma2_se: theta[0].exp(),
        l2: theta[1].exp(),
        sigma2_noise: theta[2].exp(),
        ..*start
    }
}

/// Fits σ²_SE, l² and σ²_noise to `samples` (see the module documentation),
/// starting from `params.hyper`.
pub fn fit_hyper(
    samples: &[PlacedSample],
    params: &BuildParams,
    options: &FitOptions,
) -> Result<FitReport> {
    params.validate()?;
    if options.max_samples == 0 || options.max_tiles == 0 {
        return Err(Error::param(
            "max_samples",
            "and max_tiles must be at least 1 for a fit",
        ));
    }
    let tiling = Tiling::new(params);
    let mut tiles: Vec<_> = tiling.assign(samples)?.into_iter().collect();
    // Most samples first; ties by key for determinism.
    tiles.sort_by(|a, b| b.1.len().cmp(&a.1.len()).then(a.0.cmp(&b.0)));
    tiles.truncate(options.max_tiles);
    let total: usize = tiles.iter().map(|(_, idx)| idx.len()).sum();
    if total == 0 {
        return Err(Error::Internal(
            "no samples to fit the hyperparameters to".into(),
        ));
    }
    let stride = total.div_ceil(options.max_samples).max(1);
    let grams: Vec<Gram> = tiles
        .par_iter()
        .map(|(key, idx)| {
            let basis = Basis::new(tiling.domain(*key), params.basis)?;
            let mut normal = NormalEquations::new(basis);
            for &i in idx.iter().step_by(stride) {
                let s = &samples[i as usize];
                normal.push(&s.position, &s.field);
            }
            Ok(normal.finish())
        })
        .collect::<Result<_>>()?;
    let used: usize = grams.iter().map(Gram::samples).sum();
    let omega_max = grams
        .iter()
        .filter_map(|g| g.basis().frequencies().last().copied())
        .fold(f64::INFINITY, f64::min);
    let l_min = 2.5 / omega_max;
    let l_max = params.core.min();
    let start = params.hyper;
    let objective = |theta: &[f64; 3]| -> f64 {
        let h = hyper_at(&start, theta);
        let l = h.length_scale();
        let in_bounds = [h.sigma2_se, h.sigma2_noise]
            .iter()
            .all(|&v| (1e-4..=1e6).contains(&v))
            && l >= l_min
            && l <= l_max;
        if !in_bounds {
            return f64::INFINITY;
        }
        let mut sum = 0.0;
        for g in &grams {
            match g.log_marginal_likelihood(&h) {
                Ok(v) if v.is_finite() => sum += v,
                _ => return f64::INFINITY,
            }
        }
        -sum
    };
    let theta0 = [start.sigma2_se.ln(), start.l2.ln(), start.sigma2_noise.ln()];
    let f0 = objective(&theta0);
    let (theta, f, evaluations) = nelder_mead(&objective, theta0, 0.5, options.max_evaluations);
    // The start may itself lie outside the bounds (infinite objective);
    // report the likelihood there anyway when it can be computed.
    let initial = if f0.is_finite() {
        -f0
    } else {
        let h = start;
        grams
            .iter()
            .map(|g| g.log_marginal_likelihood(&h).unwrap_or(f64::NEG_INFINITY))
            .sum()
    };
    if !f.is_finite() {
        return Err(Error::param(
            "hyperparameters",
            "(the fit's starting values) have no valid point near them",
        ));
    }
    Ok(FitReport {
        hyper: hyper_at(&start, &theta),
        initial_log_likelihood: initial,
        log_likelihood: -f,
        evaluations,
        tiles: grams.len(),
        samples: used,
        l2_range: (l_min * l_min, l_max * l_max),
    })
}

/// Minimises `f` by Nelder–Mead from `x0` with initial steps `step`, for at
/// most `max_evaluations` evaluations. Returns the best point, its value and
/// the number of evaluations.
pub fn nelder_mead<const N: usize>(
    f: &dyn Fn(&[f64; N]) -> f64,
    x0: [f64; N],
    step: f64,
    max_evaluations: usize,
) -> ([f64; N], f64, usize) {
    let evals = std::cell::Cell::new(0usize);
    let eval = |x: &[f64; N]| {
        evals.set(evals.get() + 1);
        f(x)
    };
    let mut simplex: Vec<([f64; N], f64)> = Vec::with_capacity(N + 1);
    let v0 = eval(&x0);
    simplex.push((x0, v0));
    for i in 0..N {
        let mut x = x0;
        x[i] += step;
        let v = eval(&x);
        simplex.push((x, v));
    }
    let combine = |a: &[f64; N], b: &[f64; N], t: f64| -> [f64; N] {
        std::array::from_fn(|i| a[i] + t * (b[i] - a[i]))
    };
    loop {
        // Stable sort: equal values keep their order, so runs are reproducible.
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (best, worst) = (simplex[0].1, simplex[N].1);
        let size = simplex[1..]
            .iter()
            .flat_map(|(x, _)| x.iter().zip(&simplex[0].0).map(|(a, b)| (a - b).abs()))
            .fold(0.0, f64::max);
        let spread = if worst.is_finite() {
            worst - best
        } else {
            f64::INFINITY
        };
        if evals.get() >= max_evaluations || (spread <= 1e-8 * (1.0 + best.abs()) && size < 1e-3) {
            break;
        }
        let centroid: [f64; N] =
            std::array::from_fn(|i| simplex[..N].iter().map(|(x, _)| x[i]).sum::<f64>() / N as f64);
        let xw = simplex[N].0;
        let xr = combine(&centroid, &xw, -1.0);
        let fr = eval(&xr);
        if fr < simplex[0].1 {
            let xe = combine(&centroid, &xw, -2.0);
            let fe = eval(&xe);
            simplex[N] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[N - 1].1 {
            simplex[N] = (xr, fr);
        } else {
            // Contract towards the better of the worst and the reflection.
            let (xc, fc) = if fr < simplex[N].1 {
                let xc = combine(&centroid, &xr, 0.5);
                (xc, eval(&xc))
            } else {
                let xc = combine(&centroid, &xw, 0.5);
                (xc, eval(&xc))
            };
            if fc < simplex[N].1.min(fr) {
                simplex[N] = (xc, fc);
            } else {
                let x0 = simplex[0].0;
                for entry in simplex.iter_mut().skip(1) {
                    let x = combine(&x0, &entry.0, 0.5);
                    *entry = (x, eval(&x));
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    (simplex[0].0, simplex[0].1, evals.get())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nelder_mead_finds_rosenbrock_minimum() {
        let f = |x: &[f64; 2]| (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2);
        let (x, v, _) = nelder_mead(&f, [-1.2, 1.0], 0.5, 2000);
        assert!(v < 1e-8, "value {v}");
        assert!((x[0] - 1.0).abs() < 1e-3 && (x[1] - 1.0).abs() < 1e-3);
    }

    #[test]
    fn nelder_mead_respects_infinite_walls() {
        // Minimum of (x - 2)² outside the wall x ≤ 1: the best point is at the wall.
        let f = |x: &[f64; 1]| {
            if x[0] > 1.0 {
                f64::INFINITY
            } else {
                (x[0] - 2.0).powi(2)
            }
        };
        let (x, _, _) = nelder_mead(&f, [0.0], 0.5, 500);
        assert!((x[0] - 1.0).abs() < 1e-3 && x[0] <= 1.0);
    }
}
