//! The oracle test: an analytic field (dipoles plus Earth's field) sampled
//! on the paper's BCO lattice, a walk recorded by odometry in frames offset
//! by known random transforms; the localizer must recover each transform.

use maght::eval::{EvalOptions, evaluate};
use maght::fixtures::{oracle, random_transform};
use maght::io::results::ResultRow;
use maght::recording::Recording;
use maght::transform::angle_diff;
use maght::{Backend, Localizer, Params, WindowResult};
use nalgebra::UnitQuaternion;
use std::path::Path;

/// Localizes every window of the oracle walk recorded in frame `seed`.
fn run(backend: Backend, field_seed: u64, frame_seed: u64) -> (Vec<WindowResult>, maght::GravityTransform, maght::fixtures::Scenario) {
    let truth = random_transform(frame_seed, 200.0);
    let scenario = oracle(field_seed, truth);
    let params = Params::default();
    let rec = Recording::new(
        &scenario.odometry,
        &scenario.mag,
        &UnitQuaternion::identity(),
        params.lambda,
        Path::new("mag.csv"),
    )
    .unwrap();
    let localizer = Localizer::new(&scenario.map, &params).unwrap();
    let windows: Vec<_> = rec.windows(&params).iter().map(|w| localizer.prepare(w)).collect();
    let results = match backend {
        Backend::Cpu => localizer.locate_batch(&windows),
        other => panic!("backend {other:?} is not covered by this test file"),
    };
    (results, truth, scenario)
}

fn case(backend: Backend) {
    let field_seed = 1;
    let frames = [11u64, 12, 13];
    let mut per_frame = Vec::new();
    for &frame in &frames {
        let (results, truth, scenario) = run(backend, field_seed, frame);
        let rows: Vec<ResultRow> = results.iter().map(ResultRow::from).collect();
        let (report, evals) = evaluate(&rows, &scenario.odometry, &scenario.ground_truth, None, &EvalOptions::default());
        // The eval's truth is the known transform.
        for e in &evals {
            let t = e.truth.unwrap();
            assert!((t.translation() - truth.translation()).norm() < 1e-6);
            assert!(angle_diff(t.yaw, truth.yaw).abs() < 1e-9);
        }
        eprintln!(
            "frame {frame}: {} windows, recall {:.3}, precision {:.3}, median {:.3} m / {:.2}°",
            report.windows, report.recall, report.precision, report.translation.median, report.yaw_deg.median
        );
        assert!(report.windows >= 40, "{} windows", report.windows);
        assert!(report.recall >= 0.9, "frame {frame}: recall {}", report.recall);
        assert!(report.precision >= 0.9, "frame {frame}: precision {}", report.precision);
        assert!(report.translation.median <= 0.2, "frame {frame}: median {} m", report.translation.median);
        assert!(report.yaw_deg.median <= 1.0, "frame {frame}: median {}°", report.yaw_deg.median);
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
                    if (a.translation() - b.translation()).norm() > 1e-3 || angle_diff(a.yaw, b.yaw).abs() > 1e-4 {
                        differing += 1;
                    }
                }
                (None, None) => {}
                _ => differing += 1,
            }
        }
        // f32 rounding may flip a match that sits exactly on the δ boundary
        // in one frame and not in another; anything more is a frame bug.
        assert!(differing <= n / 20, "{differing} of {n} windows depend on the odometry frame");
    }
}

#[test]
fn oracle_cpu() {
    case(Backend::Cpu);
}
