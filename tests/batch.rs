//! `maght batch`: determinism, equality with `locate`, failures reported
//! by name, kill-and-resume, bounded memory.

use maght::sim::room::random_transform;

use maght::testkit::{room_walk, write_scenario};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_maght"))
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("maght runs")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `n` recordings of one 20 m room, each walk in its own odometry frame.
/// Returns the map path and the manifest path.
fn dataset(dir: &Path, n: usize, seconds: f64) -> (PathBuf, PathBuf) {
    let mut manifest = String::from("name,odometry,mag,ground_truth\n");
    let mut map = PathBuf::new();
    for i in 0..n {
        let sub = dir.join(format!("rec{i}"));
        std::fs::create_dir_all(&sub).unwrap();
        let sc = room_walk(
            1,
            100 + i as u64,
            20.0,
            seconds,
            random_transform(200 + i as u64, 100.0),
        );
        let files = write_scenario(&sc, &sub).unwrap();
        map = files.map.clone();
        // Relative paths are relative to the manifest's folder.
        manifest.push_str(&format!(
            "run{i},rec{i}/odo.tum,rec{i}/mag.csv,rec{i}/gt.tum\n"
        ));
    }
    let path = dir.join("runs.csv");
    std::fs::write(&path, manifest).unwrap();
    (map, path)
}

/// `maght batch` on the CPU backend with `extra` flags, not yet started.
fn batch_command(map: &Path, manifest: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut command = bin();
    command
        .args([
            "batch",
            "--map",
            s(map),
            "--manifest",
            s(manifest),
            "--out",
            s(out),
            "--backend",
            "cpu",
        ])
        .args(extra);
    command
}

