//! Held-out accuracy and calibration of the GP map against the kernel
//! regression (issue R2; `docs/map_build_results.md`, "Real surveys").
//!
//! ```sh
//! cargo run --release --example gp_holdout -- SURVEY_DIR QUERY_DIR LAMBDA
//! ```
//!
//! `SURVEY_DIR` holds the survey (`gt.tum`, `mag.csv`: body poses in `w`,
//! body-frame magnetometer), `QUERY_DIR` a later walk over the same place
//! with its ground truth (`gt.tum`, `mag.csv`): the held-out passes. Each
//! query sample (every fifth) placed at its true position is predicted from
//! the survey alone by
//!
//! - the GP with its hyperparameters fitted to the survey (the default of
//!   `maght map build`), and with the paper's;
//! - the kernel regression of `maght map build --method kernel` (bandwidth λ).
//!
//! Scored on the points both maps cover (the kernel map's support: within
//! 1.5 λ of a survey sample horizontally and λ/2 vertically) and on the GP
//! map's own support: RMSE against the measured field (µT, per component;
//! it includes the query's own noise), and the RMS z-score
//! `(y − μ) / √(std² + σ²_noise)` per component (1 for a calibrated std).
//! Then the std threshold: for fractions of the prior std, the share of GP
//! support points below it and their RMSE. Last, the reduced-rank posterior
//! against the exact GP on the survey samples of one 1.6 m square (RMS
//! difference of the means at the query points inside it, µT).

use maght::map::build::{BuildParams, TiledGp};
use maght::map::fit::{FitOptions, fit_hyper};
use maght::map::gp::Hyper;
use maght::map::kernel::{KernelRegression, Support};
use maght::recording::PlacedSample;
use maght::testkit::placed_at_ground_truth;
use nalgebra::{DMatrix, DVector, Vector3};
use std::path::Path;
use std::time::Instant;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// RMS of the residuals and of the z-scores over `points` (indices into
/// `query`), for predictions `pred` (mean, std) and noise variance `s2`.
fn score(
    query: &[PlacedSample],
    points: &[usize],
    pred: &dyn Fn(usize) -> Option<(Vector3<f64>, f64)>,
    s2: f64,
) -> (f64, f64, usize) {
    let (mut e2, mut z2, mut n) = (0.0, 0.0, 0);
    for &i in points {
        if let Some((mean, std)) = pred(i) {
            let r = query[i].field - mean;
            e2 += r.norm_squared();
            z2 += r.norm_squared() / (std * std + s2);
            n += 1;
        }
    }
    let d = (3 * n.max(1)) as f64;
    ((e2 / d).sqrt(), (z2 / d).sqrt(), n)
}

