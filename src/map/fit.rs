//! Hyperparameter fit by marginal likelihood (on by default in `maght map
//! build` when no hyperparameter is given; `--fit` forces it).
//!
//! The fit maximises the log marginal likelihood of the reduced-rank model
//! ([`Gram::log_marginal_likelihood_and_gradient`], analytic gradient) over
//! three parameters, σ²_lin staying fixed (a constant field is identified by
//! any data; its prior hardly matters):
//!
//! ```text
//! θ = (log ξ, log l², log σ²_noise),   ξ = σ²_SE / l²,
//! ```
//!
//! where ξ is the prior variance of each field component's variation (the
//! SE part of [`Hyper::field_covariance`] at zero distance). Parametrising by
//! ξ rather than σ²_SE makes the bounds physical and the valley round: the
//! data fix the field's variance much better than the potential's.
//!
//! - **Bounds** (physical, not numerical): field variation `√ξ` between 0.3
//!   and 60 µT (a building's field varies by a few to tens of µT), noise std
//!   between 0.1 and 5 µT (magnetometers: 0.1–2 µT, plus pose error), l
//!   between what the fit's basis can represent (`3.5 / ω_max`,
//!   [`super::build::OMEGA_TIMES_L`], about 0.25 m with the defaults) and
//!   [`L_MAX`]. Each `θ_i = lo_i + (hi_i − lo_i) · s(u_i)` with the logistic
//!   `s`, and L-BFGS (the `argmin` crate, More–Thuente line search) runs on
//!   the unbounded `u`.
//! - **Starts**: the objective is evaluated at [`START_LENGTHS`] (with ξ the
//!   data's variance about their mean and a noise of 1 µT²) and L-BFGS runs
//!   from the best [`FitOptions::starts`] of them; the best end wins, ties to
//!   the earlier start. A marginal likelihood over the length scale often has
//!   a local optimum at a long l that explains the field as noise.
//! - **Data**: square patches of [`FitOptions::patch`] m side (the full
//!   height of a build tile), the [`FitOptions::max_tiles`] holding the most
//!   samples, every `stride`-th of their samples so that at most
//!   [`FitOptions::max_samples`] are used. The objective is the sum of the
//!   patches' log likelihoods (independent patches). Small patches keep the
//!   basis small at short length scales: its `ΦᵀΦ`, `Φᵀy`, `yᵀy` are
//!   accumulated once per patch (the basis depends on the patch's box, not on
//!   the hyperparameters); each evaluation is one Cholesky factorisation and
//!   one triangular inverse per patch.
//! - **Box**: a patch's Dirichlet box is its samples' bounding box grown by
//!   [`FIT_MARGIN`] on every side, whatever l: it must not move while the
//!   fit moves l. At long l the box's walls then lower the prior's variance
//!   near the patch's edge a little; the build that follows uses its own
//!   margin (1.5 l).

use super::build::{BuildParams, OMEGA_TIMES_L, Tiling};
use super::gp::{Basis, Domain, Gram, Hyper, NormalEquations};
use crate::error::{Error, Result};
use crate::recording::PlacedSample;
use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use nalgebra::Vector3;
use rayon::prelude::*;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Largest length scale the fit allows (m): beyond it a patch sees the field
/// as a constant plus noise and the likelihood is flat.
pub const L_MAX: f64 = 3.0;

/// Range of the field's variation std `√ξ` (µT).
pub const FIELD_STD_RANGE: (f64, f64) = (0.3, 60.0);

/// Range of the noise std `σ_noise` (µT).
pub const NOISE_STD_RANGE: (f64, f64) = (0.1, 5.0);

/// The fit's Dirichlet margin around a patch's samples (m).
pub const FIT_MARGIN: f64 = 0.6;

/// Length scales (m) at which the fit evaluates its starting points.
pub const START_LENGTHS: [f64; 4] = [0.3, 0.6, 1.2, 2.4];

