//! `maght align` end to end: simulated maps of one building, each on its own
//! BCO lattice in its own random gravity frame (positions transformed, field
//! vectors rotated by the yaw), with map noise; pairs that do not overlap;
//! the all-pairs arrangement; the merged map; bad input.
//!
//! Errors are measured at B's centroid: B's frame origin lies up to 100 m
//! from its nodes, where the translation of `a_from_b` mixes in the yaw
//! error times that lever arm; at the centroid the translation error is the
//! error where the maps are.
//!
//! Backends: the pair tests are `fn case_*(backend)`, run by a `_cpu` and a
//! `_gpu` test; `gpu_matches_cpu` compares the two backends' ALIGN.json.
//! The GPU tests run through `--backend gpu`, so they start working as soon
//! as the GPU backend is built into `open_backend`; until then (or where no
//! adapter exists) they skip with the reason ([`gpu_available`]), and with
//! `MAGHT_REQUIRE_GPU=1` they fail instead.
//!
//! The `simulator_*` tests take their pairs from the building simulator's
//! scenes (`maght simulate`; [`scene_pair`]): the scene's true field over
//! the volume it maps, cut into two maps, each on its own lattice in its
//! own random frame.

mod run_maght;
use maght::GravityTransform;
use maght::io::map_csv;
use maght::sim::room::random_transform;
use maght::sim::scene::{Scene, SceneKind};
use maght::testkit::align_pairs::{
    BAND, FLOOR_HEIGHT, Footprint, MapPair, PAIR_BUILDING, SceneRegion, building, overlapping_pair,
    pair_at_heights, pair_disc, sample_map, scene_pair, scene_pair_from, two_floor_building,
};
use maght::transform::angle_diff;
use nalgebra::Vector3;
use run_maght::{maght, p};
use serde_json::Value;
use std::path::Path;
use std::process::Output;
use std::sync::OnceLock;

fn centroid(positions: &[Vector3<f64>]) -> Vector3<f64> {
    positions.iter().sum::<Vector3<f64>>() / positions.len() as f64
}

/// Writes the pair's maps and runs `maght align` on them; returns the
/// parsed ALIGN.json and the process output.
fn align_pair(
    dir: &Path,
    pair: &MapPair,
    backend: &str,
    extra: &[&str],
) -> (Option<Value>, Output) {
    let (a, b, out) = (dir.join("a.csv"), dir.join("b.csv"), dir.join("align.json"));
    map_csv::write_map(&a, &pair.a).unwrap();
    map_csv::write_map(&b, &pair.b).unwrap();
    let mut args = vec![
        "align",
        "--map",
        p(&a),
        "--map-b",
        p(&b),
        "--out",
        p(&out),
        "--backend",
        backend,
    ];
    args.extend_from_slice(extra);
    let o = maght(&args);
    let json = std::fs::read_to_string(&out)
        .ok()
        .map(|t| serde_json::from_str(&t).expect("ALIGN.json is JSON"));
    (json, o)
}

fn pose(v: &Value) -> GravityTransform {
    let f = |k: &str| {
        v[k].as_f64()
            .unwrap_or_else(|| panic!("{k} is a number in {v}"))
    };
    GravityTransform::new(f("x"), f("y"), f("z"), f("yaw"))
}

/// Translation error at `pivot` (m) and yaw error (degrees).
fn errors(est: &GravityTransform, truth: &GravityTransform, pivot: &Vector3<f64>) -> (f64, f64) {
    (
        (est.apply(*pivot) - truth.apply(*pivot)).norm(),
        angle_diff(est.yaw, truth.yaw).abs().to_degrees(),
    )
}

/// The JSON without what may differ between runs that must agree: wall
/// times and the backend's description (which names the thread count).
fn comparable(mut v: Value) -> Value {
    if let Some(m) = v.as_object_mut() {
        for k in ["time_s", "localize_s", "backend"] {
            m.remove(k);
        }
    }
    v
}

