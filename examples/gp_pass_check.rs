//! The GP's length scale checked on held-out passes of the survey: an
//! experiment of issue R2 (EXPERIMENTS.md 5.4), not a step of `maght map
//! build`.
//!
//! ```sh
//! cargo run --release --example gp_pass_check -- SURVEY_DIR LAMBDA
//! ```
//!
//! `SURVEY_DIR` holds `gt.tum` and `mag.csv` (the survey, body poses in
//! `w`). The hyperparameters are fitted as `maght map build` does by
//! default; then the survey is cut into segments of 10 m of path,
//! alternately in fold 0 and fold 1, and inside the 6 squares of 4 m that
//! hold the most samples the GP is solved on one fold (and the samples
//! within 1 m around the square) and predicts the other fold's samples
//! inside the square, with the fitted l and with twice it (the field's
//! variation `ξ = σ²_SE / l²` and the noise kept at the fit's, the tiling
//! following l as in the build). Only held-out samples with **another
//! pass** within the map's reach are scored (a training sample within
//! `max_distance` whose path position is more than a segment away), and
//! only those both length scales predict. Neighbouring samples of one pass
//! share their errors, so each held-out segment is one observation: twice
//! l "wins" when its summed squared error is lower on clearly more segments
//! than not (a sign test, wins − losses > 2 √n on at least 5 segments,
//! after at least 100 scored samples).
//!
//! The last line, `HYPER l sigma2_se l2 sigma2_noise verdict`, gives
//! the hyperparameters of twice the fitted l for `maght map build --l2
//! --sigma2-se --sigma2-noise` (`scripts/gp/pass_check.sh` builds both
//! maps and localizes with them).

use maght::map::build::{BuildParams, TiledGp};
use maght::map::fit::{FitOptions, L_MAX, fit_hyper};
use maght::recording::PlacedSample;
use maght::testkit::placed_at_ground_truth;
use std::collections::BTreeMap;
use std::path::Path;

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

/// Options of [`choose_length`].
#[derive(Debug, Clone, PartialEq)]
struct CrossValidation {
    /// Length scales tried beside the fitted one, as multiples of it
    /// (those above 1 are used, ascending).
    factors: Vec<f64>,
    /// Path length of one segment (m).
    segment: f64,
    /// Side of a region (m).
    region: f64,
    /// Most regions used (those with the most samples).
    regions: usize,
    /// Training data taken from this far around a region (m).
    context: f64,
    /// Most training samples per region and fold (every k-th beyond).
    max_train: usize,
    /// Most held-out samples per region and fold (every k-th beyond).
    max_test: usize,
    /// Fewest held-out samples that every candidate predicts.
    min_points: usize,
    /// Fewest held-out segments a longer length scale must win on.
    min_segments: usize,
}

impl Default for CrossValidation {
    fn default() -> Self {
        Self {
            factors: vec![2.0],
            segment: 10.0,
            region: 4.0,
            regions: 6,
            context: 1.0,
            max_train: 1_500,
            max_test: 300,
            min_points: 100,
            min_segments: 5,
        }
    }
}

/// What [`choose_length`] found.
#[derive(Debug, Clone, PartialEq)]
struct LengthChoice {
    /// The length scale to build with (m).
    length_scale: f64,
    /// Each candidate length scale (m) and its held-out RMSE (µT per
    /// component); empty when too few samples could be held out.
    scores: Vec<(f64, f64)>,
    /// Held-out samples every candidate predicted.
    points: usize,
    /// Held-out segments they lie on.
    segments: usize,
    /// The held-out segments on which the best candidate did better and
    /// worse than the fitted l; `None` when the fitted l scored best or
    /// nothing was compared.
    gain: Option<(usize, usize)>,
    /// Regions used.
    regions: usize,
}

impl LengthChoice {
    /// Whether the held-out passes changed the fitted length scale.
    fn changed(&self, fitted: f64) -> bool {
        self.length_scale != fitted
    }
}

/// Every `k`-th of `items`, `k` the smallest that keeps at most `max`.
fn thinned<T: Clone>(items: Vec<T>, max: usize) -> Vec<T> {
    let k = items.len().div_ceil(max.max(1)).max(1);
    items.into_iter().step_by(k).collect()
}