fn batch(map: &Path, manifest: &Path, out: &Path, extra: &[&str]) -> Output {
    batch_command(map, manifest, out, extra)
        .output()
        .expect("maght runs")
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn jobs_do_not_change_the_output_and_batch_equals_locate() {
    let dir = tempfile::tempdir().unwrap();
    let (map, manifest) = dataset(dir.path(), 3, 40.0);
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let o = batch(
        &map,
        &manifest,
        &a,
        &["--jobs", "1", "--chunk-windows", "7"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = batch(&map, &manifest, &b, &["--jobs", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(files(&a), files(&b));

    let single = dir.path().join("single.csv");
    let rec = dir.path().join("rec1");
    let o = run(&[
        "locate",
        "--map",
        s(&map),
        "--odometry",
        s(&rec.join("odo.tum")),
        "--mag",
        s(&rec.join("mag.csv")),
        "--out",
        s(&single),
        "--backend",
        "cpu",
    ]);
    assert!(o.status.success());
    assert_eq!(
        std::fs::read(&single).unwrap(),
        std::fs::read(a.join("run1.csv")).unwrap()
    );

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    let rows = summary.as_array().unwrap();
    assert_eq!(rows.len(), 3);
    for r in rows {
        assert_eq!(r["status"], "ok");
        assert!(r["windows"].as_u64().unwrap() > 20);
        assert!(r["eval"]["recall"].as_f64().unwrap() > 0.8, "{r}");
    }
    let csv = std::fs::read_to_string(a.join("summary.csv")).unwrap();
    assert!(csv.starts_with("name,status,windows,found,"));
    assert_eq!(csv.lines().count(), 4);
}

#[test]
fn failed_recordings_are_reported_by_name_and_the_rest_finish() {
    let dir = tempfile::tempdir().unwrap();
    let (map, manifest) = dataset(dir.path(), 2, 30.0);
    let mut text = std::fs::read_to_string(&manifest).unwrap();
    text.push_str("ghost,nowhere/odo.tum,nowhere/mag.csv,\n");
    std::fs::write(dir.path().join("rec0/bad.csv"), "t,mx,my,mz\n0,1,2,x\n").unwrap();
    text.push_str("broken,rec0/odo.tum,rec0/bad.csv,\n");
    std::fs::write(&manifest, text).unwrap();
    let out = dir.path().join("out");
    let o = batch(&map, &manifest, &out, &[]);
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let by_name = |n: &str| {
        summary
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["name"] == n)
            .unwrap()
            .clone()
    };
    assert_eq!(by_name("run0")["status"], "ok");
    assert_eq!(by_name("run1")["status"], "ok");
    assert_eq!(by_name("ghost")["status"], "failed");
    assert!(
        by_name("ghost")["error"]
            .as_str()
            .unwrap()
            .contains("nowhere/odo.tum")
    );
    assert_eq!(by_name("broken")["status"], "failed");
    assert!(
        by_name("broken")["error"]
            .as_str()
            .unwrap()
            .contains("bad.csv:2")
    );
    assert!(
        out.join("run1.csv").exists()
            && !out.join("ghost.csv").exists()
            && !out.join("broken.csv").exists()
    );

    // --fail-fast stops at the first failure.
    let out2 = dir.path().join("out2");
    let o = batch(&map, &manifest, &out2, &["--fail-fast"]);
    assert_eq!(o.status.code(), Some(3));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out2.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary.as_array().unwrap().len(), 3);
}

#[test]
fn a_bad_manifest_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let (map, manifest) = dataset(dir.path(), 1, 30.0);
    for (content, expect) in [
        ("name,odo,mag,gt\nx,a,b,\n", "runs.csv:1: wrong header"),
        (
            "name,odometry,mag,ground_truth\na,o,m,\na,o,m,\n",
            "runs.csv:3: field 'name': 'a' already used on line 2",
        ),
        (
            "name,odometry,mag,ground_truth\n../x,o,m,\n",
            "runs.csv:2: field 'name'",
        ),
        ("name,odometry,mag,ground_truth\n", "lists no recordings"),
    ] {
        std::fs::write(&manifest, content).unwrap();
        let o = batch(&map, &manifest, &dir.path().join("o"), &[]);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(expect), "expected '{expect}' in {err}");
    }
}

#[test]
fn killed_then_resumed_gives_the_same_files() {
    let dir = tempfile::tempdir().unwrap();
    let (map, manifest) = dataset(dir.path(), 6, 60.0);
    let reference = dir.path().join("reference");
    assert!(batch(&map, &manifest, &reference, &[]).status.success());

    let out = dir.path().join("out");
    // Slow it down (one thread, one window per chunk) and kill it as soon as
    // the first recording is complete.
    let mut child = batch_command(
        &map,
        &manifest,
        &out,
        &["--jobs", "1", "--chunk-windows", "1"],
    )
    .stdout(std::process::Stdio::null())
    .stderr(std::process::Stdio::null())
    .spawn()
    .unwrap();
    let t0 = std::time::Instant::now();
    while !out.join("run0.csv").exists() {
        assert!(t0.elapsed().as_secs() < 120, "the batch made no progress");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let done = (0..6)
        .filter(|i| out.join(format!("run{i}.csv")).exists())
        .count();
    assert!(
        (1..6).contains(&done),
        "{done} recordings were complete when killed"
    );
    assert!(!out.join("summary.csv").exists());

    let o = batch(&map, &manifest, &out, &["--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // No temporary file survives, and every file equals the uninterrupted run's.
    assert_eq!(files(&out), files(&reference));

    // Resuming with other parameters would mix results: refused.
    let o = batch(&map, &manifest, &out, &["--resume", "--min-pts", "9"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("other parameters"));
}

/// Peak resident memory stays bounded by the chunk size, not by the number
/// of windows: tens of thousands of windows (a 0.02 m stride) in chunks of
/// 512 stay far below 1 GiB. A generous ceiling, not a timing.
#[test]
fn memory_is_bounded_by_the_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let (map, manifest) = dataset(dir.path(), 1, 240.0);
    let out = dir.path().join("out");
    let mut child = batch_command(
        &map,
        &manifest,
        &out,
        &[
            "--stride",
            "0.02",
            "--chunk-windows",
            "512",
            "--refine",
            "off",
        ],
    )
    .stdout(std::process::Stdio::null())
    .stderr(std::process::Stdio::null())
    .spawn()
    .unwrap();
    let status_path = format!("/proc/{}/status", child.id());
    let mut peak_kib = 0u64;
    loop {
        if let Ok(text) = std::fs::read_to_string(&status_path) {
            if let Some(line) = text.lines().find(|l| l.starts_with("VmHWM:")) {
                peak_kib = peak_kib.max(line.split_whitespace().nth(1).unwrap().parse().unwrap());
            }
        }
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert!(child.wait().unwrap().success());
    let windows = std::fs::read_to_string(out.join("run0.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert!(windows > 10_000, "{windows} windows");
    eprintln!("{windows} windows, peak RSS {} MiB", peak_kib / 1024);
    assert!(
        peak_kib > 0 && peak_kib < 512 * 1024,
        "peak RSS {} MiB",
        peak_kib / 1024
    );
}
