//! The building simulator: determinism, field physics, walks, odometry
//! drift, map geometry, and the `unmapped` and `changed` modes.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use maght::GravityTransform;
use maght::io::{mag_csv, map_csv, tum};
use maght::map::bco_index;
use maght::sim::field::{CELL_SIZE, SourceField};
use maght::sim::odometry::relative_pose_error;
use maght::sim::scene::{EARTH_FIELD, MAP_BAND, Mode, Scene, SceneKind};
use maght::sim::{SimOptions, Simulation, simulate};
use maght::transform::{angle_diff, yaw_of};
use nalgebra::{Matrix3, Vector3};
use std::path::Path;

/// A short simulation: `duration` seconds of query with the magnetometer at
/// `rate` Hz, survey included or not.
fn sim(
    scene: SceneKind,
    seed: u64,
    mode: Mode,
    duration: f64,
    rate: f64,
    mapping: bool,
) -> Simulation {
    let options = SimOptions {
        mode,
        duration: Some(duration),
        rate,
        mapping,
        ..SimOptions::new(scene, seed)
    };
    simulate(&options).expect("the simulation runs")
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for rel in [
        "map.csv",
        "odo.tum",
        "mag.csv",
        "gt.tum",
        "scene.json",
        "mapping/gt.tum",
        "mapping/mag.csv",
    ] {
        let bytes = std::fs::read(dir.join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"));
        out.push((rel.to_string(), bytes));
    }
    out
}

#[test]
fn same_seed_gives_identical_files_and_other_seeds_differ() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |seed: u64, name: &str| {
        let dir = tmp.path().join(name);
        sim(SceneKind::Atrium, seed, Mode::Changed, 30.0, 25.0, true)
            .write(&dir)
            .unwrap();
        files(&dir)
    };
    let (a, b, c) = (run(5, "a"), run(5, "b"), run(6, "c"));
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name} differs between two runs with the same seed");
    }
    for ((name, x), (_, y)) in a.iter().zip(&c) {
        assert!(x != y, "{name} is the same for seeds 5 and 6");
    }
    // The files follow the contract: they read back.
    let dir = tmp.path().join("a");
    let map = map_csv::read_map(&dir.join("map.csv")).unwrap();
    let odo = tum::read_tum(&dir.join("odo.tum")).unwrap();
    let mag = mag_csv::read_mag(&dir.join("mag.csv")).unwrap();
    let gt = tum::read_tum(&dir.join("gt.tum")).unwrap();
    let mgt = tum::read_tum(&dir.join("mapping/gt.tum")).unwrap();
    let mmag = mag_csv::read_mag(&dir.join("mapping/mag.csv")).unwrap();
    assert!(map.len() > 10_000 && odo.poses.len() == gt.poses.len());
    assert!(mag.len() == 751 && mgt.poses.len() > 10_000 && mmag.len() > 9_000);
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("scene.json")).unwrap()).unwrap();
    assert_eq!(meta["scene"], "atrium");
    assert_eq!(meta["seed"], 5);
    assert_eq!(meta["mode"], "changed");
    assert_eq!(meta["map"]["nodes"], map.len());
    assert!(meta["map_from_odom_at_start"]["yaw"].is_number());
}

/// Central-difference divergence and curl of `f` at `p`, and the norm of
/// its Jacobian (the scale the two are compared with).
fn div_curl(f: impl Fn(&Vector3<f64>) -> Vector3<f64>, p: Vector3<f64>, h: f64) -> (f64, f64, f64) {
    let col = |i: usize| {
        let mut e = Vector3::zeros();
        e[i] = h;
        (f(&(p + e)) - f(&(p - e))) / (2.0 * h)
    };
    let j = Matrix3::from_columns(&[col(0), col(1), col(2)]);
    let div = j.trace();
    let curl = Vector3::new(
        j[(2, 1)] - j[(1, 2)],
        j[(0, 2)] - j[(2, 0)],
        j[(1, 0)] - j[(0, 1)],
    );
    (div, curl.norm(), j.norm())
}

