//! The paper's experiment IV-E-1 on the analytic rooms:
//!
//! ```text
//! cargo run --release --example pf_vs_maght
//! ```

use maght::eval::{ErrorAt, EvalOptions, evaluate};
use maght::io::results::ResultRow;
use maght::pf::{ParticleFilter, PfParams};
use maght::recording::Recording;
use maght::sim::room::random_transform;
use maght::testkit::{Scenario, oracle};
use maght::{BatchLocalizer, Localizer, MagneticMap, Params};
use nalgebra::UnitQuaternion;
use std::path::Path;
use std::time::Instant;

/// The scenario's recording, down-sampled at the parameters' λ.
fn recording(scenario: &Scenario, params: &Params) -> Recording {
    Recording::new(
        &scenario.odometry,
        &scenario.mag,
        &UnitQuaternion::identity(),
        params.lambda,
        Path::new("mag"),
    )
    .expect("the scenario's recording is valid")
}

/// The paper's experiment IV-E-1 on the fixtures: MagHT against pf1600 and
/// pf6400 on the same windows of three oracle rooms, window lengths 3–18 m,
/// one thread per method, plus the false positives on a map of another room.
/// Prints a table (about a minute on two cores).
fn main() {
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let scenarios: Vec<Scenario> = (1..=3)
        .map(|seed| oracle(seed, random_transform(seed + 10, 100.0)))
        .collect();
    eprintln!(
        "{:<8} {:>6} {:>7} {:>6} {:>6} {:>9} {:>9} {:>8} {:>10} {:>9}",
        "method",
        "length",
        "windows",
        "recall",
        "prec",
        "median_m",
        "med_yaw°",
        "ms/win",
        "map calls",
        "foreign"
    );
    for length in [3.0, 6.0, 9.0, 12.0, 15.0, 18.0] {
        let params = Params {
            length,
            stride: 2.0,
            ..Params::default()
        };
        for method in ["maght", "pf1600", "pf6400"] {
            let (mut inside, mut correct, mut found, mut windows) = (0, 0, 0, 0);
            let (mut errors, mut yaws) = (Vec::new(), Vec::new());
            let (mut seconds, mut calls, mut foreign_found) = (0.0, 0usize, 0);
            for (s, scenario) in scenarios.iter().enumerate() {
                let rec = recording(scenario, &params);
                // Another room's map: every found window is a false positive.
                let other = oracle(s as u64 + 100, random_transform(1, 1.0)).map;
                let locate = |map: &MagneticMap| -> (Vec<ResultRow>, f64, usize) {
                    one_thread.install(|| match method {
                        "maght" => {
                            // The paper's rule, as in its comparison: every
                            // cluster is reported.
                            let p = Params {
                                min_confidence: 0.0,
                                ..params
                            };
                            let localizer = Localizer::new(map, &p).unwrap();
                            let t = Instant::now();
                            let r = localizer.locate_recording(&rec).unwrap();
                            let secs = t.elapsed().as_secs_f64();
                            (r.iter().map(ResultRow::from).collect(), secs, 0)
                        }
                        _ => {
                            let particles = method[2..].parse().unwrap();
                            let pf = PfParams {
                                particles,
                                ..PfParams::default()
                            };
                            let filter = ParticleFilter::new(map, &params, pf).unwrap();
                            let w = filter.locate_all(&rec);
                            let secs = w.iter().map(|w| w.elapsed.as_secs_f64()).sum();
                            let calls = w.iter().map(|w| w.map_calls).sum();
                            (
                                w.iter().map(|w| ResultRow::from(&w.result)).collect(),
                                secs,
                                calls,
                            )
                        }
                    })
                };
                let (rows, secs, c) = locate(&scenario.map);
                let options = EvalOptions {
                    at: if method == "maght" {
                        ErrorAt::Centroid
                    } else {
                        ErrorAt::End
                    },
                    ..EvalOptions::default()
                };
                let (report, evals) = evaluate(
                    &rows,
                    &scenario.odometry,
                    &scenario.ground_truth,
                    Some(&scenario.map),
                    &options,
                );
                inside += report.inside;
                correct += report.correct;
                found += report.found;
                windows += rows.len();
                seconds += secs;
                calls += c;
                for e in evals.iter().filter(|e| e.correct) {
                    errors.push(e.translation_error.unwrap());
                    yaws.push(e.yaw_error.unwrap().to_degrees());
                }
                foreign_found += locate(&other).0.iter().filter(|r| r.pose.is_some()).count();
            }
            let median = |v: &mut Vec<f64>| maght::stats::median(v).unwrap_or(f64::NAN);
            eprintln!(
                "{method:<8} {length:>6} {windows:>7} {:>6.3} {:>6.3} {:>9.3} {:>9.2} {:>8.3} {:>10} {:>5}/{windows}",
                correct as f64 / inside.max(1) as f64,
                correct as f64 / found.max(1) as f64,
                median(&mut errors),
                median(&mut yaws),
                seconds * 1e3 / windows.max(1) as f64,
                calls / windows.max(1),
                foreign_found
            );
        }
    }
}
