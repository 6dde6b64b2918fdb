//! Rejection and confidence: a walk outside the map is `none`, the decision
//! does not depend on how a recording is chunked, and both backends decide
//! alike.

mod common;

use maght::eval::{EvalOptions, evaluate};
use maght::gpu::{GpuLocalizer, GpuOptions};
use maght::io::results::ResultRow;
use maght::localizer::decision::{Sequencer, decide};
use maght::recording::Recording;
use maght::sim::room::random_transform;
use maght::testkit::{oracle, room_walk};
use maght::{BatchLocalizer, Candidate, Localizer, Params, PreparedWindow, WindowResult};
use nalgebra::UnitQuaternion;
use std::path::Path;

fn windows(
    localizer: &Localizer,
    scenario: &maght::testkit::Scenario,
    params: &Params,
) -> Vec<PreparedWindow> {
    let rec = Recording::new(
        &scenario.odometry,
        &scenario.mag,
        &UnitQuaternion::identity(),
        params.lambda,
        Path::new("mag"),
    )
    .unwrap();
    rec.windows(&params.windows())
        .iter()
        .map(|w| localizer.prepare(w))
        .collect()
}

/// The paper's rule: every cluster is reported.
fn every_cluster(candidates: &[Candidate], params: &Params) -> Vec<WindowResult> {
    decide(candidates, &[], &[], &params.confidence_model, 0.0)
}

/// The decision with the parameters' threshold.
fn decided(candidates: &[Candidate], params: &Params) -> Vec<WindowResult> {
    decide(
        candidates,
        &[],
        &[],
        &params.confidence_model,
        params.min_confidence,
    )
}

/// A walk through one room localized against the map of another room of
/// the same construction (other steel): the paper's rule finds clusters in
/// many windows; with the confidence rule they are `none`.
#[test]
fn a_walk_outside_the_map_is_none() {
    let params = Params::default();
    let walk = room_walk(7, 3, 20.0, 90.0, random_transform(4, 100.0));
    let other = oracle(8, random_transform(5, 10.0)).map;
    let localizer = Localizer::new(&other, &params).unwrap();
    let w = windows(&localizer, &walk, &params);
    let candidates = localizer.candidate_batch(&w);
    let clusters = every_cluster(&candidates, &params)
        .iter()
        .filter(|r| r.pose.is_some())
        .count();
    let results = decided(&candidates, &params);
    assert_eq!(results, localizer.locate_windows(&w).unwrap());
    let found = results.iter().filter(|r| r.pose.is_some()).count();
    eprintln!(
        "{} windows: {clusters} with a cluster, {found} found after the decision",
        results.len()
    );
    assert!(
        clusters * 2 > results.len(),
        "the test needs a map where the paper's rule is fooled"
    );
    assert!(
        found * 50 <= results.len(),
        "{found} of {} windows found on a foreign map",
        results.len()
    );
    // Rejected windows keep their diagnosis.
    assert!(results.iter().filter(|r| r.pose.is_none()).all(|r| {
        r.confidence
            .is_none_or(|c| c.probability < params.min_confidence)
    }));
}

/// The same walk on its own map keeps (nearly) every correct window.
#[test]
fn correct_windows_survive_the_decision() {
    let params = Params::default();
    let sc = oracle(1, random_transform(11, 100.0));
    let localizer = Localizer::new(&sc.map, &params).unwrap();
    let w = windows(&localizer, &sc, &params);
    let candidates = localizer.candidate_batch(&w);
    let raw = every_cluster(&candidates, &params);
    let decided = decided(&candidates, &params);
    let score = |r: &[WindowResult]| {
        let rows: Vec<ResultRow> = r.iter().map(ResultRow::from).collect();
        evaluate(
            &rows,
            &sc.odometry,
            &sc.ground_truth,
            None,
            &EvalOptions::default(),
        )
        .0
    };
    let (before, after) = (score(&raw), score(&decided));
    eprintln!(
        "recall {:.3} -> {:.3}, precision {:.3} -> {:.3}",
        before.recall, after.recall, before.precision, after.precision
    );
    assert!(after.recall >= before.recall - 0.05);
    assert!(after.precision >= before.precision);
    assert!(after.precision == 1.0);
}

/// Streaming a recording in chunks of any size decides exactly as deciding
/// it whole.
#[test]
fn chunking_does_not_change_the_decision() {
    let params = Params::default();
    // The walk's windows on its own map, then on a foreign one: a sequence
    // with accepted, rejected and cluster-less windows and both kinds of
    // boundary between them.
    let sc = room_walk(7, 3, 20.0, 60.0, random_transform(4, 100.0));
    let own = Localizer::new(&oracle(7, random_transform(1, 1.0)).map, &params).unwrap();
    let foreign = Localizer::new(&oracle(8, random_transform(1, 1.0)).map, &params).unwrap();
    let mut raw = own.candidate_batch(&windows(&own, &sc, &params));
    raw.extend(foreign.candidate_batch(&windows(&foreign, &sc, &params)));
    let whole = decided(&raw, &params);
    for chunk in [1, 2, 3, 4, 7, 1000] {
        let mut seq = Sequencer::new(params.confidence_model, params.min_confidence);
        let mut streamed = Vec::new();
        for c in raw.chunks(chunk) {
            streamed.extend(seq.push(c.to_vec()));
        }
        streamed.extend(seq.finish());
        assert_eq!(streamed, whole, "chunks of {chunk}");
    }
    assert!(whole.iter().any(|r| r.pose.is_some()));
    assert!(
        whole
            .iter()
            .any(|r| r.pose.is_none() && r.confidence.is_some())
    );
}

#[test]
fn both_backends_decide_alike() {
    let Some(gpu) = common::gpu() else { return };
    let params = Params::default();
    let sc = room_walk(7, 3, 20.0, 60.0, random_transform(4, 100.0));
    let localizer = Localizer::new(&oracle(7, random_transform(1, 1.0)).map, &params).unwrap();
    let w = windows(&localizer, &sc, &params);
    let cpu = localizer.locate_windows(&w).unwrap();
    let gpu = GpuLocalizer::with_gpu(&localizer, gpu, GpuOptions::default())
        .unwrap()
        .locate_windows(&w)
        .unwrap();
    assert_eq!(
        cpu.iter().map(|r| r.pose.is_some()).collect::<Vec<_>>(),
        gpu.iter().map(|r| r.pose.is_some()).collect::<Vec<_>>()
    );
    for (a, b) in cpu.iter().zip(&gpu) {
        if let (Some(a), Some(b)) = (a.pose, b.pose) {
            assert!((a.translation() - b.translation()).norm() < 1e-3);
        }
    }
}
