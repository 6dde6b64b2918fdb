//! End-to-end tests of the `maght` binary on the file contract, and its
//! behaviour on bad input.

mod run_maght;
use maght::sim::room::random_transform;
use run_maght::{maght, p};

use maght::io::dataset::DatasetFiles;

use maght::testkit::{oracle, write_scenario};
use std::path::{Path, PathBuf};
use std::process::Output;

fn scenario(dir: &Path) -> DatasetFiles {
    write_scenario(&oracle(1, random_transform(21, 300.0)), dir).unwrap()
}

fn locate(files: &DatasetFiles, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "locate",
        "--map",
        p(&files.map),
        "--odometry",
        p(&files.odometry),
        "--mag",
        p(&files.mag),
        "--out",
        p(out),
        "--backend",
        "cpu",
    ];
    args.extend_from_slice(extra);
    maght(&args)
}

#[test]
fn locate_then_eval_on_the_contract_files() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let out = dir.path().join("results.csv");
    let est = dir.path().join("est.tum");
    let o = locate(&files, &out, &["--tum-out", p(&est)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    // Results: the contract header, one line per window in order, poses in
    // the original odometry frame.
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert!(
        lines
            .next()
            .unwrap()
            .starts_with("window,t_start,t_end,status,x,y,z,yaw")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 60);
    let mut found = 0;
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r[0], k.to_string());
        let (t0, t1): (f64, f64) = (r[1].parse().unwrap(), r[2].parse().unwrap());
        assert!(t0 < t1 && t0 >= 0.0);
        match r[3] {
            "found" => {
                found += 1;
                assert!(r[4..8].iter().all(|v| v.parse::<f64>().is_ok()));
            }
            "none" => assert!(r[4..8].iter().all(|v| v.is_empty())),
            s => panic!("status {s}"),
        }
    }
    assert!(found >= 55, "{found} found");
    // --tum-out: one evo-readable pose per found window.
    let tum = std::fs::read_to_string(&est).unwrap();
    assert_eq!(tum.lines().count(), found);
    assert!(tum.lines().all(|l| l.split(' ').count() == 8));

    let json = dir.path().join("eval.json");
    let o = maght(&[
        "eval",
        "--results",
        p(&out),
        "--ground-truth",
        p(&files.ground_truth),
        "--odometry",
        p(&files.odometry),
        "--map",
        p(&files.map),
        "--json",
        p(&json),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("recall") && stdout.contains("precision"));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["windows"], 60);
    assert_eq!(report["inside"], 60);
    assert!(report["recall"].as_f64().unwrap() >= 0.9);
    assert!(report["precision"].as_f64().unwrap() >= 0.9);
    let median = report["translation"]["median"].as_f64().unwrap();
    assert!(median > 0.0 && median < 0.25, "median {median}");
    for key in ["rmse", "mean", "median", "std", "min", "max"] {
        assert!(report["yaw_deg"][key].is_number());
    }

    // The TUM output is the body pose in w at the window's first sample:
    // compare with the ground truth at that time.
    let gt = maght::io::tum::read_tum(&files.ground_truth).unwrap();
    let est = maght::io::tum::read_tum(&est).unwrap();
    let close = est
        .poses
        .iter()
        .filter(|e| (gt.interpolate(e.t).unwrap().position - e.position).norm() < 0.5)
        .count();
    assert!(
        close * 10 >= est.poses.len() * 9,
        "{close} of {}",
        est.poses.len()
    );
}

