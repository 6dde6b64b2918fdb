//! End-to-end parity: the oracle scenarios localized by the CPU path and by
//! the GPU backend give the same statuses, vote counts and cluster sizes,
//! and the same poses (within 1e-3 m and 1e-4 rad). The GPU half skips
//! without an adapter and fails instead with `MAGHT_REQUIRE_GPU=1`.

mod common;

use maght::backend::open;
use maght::gpu::{GpuLocalizer, GpuOptions};
use maght::{Backend, BatchLocalizer, Localizer, PreparedWindow, WindowResult};

/// Localizes and decides the windows with `backend`, opened the way the
/// commands open it.
fn case(
    backend: Backend,
    localizer: &Localizer,
    windows: &[PreparedWindow],
) -> Option<Vec<WindowResult>> {
    if backend == Backend::Gpu {
        common::gpu()?;
    }
    let opened = open(backend, localizer).expect("the backend opens");
    Some(
        opened
            .localizer
            .locate_windows(windows)
            .expect("the batch runs"),
    )
}

#[test]
fn oracle_scenarios_agree_across_backends() {
    for seed in [1, 2, 3] {
        let (localizer, windows) = common::oracle_windows(seed);
        let cpu = case(Backend::Cpu, &localizer, &windows).expect("cpu always runs");
        // The scenario must exercise the pipeline: found windows and clusters.
        let found = cpu.iter().filter(|r| r.pose.is_some()).count();
        assert!(
            found * 2 > cpu.len(),
            "seed {seed}: only {found} of {} found",
            cpu.len()
        );
        // auto: the GPU on a hardware adapter, the CPU otherwise; same results.
        let auto = case(Backend::Auto, &localizer, &windows).expect("auto always runs");
        common::assert_same_results(&auto, &cpu);
        let Some(gpu) = case(Backend::Gpu, &localizer, &windows) else {
            continue;
        };
        let identical = common::assert_same_results(&gpu, &cpu);
        eprintln!(
            "seed {seed}: {found} of {} found; {identical} poses bit-identical",
            cpu.len()
        );
    }
}

#[test]
fn gpu_backend_reports_stage_times() {
    let Some(gpu) = common::gpu() else { return };
    let (localizer, windows) = common::oracle_windows(4);
    let backend = GpuLocalizer::with_gpu(&localizer, gpu, GpuOptions::default()).unwrap();
    let (results, times) = backend.candidates_timed(&windows).unwrap();
    common::assert_same_results(&results, &localizer.candidate_batch(&windows));
    assert_eq!(times.windows, windows.len());
    assert_eq!(times.cpu_path_windows, 0);
    assert_eq!(
        times.votes,
        results.iter().map(|r| r.votes as u64).sum::<u64>()
    );
    assert!(times.candidates > 0 && times.candidates < times.votes);
    // Every match was examined, and more besides (cells hold non-matches).
    assert!(times.nodes_scanned > times.votes);
    assert_eq!(
        times.matches_per_sample,
        times.votes as f64 / times.samples as f64
    );
    assert!(times.total_s > 0.0 && times.windows_per_s > 0.0);
    let json = serde_json::to_value(&times).unwrap();
    for key in [
        "upload_s",
        "match_s",
        "vote_count_s",
        "readback_s",
        "refine_s",
        "windows_per_s",
        "nodes_scanned_per_sample",
        "matches_per_sample",
    ] {
        assert!(json[key].as_f64().is_some_and(|v| v >= 0.0), "{key}");
    }
    assert!(backend.describe().starts_with("gpu ("));
}