/// Points in walkable space: a spread of map nodes, at walking and map heights.
fn walkable_points(scene: &Scene, n: usize) -> Vec<Vector3<f64>> {
    let nodes = scene.map_nodes(&scene.zones(Mode::Normal).mapped, 0.5);
    let step = (nodes.len() / n).max(1);
    // Off the lattice (whose planes are the evaluator's cell faces), still
    // within the walkable volume (nodes keep 15 cm to walls).
    let off = Vector3::new(0.13, 0.07, 0.11);
    nodes
        .iter()
        .step_by(step)
        .take(n)
        .map(|p| p + off)
        .collect()
}

#[test]
fn fields_are_divergence_and_curl_free_away_from_sources() {
    for kind in SceneKind::ALL {
        let scene = Scene::build(kind, 11);
        let points = walkable_points(&scene, 40);
        // Each physical source type alone, summed exactly.
        let dipoles = SourceField {
            lines: Vec::new(),
            ..scene.field.clone()
        };
        let lines = SourceField {
            dipoles: Vec::new(),
            ..scene.field.clone()
        };
        for (name, f) in [("dipoles", &dipoles), ("bars", &lines)] {
            for p in &points {
                let (div, curl, scale) = div_curl(|q| f.field_at_exact(q), *p, 1e-4);
                assert!(scale > 0.0);
                assert!(
                    div.abs() < 1e-6 * scale,
                    "{kind:?} {name}: div {div} vs {scale} at {p}"
                );
                assert!(
                    curl < 1e-6 * scale,
                    "{kind:?} {name}: curl {curl} vs {scale} at {p}"
                );
            }
        }
        // The fast evaluator too, inside its cells (it is exactly static
        // there: near sources summed, far ones as a harmonic expansion).
        let mut checked = 0;
        for p in &points {
            let h = 1e-4;
            let cell = |q: Vector3<f64>| (q / CELL_SIZE).map(f64::floor);
            let inside = [Vector3::x(), Vector3::y(), Vector3::z()]
                .iter()
                .all(|e| cell(p + e * h) == cell(*p) && cell(p - e * h) == cell(*p));
            if !inside {
                continue;
            }
            let (div, curl, scale) = div_curl(|q| scene.field.field_at(q), *p, h);
            assert!(
                div.abs() < 1e-6 * scale,
                "{kind:?}: div {div} vs {scale} at {p}"
            );
            assert!(
                curl < 1e-6 * scale,
                "{kind:?}: curl {curl} vs {scale} at {p}"
            );
            checked += 1;
        }
        assert!(checked > 30, "{kind:?}: only {checked} points checked");
    }
}

#[test]
fn fast_field_evaluation_matches_the_exact_sum() {
    for kind in SceneKind::ALL {
        let scene = Scene::build(kind, 12);
        let points = walkable_points(&scene, 60);
        let fast = scene.field.field_at_many(&points);
        for (p, b) in points.iter().zip(&fast) {
            let e = (b - scene.field.field_at_exact(p)).norm();
            assert!(e < 0.1, "{kind:?}: error {e} µT at {p}");
        }
    }
}

fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q) as usize]
}

#[test]
fn anomalies_are_plausible() {
    let earth = Vector3::from(EARTH_FIELD);
    let anomaly = |scene: &Scene, pts: &[Vector3<f64>]| -> Vec<f64> {
        scene
            .field
            .field_at_many(pts)
            .iter()
            .map(|b| (b - earth).norm())
            .collect()
    };
    // At the query's sensor positions in the corridors: a few µT typically,
    // tens near structure.
    let scene = Scene::build(SceneKind::Corridor, 3);
    let walk = scene.query_walk(Mode::Normal, 300.0).unwrap();
    let pts: Vec<_> = walk.sample(5.0).iter().map(|p| p.position).collect();
    let a = anomaly(&scene, &pts);
    let (median, p99) = (percentile(a.clone(), 0.5), percentile(a, 0.99));
    assert!(
        (3.0..20.0).contains(&median),
        "corridor median anomaly {median} µT"
    );
    assert!(
        (12.0..80.0).contains(&p99),
        "corridor 99th percentile {p99} µT"
    );
    // Weaker in the open hall of the atrium, 4 m or more from any column.
    let atrium = Scene::build(SceneKind::Atrium, 3);
    let open: Vec<_> = (0..20)
        .flat_map(|i| {
            (0..15).map(move |j| Vector3::new(2.0 + 1.9 * i as f64, 1.5 + 1.9 * j as f64, 1.65))
        })
        .filter(|p| {
            atrium
                .building
                .obstacles
                .iter()
                .all(|o| o.rect.distance(p.x, p.y) > 4.0)
        })
        .collect();
    assert!(open.len() > 30);
    let open_median = percentile(anomaly(&atrium, &open), 0.5);
    assert!(
        (1.0..median).contains(&open_median),
        "atrium open-space median {open_median} µT vs corridor {median} µT"
    );
    // Far from the building, Earth's field alone.
    let far = Vector3::new(20.0, 10.0, 150.0);
    assert!((scene.field.field_at_exact(&far) - earth).norm() < 0.05);
}