/// Options of the hyperparameter fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Most samples used in all (the rest are skipped by a fixed stride).
    pub max_samples: usize,
    /// Most patches used (those with the most samples).
    pub max_tiles: usize,
    /// Side of a patch (m).
    pub patch: f64,
    /// Shortest length scale the fit's basis must represent (m): it sets the
    /// basis size of a patch, at most [`FitOptions::max_basis`].
    pub shortest_length: f64,
    /// Most basis functions per patch.
    pub max_basis: usize,
    /// Starting points L-BFGS runs from.
    pub starts: usize,
    /// Most L-BFGS iterations per start.
    pub max_iterations: u64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            max_samples: 6_000,
            max_tiles: 16,
            patch: 1.5,
            shortest_length: 0.25,
            max_basis: 400,
            starts: 2,
            max_iterations: 30,
        }
    }
}

/// What the fit found.
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    /// The fitted hyperparameters (σ²_lin unchanged).
    pub hyper: Hyper,
    /// Summed log marginal likelihood at the best starting point.
    pub initial_log_likelihood: f64,
    /// Summed log marginal likelihood at the fitted hyperparameters.
    pub log_likelihood: f64,
    /// Objective evaluations used (values and gradients together).
    pub evaluations: usize,
    /// Each L-BFGS run: its starting length scale (m), the fitted length
    /// scale (m) and its log likelihood.
    pub runs: Vec<(f64, f64, f64)>,
    /// Patches used.
    pub tiles: usize,
    /// Samples used (summed over patches).
    pub samples: usize,
    /// The range of l² the fit was allowed (m²): a fit ending at its lower
    /// end asks for a larger `--fit-basis` or smaller patches.
    pub l2_range: (f64, f64),
}

impl FitReport {
    /// Whether the fitted l² lies within 2 % of a bound of its range.
    pub fn l2_at_bound(&self) -> bool {
        let (lo, hi) = self.l2_range;
        self.hyper.l2 < lo * 1.02 || self.hyper.l2 > hi * 0.98
    }
}

/// The logistic function.
fn logistic(u: f64) -> f64 {
    1.0 / (1.0 + (-u).exp())
}

/// The bounded log parameters θ and the map between θ and the unbounded u.
#[derive(Debug, Clone, Copy)]
struct Bounds {
    lo: [f64; 3],
    hi: [f64; 3],
}

impl Bounds {
    fn theta(&self, u: &[f64]) -> [f64; 3] {
        std::array::from_fn(|i| self.lo[i] + (self.hi[i] - self.lo[i]) * logistic(u[i]))
    }

    /// dθ/du.
    fn slope(&self, u: &[f64]) -> [f64; 3] {
        std::array::from_fn(|i| {
            let s = logistic(u[i]);
            (self.hi[i] - self.lo[i]) * s * (1.0 - s)
        })
    }

    /// The u of θ, θ clamped just inside the bounds.
    fn unbounded(&self, theta: &[f64; 3]) -> Vec<f64> {
        (0..3)
            .map(|i| {
                let t =
                    ((theta[i] - self.lo[i]) / (self.hi[i] - self.lo[i])).clamp(1e-6, 1.0 - 1e-6);
                (t / (1.0 - t)).ln()
            })
            .collect()
    }
}

/// The hyperparameters at θ = (log ξ, log l², log σ²_noise).
fn hyper_at(start: &Hyper, theta: &[f64; 3]) -> Hyper {
    let l2 = theta[1].exp();
    Hyper {
        sigma2_se: theta[0].exp() * l2,
        l2,
        sigma2_noise: theta[2].exp(),
        ..*start
    }
}

/// The summed log likelihood of the patches and its gradient in θ.
fn value_and_gradient(grams: &[Gram], hyper: &Hyper) -> Result<(f64, [f64; 3])> {
    let parts: Vec<_> = grams
        .par_iter()
        .map(|g| g.log_marginal_likelihood_and_gradient(hyper))
        .collect::<Result<_>>()?;
    let (mut v, mut g) = (0.0, [0.0; 3]);
    for (value, grad) in parts {
        v += value;
        // log σ²_SE = log ξ + log l².
        g[0] += grad.sigma2_se;
        g[1] += grad.sigma2_se + grad.l2;
        g[2] += grad.sigma2_noise;
    }
    Ok((v, g))
}

