//! The oracle test: an analytic field (dipoles plus Earth's field) sampled
//! on the paper's BCO lattice, a walk recorded by odometry in frames offset
//! by known random transforms; the localizer must recover each transform.

mod common;

use maght::eval::{EvalOptions, evaluate};
use maght::gpu::{GpuLocalizer, GpuOptions};
use maght::io::results::ResultRow;
use maght::localizer::BatchLocalizer;
use maght::recording::Recording;
use maght::sim::room::random_transform;
use maght::testkit::oracle;
use maght::transform::angle_diff;
use maght::{Backend, Localizer, Params, WindowResult};
use nalgebra::UnitQuaternion;
use std::path::Path;

/// Localizes every window of the oracle walk recorded in frame `seed`.
fn run(
    backend: Backend,
    field_seed: u64,
    frame_seed: u64,
    params: Params,
) -> (
    Vec<WindowResult>,
    maght::GravityTransform,
    maght::testkit::Scenario,
) {
    // The oracle checks the algorithm itself: every cluster is reported.
    let params = Params {
        min_confidence: 0.0,
        ..params
    };
    let truth = random_transform(frame_seed, 200.0);
    let scenario = oracle(field_seed, truth);
    let rec = Recording::new(
        &scenario.odometry,
        &scenario.mag,
        &UnitQuaternion::identity(),
        params.lambda,
        Path::new("mag.csv"),
    )
    .unwrap();
    let localizer = Localizer::new(&scenario.map, &params).unwrap();
    let windows: Vec<_> = rec
        .windows(&params.windows())
        .iter()
        .map(|w| localizer.prepare(w))
        .collect();
    let results = match backend {
        Backend::Cpu => localizer.locate_windows(&windows).unwrap(),
        Backend::Gpu => {
            let gpu = common::gpu().expect("the GPU cases check for an adapter first");
            let gpu = GpuLocalizer::with_gpu(&localizer, gpu, GpuOptions::default()).unwrap();
            gpu.locate_windows(&windows).unwrap()
        }
        Backend::Auto => panic!("the oracle runs each backend explicitly"),
    };
    (results, truth, scenario)
}

fn case(backend: Backend) {
    let field_seed = 1;
    let frames = [11u64, 12, 13];
    let mut per_frame = Vec::new();
    for &frame in &frames {
        let (results, truth, scenario) = run(backend, field_seed, frame, Params::default());
        let rows: Vec<ResultRow> = results.iter().map(ResultRow::from).collect();
        let (report, evals) = evaluate(
            &rows,
            &scenario.odometry,
            &scenario.ground_truth,
            None,
            &EvalOptions::default(),
        );
        // Every correct window is recovered within 0.1 m and 1°.
        for e in evals.iter().filter(|e| e.correct) {
            let (et, ey) = (
                e.translation_error.unwrap(),
                e.yaw_error.unwrap().to_degrees(),
            );
            assert!(
                et <= 0.1 && ey <= 1.0,
                "frame {frame} window {}: {et:.3} m, {ey:.2}°",
                e.window
            );
        }
        // The eval's truth is the known transform.
        for e in &evals {
            let t = e.truth.unwrap();
            assert!((t.translation() - truth.translation()).norm() < 1e-6);
            assert!(angle_diff(t.yaw, truth.yaw).abs() < 1e-9);
        }
        eprintln!(
            "frame {frame}: {} windows, recall {:.3}, precision {:.3}, median {:.3} m / {:.2}°",
            report.windows,
            report.recall,
            report.precision,
            report.translation.median,
            report.yaw_deg.median
        );
        assert!(report.windows >= 40, "{} windows", report.windows);
        assert!(
            report.recall >= 0.9,
            "frame {frame}: recall {}",
            report.recall
        );
        assert!(
            report.precision >= 0.9,
            "frame {frame}: precision {}",
            report.precision
        );
        assert!(
            report.translation.median <= 0.05,
            "frame {frame}: median {} m",
            report.translation.median
        );
        assert!(
            report.yaw_deg.median <= 0.3,
            "frame {frame}: median {}°",
            report.yaw_deg.median
        );
        // The estimates mapped back through the truth: the error transform
        // T̂_wa · T_aw must not depend on the frame the walk was recorded in.
        let errors: Vec<Option<maght::GravityTransform>> = results
            .iter()
            .map(|r| r.pose.map(|p| p.compose(&truth.inverse())))
            .collect();
        per_frame.push(errors);
    }
    let n = per_frame[0].len();
    for f in &per_frame[1..] {
        let mut differing = 0;
        for k in 0..n {
            match (per_frame[0][k], f[k]) {
                (Some(a), Some(b)) => {
                    if (a.translation() - b.translation()).norm() > 1e-3
                        || angle_diff(a.yaw, b.yaw).abs() > 1e-4
                    {
                        differing += 1;
                    }
                }
                (None, None) => {}
                _ => differing += 1,
            }
        }
        // f32 rounding may flip a match that sits exactly on the δ boundary
        // in one frame and not in another; anything more is a frame bug.
        assert!(
            differing <= n / 20,
            "{differing} of {n} windows depend on the odometry frame"
        );
    }
}