#[test]
fn walks_never_enter_walls_or_obstacles() {
    for kind in SceneKind::ALL {
        let scene = Scene::build(kind, 21);
        for mode in [Mode::Normal, Mode::Unmapped] {
            let query = scene.query_walk(mode, 240.0).unwrap();
            let survey = scene.survey_walk(mode).unwrap();
            for (name, walk) in [("query", &query), ("survey", &survey)] {
                let poses = walk.sample(20.0);
                assert!(
                    poses.len() > 1000,
                    "{kind:?} {mode:?} {name}: {} poses",
                    poses.len()
                );
                for p in &poses {
                    assert!(
                        scene.building.is_free(&p.position, 0.2),
                        "{kind:?} {mode:?} {name} at t = {}: {} is not free",
                        p.t,
                        p.position
                    );
                }
                // Walking, not teleporting: steps below 2 m/s at 20 Hz.
                for w in poses.windows(2) {
                    assert!((w[1].position - w[0].position).norm() < 0.1);
                }
            }
        }
    }
}

#[test]
fn walks_change_floors_by_the_stairs_and_cross_the_atrium_survey() {
    let scene = Scene::build(SceneKind::Corridor, 4);
    let walk = scene.query_walk(Mode::Normal, 780.0).unwrap();
    let floors: std::collections::BTreeSet<i64> = walk
        .sample(1.0)
        .iter()
        .map(|p| (p.position.z / 3.5).floor() as i64)
        .collect();
    assert!(
        floors.len() >= 2,
        "the corridor query stays on floors {floors:?}"
    );
    let speed = walk.length() / walk.duration();
    assert!((0.9..1.5).contains(&speed), "mean speed {speed} m/s");
    // In the atrium the survey runs along x; the query crosses at ≥ 30°.
    let atrium = Scene::build(SceneKind::Atrium, 4);
    let poses = atrium.query_walk(Mode::Normal, 190.0).unwrap().sample(1.0);
    let mut crossing = 0;
    let mut moving = 0;
    for w in poses.windows(2) {
        let d = w[1].position - w[0].position;
        if d.xy().norm() > 0.8 {
            moving += 1;
            if d.y.abs() > 0.45 * d.xy().norm() {
                crossing += 1;
            }
        }
    }
    assert!(
        crossing * 10 > moving * 7,
        "{crossing} of {moving} steps cross the lanes"
    );
}

/// The yaw of `q` in `w` through `t_wa`.
fn yaw_in_map(t_wa: &GravityTransform, q: &nalgebra::UnitQuaternion<f64>) -> f64 {
    yaw_of(&(t_wa.rotation() * q))
}