/// One evaluation of the objective: the point u, the value, the gradient.
type Evaluation = (Vec<f64>, f64, Vec<f64>);

/// The negative mean log likelihood per observation as a function of u,
/// for argmin. Values and gradients come together; the last one is cached
/// because the line search asks for both at the same point.
struct Objective<'a> {
    grams: &'a [Gram],
    start: Hyper,
    bounds: Bounds,
    scale: f64,
    cache: Mutex<Option<Evaluation>>,
    evaluations: &'a AtomicUsize,
}

impl Objective<'_> {
    fn eval(&self, u: &[f64]) -> std::result::Result<(f64, Vec<f64>), argmin::core::Error> {
        let mut cache = self
            .cache
            .lock()
            .map_err(|_| Error::Internal("fit cache".into()))?;
        if let Some((_, v, g)) = cache.as_ref().filter(|(p, _, _)| p.as_slice() == u) {
            return Ok((*v, g.clone()));
        }
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let theta = self.bounds.theta(u);
        let (v, g) = value_and_gradient(self.grams, &hyper_at(&self.start, &theta))?;
        let slope = self.bounds.slope(u);
        let value = -v * self.scale;
        let grad: Vec<f64> = (0..3).map(|i| -g[i] * slope[i] * self.scale).collect();
        *cache = Some((u.to_vec(), value, grad.clone()));
        Ok((value, grad))
    }
}

impl CostFunction for Objective<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, u: &Self::Param) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.eval(u)?.0)
    }
}

impl Gradient for Objective<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, u: &Self::Param) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        Ok(self.eval(u)?.1)
    }
}

/// The patches' normal equations: the `max_tiles` patches with the most
/// samples, subsampled by one stride.
fn patch_grams(
    samples: &[PlacedSample],
    params: &BuildParams,
    options: &FitOptions,
) -> Result<Vec<Gram>> {
    let tiling = Tiling {
        core: Vector3::new(options.patch, options.patch, params.core().z),
        overlap: Vector3::zeros(),
        margin: FIT_MARGIN,
    };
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
    tiles
        .par_iter()
        .map(|(_, idx)| {
            let used: Vec<Vector3<f64>> = idx
                .iter()
                .step_by(stride)
                .map(|&i| samples[i as usize].position)
                .collect();
            let first = used[0];
            let (lo, hi) = used
                .iter()
                .fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
            let pad = Vector3::repeat(FIT_MARGIN);
            let domain = Domain::from_corners(lo - pad, hi + pad);
            let m = Basis::count_below(
                &domain,
                OMEGA_TIMES_L / options.shortest_length,
                options.max_basis,
            )
            .max(16);
            let mut normal = NormalEquations::new(Basis::new(domain, m)?);
            for &i in idx.iter().step_by(stride) {
                let s = &samples[i as usize];
                normal.push(&s.position, &s.field);
            }
            Ok(normal.finish())
        })
        .collect()
}

