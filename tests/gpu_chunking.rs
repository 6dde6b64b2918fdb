//! Chunking and routing: tiny chunk limits force many sample and vote
//! chunks and send oversize windows to the CPU path; odd windows (no
//! samples, no matches, inputs the shaders do not take) are routed. The
//! results always equal the CPU path's.

mod common;

use maght::gpu::{GpuLocalizer, GpuOptions};
use maght::layout::Sample;

#[test]
fn tiny_chunks_and_oversize_windows_give_cpu_results() {
    let Some(gpu) = common::gpu() else { return };
    let (localizer, mut windows) = common::oracle_windows(5);
    // Every third window loses half its samples, so that a sample cap can
    // fall between window sizes.
    for w in windows.iter_mut().step_by(3) {
        w.samples.truncate(w.samples.len() / 2);
    }
    let cpu = localizer.candidate_batch(&windows);
    let mut votes: Vec<usize> = cpu.iter().map(|r| r.votes).collect();
    votes.sort_unstable();
    // A vote chunk smaller than the largest windows: those go to the CPU path.
    let max_votes = votes[votes.len() * 3 / 4];
    let samples: usize = windows.iter().map(|w| w.samples.len()).max().unwrap_or(0);
    for options in [
        GpuOptions {
            max_samples_per_chunk: Some(3 * samples),
            max_votes_per_chunk: Some(max_votes),
            max_windows_per_chunk: Some(4),
        },
        // Windows with more samples than a chunk holds go to the CPU path too.
        GpuOptions {
            max_samples_per_chunk: Some(samples - 1),
            max_votes_per_chunk: Some(2 * max_votes),
            max_windows_per_chunk: None,
        },
    ] {
        let backend = GpuLocalizer::with_gpu(&localizer, gpu.clone(), options).unwrap();
        let (results, times) = backend.candidates_timed(&windows).unwrap();
        common::assert_same_results(&results, &cpu);
        assert!(times.sample_chunks > 1, "{options:?}: {times:?}");
        assert!(times.vote_chunks > 1, "{options:?}: {times:?}");
        assert!(
            times.cpu_path_windows > 0 && times.cpu_path_windows < windows.len(),
            "{options:?}: {times:?}"
        );
        // The host-side counts (issue C2): every chunk submits at least once
        // and the run makes buffers and bind groups. (Lower bounds only: the
        // device is shared with the other tests of this file, whose work
        // counts too while they run.)
        let c = times.counts;
        assert!(
            c.submits >= (times.sample_chunks + times.vote_chunks) as u64
                && c.buffers_created > 0
                && c.bind_groups_created > 0,
            "{times:?}"
        );
        eprintln!(
            "{options:?}: {} sample chunks, {} vote chunks, {} windows on the CPU path, {:?}",
            times.sample_chunks, times.vote_chunks, times.cpu_path_windows, c
        );
    }
}

#[test]
fn odd_windows_are_routed_and_never_dropped() {
    let Some(gpu) = common::gpu() else { return };
    let (localizer, mut windows) = common::oracle_windows(6);
    let template = windows[3].clone();
    let reach = localizer.params().delta_max as f32;
    let mut odd = |f: &dyn Fn(&mut Vec<Sample>)| {
        let mut w = template.clone();
        w.index = windows.len();
        f(&mut w.samples);
        windows.push(w);
    };
    // No samples; samples matching nothing; a NaN δ; δ beyond the grid's
    // reach; a heading that is not a unit vector; a non-finite position.
    odd(&|s| s.clear());
    odd(&|s| s.iter_mut().for_each(|s| s.fxy += 1000.0));
    odd(&|s| s[0].delta = f32::NAN);
    odd(&|s| s[1].delta = 2.0 * reach);
    odd(&|s| s[2].hx *= 1.5);
    odd(&|s| s[0].px = f32::INFINITY);
    odd(&|s| s.iter_mut().for_each(|s| s.delta = 0.0));
    let cpu = localizer.candidate_batch(&windows);
    let backend = GpuLocalizer::with_gpu(&localizer, gpu, GpuOptions::default()).unwrap();
    let (results, times) = backend.candidates_timed(&windows).unwrap();
    common::assert_same_results(&results, &cpu);
    // δ beyond reach, the bad heading and the infinite position.
    assert_eq!(times.cpu_path_windows, 3, "{times:?}");
    let n = windows.len();
    assert_eq!(cpu[n - 7].votes, 0);
    assert_eq!(cpu[n - 6].votes, 0);
    // An empty batch.
    assert!(backend.candidates_timed(&[]).unwrap().0.is_empty());
}

