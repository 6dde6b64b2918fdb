//! The particle-filter baseline on the analytic room scenario: it converges
//! from a uniform prior, stays undecided outside the map, is reproducible,
//! and runs end to end through `maght locate --method pf` and
//! `maght eval --error-at end`.

use maght::eval::{ErrorAt, EvalOptions, EvalReport, evaluate};
use maght::io::results::ResultRow;
use maght::pf::{ParticleFilter, PfParams, PfWindow};
use maght::recording::Recording;
use maght::sim::room::random_transform;
use maght::testkit::{Scenario, oracle, write_scenario};
use maght::{MagneticMap, Params};
use nalgebra::UnitQuaternion;
use std::path::Path;
use std::process::Command;

/// 12 m windows every 3 m: 20 windows of the 72 m oracle walk.
fn params() -> Params {
    Params {
        stride: 3.0,
        ..Params::default()
    }
}

fn recording(scenario: &Scenario, params: &Params) -> Recording {
    Recording::new(
        &scenario.odometry,
        &scenario.mag,
        &UnitQuaternion::identity(),
        params.lambda,
        Path::new("mag.csv"),
    )
    .unwrap()
}

fn run(scenario: &Scenario, map: &MagneticMap, pf: PfParams) -> Vec<PfWindow> {
    let params = params();
    let filter = ParticleFilter::new(map, &params, pf).unwrap();
    filter.locate_all(&recording(scenario, &params))
}

fn score(scenario: &Scenario, windows: &[PfWindow], map: Option<&MagneticMap>) -> EvalReport {
    let rows: Vec<ResultRow> = windows.iter().map(|w| ResultRow::from(&w.result)).collect();
    let options = EvalOptions {
        at: ErrorAt::End,
        ..EvalOptions::default()
    };
    evaluate(
        &rows,
        &scenario.odometry,
        &scenario.ground_truth,
        map,
        &options,
    )
    .0
}

#[test]
fn converges_from_a_uniform_prior() {
    let scenario = oracle(1, random_transform(11, 200.0));
    let windows = run(&scenario, &scenario.map, PfParams::default());
    let report = score(&scenario, &windows, None);
    eprintln!(
        "pf1600: {} windows, found {}, recall {:.3}, precision {:.3}, median {:.3} m / {:.2}°",
        report.windows,
        report.found,
        report.recall,
        report.precision,
        report.translation.median,
        report.yaw_deg.median
    );
    assert_eq!(report.windows, 20);
    assert!(report.recall >= 0.8, "recall {}", report.recall);
    assert!(report.precision >= 0.9, "precision {}", report.precision);
    assert!(
        report.translation.median < 0.3,
        "median {} m",
        report.translation.median
    );
    assert!(
        report.yaw_deg.median < 3.0,
        "median {}°",
        report.yaw_deg.median
    );
    // Every window was filtered over its whole length: 12 updates of 1 m.
    assert!(
        windows
            .iter()
            .all(|w| w.updates == 12 && w.result.samples == 12)
    );
    let calls = windows[0].map_calls;
    assert!(
        (12 * 1600..=13 * 1600).contains(&calls),
        "{calls} map calls"
    );
}

#[test]
fn stays_undecided_outside_the_map() {
    let scenario = oracle(1, random_transform(11, 200.0));
    // Crop away every node within 2.5 m of the walk: the map keeps the
    // room's corners and the holes of the walk's loops.
    let walk = &scenario.ground_truth.poses;
    let cropped = scenario.map.filter(|i| {
        let p = scenario.map.positions[i];
        walk.iter().all(|g| (g.position - p).xy().norm() > 2.5)
    });
    assert!(cropped.len() > 200, "{} nodes left", cropped.len());
    let windows = run(&scenario, &cropped, PfParams::default());
    let found = windows.iter().filter(|w| w.result.pose.is_some()).count();
    let report = score(&scenario, &windows, Some(&cropped));
    eprintln!(
        "cropped map: {} nodes, found {found} of {}, inside {}",
        cropped.len(),
        windows.len(),
        report.inside
    );
    assert_eq!(report.inside, 0, "the walk must be outside the cropped map");
    assert!(found * 4 <= windows.len(), "{found} found outside the map");
}

