//! The magnetometer-offset estimator ([R3]) on the real handheld walks of
//! Kok & Solin (2024): the iPad's magnetometer as published, the ARKit poses
//! as odometry, against the reference offsets of the data's README (fitted on
//! each whole walk's revisits with the ground-truth positions). The iPad is
//! held upright, so its body y axis points up and is weakly observable: the
//! target is 1.5 µT on the two horizontal body axes, x and z.
//!
//! Reads the contract files of `tests/data/kok2024` (converted by `maght
//! import kok2024` on the kok branch; see the README there): the survey
//! (`mapping/gt.tum`, `mapping/mag_raw.csv`: the first loop) and the query
//! (`odo.tum`, `mag_raw.csv`: the rest, odometry in a random gravity frame),
//! magnetometer as published. The query is what `--mag-bias auto` will see:
//! it must be within 1.5 µT; the survey and the query's halves (15–80 s of
//! walking) are printed, for the transfer between parts of a walk, and must
//! be within 2.5 µT.

mod run_maght;
use maght::io::{mag_csv::read_mag, tum::read_tum};
use maght::mag_bias::{BiasOptions, BiasOutcome, Observability, estimate};
use maght::recording::MagSample;
use maght::trajectory::Trajectory;
use nalgebra::{UnitQuaternion, Vector3};
use run_maght::{maght, p};
use std::path::PathBuf;

/// The README's offsets are *added* to the published samples; the estimator's
/// offset is the one of `y = m + b`, so `b = −reference`.
const REFERENCE: [(&str, [f64; 3]); 3] = [
    ("eight", [13.5, 0.9, -1.2]),
    ("square", [-2.8, -0.8, 4.0]),
    ("library", [0.4, -0.6, 2.0]),
];

fn walk_dir(walk: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/kok2024")
        .join(walk)
}

fn read(walk: &str, odometry: &str, mag: &str) -> (Trajectory, Vec<MagSample>) {
    let dir = walk_dir(walk);
    (
        read_tum(&dir.join(odometry)).unwrap(),
        read_mag(&dir.join(mag)).unwrap(),
    )
}

/// The part of a recording with `t0 <= t < t1`.
fn part(odo: &Trajectory, mag: &[MagSample], t0: f64, t1: f64) -> (Trajectory, Vec<MagSample>) {
    let inside = |t: f64| t >= t0 && t < t1;
    (
        Trajectory::new(odo.poses.iter().copied().filter(|p| inside(p.t)).collect()),
        mag.iter().copied().filter(|m| inside(m.t)).collect(),
    )
}

#[test]
fn real_walks_are_within_1_5_ut_of_the_reference_on_the_horizontal_axes() {
    let options = BiasOptions::default();
    let identity = UnitQuaternion::identity();
    println!(
        "| walk | part | samples | b_x | b_y | b_z | err x | err z | σ x | σ z | up: joint fit | time |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for (walk, reference) in REFERENCE {
        let reference = Vector3::from(reference);
        let survey = read(walk, "mapping/gt.tum", "mapping/mag_raw.csv");
        let (odo, mag) = read(walk, "odo.tum", "mag_raw.csv");
        let (t0, t1) = odo.span().unwrap();
        let half = t0 + (t1 - t0) / 2.0;
        let parts = [
            ("survey", survey),
            ("query", (odo.clone(), mag.clone())),
            ("query 1st half", part(&odo, &mag, t0, half)),
            ("query 2nd half", part(&odo, &mag, half, t1 + 1.0)),
        ];
        for (name, (o, m)) in parts {
            let started = std::time::Instant::now();
            let outcome = estimate(&o, &m, &identity, &options).unwrap();
            let seconds = started.elapsed().as_secs_f64();
            let e = match outcome {
                BiasOutcome::Estimated(e) => e,
                BiasOutcome::Insufficient(i) => panic!("{walk} {name}: {i}"),
            };
            let err = e.offset - reference;
            let weak = e
                .weak
                .iter()
                .map(|w| format!("{:.1} ± {:.1}", w.estimate, w.sigma))
                .collect::<Vec<_>>()
                .join(", ");
            println!(
                "| {walk} | {name} | {} | {:.2} | {:.2} | {:.2} | {:+.2} | {:+.2} | {:.2} | {:.2} | {weak} | {seconds:.2} s |",
                e.samples,
                e.offset.x,
                e.offset.y,
                e.offset.z,
                err.x,
                err.z,
                e.axes[0].sigma,
                e.axes[2].sigma
            );
            // Body x and z are horizontal, y points up: reported, not failed on.
            assert_eq!(
                e.axes[0].observability,
                Observability::Observed,
                "{walk} {name}"
            );
            assert_eq!(
                e.axes[2].observability,
                Observability::Observed,
                "{walk} {name}"
            );
            assert_eq!(
                e.axes[1].observability,
                Observability::Unobserved,
                "{walk} {name}"
            );
            assert_eq!(e.weak.len(), 1, "{walk} {name}");
            assert!(e.weak[0].direction.y > 0.9, "{walk} {name}: {:?}", e.weak);
            let bound = if name == "query" { 1.5 } else { 2.5 };
            assert!(
                err.x.abs() < bound && err.z.abs() < bound,
                "{walk} {name}: offset {:?} vs reference {:?}",
                e.offset,
                reference
            );
        }
    }
}