#[test]
fn odometry_drift_is_as_stated() {
    let s = sim(SceneKind::Corridor, 8, Mode::Normal, 400.0, 5.0, false);
    let (odo, gt) = (&s.query.odometry.poses, &s.query.ground_truth.poses);
    let t_wa = s.query.map_from_odom_at_start;
    let drift = &s.metadata.drift;
    // The stated T_wa maps the first odometry pose onto the first true one.
    assert!((t_wa.apply(odo[0].position) - gt[0].position).norm() < 0.02);
    assert!(
        angle_diff(yaw_in_map(&t_wa, &odo[0].rotation), yaw_of(&gt[0].rotation)).abs()
            < 0.2f64.to_radians()
    );
    // Scale: the odometry's path is longer or shorter by the stated error.
    let length = |p: &[maght::trajectory::StampedPose]| -> f64 {
        p.windows(60)
            .step_by(60)
            .map(|w| (w[59].position - w[0].position).norm())
            .sum()
    };
    let ratio = length(odo) / length(gt);
    assert!((0.003..0.0081).contains(&drift.scale_error.abs()));
    assert!(
        (ratio - (1.0 + drift.scale_error)).abs() < 0.002,
        "ratio {ratio} vs {drift:?}"
    );
    // Yaw: the final heading error is the stated one.
    let last = odo.len() - 1;
    let final_err = angle_diff(
        yaw_in_map(&t_wa, &odo[last].rotation),
        yaw_of(&gt[last].rotation),
    )
    .to_degrees();
    assert!(
        (final_err - drift.final_yaw_error_deg).abs() < 0.3,
        "{final_err} vs {drift:?}"
    );
    let expected = drift.yaw_rate_deg_per_min * gt[last].t / 60.0;
    assert!(
        (final_err - expected).abs() < 3.0,
        "{final_err} vs the rate's {expected}"
    );
    // The whole recording does not fit one rigid transform: drift is there.
    let from: Vec<_> = odo.iter().map(|p| p.position).collect();
    let to: Vec<_> = gt.iter().map(|p| p.position).collect();
    let fit = GravityTransform::align(&from, &to).unwrap();
    let rms = (from
        .iter()
        .zip(&to)
        .map(|(a, b)| (fit.apply(*a) - b).norm_squared())
        .sum::<f64>()
        / from.len() as f64)
        .sqrt();
    assert!(rms > 0.1, "whole-recording alignment residual {rms} m");
    // Relative pose error over 12 m, in the range of the paper's VIO.
    let rpe = relative_pose_error(&s.query.ground_truth, &s.query.odometry, 12.0);
    assert_eq!(rpe, drift.rpe_12m);
    assert!((0.02..0.12).contains(&rpe.translation_median), "{rpe:?}");
    assert!((0.08..0.5).contains(&rpe.rotation_median_deg), "{rpe:?}");
}

#[test]
fn magnetometer_samples_are_in_the_body_frame() {
    let s = sim(SceneKind::Offices, 9, Mode::Normal, 60.0, 100.0, false);
    let scene = Scene::build(SceneKind::Offices, 9);
    let gt = &s.query.ground_truth;
    let (mut rotated, mut raw, mut n) = (0.0, 0.0, 0.0);
    for m in s.query.mag.iter().step_by(10) {
        let pose = gt.interpolate(m.t).unwrap();
        let b = scene.field.field_at(&pose.position);
        rotated += (pose.rotation * m.field - b).norm();
        raw += (m.field - b).norm();
        n += 1.0;
    }
    // Noise, bias and soft iron leave about 1 µT; skipping the rotation
    // would leave tens.
    assert!(rotated / n < 1.5, "mean error {}", rotated / n);
    assert!(raw / n > 10.0, "mean unrotated error {}", raw / n);
    // Samples lie within the odometry's span, at the stated rate.
    let (t0, t1) = s.query.odometry.span().unwrap();
    assert!(s.query.mag.iter().all(|m| m.t >= t0 && m.t <= t1));
    assert!((s.query.mag[1].t - s.query.mag[0].t - 0.01).abs() < 1e-12);
}