#[test]
fn reproducible_given_the_seed_whatever_the_threads() {
    let scenario = oracle(2, random_transform(5, 50.0));
    let pf = PfParams {
        particles: 400,
        ..PfParams::default()
    };
    let on = |threads: usize, pf: PfParams| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| run(&scenario, &scenario.map, pf))
            .into_iter()
            .map(|w| (w.result, w.std_xy, w.ess, w.resamplings, w.map_calls))
            .collect::<Vec<_>>()
    };
    let one = on(1, pf);
    assert_eq!(one, on(2, pf), "1 and 2 threads differ");
    assert_eq!(one, on(2, pf), "two runs differ");
    let other = on(2, PfParams { seed: 1, ..pf });
    let differing = one
        .iter()
        .zip(&other)
        .filter(|(a, b)| a.0.pose != b.0.pose || a.1 != b.1)
        .count();
    assert!(
        differing * 2 > one.len(),
        "only {differing} windows depend on the seed"
    );
    // One window alone gets the same random stream as inside the batch.
    let params = params();
    let filter = ParticleFilter::new(&scenario.map, &params, pf).unwrap();
    let rec = recording(&scenario, &params);
    assert_eq!(filter.locate_window(&rec, 3).result, one[3].0);
}

#[test]
fn cli_locate_pf_then_eval_at_the_end() {
    let dir = tempfile::tempdir().unwrap();
    let files = write_scenario(&oracle(1, random_transform(21, 300.0)), dir.path()).unwrap();
    let out = dir.path().join("pf.csv");
    let tum = dir.path().join("pf.tum");
    let json = dir.path().join("eval.json");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let maght = |args: &[String]| {
        Command::new(env!("CARGO_BIN_EXE_maght"))
            .args(args)
            .output()
            .unwrap()
    };
    let args: Vec<String> = [
        "locate",
        "--method",
        "pf",
        "--particles",
        "1600",
        "--seed",
        "3",
        "--stride",
        "4",
        "--map",
        &s(&files.map),
        "--odometry",
        &s(&files.odometry),
        "--mag",
        &s(&files.mag),
        "--out",
        &s(&out),
        "--tum-out",
        &s(&tum),
    ]
    .map(String::from)
    .to_vec();
    let o = maght(&args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("ms/window"), "{stderr}");
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert!(
        lines
            .next()
            .unwrap()
            .starts_with("window,t_start,t_end,status,x,y,z,yaw")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // 72 m of walk: windows k = 0..=14 at a 4 m stride.
    assert_eq!(rows.len(), 15);
    assert!(rows.iter().enumerate().all(|(k, r)| r[0] == k.to_string()));
    let found = rows.iter().filter(|r| r[3] == "found").count();
    assert!(found >= 12, "{found} found");
    assert_eq!(
        std::fs::read_to_string(&tum).unwrap().lines().count(),
        found
    );
    // The --tum-out poses are the body at each found window's last sample.
    let first_found = rows.iter().find(|r| r[3] == "found").unwrap();
    let tum_text = std::fs::read_to_string(&tum).unwrap();
    let stamp: f64 = tum_text.split(' ').next().unwrap().parse().unwrap();
    assert_eq!(stamp, first_found[2].parse::<f64>().unwrap());

    let eval = |at: &str| {
        let args: Vec<String> = [
            "eval",
            "--results",
            &s(&out),
            "--ground-truth",
            &s(&files.ground_truth),
            "--odometry",
            &s(&files.odometry),
            "--error-at",
            at,
            "--json",
            &s(&json),
        ]
        .map(String::from)
        .to_vec();
        let o = maght(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        v
    };
    let end = eval("end");
    assert_eq!(end["options"]["at"], "end");
    assert!(end["recall"].as_f64().unwrap() >= 0.75, "{end}");
    let centroid = eval("centroid");
    assert_eq!(centroid["options"]["at"], "centroid");
    // The filter estimates the last pose: measured there, its error is no
    // larger than 6 m back along the walk, where yaw errors add a lever arm.
    let median = |v: &serde_json::Value| v["translation_all_found"]["median"].as_f64().unwrap();
    assert!(
        median(&end) <= median(&centroid) + 0.02,
        "{end} vs {centroid}"
    );
}