#[test]
fn a_few_seconds_of_a_real_walk_are_insufficient() {
    let (odo, mag) = read("eight", "odo.tum", "mag_raw.csv");
    let t0 = odo.span().unwrap().0;
    let (o, m) = part(&odo, &mag, t0, t0 + 4.0);
    let outcome = estimate(&o, &m, &UnitQuaternion::identity(), &BiasOptions::default()).unwrap();
    assert!(
        matches!(outcome, BiasOutcome::Insufficient(_)),
        "{outcome:?}"
    );
}

/// `--mag-bias auto` as `locate` runs it: the map-free estimate, then the
/// map step against the walk's own map (built from the survey with the
/// reference offset applied). The map fixes the up axis too, so all three
/// axes are held to 1 µT of the reference; the errors are printed.
#[test]
fn auto_with_the_map_recovers_every_axis_of_the_real_walks() {
    use maght::io::map_csv::read_map;
    println!("| walk | auto offset | reference | error | σ | windows |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for (walk, reference) in REFERENCE {
        let reference = Vector3::from(reference);
        let dir = walk_dir(walk);
        let map = read_map(&dir.join("map.csv")).unwrap();
        let (lambda, _) =
            maght::map::lattice::resolve_step(&map, None, maght::Params::default().lambda).unwrap();
        let params = maght::Params {
            lambda,
            ..Default::default()
        };
        let report = auto_on_raw(
            walk,
            &map,
            &params,
            &BiasOptions {
                soft_iron: true,
                ..Default::default()
            },
        );
        assert_eq!(report.status, "estimated", "{walk}: {report:?}");
        let b = Vector3::from(report.offset.unwrap());
        let err = b - reference;
        println!(
            "| {walk} | {b:.2?} | {reference:.2?} | {err:+.2?} | {:.2?} | {:?} |",
            report.sigma.unwrap(),
            report.map_windows
        );
        assert!(
            report.map_windows.is_some(),
            "{walk}: the map step did not run: {report:?}"
        );
        assert!(err.amax() < 1.0, "{walk}: {b:?} vs reference {reference:?}");
    }
}

/// `--mag-bias auto` on a walk's magnetometer as published.
fn auto_on_raw(
    walk: &str,
    map: &maght::map::MagneticMap,
    params: &maght::Params,
    options: &BiasOptions,
) -> maght::mag_bias::BiasReport {
    let (odo, mag) = read(walk, "odo.tum", "mag_raw.csv");
    let localizer = maght::Localizer::new(map, params).unwrap();
    maght::bias_refine::resolve_with_map(
        &maght::mag_bias::MagBias::Auto,
        &localizer,
        &odo,
        &mag,
        &UnitQuaternion::identity(),
        &walk_dir(walk).join("mag_raw.csv"),
        options,
    )
    .unwrap()
    .1
}