/// Issue C2: once a batch has run, the same batch again makes no buffer and
/// no bind group, and costs at most 3 submissions per vote chunk (matching,
/// voting with the filter, the candidates' read-back).
#[test]
fn a_gpu_batch_in_the_steady_state_creates_nothing() {
    if common::gpu().is_none() {
        return;
    }
    // A device of its own: the shared one counts the other tests' work too.
    let gpu = std::sync::Arc::new(maght::gpu::Gpu::new().unwrap());
    let (localizer, windows) = common::oracle_windows(5);
    // Small vote chunks, so that there are several of them.
    let options = GpuOptions {
        max_votes_per_chunk: Some(20_000),
        ..GpuOptions::default()
    };
    let backend = GpuLocalizer::with_gpu(&localizer, gpu, options).unwrap();
    let (first, cold) = backend.candidates_timed(&windows).unwrap();
    let (second, warm) = backend.candidates_timed(&windows).unwrap();
    common::assert_same_results(&second, &first);
    common::assert_same_results(&second, &localizer.candidate_batch(&windows));
    assert!(warm.vote_chunks >= 2, "{} vote chunks", warm.vote_chunks);
    assert!(cold.counts.buffers_created > 0 && cold.counts.bind_groups_created > 0);
    assert_eq!(warm.counts.buffers_created, 0, "{warm:?}");
    assert_eq!(warm.counts.bind_groups_created, 0, "{warm:?}");
    assert!(warm.submits_per_vote_chunk <= 3.0, "{warm:?}");
}

/// The oracle scenario of seed 7 written as the three input files.
fn write_scenario(dir: &std::path::Path) -> [std::path::PathBuf; 3] {
    use maght::sim::room::random_transform;
    use maght::testkit::oracle;
    let scenario = oracle(7, random_transform(7, 50.0));
    let files = [
        dir.join("map.csv"),
        dir.join("odometry.tum"),
        dir.join("mag.csv"),
    ];
    maght::io::map_csv::write_map(&files[0], &scenario.map).unwrap();
    maght::io::tum::write_tum(&files[1], &scenario.odometry.poses).unwrap();
    maght::io::mag_csv::write_mag(&files[2], &scenario.mag).unwrap();
    files
}

/// Runs `maght locate --backend <backend>` with extra environment variables.
fn locate(
    files: &[std::path::PathBuf; 3],
    out: &std::path::Path,
    backend: &str,
    env: &[(&str, &str)],
) -> std::process::Output {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_maght"));
    cmd.arg("locate");
    for (flag, path) in ["--map", "--odometry", "--mag"].iter().zip(files) {
        cmd.arg(flag).arg(path);
    }
    cmd.arg("--out").arg(out).args(["--backend", backend]);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("the maght binary runs")
}

#[test]
fn cli_backend_selection() {
    let dir = tempfile::tempdir().unwrap();
    let files = write_scenario(dir.path());
    let read = |name: &str| maght::io::results::read_results(&dir.path().join(name)).unwrap();
    let cpu = locate(&files, &dir.path().join("cpu.csv"), "cpu", &[]);
    assert!(
        cpu.status.success(),
        "{}",
        String::from_utf8_lossy(&cpu.stderr)
    );
    // No adapter (no Metal on this platform): gpu fails with exit code 1,
    // auto falls back to the CPU and says so.
    let no_gpu = [("WGPU_BACKEND", "metal")];
    if cfg!(not(target_os = "macos")) {
        let gpu = locate(&files, &dir.path().join("none.csv"), "gpu", &no_gpu);
        let stderr = String::from_utf8_lossy(&gpu.stderr);
        assert_eq!(gpu.status.code(), Some(1), "{stderr}");
        assert!(stderr.contains("gpu: no GPU adapter"), "{stderr}");
        let auto = locate(&files, &dir.path().join("auto.csv"), "auto", &no_gpu);
        let stderr = String::from_utf8_lossy(&auto.stderr);
        assert!(auto.status.success(), "{stderr}");
        assert!(stderr.contains("using the CPU backend"), "{stderr}");
        assert_eq!(read("auto.csv"), read("cpu.csv"));
    }
    if common::gpu().is_some() {
        let gpu = locate(&files, &dir.path().join("gpu.csv"), "gpu", &[]);
        let stderr = String::from_utf8_lossy(&gpu.stderr);
        assert!(gpu.status.success(), "{stderr}");
        assert!(stderr.contains("backend: gpu ("), "{stderr}");
        let (g, c) = (read("gpu.csv"), read("cpu.csv"));
        assert_eq!(g.len(), c.len());
        for (g, c) in g.iter().zip(&c) {
            assert_eq!(g.pose.is_some(), c.pose.is_some(), "window {}", c.window);
            if let (Some(a), Some(b)) = (g.pose, c.pose) {
                assert!((a.translation() - b.translation()).norm() <= 1e-3);
                assert!(maght::transform::angle_diff(a.yaw, b.yaw).abs() <= 1e-4);
            }
        }
    }
}