#[test]
fn map_nodes_lie_exactly_on_the_bco_lattice() {
    let s = sim(SceneKind::Corridor, 2, Mode::Normal, 10.0, 10.0, false);
    let scene = Scene::build(SceneKind::Corridor, 2);
    let coarse = scene.map_nodes(&scene.zones(Mode::Normal).mapped, 0.4);
    assert_eq!(
        s.map.positions,
        scene.map_nodes(&scene.zones(Mode::Normal).mapped, 0.5)
    );
    for (lambda, nodes) in [(0.5, &s.map.positions), (0.4, &coarse)] {
        let mut columns = std::collections::BTreeMap::new();
        for p in nodes {
            let (i, j, k) = bco_index(*p, Vector3::zeros(), lambda);
            let odd = (i + j).rem_euclid(2) == 1;
            let q =
                Vector3::new(i as f64, j as f64, k as f64 + if odd { 0.5 } else { 0.0 }) * lambda;
            assert!(
                (p - q).norm() < 1e-6,
                "{p} is not a lattice node (nearest {q})"
            );
            columns.entry((i, j)).or_insert_with(Vec::new).push(p.z);
        }
        // Columns hold nodes every λ; odd columns are shifted by λ/2.
        for ((i, j), zs) in &columns {
            let shift = if (i + j).rem_euclid(2) == 1 {
                0.5 * lambda
            } else {
                0.0
            };
            for z in zs {
                let r = (z - shift) / lambda;
                assert!((r - r.round()).abs() < 1e-9);
            }
            for w in zs.windows(2) {
                let gap = w[1] - w[0];
                assert!(
                    gap > lambda - 1e-9,
                    "nodes {} apart in column ({i}, {j})",
                    gap
                );
            }
        }
        // Even and odd columns both exist, side by side.
        assert!(columns.keys().any(|(i, j)| (i + j) % 2 == 0));
        assert!(columns.keys().any(|(i, j)| (i + j).rem_euclid(2) == 1));
        // Heights within the band above the floors (7 m for the top one).
        for p in nodes {
            assert!(
                p.z >= MAP_BAND.0 - 1e-9 && p.z <= 7.0 + MAP_BAND.1 + 1e-9,
                "{p}"
            );
        }
        if lambda == 0.5 {
            assert_eq!(s.metadata.map.nodes, nodes.len());
            assert!(
                (10_000..13_000).contains(&nodes.len()),
                "{} nodes",
                nodes.len()
            );
        }
    }
}

/// Distance from each point to the nearest of `nodes`.
fn distances_to_map(nodes: &[Vector3<f64>], pts: &[Vector3<f64>]) -> Vec<f64> {
    let nodes: Vec<[f64; 3]> = nodes.iter().map(|p| [p.x, p.y, p.z]).collect();
    let tree = ImmutableKdTree::<f64, 3>::new_from_slice(&nodes).unwrap();
    pts.iter()
        .map(|p| {
            tree.query(&[p.x, p.y, p.z])
                .nearest_one::<SquaredEuclidean<f64>>()
                .execute()
                .distance
                .sqrt()
        })
        .collect()
}

#[test]
fn unmapped_queries_walk_outside_the_map_and_normal_ones_inside() {
    for kind in SceneKind::ALL {
        let scene = Scene::build(kind, 13);
        for mode in [Mode::Normal, Mode::Unmapped] {
            let nodes = scene.map_nodes(&scene.zones(mode).mapped, 0.5);
            let walk = scene.query_walk(mode, 300.0).unwrap();
            let pts: Vec<_> = walk.sample(10.0).iter().map(|p| p.position).collect();
            let d = distances_to_map(&nodes, &pts);
            let n = d.len() as f64;
            match mode {
                Mode::Unmapped => {
                    let far = d.iter().filter(|&&d| d > 2.0).count() as f64;
                    assert!(
                        far > 0.95 * n,
                        "{kind:?}: {far} of {n} samples 2 m from the map"
                    );
                }
                _ => {
                    let near = d.iter().filter(|&&d| d < 1.0).count() as f64;
                    assert!(
                        near > 0.99 * n,
                        "{kind:?}: {near} of {n} samples within 1 m of the map"
                    );
                }
            }
        }
    }
    // The corridor's unmapped mode maps floor 1 and walks floor 2 (the
    // paper's "map of floor 2, query on floor 3").
    let s = sim(SceneKind::Corridor, 13, Mode::Unmapped, 10.0, 10.0, false);
    let mapped: Vec<usize> = s
        .metadata
        .floors
        .iter()
        .filter(|f| f.mapped)
        .map(|f| f.index)
        .collect();
    let queried: Vec<usize> = s
        .metadata
        .floors
        .iter()
        .filter(|f| f.queried)
        .map(|f| f.index)
        .collect();
    assert_eq!((mapped, queried), (vec![1], vec![2]));
}