/// A recording with more windows than the map step localizes per round
/// (windows every 4 cm of *eight*: about 500): the step uses an even share
/// of at most `MAP_STEP_WINDOWS`, and still recovers the reference offset.
#[test]
fn the_map_step_localizes_a_bounded_share_of_a_long_recording() {
    use maght::bias_refine::MAP_STEP_WINDOWS;
    use maght::io::map_csv::read_map;
    let dir = walk_dir("eight");
    let map = read_map(&dir.join("map.csv")).unwrap();
    let (lambda, _) =
        maght::map::lattice::resolve_step(&map, None, maght::Params::default().lambda).unwrap();
    let params = maght::Params {
        lambda,
        stride: 0.04,
        ..Default::default()
    };
    let (odo, mag) = read("eight", "odo.tum", "mag_raw.csv");
    let recording = maght::recording::Recording::new(
        &odo,
        &mag,
        &UnitQuaternion::identity(),
        lambda,
        &dir.join("mag_raw.csv"),
    )
    .unwrap();
    let windows = recording.window_count(&params.windows());
    assert!(windows > 2 * MAP_STEP_WINDOWS - 100, "{windows} windows");
    let report = auto_on_raw("eight", &map, &params, &BiasOptions::default());
    let used = report.map_windows.expect("the map step ran");
    assert!(
        used <= MAP_STEP_WINDOWS && used > MAP_STEP_WINDOWS / 2,
        "{used} of {windows} windows"
    );
    let err = Vector3::from(report.offset.unwrap()) - Vector3::from(REFERENCE[0].1);
    assert!(err.amax() < 1.0, "{err:?}");
}

// ---- the command line ----

use std::path::Path;
use std::process::Output;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `locate` then `eval` on one walk's query; returns (found, correct, stderr).
fn locate_eval(walk: &str, mag: &Path, extra: &[&str], out: &Path) -> (u64, u64, String) {
    let dir = walk_dir(walk);
    let results = out.join("results.csv");
    let (map, odo) = (dir.join("map.csv"), dir.join("odo.tum"));
    let mut args = vec![
        "locate",
        "--map",
        p(&map),
        "--odometry",
        p(&odo),
        "--mag",
        p(mag),
        "--out",
        p(&results),
        "--backend",
        "cpu",
    ];
    args.extend_from_slice(extra);
    let o = maght(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let json = out.join("eval.json");
    let e = maght(&[
        "eval",
        "--results",
        p(&results),
        "--ground-truth",
        p(&dir.join("gt.tum")),
        "--odometry",
        p(&dir.join("odo.tum")),
        "--map",
        p(&dir.join("map.csv")),
        "--json",
        p(&json),
        "-q",
    ]);
    assert!(e.status.success(), "{}", stderr(&e));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    (
        r["found"].as_u64().unwrap(),
        r["correct"].as_u64().unwrap(),
        stderr(&o),
    )
}

#[test]
fn locate_auto_localizes_the_raw_walk_that_none_cannot() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = walk_dir("eight").join("mag_raw.csv");
    let (found, _, _) = locate_eval("eight", &raw, &["--mag-bias", "none"], tmp.path());
    assert_eq!(found, 0, "the published offset should defeat the features");
    let (found, correct, err) = locate_eval("eight", &raw, &["--mag-bias", "auto"], tmp.path());
    println!("{err}");
    assert!(err.contains("estimated offset"), "{err}");
    assert!(err.contains("fitted against the map"), "{err}");
    assert!(
        correct >= 20 && correct == found,
        "found {found}, correct {correct} of 23"
    );
    // The default is auto.
    let (_, correct_default, _) = locate_eval("eight", &raw, &[], tmp.path());
    assert_eq!(correct_default, correct);
    // Calibrated data: nothing gets worse.
    let calibrated = walk_dir("eight").join("mag.csv");
    let (_, c_none, _) = locate_eval("eight", &calibrated, &["--mag-bias", "none"], tmp.path());
    let (_, c_auto, _) = locate_eval("eight", &calibrated, &["--mag-bias", "auto"], tmp.path());
    assert!(
        c_auto >= c_none,
        "auto {c_auto} < none {c_none} on calibrated data"
    );
}