/// Fits σ²_SE, l² and σ²_noise to `samples` (see the module documentation);
/// σ²_lin is taken from `params.hyper`.
pub fn fit_hyper(
    samples: &[PlacedSample],
    params: &BuildParams,
    options: &FitOptions,
) -> Result<FitReport> {
    params.validate()?;
    if options.max_samples == 0 || options.max_tiles == 0 || options.starts == 0 {
        return Err(Error::param(
            "max_samples",
            "max_tiles and starts must be at least 1 for a fit",
        ));
    }
    crate::validate::positive("patch", options.patch)?;
    crate::validate::positive("shortest_length", options.shortest_length)?;
    let grams = patch_grams(samples, params, options)?;
    let used: usize = grams.iter().map(Gram::samples).sum();
    let omega_max = grams
        .iter()
        .filter_map(|g| g.basis().frequencies().last().copied())
        .fold(f64::INFINITY, f64::min);
    let l_min = (OMEGA_TIMES_L / omega_max).min(L_MAX / 2.0);
    let (f_lo, f_hi) = FIELD_STD_RANGE;
    let (n_lo, n_hi) = NOISE_STD_RANGE;
    let bounds = Bounds {
        lo: [2.0 * f_lo.ln(), 2.0 * l_min.ln(), 2.0 * n_lo.ln()],
        hi: [2.0 * f_hi.ln(), 2.0 * L_MAX.ln(), 2.0 * n_hi.ln()],
    };
    // ξ at the start: the samples' variance about their mean, per component.
    let n = samples.len() as f64;
    let mean: Vector3<f64> = samples.iter().map(|s| s.field).sum::<Vector3<f64>>() / n;
    let variance = samples
        .iter()
        .map(|s| (s.field - mean).norm_squared())
        .sum::<f64>()
        / (3.0 * n);
    let xi0 = variance.clamp(f_lo * f_lo * 1.01, f_hi * f_hi * 0.99);
    let start = params.hyper;
    let evaluations = AtomicUsize::new(0);
    let objective = || Objective {
        grams: &grams,
        start,
        bounds,
        scale: 1.0 / (3.0 * used as f64),
        cache: Mutex::new(None),
        evaluations: &evaluations,
    };
    // Score the starting points, best first (ties: the earlier).
    let mut starts: Vec<(f64, Vec<f64>, f64)> = START_LENGTHS
        .iter()
        .map(|&l| {
            let u = bounds.unbounded(&[xi0.ln(), (l * l).ln(), 0.0]);
            let f = objective().cost(&u).unwrap_or(f64::INFINITY);
            (l, u, f)
        })
        .collect();
    starts.sort_by(|a, b| a.2.total_cmp(&b.2));
    let initial = -starts[0].2 / objective().scale;
    let mut runs = Vec::new();
    let mut best: Option<(Vec<f64>, f64)> = None;
    for (l, u0, f0) in starts.into_iter().take(options.starts) {
        let solver = LBFGS::new(MoreThuenteLineSearch::new(), 7)
            .with_tolerance_grad(1e-7)
            .and_then(|s| s.with_tolerance_cost(1e-10))
            .map_err(|e| Error::Internal(format!("L-BFGS setup: {e}")))?;
        let result = Executor::new(objective(), solver)
            .configure(|state| state.param(u0.clone()).max_iters(options.max_iterations))
            .run();
        // A run that fails (a line search that finds no descent) keeps its start.
        let end = result.ok().and_then(|r| {
            Some((
                r.state().get_best_param()?.clone(),
                r.state().get_best_cost(),
            ))
        });
        let (u, f) = match end {
            Some((u, f)) if f <= f0 => (u, f),
            _ => (u0, f0),
        };
        let h = hyper_at(&start, &bounds.theta(&u));
        runs.push((l, h.length_scale(), -f / objective().scale));
        if best.as_ref().is_none_or(|(_, b)| f < *b) {
            best = Some((u, f));
        }
    }
    let Some((u, f)) = best.filter(|(_, f)| f.is_finite()) else {
        return Err(Error::param(
            "hyperparameters",
            "could not be fitted: the marginal likelihood is not finite at any start",
        ));
    };
    Ok(FitReport {
        hyper: hyper_at(&start, &bounds.theta(&u)),
        initial_log_likelihood: initial,
        log_likelihood: -f / objective().scale,
        evaluations: evaluations.load(Ordering::Relaxed),
        runs,
        tiles: grams.len(),
        samples: used,
        l2_range: (l_min * l_min, L_MAX * L_MAX),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_map_back_and_forth() {
        let b = Bounds {
            lo: [-1.0, -3.0, 0.0],
            hi: [4.0, 2.0, 1.0],
        };
        let theta = [0.5, -2.0, 0.25];
        let back = b.theta(&b.unbounded(&theta));
        for i in 0..3 {
            assert!((back[i] - theta[i]).abs() < 1e-9);
        }
        // The slope is the derivative of θ(u).
        let u = b.unbounded(&theta);
        let h = 1e-6;
        for i in 0..3 {
            let (mut up, mut down) = (u.clone(), u.clone());
            up[i] += h;
            down[i] -= h;
            let numeric = (b.theta(&up)[i] - b.theta(&down)[i]) / (2.0 * h);
            assert!((b.slope(&u)[i] - numeric).abs() < 1e-6);
        }
    }
}