#[test]
fn changed_mode_moves_objects_and_nothing_else() {
    let normal = sim(SceneKind::Offices, 14, Mode::Normal, 300.0, 20.0, false);
    let changed = sim(SceneKind::Offices, 14, Mode::Changed, 300.0, 20.0, false);
    // The map and the walk are those of the normal mode.
    assert_eq!(normal.map, changed.map);
    assert_eq!(normal.query.ground_truth, changed.query.ground_truth);
    assert_eq!(normal.query.odometry, changed.query.odometry);
    let moves = &changed.metadata.changes;
    assert!(moves.len() > 10, "{} changes", moves.len());
    assert!(moves.iter().any(|c| c.to.is_none()) && moves.iter().any(|c| c.to.is_some()));
    // In the scene's own terms: only the listed objects changed.
    let scene = Scene::build(SceneKind::Offices, 14);
    let (after, changes) = scene.changed_field();
    assert_eq!(changes, *moves);
    let edited: Vec<usize> = (0..after.dipoles.len())
        .filter(|&i| after.dipoles[i] != scene.field.dipoles[i])
        .collect();
    assert_eq!(edited.len(), moves.len());
    assert_eq!(after.lines, scene.field.lines);
    // The query's field differs by no more than the moved dipoles' fields
    // (|B| ≤ μ0/4π·2|m|/r³ for a dipole), and noise is shared, so the
    // samples differ only near moved objects.
    let mut largest: f64 = 0.0;
    for (a, b) in normal.query.mag.iter().zip(&changed.query.mag) {
        assert_eq!(a.t, b.t);
        let p = changed
            .query
            .ground_truth
            .interpolate(a.t)
            .unwrap()
            .position;
        let bound: f64 = edited
            .iter()
            .flat_map(|&i| [scene.field.dipoles[i], after.dipoles[i]])
            .map(|d| 0.2 * d.moment.norm() / (p - d.position).norm().max(0.05).powi(3))
            .sum();
        let diff = (a.field - b.field).norm();
        // 1 % soft iron on top, and the far-field expansion's error.
        assert!(
            diff <= 1.02 * bound + 0.02,
            "{diff} µT at {p}, bound {bound} µT"
        );
        largest = largest.max(diff);
    }
    assert!(
        largest > 0.2,
        "the changes are invisible: {largest} µT at most"
    );
}

#[test]
fn the_command_line_writes_a_recording_that_locates() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sim");
    let exe = env!("CARGO_BIN_EXE_maght");
    let run = |args: &[&str]| {
        let o = std::process::Command::new(exe).args(args).output().unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let dir = out.to_str().unwrap();
    run(&[
        "simulate",
        "--scene",
        "atrium",
        "--seed",
        "3",
        "--duration",
        "60",
        "--no-mapping",
        "--out",
        dir,
        "--quiet",
    ]);
    assert!(!out.join("mapping").exists());
    let p = |f: &str| out.join(f).to_str().unwrap().to_string();
    run(&[
        "locate",
        "--map",
        &p("map.csv"),
        "--odometry",
        &p("odo.tum"),
        "--mag",
        &p("mag.csv"),
        "--out",
        &p("res.csv"),
        "--backend",
        "cpu",
        "--quiet",
    ]);
    run(&[
        "eval",
        "--results",
        &p("res.csv"),
        "--ground-truth",
        &p("gt.tum"),
        "--odometry",
        &p("odo.tum"),
        "--map",
        &p("map.csv"),
        "--json",
        &p("eval.json"),
        "--quiet",
    ]);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(p("eval.json")).unwrap()).unwrap();
    let recall = report["recall"].as_f64().unwrap();
    assert!(report["windows"].as_u64().unwrap() > 30);
    assert!(recall > 0.5, "recall {recall}");
    // Bad options are errors, not panics.
    let o = std::process::Command::new(exe)
        .args(["simulate", "--scene", "atrium", "--out", dir, "--lambda=0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--lambda"));
    let o = std::process::Command::new(exe)
        .args(["simulate", "--scene", "mall", "--out", dir])
        .output()
        .unwrap();
    assert!(!o.status.success());
}

#[test]
fn scenes_are_found_by_name() {
    assert!(Scene::by_name("corridor", 1).is_ok());
    let err = Scene::by_name("mall", 1).unwrap_err().to_string();
    assert!(err.contains("corridor, atrium, offices or lab"), "{err}");
}