#[test]
fn a_given_offset_is_subtracted() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = walk_dir("eight").join("mag_raw.csv");
    // b = −reference: the published samples minus b are mag.csv.
    let (found, correct, err) =
        locate_eval("eight", &raw, &["--mag-bias", "13.5,0.9,-1.2"], tmp.path());
    assert!(err.contains("given offset (13.50, 0.90, -1.20)"), "{err}");
    assert_eq!((found, correct), (23, 23));
}

#[test]
fn bad_mag_bias_values_are_usage_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = walk_dir("eight");
    for bad in ["sometimes", "1,2", "1,x,3", "1,2,NaN"] {
        let o = maght(&[
            "locate",
            "--map",
            p(&dir.join("map.csv")),
            "--odometry",
            p(&dir.join("odo.tum")),
            "--mag",
            p(&dir.join("mag_raw.csv")),
            "--out",
            p(&tmp.path().join("r.csv")),
            "--mag-bias",
            bad,
        ]);
        assert_eq!(o.status.code(), Some(2), "{bad}: {}", stderr(&o));
        assert!(stderr(&o).contains("--mag-bias"), "{bad}: {}", stderr(&o));
        assert!(!tmp.path().join("r.csv").exists());
    }
}

/// A straight 20 m walk with a hand's sway: windows to localize, but no turn
/// to calibrate on.
fn straight_walk(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let odo = dir.join("straight.tum");
    let mag = dir.join("straight_mag.csv");
    let mut o = String::new();
    let mut m = String::from("t,mx,my,mz\n");
    for i in 0..600 {
        let t = i as f64 / 30.0;
        let q =
            UnitQuaternion::from_euler_angles(0.02 * (1.9 * t).sin(), 0.02 * (1.3 * t).sin(), 0.3);
        let c = q.coords;
        o.push_str(&format!(
            "{t:.4} {:.4} 0.0 0.0 {} {} {} {}\n",
            t, c.x, c.y, c.z, c.w
        ));
        let field = q.inverse() * Vector3::new(14.0 + (0.7 * t).sin(), 2.0, -42.0);
        let y = field + Vector3::new(20.0, -5.0, 3.0);
        m.push_str(&format!("{t:.4},{:.4},{:.4},{:.4}\n", y.x, y.y, y.z));
    }
    std::fs::write(&odo, o).unwrap();
    std::fs::write(&mag, m).unwrap();
    (odo, mag)
}

#[test]
fn auto_on_a_straight_walk_warns_and_uses_no_correction() {
    let tmp = tempfile::tempdir().unwrap();
    let (odo, mag) = straight_walk(tmp.path());
    let map = walk_dir("eight").join("map.csv");
    let run = |bias: &str, out: &str| {
        maght(&[
            "locate",
            "--map",
            p(&map),
            "--odometry",
            p(&odo),
            "--mag",
            p(&mag),
            "--out",
            p(&tmp.path().join(out)),
            "--backend",
            "cpu",
            "--mag-bias",
            bias,
        ])
    };
    let auto = run("auto", "auto.csv");
    assert!(auto.status.success(), "{}", stderr(&auto));
    let err = stderr(&auto);
    assert!(
        err.contains("WARNING: the recording does not determine the offset"),
        "{err}"
    );
    assert!(err.contains("NO correction applied"), "{err}");
    let none = run("none", "none.csv");
    assert!(none.status.success(), "{}", stderr(&none));
    assert_eq!(
        std::fs::read(tmp.path().join("auto.csv")).unwrap(),
        std::fs::read(tmp.path().join("none.csv")).unwrap(),
        "an insufficient auto must be exactly none"
    );
}