/// The paper's plain estimate (centroid of the largest cluster, no
/// refinement) reaches the paper's accuracy on the oracle, and refinement
/// changes no decision and makes no correct window worse.
fn case_plain_centroid(backend: Backend) {
    let frame = 11;
    let plain = Params {
        refine: false,
        ..Params::default()
    };
    let (coarse, _, scenario) = run(backend, 1, frame, plain);
    let (refined, _, _) = run(backend, 1, frame, Params::default());
    let score = |results: &[WindowResult]| {
        let rows: Vec<ResultRow> = results.iter().map(ResultRow::from).collect();
        evaluate(
            &rows,
            &scenario.odometry,
            &scenario.ground_truth,
            None,
            &EvalOptions::default(),
        )
    };
    let (report, coarse_evals) = score(&coarse);
    let (_, refined_evals) = score(&refined);
    eprintln!(
        "plain centroid: recall {:.3}, median {:.3} m / {:.2}°",
        report.recall, report.translation.median, report.yaw_deg.median
    );
    assert!(report.recall >= 0.9);
    assert!(report.translation.median <= 0.2 && report.yaw_deg.median <= 1.0);
    for (c, r) in coarse_evals.iter().zip(&refined_evals) {
        assert_eq!(
            c.found, r.found,
            "refinement changed the decision of window {}",
            c.window
        );
        if c.correct {
            let (ec, er) = (c.translation_error.unwrap(), r.translation_error.unwrap());
            let (yc, yr) = (c.yaw_error.unwrap(), r.yaw_error.unwrap());
            // "Worse" in the paper's pose distance, yaw scaled by r, beyond
            // the 2 cm the refinement's map interpolation can resolve.
            let r_scale = Params::default().yaw_scale;
            let (dc, dr) = (ec.hypot(r_scale * yc), er.hypot(r_scale * yr));
            assert!(
                r.correct && dr <= dc + 0.02,
                "window {}: refined {er:.3} m / {yr:.4} rad vs centroid {ec:.3} m / {yc:.4} rad",
                c.window
            );
        }
    }
}

#[test]
fn oracle_cpu() {
    case(Backend::Cpu);
}

#[test]
fn oracle_plain_centroid_cpu() {
    case_plain_centroid(Backend::Cpu);
}

#[test]
fn oracle_gpu() {
    if common::gpu().is_none() {
        return;
    }
    case(Backend::Gpu);
}

#[test]
fn oracle_plain_centroid_gpu() {
    if common::gpu().is_none() {
        return;
    }
    case_plain_centroid(Backend::Gpu);
}