/// Every row of a results file has every column of its header (read with
/// a strict CSV reader), and the confidence columns are filled for every
/// window whose votes formed a cluster, whatever the threshold.
#[test]
fn results_are_a_complete_rectangle() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    for threshold in ["0", "0.86", "1"] {
        let out = dir.path().join(format!("results-{threshold}.csv"));
        let o = locate(&files, &out, &["--min-confidence", threshold]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let mut reader = csv::ReaderBuilder::new()
            .flexible(false)
            .from_path(&out)
            .unwrap();
        let header = reader.headers().unwrap().clone();
        let col = |name: &str| header.iter().position(|h| h == name).unwrap();
        let (status, cluster, score, confidence, coverage) = (
            col("status"),
            col("cluster_size"),
            col("score"),
            col("confidence"),
            col("coverage"),
        );
        let (mut clusters, mut rejected) = (0, 0);
        for record in reader.records() {
            let r = record.expect("every row has the header's columns");
            assert_eq!(r.len(), header.len());
            let has_cluster = r[cluster].parse::<usize>().unwrap() > 0;
            for c in [score, confidence, coverage] {
                assert_eq!(
                    !r[c].is_empty(),
                    has_cluster,
                    "threshold {threshold}: {r:?}"
                );
            }
            if has_cluster {
                clusters += 1;
                let p: f64 = r[confidence].parse().unwrap();
                assert!((0.0..=1.0).contains(&p));
                let found = &r[status] == "found";
                // The file holds the probability to 6 decimals: at the
                // threshold itself the rounding decides nothing.
                let t = threshold.parse::<f64>().unwrap();
                if (p - t).abs() > 1e-6 {
                    assert_eq!(found, p >= t, "threshold {threshold}: {r:?}");
                }
                rejected += usize::from(!found);
            } else {
                assert_eq!(&r[status], "none");
            }
        }
        assert!(clusters > 50, "{clusters} windows with a cluster");
        if threshold == "1" {
            assert!(rejected > 0);
        }
    }
}

/// λ follows the map: its metadata line, or its nodes when it has none;
/// an explicit `--lambda` that contradicts the map is an error naming both.
#[test]
fn lambda_follows_the_map() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let text = std::fs::read_to_string(&files.map).unwrap();
    assert!(
        text.starts_with("# maght-map lambda=0.5\n"),
        "{}",
        &text[..40]
    );
    let out = dir.path().join("r.csv");
    let o = locate(&files, &out, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && stderr.contains("λ = 0.5 m (from its metadata line)"),
        "{stderr}"
    );
    let o = locate(&files, &out, &["--lambda", "0.2", "-q"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--lambda 0.2 contradicts the map") && stderr.contains("0.5 m"),
        "{stderr}"
    );
    // Without the metadata line (another tool's map): detected from the nodes.
    let bare: String = text.lines().skip(1).map(|l| format!("{l}\n")).collect();
    std::fs::write(&files.map, bare).unwrap();
    let o = locate(&files, &out, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && stderr.contains("λ = 0.5 m (detected from its nodes)"),
        "{stderr}"
    );
}

#[test]
fn locate_is_deterministic_and_independent_of_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
    assert!(locate(&files, &a, &["--jobs", "1"]).status.success());
    assert!(locate(&files, &b, &["--jobs", "2"]).status.success());
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

/// Writes `content` over one of the scenario's files, runs locate, and
/// checks: exit code 2, the message names the file (and line), no panic,
/// no results file.
fn bad_input(which: fn(&DatasetFiles) -> &PathBuf, content: &str, expect: &str) {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    std::fs::write(which(&files), content).unwrap();
    let out = dir.path().join("results.csv");
    let o = locate(&files, &out, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "stderr: {stderr}");
    assert!(stderr.contains(expect), "expected '{expect}' in: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out.exists(), "a results file was written");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left behind");
}

fn map_of(f: &DatasetFiles) -> &PathBuf {
    &f.map
}
fn mag_of(f: &DatasetFiles) -> &PathBuf {
    &f.mag
}
fn odo_of(f: &DatasetFiles) -> &PathBuf {
    &f.odometry
}

#[test]
fn malformed_line() {
    bad_input(
        map_of,
        "x,y,z,mx,my,mz\n0,0,0,1,2,3\n0,1,0,1,two,3\n",
        "map.csv:3: field 'my': 'two' is not a number",
    );
}

#[test]
fn nan_value() {
    bad_input(
        mag_of,
        "t,mx,my,mz\n0.0,1,2,3\n0.01,NaN,2,3\n",
        "mag.csv:3: field 'mx': 'NaN' is not a finite number",
    );
}

#[test]
fn missing_column() {
    bad_input(
        odo_of,
        "0.0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 1\n",
        "odo.tum:2: expected 8 fields",
    );
}

#[test]
fn wrong_header() {
    bad_input(
        map_of,
        "x,y,z,bx,by,bz\n0,0,0,1,2,3\n",
        "map.csv:1: wrong header",
    );
}

#[test]
fn empty_file() {
    bad_input(map_of, "", "map.csv: empty file");
    bad_input(odo_of, "", "odo.tum: empty trajectory");
    bad_input(mag_of, "t,mx,my,mz\n", "mag.csv: no magnetometer samples");
}