#[test]
fn mag_calibrate_writes_a_bias_json_that_locate_reads() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = walk_dir("eight");
    let bias = tmp.path().join("BIAS.json");
    let o = maght(&[
        "mag-calibrate",
        "--odometry",
        p(&dir.join("odo.tum")),
        "--mag",
        p(&dir.join("mag_raw.csv")),
        "--out",
        p(&bias),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    println!("{err}");
    // A level walk: the soft-iron check says no.
    assert!(
        err.contains("soft iron: not fitted, the data do not support it"),
        "{err}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&bias).unwrap()).unwrap();
    assert_eq!(j["format"], "maght-mag-bias 1");
    assert!(j["soft_iron"].is_null());
    let b: Vec<f64> = j["offset"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        (b[0] - 13.5).abs() < 1.5 && (b[2] + 1.2).abs() < 1.5,
        "{b:?}"
    );
    assert_eq!(j["observability"][1], "unobserved");
    // Read back by --mag-bias PATH.
    let (found, _, err) = locate_eval(
        "eight",
        &dir.join("mag_raw.csv"),
        &["--mag-bias", p(&bias)],
        tmp.path(),
    );
    assert!(
        err.contains("given offset") && err.contains("BIAS.json"),
        "{err}"
    );
    let _ = found;
}

#[test]
fn mag_calibrate_on_a_too_short_or_straight_recording_says_so_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let (odo, mag) = straight_walk(tmp.path());
    let out = tmp.path().join("BIAS.json");
    let o = maght(&[
        "mag-calibrate",
        "--odometry",
        p(&odo),
        "--mag",
        p(&mag),
        "--out",
        p(&out),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("cannot estimate the magnetometer offset"),
        "{err}"
    );
    assert!(
        err.contains("straight_mag.csv"),
        "the error names the file: {err}"
    );
    assert!(!out.exists());
    // Writing over an input is refused.
    let o = maght(&[
        "mag-calibrate",
        "--odometry",
        p(&odo),
        "--mag",
        p(&mag),
        "--out",
        p(&mag),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn batch_takes_a_mag_bias_column_and_reports_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = walk_dir("eight");
    let manifest = tmp.path().join("runs.csv");
    let (odo, raw, gt) = (
        dir.join("odo.tum"),
        dir.join("mag_raw.csv"),
        dir.join("gt.tum"),
    );
    std::fs::write(
        &manifest,
        format!(
            "name,odometry,mag,ground_truth,mag_bias\n\
             default,{o},{m},{g},\n\
             auto,{o},{m},{g},auto\n\
             given,{o},{m},{g},\"13.5,0.9,-1.2\"\n",
            o = p(&odo),
            m = p(&raw),
            g = p(&gt)
        ),
    )
    .unwrap();
    let out = tmp.path().join("out");
    let o = maght(&[
        "batch",
        "--map",
        p(&dir.join("map.csv")),
        "--manifest",
        p(&manifest),
        "--out",
        p(&out),
        "--backend",
        "cpu",
        "--mag-bias",
        "none",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let row = |i: usize| &s[i];
    assert_eq!(row(0)["mag_bias"]["status"], "none");
    assert_eq!(row(0)["found"], 0);
    assert_eq!(row(1)["mag_bias"]["status"], "estimated");
    assert!(row(1)["mag_bias"]["sigma"].is_array());
    assert!(row(1)["eval"]["correct"].as_u64().unwrap() >= 20);
    assert_eq!(row(2)["mag_bias"]["status"], "given");
    assert_eq!(row(2)["eval"]["correct"], 23);
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .contains("mag_bias,bias_x,bias_y,bias_z"),
        "{csv}"
    );
    assert!(csv.contains("auto:estimated"), "{csv}");
    // A bad value names the manifest line.
    std::fs::write(
        &manifest,
        format!(
            "name,odometry,mag,ground_truth,mag_bias\na,{},{},,often\n",
            p(&odo),
            p(&raw)
        ),
    )
    .unwrap();
    let o = maght(&[
        "batch",
        "--map",
        p(&dir.join("map.csv")),
        "--manifest",
        p(&manifest),
        "--out",
        p(&tmp.path().join("out2")),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("runs.csv:2") && stderr(&o).contains("mag_bias"),
        "{}",
        stderr(&o)
    );
}
