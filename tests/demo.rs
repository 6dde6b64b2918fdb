//! The demo runs end to end (a short variant), and its accuracy is checked
//! loosely so that a regression in the localizer shows up here.

use std::process::Command;

#[test]
fn short_demo_runs_and_localizes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = Command::new(env!("CARGO_BIN_EXE_maght"))
        .args([
            "demo",
            "--duration",
            "150",
            "--backend",
            "cpu",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("windows/s"), "{stdout}");
    for f in [
        "results.csv",
        "found.tum",
        "eval.json",
        "summary.json",
        "top_view.png",
        "error_cdf.png",
        "corridor/map.csv",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let row = |what: &str| {
        rows.as_array()
            .unwrap()
            .iter()
            .find(|r| r["what"] == what)
            .unwrap()
            .clone()
    };
    let corridor = row("corridor, maght");
    assert!(corridor["windows"].as_u64().unwrap() >= 100);
    assert!(corridor["recall"].as_f64().unwrap() >= 0.5, "{corridor}");
    assert!(corridor["precision"].as_f64().unwrap() >= 0.9, "{corridor}");
    assert!(
        corridor["median_translation"].as_f64().unwrap() < 0.3,
        "{corridor}"
    );
    let unmapped = row("corridor, maght, unmapped floor");
    let fp = unmapped["found"].as_f64().unwrap() / unmapped["windows"].as_f64().unwrap();
    assert!(fp <= 0.1, "false positive rate on the unmapped floor {fp}");
    // The particle-filter comparison ran on the atrium (its accuracy is an
    // experiment's business, not this test's).
    assert!(row("atrium, pf1600")["windows"].as_u64().unwrap() > 50);
}

/// A walk too short for one window is an error of `--duration`, and the
/// demo then writes nothing (not even its folder).
#[test]
fn a_demo_too_short_for_a_window_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = Command::new(env!("CARGO_BIN_EXE_maght"))
        .args(["demo", "--duration", "3", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--duration"), "{stderr}");
    assert!(!out.exists(), "the demo left {}", out.display());
}