#[test]
fn non_monotonic_timestamps() {
    bad_input(
        mag_of,
        "t,mx,my,mz\n0.0,1,2,3\n0.02,1,2,3\n0.01,1,2,3\n",
        "mag.csv:4: timestamp 0.01 is not after",
    );
    bad_input(
        odo_of,
        "0.0 0 0 0 0 0 0 1\n0.0 1 0 0 0 0 0 1\n",
        "odo.tum:2: timestamp",
    );
}

#[test]
fn too_short_recording() {
    // 5 m of walking: shorter than one 12 m window.
    let odo: String = (0..=50)
        .map(|i| format!("{} {} 0 1.2 0 0 0 1\n", i as f64 * 0.1, i as f64 * 0.1))
        .collect();
    bad_input(odo_of, &odo, "recording too short");
}

#[test]
fn bad_quaternion_and_parameters() {
    bad_input(odo_of, "0.0 0 0 0 0 0 0 0\n", "odo.tum:1: quaternion");
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let out = dir.path().join("r.csv");
    let o = locate(&files, &out, &["--lambda", "-1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--lambda"));
    let o = locate(&files, &out, &["--min-pts", "banana"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists());
}

#[test]
fn missing_file_names_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    std::fs::remove_file(&files.mag).unwrap();
    let out = dir.path().join("r.csv");
    let o = locate(&files, &out, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("mag.csv"));
}

/// Lines whose fields do not match the header (or TUM's eight) are bad
/// input naming the line; empty fields past the end (a trailing delimiter
/// or space) are not.
#[test]
fn lines_of_the_wrong_width() {
    bad_input(
        odo_of,
        "0.0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 1 5\n",
        "odo.tum:2: expected 8 fields",
    );
    bad_input(
        mag_of,
        "t,mx,my,mz,temp\n0.0,1,2,3,20\n0.01,1,2,3\n",
        "mag.csv:3: expected 5 fields (t,mx,my,mz,temp), found 4",
    );
    bad_input(
        map_of,
        "x,y,z,mx,my,mz\n0,0,0,1,2,3\n0,1,0,1,2,3,4\n",
        "map.csv:3: expected 6 fields",
    );
    // Trailing delimiters and spaces still read.
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let odo = std::fs::read_to_string(&files.odometry).unwrap();
    std::fs::write(&files.odometry, odo.replace('\n', " \n")).unwrap();
    let mag = std::fs::read_to_string(&files.mag).unwrap();
    std::fs::write(&files.mag, mag.replace('\n', ",\n")).unwrap();
    // A header with a trailing delimiter over lines without one.
    let map = std::fs::read_to_string(&files.map).unwrap();
    std::fs::write(
        &files.map,
        map.replacen("x,y,z,mx,my,mz", "x,y,z,mx,my,mz,", 1),
    )
    .unwrap();
    let out = dir.path().join("r.csv");
    let o = locate(&files, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A metadata line whose λ the nodes contradict (a 0.5 m line over a
/// 0.1 m lattice) is bad input naming the first node off its lattice, not
/// a silent run with the wrong step.
#[test]
fn metadata_step_that_the_nodes_contradict() {
    let nodes: String = (0..12)
        .map(|i| {
            format!(
                "{},{},0,20,0,-40\n",
                0.1 * (i % 4) as f64,
                0.1 * (i / 4) as f64
            )
        })
        .collect();
    bad_input(
        map_of,
        &format!("# maght-map lambda=0.5\nx,y,z,mx,my,mz\n{nodes}"),
        "map.csv:4: the metadata line says lambda=0.5, but the nodes lie on a 0.1 m lattice",
    );
}

fn eval_with(results: &str) -> std::process::Output {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let res = dir.path().join("r.csv");
    std::fs::write(&res, results).unwrap();
    maght(&[
        "eval",
        "--results",
        p(&res),
        "--ground-truth",
        p(&files.ground_truth),
        "--odometry",
        p(&files.odometry),
    ])
}

#[test]
fn eval_rejects_a_bad_results_file() {
    let o = eval_with("window,t_start,t_end,status,x,y,z,yaw\n0,1,2,maybe,,,,\n");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("r.csv:2: field 'status'"));
    // The contract: every line has every column of the header.
    let o = eval_with("window,t_start,t_end,status,x,y,z,yaw,score\n0,1,2,none,,,,\n");
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("r.csv:2: expected 9 fields"), "{stderr}");
}