/// Horizontal distances (m) from the query walk (2 Hz) to the survey walk
/// (10 Hz) of scene `kind`, seed 1, normal mode.
fn query_to_survey(kind: SceneKind) -> Vec<f64> {
    let scene = Scene::build(kind, 1);
    let survey: Vec<[f64; 2]> = scene
        .survey_walk(Mode::Normal)
        .unwrap()
        .sample(10.0)
        .iter()
        .map(|p| [p.position.x, p.position.y])
        .collect();
    let tree = ImmutableKdTree::<f64, 2>::new_from_slice(&survey).unwrap();
    scene
        .query_walk(Mode::Normal, kind.default_duration())
        .unwrap()
        .sample(2.0)
        .iter()
        .map(|p| {
            tree.query(&[p.position.x, p.position.y])
                .nearest_one::<SquaredEuclidean<f64>>()
                .execute()
                .distance
                .sqrt()
        })
        .collect()
}

/// A GP map is only as good as the survey is dense where the query walks:
/// its error grows from 0.6 µT at the walk to 2–3 µT 0.4 m away and 5–8 µT
/// at 0.8 m (`examples/gp_diagnose.rs`). The atrium's lawnmower with lanes
/// 2.5 m apart left the query a median 0.57 m from it (GP-map recall 0.01);
/// the corridor's single lap left 10 % of it more than 0.19 m away.
#[test]
fn surveys_pass_close_to_where_the_query_walks() {
    let atrium = query_to_survey(SceneKind::Atrium);
    let median = percentile(atrium.clone(), 0.5);
    assert!(
        median < 0.45,
        "atrium: query a median {median:.2} m from the survey"
    );
    let corridor = query_to_survey(SceneKind::Corridor);
    let p90 = percentile(corridor, 0.9);
    assert!(p90 < 0.16, "corridor: query p90 {p90:.2} m from the survey");
}

/// The lab is what the robot recordings look like: a 6 × 6 m room mapped at
/// one height at λ = 0.1 m, a field that varies steeply (per-axis σ of
/// several µT across the room), a slow robot sampled at 100 Hz.
#[test]
fn the_lab_is_a_small_steep_room_mapped_at_one_height() {
    use maght::sim::{SimOptions, simulate};
    let sim = simulate(&SimOptions::new(SceneKind::Lab, 1)).unwrap();
    assert_eq!(sim.map.meta.lambda, Some(0.1));
    let fields = &sim.map.fields;
    let (lo, hi) = sim.map.bounds().unwrap();
    assert!(hi.x - lo.x < 6.0 && hi.y - lo.y < 6.0, "{lo} {hi}");
    assert!(
        hi.z - lo.z <= 0.1 + 1e-9,
        "one height: {} to {}",
        lo.z,
        hi.z
    );
    let n = fields.len() as f64;
    let mean = fields.iter().sum::<Vector3<f64>>() / n;
    for axis in 0..3 {
        let var = fields
            .iter()
            .map(|b| (b[axis] - mean[axis]).powi(2))
            .sum::<f64>()
            / n;
        assert!(
            (4.0..20.0).contains(&var.sqrt()),
            "axis {axis}: σ {}",
            var.sqrt()
        );
    }
    let q = &sim.query;
    let poses = &q.ground_truth.poses;
    let path: f64 = poses
        .windows(2)
        .map(|w| (w[1].position - w[0].position).norm())
        .sum();
    let speed = path / (poses[poses.len() - 1].t - poses[0].t);
    assert!((0.2..0.6).contains(&speed), "robot speed {speed} m/s");
    let rate = q.mag.len() as f64 / (poses[poses.len() - 1].t - poses[0].t);
    assert!((rate - 100.0).abs() < 2.0, "{rate} Hz");
    let (z0, z1) = poses.iter().fold((f64::MAX, f64::MIN), |(a, b), p| {
        (a.min(p.position.z), b.max(p.position.z))
    });
    assert!(
        z1 - z0 < 0.05 && (z0 - 0.3).abs() < 0.1,
        "heights {z0}..{z1}"
    );
}