fn main() -> Res<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 4 {
        return Err("usage: gp_holdout SURVEY_DIR QUERY_DIR LAMBDA".into());
    }
    let lambda: f64 = args[3].parse()?;
    let survey = placed_at_ground_truth(Path::new(&args[1]), lambda)?;
    let query: Vec<PlacedSample> = placed_at_ground_truth(Path::new(&args[2]), lambda)?
        .into_iter()
        .step_by(5)
        .collect();
    let t = Instant::now();
    let base = BuildParams {
        lambda,
        ..BuildParams::default()
    };
    let fit = fit_hyper(&survey, &base, &FitOptions::default())?;
    let fit_s = t.elapsed().as_secs_f64();
    let h = fit.hyper;
    println!(
        "survey {} samples, query {} points; fit {fit_s:.2} s ({} evaluations): l {:.3} m, field variation {:.2} µT, noise {:.3} µT; runs {:?}",
        survey.len(),
        query.len(),
        fit.evaluations,
        h.length_scale(),
        (h.sigma2_se / h.l2).sqrt(),
        h.sigma2_noise.sqrt(),
        fit.runs
    );
    let fitted = BuildParams { hyper: h, ..base };
    let t = Instant::now();
    let gp = TiledGp::fit(&survey, &fitted)?;
    println!("GP (fitted) solved in {:.2} s", t.elapsed().as_secs_f64());
    let paper = TiledGp::fit(&survey, &base)?;
    let kernel = KernelRegression::new(&survey, lambda, 3.0)?;
    let common_support = Support::new(&survey, lambda, 1.5 * lambda, 0.5 * lambda)?;
    let gp_support = Support::new(&survey, lambda, fitted.max_distance(), fitted.height_band())?;
    let common: Vec<usize> = (0..query.len())
        .filter(|&i| common_support.covers(&query[i].position))
        .collect();
    let own: Vec<usize> = (0..query.len())
        .filter(|&i| gp_support.covers(&query[i].position))
        .collect();
    let gp_pred = |i: usize| gp.predict(&query[i].position);
    let paper_pred = |i: usize| paper.predict(&query[i].position);
    let kernel_pred = |i: usize| {
        kernel
            .estimate(&query[i].position)
            .map(|e| (e.field, e.std))
    };
    println!(
        "| points | n | GP fitted RMSE | GP fitted z RMS | GP paper RMSE | GP paper z RMS | kernel RMSE |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for (name, set) in [("kernel support", &common), ("GP support", &own)] {
        let (a, za, n) = score(&query, set, &gp_pred, h.sigma2_noise);
        let (b, zb, _) = score(&query, set, &paper_pred, Hyper::default().sigma2_noise);
        let (c, _, nc) = score(&query, set, &kernel_pred, 0.0);
        println!("| {name} | {n} ({nc} kernel) | {a:.3} | {za:.3} | {b:.3} | {zb:.3} | {c:.3} |");
    }
    // The std threshold, as a fraction of the prior std of the variation.
    let prior = (h.sigma2_se / h.l2).sqrt();
    let preds: Vec<Option<(Vector3<f64>, f64)>> = own.iter().map(|&i| gp_pred(i)).collect();
    for fraction in [0.2, 0.3, 0.4, 0.6, 0.8, 1.0] {
        let kept: Vec<usize> = own
            .iter()
            .zip(&preds)
            .filter(|(_, p)| p.is_some_and(|(_, s)| s < fraction * prior))
            .map(|(&i, _)| i)
            .collect();
        let (e, z, n) = score(&query, &kept, &gp_pred, h.sigma2_noise);
        println!(
            "max_std {fraction} × {prior:.2} µT: {n} of {} GP-support points kept, RMSE {e:.3} µT, z RMS {z:.3}",
            own.len()
        );
    }
    // Reduced-rank against the exact GP on one patch of the survey.
    let Some(&centre) = common.get(common.len() / 2) else {
        return Ok(());
    };
    let c = query[centre].position;
    let inside = |p: &Vector3<f64>, r: f64| (p - c).xy().amax() <= r && (p.z - c.z).abs() <= 1.0;
    let patch: Vec<PlacedSample> = survey
        .iter()
        .filter(|s| inside(&s.position, 0.8))
        .cloned()
        .take(700)
        .collect();
    let n = 3 * patch.len();
    let mut k = DMatrix::zeros(n, n);
    let mut y = DVector::zeros(n);
    for (i, a) in patch.iter().enumerate() {
        for d in 0..3 {
            y[3 * i + d] = a.field[d];
        }
        for (j, b) in patch.iter().enumerate() {
            k.view_mut((3 * i, 3 * j), (3, 3))
                .copy_from(&h.field_covariance(&a.position, &b.position));
        }
        for d in 0..3 {
            k[(3 * i + d, 3 * i + d)] += h.sigma2_noise;
        }
    }
    let chol = k.cholesky().ok_or("exact GP: not positive definite")?;
    let alpha = chol.solve(&y);
    let reduced = TiledGp::fit(&patch, &fitted)?;
    let (mut d2, mut m) = (0.0, 0);
    for q in query.iter().filter(|q| inside(&q.position, 0.5)) {
        let mut ks = DMatrix::zeros(n, 3);
        for (i, a) in patch.iter().enumerate() {
            ks.view_mut((3 * i, 0), (3, 3))
                .copy_from(&h.field_covariance(&a.position, &q.position));
        }
        let exact = ks.transpose() * &alpha;
        if let Some((mean, _)) = reduced.predict(&q.position) {
            d2 += (mean - Vector3::new(exact[0], exact[1], exact[2])).norm_squared();
            m += 1;
        }
    }
    println!(
        "exact GP vs reduced rank on {} survey samples around {:?}: RMS mean difference {:.3} µT at {m} query points",
        patch.len(),
        c.as_slice(),
        (d2 / (3 * m.max(1)) as f64).sqrt()
    );
    Ok(())
}