/// A map of 70 000 nodes whose features crowd the 3×3 feature cells around
/// one point: a sample there has 70 000 candidates. Implementations that
/// cap loops (llvmpipe stops each invocation after 65 535 iterations) must
/// notice and hand the window to the CPU path; others run it on the GPU.
/// Either way the results equal the CPU path's.
#[test]
fn crowded_feature_cells_stay_exact() {
    use maght::{Localizer, MagneticMap, Params, PreparedWindow};
    use nalgebra::Vector3;
    use rand::{RngExt, SeedableRng};
    let Some(gpu) = common::gpu() else { return };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    let n = 70_000;
    let positions: Vec<Vector3<f64>> = (0..n)
        .map(|i| Vector3::new((i % 300) as f64 * 0.5, (i / 300) as f64 * 0.5, 1.0))
        .collect();
    let fields: Vec<Vector3<f64>> = (0..n)
        .map(|_| {
            let (fxy, fz, th) = (
                rng.random_range(14.5..23.4),
                rng.random_range(-44.4..-35.5),
                rng.random_range(-3.1..3.1f64),
            );
            Vector3::new(fxy * th.cos(), fxy * th.sin(), fz)
        })
        .collect();
    let params = Params {
        refine: false,
        ..Params::default()
    };
    let localizer = Localizer::new(&MagneticMap::new(positions, fields), &params).unwrap();
    let sample = |k: usize| {
        let th = 0.3 * k as f32;
        maght::layout::Sample {
            px: k as f32,
            py: 0.5,
            pz: 0.0,
            hx: th.cos(),
            hy: th.sin(),
            fxy: 19.0,
            fz: -40.0,
            delta: 2.5,
        }
    };
    let windows: Vec<PreparedWindow> = (0..2)
        .map(|w| PreparedWindow {
            index: w,
            t_start: w as f64,
            t_end: w as f64 + 1.0,
            origin: Vector3::zeros(),
            samples: (0..3).map(|k| sample(k + w)).collect(),
        })
        .collect();
    let cpu = localizer.candidate_batch(&windows);
    assert!(
        cpu.iter().all(|r| r.votes > 10_000),
        "the windows should cast many votes"
    );
    let backend = GpuLocalizer::with_gpu(&localizer, gpu.clone(), GpuOptions::default()).unwrap();
    let (results, times) = backend.candidates_timed(&windows).unwrap();
    common::assert_same_results(&results, &cpu);
    let capped = gpu.adapter_info().name.contains("llvmpipe");
    eprintln!(
        "{} windows on the CPU path ({})",
        times.cpu_path_windows,
        gpu.describe()
    );
    if capped {
        assert_eq!(times.cpu_path_windows, windows.len(), "{times:?}");
    }
}

/// Issue C2: on a 10⁵-node map every window runs on the GPU, llvmpipe
/// included (with one δmax-wide grid, a sample's cells held more nodes than
/// llvmpipe's 65 535 loop iterations and 97 of 100 windows fell back to the
/// CPU path), and the results equal the CPU path's.
#[test]
fn a_large_map_needs_no_cpu_fallback() {
    let Some(gpu) = common::gpu() else { return };
    let scene = maght::bench::scene(100_000, 1, &maght::Params::default(), 4).unwrap();
    assert!(scene.localizer.nodes().len() > 90_000);
    let windows = &scene.windows;
    let cpu = scene.localizer.candidate_batch(windows);
    let backend =
        GpuLocalizer::with_gpu(&scene.localizer, gpu.clone(), GpuOptions::default()).unwrap();
    let (results, times) = backend.candidates_timed(windows).unwrap();
    common::assert_same_results(&results, &cpu);
    assert_eq!(times.cpu_path_windows, 0, "{times:?}");
    assert!(times.votes > 100_000, "{times:?}");
    eprintln!(
        "{} nodes, {} windows: {:.0} nodes scanned and {:.0} matched per sample",
        scene.localizer.nodes().len(),
        windows.len(),
        times.nodes_scanned_per_sample,
        times.matches_per_sample
    );
}