fn case_recovers_transform(backend: &str) {
    for (seed, overlap) in [(11, 0.3), (12, 0.6), (13, 1.0)] {
        let pair = overlapping_pair(seed, overlap, 0.5, false);
        assert!(
            (pair.overlap - overlap).abs() < 0.05,
            "fixture overlap {} for {overlap}",
            pair.overlap
        );
        let dir = tempfile::tempdir().unwrap();
        let (json, o) = align_pair(dir.path(), &pair, backend, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v = json.unwrap();
        assert_eq!(v["overlap"], true, "overlap {overlap}: {v:#}");
        let est = pose(&v);
        let (et, ey) = errors(&est, &pair.a_from_b, &centroid(&pair.b.positions));
        assert!(
            et < 0.1 && ey < 0.5,
            "overlap {overlap}: error {et:.4} m, {ey:.3}° ({v:#})"
        );
        // With the whole of B inside A the symmetric refinement is good to
        // millimetres (each one-sided estimate alone is 2–5 cm off in z).
        if overlap == 1.0 {
            assert!(et < 0.015, "full overlap: error {et:.4} m");
        }
        // The contract's keys.
        for k in ["confidence", "probes", "agreeing"] {
            assert!(v[k].is_number(), "{k} in {v:#}");
        }
        let agreeing = v["agreeing"].as_u64().unwrap();
        assert!(agreeing >= 5 && agreeing <= v["probes"].as_u64().unwrap());
        let conf = v["confidence"].as_f64().unwrap();
        assert!(conf > 0.3 && conf <= 1.0, "confidence {conf}");
        // The overlap fraction of B's nodes follows the geometry.
        let frac = v["overlap_fraction_b"].as_f64().unwrap();
        assert!(
            (frac - pair.overlap).abs() < 0.1,
            "overlap_fraction_b {frac} for {}",
            pair.overlap
        );
        // The overlap box is in A's frame: it holds A's nodes near B's.
        let bmin = &v["overlap_box"]["min"];
        let bmax = &v["overlap_box"]["max"];
        let inside = pair
            .b
            .positions
            .iter()
            .map(|q| pair.a_from_b.apply(*q))
            .filter(|q| {
                (0..3).all(|k| {
                    q[k] >= bmin[k].as_f64().unwrap() - 0.05
                        && q[k] <= bmax[k].as_f64().unwrap() + 0.05
                })
            })
            .count();
        assert!(
            inside as f64 >= 0.9 * frac * pair.b.len() as f64,
            "{inside} of {} nodes in the box {bmin} {bmax}, frac {frac}",
            pair.b.len()
        );
    }
}

#[test]
fn recovers_transform_at_30_60_100_percent_overlap_cpu() {
    case_recovers_transform("cpu");
}

fn case_no_overlap(backend: &str) {
    // Another building: the same Earth field, other sources.
    let other_building = pair_at_heights(
        &building(21, PAIR_BUILDING),
        &building(22, PAIR_BUILDING),
        pair_disc(1.0),
        BAND,
        21,
        0.5,
        false,
    );
    // The floor above, right over A: the slab between holds sources both
    // floors see, so the fields are correlated.
    let field = two_floor_building(23, PAIR_BUILDING);
    let other_floor = pair_at_heights(
        &field,
        &field,
        pair_disc(1.0),
        (BAND.0 + FLOOR_HEIGHT, BAND.1 + FLOOR_HEIGHT),
        23,
        0.5,
        false,
    );
    for (name, pair) in [("building", other_building), ("floor", other_floor)] {
        let dir = tempfile::tempdir().unwrap();
        let tum = dir.path().join("t.tum");
        let merged = dir.path().join("m.csv");
        let (json, o) = align_pair(
            dir.path(),
            &pair,
            backend,
            &["--tum-out", p(&tum), "--merged-out", p(&merged)],
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v = json.unwrap();
        assert_eq!(v["overlap"], false, "other {name}: {v:#}");
        for k in ["x", "y", "z", "yaw"] {
            assert!(v[k].is_null(), "other {name}: {k} must be null");
        }
        assert!(v["reason"].is_string());
        assert!(v["confidence"].as_f64().unwrap() < 0.3);
        // Nothing to merge, no pose.
        assert!(!merged.exists());
        assert_eq!(std::fs::read_to_string(&tum).unwrap(), "");
    }
}

#[test]
fn other_building_and_other_floor_have_no_overlap_cpu() {
    case_no_overlap("cpu");
}

/// Whether the GPU backend can run here. When it cannot (no GPU backend
/// built in, or no adapter: `maght` exits with code 1 and a `gpu:` error)
/// the calling test prints why and skips, unless `MAGHT_REQUIRE_GPU=1`,
/// which makes it fail instead.
fn gpu_available(test: &str) -> bool {
    let dir = tempfile::tempdir().unwrap();
    let tiny = Footprint::Rect {
        min: [10.0, 10.0],
        max: [13.0, 13.0],
    };
    let field = building(1, PAIR_BUILDING);
    let map = sample_map(
        &field,
        &tiny,
        BAND,
        &GravityTransform::identity(),
        0.5,
        0.0,
        1,
        false,
    );
    let (a, out) = (dir.path().join("a.csv"), dir.path().join("o.json"));
    map_csv::write_map(&a, &map).unwrap();
    let o = maght(&[
        "align",
        "--map",
        p(&a),
        "--map-b",
        p(&a),
        "--out",
        p(&out),
        "--backend",
        "gpu",
        "--probes",
        "1",
    ]);
    if o.status.success() {
        return true;
    }
    let stderr = String::from_utf8_lossy(&o.stderr);
    let unavailable = o.status.code() == Some(1) && stderr.contains("gpu:");
    assert!(unavailable, "the GPU run failed: {stderr}");
    // No adapter: skip, unless MAGHT_REQUIRE_GPU=1 (as CI sets it).
    if std::env::var("MAGHT_REQUIRE_GPU").is_ok_and(|v| v == "1") {
        panic!("{test}: MAGHT_REQUIRE_GPU=1 but the GPU backend is unavailable: {stderr}");
    }
    eprintln!("skipping {test}: {}", stderr.trim());
    false
}

#[test]
fn recovers_transform_at_30_60_100_percent_overlap_gpu() {
    if gpu_available("recovers_transform_at_30_60_100_percent_overlap_gpu") {
        case_recovers_transform("gpu");
    }
}

#[test]
fn other_building_and_other_floor_have_no_overlap_gpu() {
    if gpu_available("other_building_and_other_floor_have_no_overlap_gpu") {
        case_no_overlap("gpu");
    }
}

/// The GPU backend must give the same ALIGN.json as the CPU one.
#[test]
fn gpu_matches_cpu() {
    if !gpu_available("gpu_matches_cpu") {
        return;
    }
    let pair = overlapping_pair(14, 0.6, 0.5, false);
    let (gpu_dir, cpu_dir) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (gpu, o) = align_pair(gpu_dir.path(), &pair, "gpu", &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (cpu, o) = align_pair(cpu_dir.path(), &pair, "cpu", &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let strip = |v: Value| {
        let mut v = comparable(v);
        if let Some(m) = v.as_object_mut() {
            m.remove("map_a");
            m.remove("map_b");
        }
        v
    };
    assert_eq!(strip(gpu.unwrap()), strip(cpu.unwrap()));
}

#[test]
fn same_output_for_any_thread_count() {
    let pair = overlapping_pair(15, 0.45, 1.0, false);
    let one = tempfile::tempdir().unwrap();
    let two = tempfile::tempdir().unwrap();
    let (a, o1) = align_pair(one.path(), &pair, "cpu", &["--jobs", "1"]);
    let (b, o2) = align_pair(two.path(), &pair, "cpu", &["--jobs", "2"]);
    assert!(o1.status.success() && o2.status.success());
    let strip = |v: Value| {
        let mut v = comparable(v);
        if let Some(m) = v.as_object_mut() {
            m.remove("map_a");
            m.remove("map_b");
        }
        v
    };
    let (a, b) = (strip(a.unwrap()), strip(b.unwrap()));
    assert_eq!(a["overlap"], true);
    assert_eq!(a, b);
}

#[test]
fn all_pairs_arranges_the_maps_and_finds_the_disconnected_one() {
    let field = building(31, PAIR_BUILDING);
    // M0 and M2 do not overlap; M1 overlaps both (about a third each).
    let discs = [12.0, 20.0, 29.0].map(|x| Footprint::Disc {
        centre: [x, 18.0],
        radius: 8.0,
    });
    let w_from: Vec<GravityTransform> = (0..4).map(|i| random_transform(300 + i, 100.0)).collect();
    let mut maps: Vec<maght::MagneticMap> = discs
        .iter()
        .enumerate()
        .map(|(i, d)| sample_map(&field, d, BAND, &w_from[i], 0.5, 0.5, 40 + i as u64, false))
        .collect();
    // M3: another building, nowhere near.
    maps.push(sample_map(
        &building(99, PAIR_BUILDING),
        &discs[1],
        BAND,
        &w_from[3],
        0.5,
        0.5,
        43,
        false,
    ));
    let dir = tempfile::tempdir().unwrap();
    let maps_dir = dir.path().join("maps");
    std::fs::create_dir(&maps_dir).unwrap();
    for (i, m) in maps.iter().enumerate() {
        map_csv::write_map(&maps_dir.join(format!("m{i}.csv")), m).unwrap();
    }
    // Not a CSV: ignored.
    std::fs::write(maps_dir.join("notes.txt"), "not a map").unwrap();
    let out = dir.path().join("align.json");
    let tum = dir.path().join("poses.tum");
    let merged = dir.path().join("merged.csv");
    let o = maght(&[
        "align",
        "--maps",
        p(&maps_dir),
        "--out",
        p(&out),
        "--backend",
        "cpu",
        "--tum-out",
        p(&tum),
        "--merged-out",
        p(&merged),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["reference"], "m0.csv");
    assert_eq!(v["pairs"].as_array().unwrap().len(), 6);
    let pair = |a: &str, b: &str| {
        v["pairs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["a"] == a && e["b"] == b)
            .unwrap_or_else(|| panic!("pair {a} {b}"))
            .clone()
    };
    assert_eq!(pair("m0.csv", "m1.csv")["overlap"], true);
    assert_eq!(pair("m1.csv", "m2.csv")["overlap"], true);
    assert_eq!(pair("m0.csv", "m2.csv")["overlap"], false);
    for a in ["m0.csv", "m1.csv", "m2.csv"] {
        assert_eq!(pair(a, "m3.csv")["overlap"], false);
    }
    assert_eq!(v["disconnected"], serde_json::json!(["m3.csv"]));
    assert_eq!(v["tree"].as_array().unwrap().len(), 2);
    // M2's pose comes through M1 and agrees with the truth.
    for (k, m) in v["maps"].as_array().unwrap().iter().enumerate().take(3) {
        assert_eq!(m["connected"], true);
        let est = pose(m);
        let truth = w_from[0].inverse().compose(&w_from[k]);
        let (et, ey) = errors(&est, &truth, &centroid(&maps[k].positions));
        assert!(et < 0.1 && ey < 0.5, "m{k}: {et:.4} m, {ey:.3}°");
    }
    assert_eq!(v["maps"][3]["connected"], false);
    assert!(v["maps"][3]["x"].is_null());
    // One TUM pose per connected map, timestamped by index; the reference
    // is the identity.
    let tum = std::fs::read_to_string(&tum).unwrap();
    let lines: Vec<Vec<f64>> = tum
        .lines()
        .map(|l| l.split(' ').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0], vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    assert_eq!(lines[2][0], 2.0);
    // The merged map covers the three maps of the building.
    let merged = map_csv::read_map(&merged).unwrap();
    for (k, m) in maps.iter().enumerate().take(3) {
        let truth = w_from[0].inverse().compose(&w_from[k]);
        let uncovered = m
            .positions
            .iter()
            .filter(|q| {
                let q = truth.apply(**q);
                merged.positions.iter().all(|r| (r - q).norm() > 0.45)
            })
            .count();
        assert!(
            uncovered * 100 < m.len(),
            "m{k}: {uncovered} nodes uncovered"
        );
    }
}

#[test]
fn merged_map_covers_both_and_keeps_the_lower_variance() {
    let mut pair = overlapping_pair(16, 0.6, 0.5, false);
    // A declares 1 µT, B 0.5 µT: where both are, B's field must win.
    pair.a.std = Some(vec![1.0; pair.a.len()]);
    pair.b.std = Some(vec![0.5; pair.b.len()]);
    let dir = tempfile::tempdir().unwrap();
    let merged_path = dir.path().join("merged.csv");
    let tum = dir.path().join("t.tum");
    let (json, o) = align_pair(
        dir.path(),
        &pair,
        "cpu",
        &["--merged-out", p(&merged_path), "--tum-out", p(&tum)],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = json.unwrap();
    assert_eq!(v["overlap"], true);
    // The TUM line: timestamp 0, B's origin in A, the yaw as a quaternion.
    let est = pose(&v);
    let tum = std::fs::read_to_string(&tum).unwrap();
    let f: Vec<f64> = tum.trim().split(' ').map(|x| x.parse().unwrap()).collect();
    assert_eq!(f.len(), 8);
    assert_eq!(f[0], 0.0);
    assert!((f[1] - est.x).abs() < 1e-5 && (f[2] - est.y).abs() < 1e-5);
    assert!(angle_diff(2.0 * f[6].atan2(f[7]), est.yaw).abs() < 1e-6);
    // A valid map file: the reader accepts it, with a std column.
    let merged = map_csv::read_map(&merged_path).unwrap();
    let std = merged.std.clone().expect("both maps carry std");
    let stats = &v["merged"];
    let (fused, b_only) = (
        stats["fused"].as_u64().unwrap() as usize,
        stats["b_only"].as_u64().unwrap() as usize,
    );
    assert_eq!(merged.len(), pair.a.len() + b_only);
    assert_eq!(stats["took_b"].as_u64().unwrap() as usize, fused);
    assert!(fused > pair.a.len() / 5 && b_only > pair.b.len() / 5);
    assert_eq!(std.iter().filter(|&&s| s == 0.5).count(), fused + b_only);
    // A's nodes come first, in place (to the file's 6 decimals).
    assert!(
        merged.positions[..pair.a.len()]
            .iter()
            .zip(&pair.a.positions)
            .all(|(m, a)| (m - a).norm() < 1e-5)
    );
    // Every node of B is covered (within 0.8 λ) by the merged map.
    let uncovered = pair
        .b
        .positions
        .iter()
        .filter(|q| {
            let q = pair.a_from_b.apply(**q);
            merged.positions.iter().all(|r| (r - q).norm() > 0.4)
        })
        .count();
    assert!(
        uncovered * 100 < pair.b.len(),
        "{uncovered} nodes of B uncovered"
    );
    // Fields are in A's frame: an appended node's field is B's rotated by
    // the yaw (compared with the true field at that place, from A's side).
    let appended = &merged.fields[pair.a.len()..];
    let b_rotated: Vec<Vector3<f64>> = pair
        .b
        .fields
        .iter()
        .map(|m| pair.a_from_b.rotate(*m))
        .collect();
    assert!(
        appended
            .iter()
            .all(|f| b_rotated.iter().any(|g| (f - g).norm() < 0.2))
    );
}

#[test]
fn bad_map_files_exit_2_with_file_and_line() {
    let pair = overlapping_pair(17, 1.0, 0.0, false);
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("a.csv");
    map_csv::write_map(&good, &pair.a).unwrap();
    let bad = dir.path().join("b.csv");
    std::fs::write(&bad, "x,y,z,mx,my,mz\n0,0,0,1,2,3\n1,0,0,1,two,3\n").unwrap();
    let out = dir.path().join("align.json");
    let o = maght(&[
        "align",
        "--map",
        p(&good),
        "--map-b",
        p(&bad),
        "--out",
        p(&out),
        "--backend",
        "cpu",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("b.csv:3"), "{stderr}");
    assert!(!out.exists());
    // A folder with fewer than two maps.
    let lonely = dir.path().join("lonely");
    std::fs::create_dir(&lonely).unwrap();
    std::fs::copy(&good, lonely.join("a.csv")).unwrap();
    let o = maght(&["align", "--maps", p(&lonely), "--out", p(&out)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("lonely"));
    // Maps of two lattice steps: the error says so (not that a --lambda
    // nobody gave contradicts one).
    let real = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/kok2024/eight/map.csv");
    std::fs::copy(&real, lonely.join("0.csv")).unwrap();
    let o = maght(&["align", "--maps", p(&lonely), "--out", p(&out)]);
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("a.csv: its lattice step is 0.5 m, the first map's")
            && stderr.contains("0.2 m: align needs maps of one lattice step"),
        "{stderr}"
    );
    // Both modes at once is a usage error.
    let o = maght(&[
        "align",
        "--map",
        p(&good),
        "--map-b",
        p(&good),
        "--maps",
        p(&lonely),
        "--out",
        p(&out),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn merge_without_std_averages_the_two_fields_in_a_frame() {
    use maght::align::PreparedMap;
    use maght::align::merge::merge;
    let pair = overlapping_pair(18, 0.6, 0.0, false);
    let a = PreparedMap::new(pair.a.clone(), 0.5).unwrap();
    let b = PreparedMap::new(pair.b.clone(), 0.5).unwrap();
    let (m, stats) = merge(&a, &b, &pair.a_from_b);
    assert!(m.std.is_none());
    assert_eq!(m.len(), stats.a_only + stats.fused + stats.b_only);
    assert_eq!(stats.took_b, 0);
    // Noise-free maps of one field: a fused node averages A's node with
    // B's field there rotated into A, which is the same field up to the
    // interpolation error; an unrotated or misplaced B would be tens of µT
    // off.
    let changed: Vec<f64> = (0..a.map.len())
        .map(|i| (m.fields[i] - a.map.fields[i]).norm())
        .filter(|&d| d > 0.0)
        .collect();
    assert_eq!(changed.len(), stats.fused);
    let rms = (changed.iter().map(|d| d * d).sum::<f64>() / changed.len() as f64).sqrt();
    assert!(rms < 1.0, "fused nodes move by {rms} µT RMS");
    // The appended nodes sit outside A's lattice (more than 0.8 λ from it).
    for q in &m.positions[a.map.len()..] {
        assert!(a.nearest(q).1 > 0.4);
    }
}

/// The simulator's scenes (seed 1), built once per test binary.
fn scene(kind: SceneKind) -> &'static Scene {
    static ATRIUM: OnceLock<Scene> = OnceLock::new();
    static CORRIDOR: OnceLock<Scene> = OnceLock::new();
    let cell = match kind {
        SceneKind::Atrium => &ATRIUM,
        SceneKind::Corridor => &CORRIDOR,
        SceneKind::Offices | SceneKind::Lab => {
            unreachable!("the tests use the atrium and the corridor")
        }
    };
    cell.get_or_init(|| Scene::build(kind, 1))
}

/// Aligns pairs of the simulator scene `kind` with 30, 60 and 100 % of B
/// inside A (1 µT of noise per component on both maps), with the extra
/// `maght align` arguments `extra`.
fn case_simulator_recovers_transform(kind: SceneKind, backend: &str, extra: &[&str]) {
    for (seed, overlap) in [(31, 0.3), (32, 0.6), (33, 1.0)] {
        let pair = scene_pair(scene(kind), overlap, 1.0, seed);
        assert!(
            (pair.overlap - overlap).abs() < 0.05,
            "{kind:?}: fixture overlap {} for {overlap}",
            pair.overlap
        );
        let dir = tempfile::tempdir().unwrap();
        let (json, o) = align_pair(dir.path(), &pair, backend, extra);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v = json.unwrap();
        assert_eq!(v["overlap"], true, "{kind:?}, overlap {overlap}: {v:#}");
        let (et, ey) = errors(&pose(&v), &pair.a_from_b, &centroid(&pair.b.positions));
        assert!(
            et < 0.1 && ey < 0.5,
            "{kind:?}, overlap {overlap}: error {et:.4} m, {ey:.3}° ({v:#})"
        );
        let frac = v["overlap_fraction_b"].as_f64().unwrap();
        assert!(
            (frac - pair.overlap).abs() < 0.1,
            "{kind:?}: overlap_fraction_b {frac} for {}",
            pair.overlap
        );
    }
}

/// The atrium, at the defaults. Its right alignments have a residual RMS
/// of 10–17 µT (the two maps' field models disagree next to the hall's
/// strong sources), which the earlier RMS-based test rejected for two of
/// these three pairs; the median-based one accepts them.
#[test]
fn simulator_atrium_recovers_transform_at_30_60_100_percent_overlap_cpu() {
    case_simulator_recovers_transform(SceneKind::Atrium, "cpu", &[]);
}

#[test]
fn simulator_corridor_recovers_transform_at_30_60_100_percent_overlap_cpu() {
    case_simulator_recovers_transform(SceneKind::Corridor, "cpu", &[]);
}

/// Another building (the atrium against the corridor building's ground
/// floor) and another storey (the corridor's storeys 1 and 2, 3.5 m apart:
/// the same building's sources, the slab between them seen by both).
#[test]
fn simulator_other_building_and_other_floor_have_no_overlap_cpu() {
    let storey = |f: usize| SceneRegion {
        floor: Some(f),
        ..SceneRegion::ALL
    };
    let (atrium, corridor) = (scene(SceneKind::Atrium), scene(SceneKind::Corridor));
    let other_building = scene_pair_from(atrium, &SceneRegion::ALL, corridor, &storey(0), 1.0, 41);
    let other_floor = scene_pair_from(corridor, &storey(1), corridor, &storey(2), 1.0, 42);
    assert_eq!(other_floor.overlap, 0.0);
    for (name, pair) in [("building", other_building), ("floor", other_floor)] {
        assert!(pair.a.len() > 1000 && pair.b.len() > 1000, "other {name}");
        let dir = tempfile::tempdir().unwrap();
        let (json, o) = align_pair(dir.path(), &pair, "cpu", &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v = json.unwrap();
        assert_eq!(v["overlap"], false, "other {name}: {v:#}");
        assert!(v["x"].is_null() && v["reason"].is_string(), "other {name}");
        assert!(
            v["confidence"].as_f64().unwrap() < 0.3,
            "other {name}: {v:#}"
        );
    }
}

/// The GPU backend on a simulator pair: the same ALIGN.json as the CPU,
/// and the right transform (64 probes: a software adapter is slow).
#[test]
fn simulator_gpu_matches_cpu() {
    if !gpu_available("simulator_gpu_matches_cpu") {
        return;
    }
    let pair = scene_pair(scene(SceneKind::Atrium), 0.6, 1.0, 34);
    let (gpu_dir, cpu_dir) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (gpu, o) = align_pair(gpu_dir.path(), &pair, "gpu", &["--probes", "64"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (cpu, o) = align_pair(cpu_dir.path(), &pair, "cpu", &["--probes", "64"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let strip = |v: Value| {
        let mut v = comparable(v);
        if let Some(m) = v.as_object_mut() {
            m.remove("map_a");
            m.remove("map_b");
        }
        v
    };
    let (gpu, cpu) = (strip(gpu.unwrap()), strip(cpu.unwrap()));
    assert_eq!(gpu, cpu);
    assert_eq!(cpu["overlap"], true, "{cpu:#}");
    let (et, ey) = errors(&pose(&cpu), &pair.a_from_b, &centroid(&pair.b.positions));
    assert!(et < 0.1 && ey < 0.5, "error {et:.4} m, {ey:.3}°");
}

/// Two maps of one small lab (the robot case of issue R1: λ = 0.1 m, a
/// 6 m room) align with **default flags** — λ, the yaw scale and the probe
/// length follow the maps — and maps of two different labs report no
/// overlap.
#[test]
fn two_maps_of_one_lab_align_with_default_flags() {
    use maght::sim::{SimOptions, simulate};
    let lab = |seed| {
        let mut o = SimOptions::new(SceneKind::Lab, seed);
        o.mapping = false;
        simulate(&o).unwrap().map
    };
    let a = lab(5);
    // B: the part of the room with x > 1.5 m, surveyed again (0.5 µT of
    // independent noise per axis), in its own frame.
    let b_from_a = GravityTransform::new(3.2, -1.7, 0.0, 37f64.to_radians());
    let keep: Vec<usize> = (0..a.len()).filter(|&i| a.positions[i].x > 1.5).collect();
    let noise = |i: usize, k: usize| 0.5 * (((i * 7 + k * 13) % 17) as f64 / 8.0 - 1.0);
    let mut b = maght::MagneticMap::new(
        keep.iter()
            .map(|&i| b_from_a.apply(a.positions[i]))
            .collect(),
        keep.iter()
            .map(|&i| {
                b_from_a.rotate(a.fields[i] + Vector3::new(noise(i, 0), noise(i, 1), noise(i, 2)))
            })
            .collect(),
    );
    b.meta = a.meta.clone();
    let pair = MapPair {
        a_from_b: b_from_a.inverse(),
        overlap: keep.len() as f64 / a.len() as f64,
        a,
        b,
    };
    let dir = tempfile::tempdir().unwrap();
    let (json, o) = align_pair(dir.path(), &pair, "cpu", &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("probes of"), "{stderr}");
    let json = json.unwrap();
    assert_eq!(json["overlap"], Value::Bool(true), "{json}");
    let (dt, dyaw) = errors(&pose(&json), &pair.a_from_b, &centroid(&pair.b.positions));
    assert!(dt < 0.1 && dyaw < 1.0, "{dt} m, {dyaw}°");

    let other = MapPair { b: lab(6), ..pair };
    let (json, o) = align_pair(dir.path(), &other, "cpu", &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(json.unwrap()["overlap"], Value::Bool(false));
}