/// Chooses the length scale of `params.hyper` (the fit's) among its
/// multiples by held-out passes of `samples` (see the module documentation).
fn choose_length(
    samples: &[PlacedSample],
    params: &BuildParams,
    options: &CrossValidation,
) -> Result<LengthChoice> {
    let fitted = params.hyper.length_scale();
    let xi = params.hyper.sigma2_se / params.hyper.l2;
    let keep = |points: usize, regions: usize| LengthChoice {
        length_scale: fitted,
        scores: Vec::new(),
        points,
        segments: 0,
        regions,
        gain: None,
    };
    if !(options.segment > 0.0 && options.region > 0.0) {
        return Ok(keep(0, 0));
    }
    let segment = |s: &PlacedSample| (s.path / options.segment).floor() as i64;
    let fold = |s: &PlacedSample| segment(s).rem_euclid(2) as usize;
    let cell = |s: &PlacedSample| {
        let c = s.position.xy() / options.region;
        (c.x.floor() as i64, c.y.floor() as i64)
    };
    // The squares with the most samples of both folds (ties: lowest key).
    let mut counts: BTreeMap<(i64, i64), [usize; 2]> = BTreeMap::new();
    for s in samples {
        counts.entry(cell(s)).or_default()[fold(s)] += 1;
    }
    let mut squares: Vec<((i64, i64), usize)> = counts
        .into_iter()
        .filter(|(_, n)| n[0] > 0 && n[1] > 0)
        .map(|(k, n)| (k, n[0] + n[1]))
        .collect();
    squares.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    squares.truncate(options.regions);
    // The fitted l first: the gain below is against it.
    let mut factors: Vec<f64> = options
        .factors
        .iter()
        .copied()
        .filter(|&f| f > 1.0)
        .collect();
    factors.sort_by(f64::total_cmp);
    let candidates: Vec<f64> = std::iter::once(fitted)
        .chain(factors.iter().map(|f| (fitted * f).min(L_MAX)))
        .collect();
    // predictions[candidate][test point]; tests in (region, fold) order.
    let mut tests: Vec<&PlacedSample> = Vec::new();
    let mut predictions: Vec<Vec<Option<nalgebra::Vector3<f64>>>> =
        vec![Vec::new(); candidates.len()];
    for &((cx, cy), _) in &squares {
        let (x0, y0) = (cx as f64 * options.region, cy as f64 * options.region);
        let within = |s: &PlacedSample, grow: f64| {
            let p = s.position;
            p.x >= x0 - grow
                && p.x < x0 + options.region + grow
                && p.y >= y0 - grow
                && p.y < y0 + options.region + grow
        };
        for f in 0..2 {
            let train: Vec<PlacedSample> = thinned(
                samples
                    .iter()
                    .filter(|s| fold(s) != f && within(s, options.context))
                    .cloned()
                    .collect(),
                options.max_train,
            );
            // Held-out samples with another pass within the map's reach: a
            // training sample that near whose path is more than a segment
            // away (the neighbouring segments of the same pass do not count).
            let reach2 = params.max_distance().powi(2);
            // Thinned first to a few times what is kept: the test below
            // compares each with every training sample.
            let pool: Vec<&PlacedSample> = thinned(
                samples
                    .iter()
                    .filter(|s| fold(s) == f && within(s, 0.0))
                    .collect(),
                4 * options.max_test,
            );
            let test: Vec<&PlacedSample> = thinned(
                pool.into_iter()
                    .filter(|q| {
                        train.iter().any(|t| {
                            (t.position - q.position).xy().norm_squared() <= reach2
                                && (t.path - q.path).abs() > options.segment
                        })
                    })
                    .collect(),
                options.max_test,
            );
            if train.is_empty() || test.is_empty() {
                continue;
            }
            for (c, &l) in candidates.iter().enumerate() {
                let mut p = *params;
                p.hyper.l2 = l * l;
                p.hyper.sigma2_se = xi * l * l;
                let gp = TiledGp::fit(&train, &p)?;
                predictions[c].extend(test.iter().map(|q| gp.predict(&q.position).map(|x| x.0)));
            }
            tests.extend(test);
        }
    }
    let common: Vec<usize> = (0..tests.len())
        .filter(|&i| predictions.iter().all(|p| p[i].is_some()))
        .collect();
    if common.len() < options.min_points {
        return Ok(keep(common.len(), squares.len()));
    }
    let errors: Vec<Vec<f64>> = predictions
        .iter()
        .map(|pred| {
            common
                .iter()
                .map(|&i| pred[i].map_or(0.0, |m| (tests[i].field - m).norm_squared()))
                .collect()
        })
        .collect();
    let scores: Vec<(f64, f64)> = candidates
        .iter()
        .zip(&errors)
        .map(|(&l, e)| {
            (
                l,
                (e.iter().sum::<f64>() / (3 * common.len()) as f64).sqrt(),
            )
        })
        .collect();
    // The lowest score; the shorter length scale on a tie.
    let mut best = 0;
    for (c, score) in scores.iter().enumerate() {
        if score.1 < scores[best].1 {
            best = c;
        }
    }
    // Per held-out segment, the summed squared error of the fitted l minus
    // the best's (segments in order of their index).
    let mut per_segment: BTreeMap<i64, f64> = BTreeMap::new();
    for (k, &i) in common.iter().enumerate() {
        *per_segment.entry(segment(tests[i])).or_default() += errors[0][k] - errors[best][k];
    }
    let segments = per_segment.len();
    // A sign test over the segments: the errors are heavy-tailed (a segment
    // past a strong source weighs as much as ten elsewhere), so what counts
    // is on how many segments the longer l does better.
    let gain = (best > 0).then(|| {
        let wins = per_segment.values().filter(|&&d| d > 0.0).count();
        let losses = per_segment.values().filter(|&&d| d < 0.0).count();
        (wins, losses)
    });
    let clear = gain.is_some_and(|(w, l)| {
        let n = w + l;
        n >= options.min_segments && (w as f64 - l as f64) > 2.0 * (n as f64).sqrt()
    });
    Ok(LengthChoice {
        length_scale: if clear { candidates[best] } else { fitted },
        scores,
        points: common.len(),
        segments,
        regions: squares.len(),
        gain,
    })
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        return Err("usage: gp_pass_check SURVEY_DIR LAMBDA".into());
    }
    let dir = Path::new(&args[1]);
    let lambda: f64 = args[2].parse()?;
    let samples = placed_at_ground_truth(dir, lambda)?;
    let mut params = BuildParams {
        lambda,
        ..BuildParams::default()
    };
    params.hyper = fit_hyper(&samples, &params, &FitOptions::default())?.hyper;
    let h = params.hyper;
    let t = std::time::Instant::now();
    let choice = choose_length(&samples, &params, &CrossValidation::default())?;
    let scores: Vec<String> = choice
        .scores
        .iter()
        .map(|(l, e)| format!("l {l:.3} m: {e:.3} µT"))
        .collect();
    println!(
        "fitted l {:.3} m (field variation {:.2} µT, noise {:.2} µT); {} held-out samples near \
         another pass on {} segments in {} regions ({:.2} s); RMSE {}; better / worse segments \
         {:?}; twice l wins: {}",
        h.length_scale(),
        (h.sigma2_se / h.l2).sqrt(),
        h.sigma2_noise.sqrt(),
        choice.points,
        choice.segments,
        choice.regions,
        t.elapsed().as_secs_f64(),
        if scores.is_empty() {
            "–".to_string()
        } else {
            scores.join(", ")
        },
        choice.gain,
        choice.changed(h.length_scale())
    );
    let l = 2.0 * h.length_scale();
    println!(
        "HYPER {l} {} {} {} {}",
        h.sigma2_se / h.l2 * l * l,
        l * l,
        h.sigma2_noise,
        if choice.scores.is_empty() {
            "too-few"
        } else if choice.changed(h.length_scale()) {
            "wins"
        } else {
            "does-not-win"
        }
    );
    Ok(())
}
