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
    let cpu = localizer.locate_batch(&windows);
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
        let (results, times) = backend.locate_batch_timed(&windows).unwrap();
        common::assert_same_results(&results, &cpu);
        assert!(times.sample_chunks > 1, "{options:?}: {times:?}");
        assert!(times.vote_chunks > 1, "{options:?}: {times:?}");
        assert!(
            times.cpu_path_windows > 0 && times.cpu_path_windows < windows.len(),
            "{options:?}: {times:?}"
        );
        eprintln!(
            "{options:?}: {} sample chunks, {} vote chunks, {} windows on the CPU path",
            times.sample_chunks, times.vote_chunks, times.cpu_path_windows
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
    let cpu = localizer.locate_batch(&windows);
    let backend = GpuLocalizer::with_gpu(&localizer, gpu, GpuOptions::default()).unwrap();
    let (results, times) = backend.locate_batch_timed(&windows).unwrap();
    common::assert_same_results(&results, &cpu);
    // δ beyond reach, the bad heading and the infinite position.
    assert_eq!(times.cpu_path_windows, 3, "{times:?}");
    let n = windows.len();
    assert_eq!(cpu[n - 7].votes, 0);
    assert_eq!(cpu[n - 6].votes, 0);
    // An empty batch.
    assert!(backend.locate_batch_timed(&[]).unwrap().0.is_empty());
}
