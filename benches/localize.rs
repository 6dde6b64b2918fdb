//! The CPU reference path on the paper's scale: one 12 m window against a
//! map of about 11 000 nodes (paper: 4.6 ms on one i7-11800H core), and the
//! feature index build (the paper reports 1.7 ms for its k-d tree).
//!
//! `cargo bench --bench localize`

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use maght::features::FeatureIndex;
use maght::recording::Recording;
use maght::sim::room::random_transform;
use maght::testkit::room;
use maght::{Localizer, Params, PreparedWindow};
use nalgebra::UnitQuaternion;
use std::hint::black_box;
use std::path::Path;

/// The windows of a 2-minute walk in a 32 m room (10 563 map nodes).
fn setup() -> (Localizer, Vec<PreparedWindow>) {
    let truth = random_transform(3, 50.0);
    let scenario = room(1, 32.0, 120.0, truth);
    let params = Params::default();
    let rec = Recording::new(
        &scenario.odometry,
        &scenario.mag,
        &UnitQuaternion::identity(),
        params.lambda,
        Path::new("mag"),
    )
    .expect("fixture recording");
    let localizer = Localizer::new(&scenario.map, &params).expect("fixture map");
    let windows = rec
        .windows(&params.windows())
        .iter()
        .map(|w| localizer.prepare(w))
        .collect();
    (localizer, windows)
}

fn bench(c: &mut Criterion) {
    let (localizer, windows) = setup();
    let mut group = c.benchmark_group("cpu");
    group.sample_size(20);
    group.bench_function(
        BenchmarkId::new("feature_index_build", localizer.nodes().len()),
        |b| b.iter(|| FeatureIndex::build(black_box(localizer.nodes()))),
    );
    group.throughput(Throughput::Elements(windows.len() as u64));
    group.bench_function(
        BenchmarkId::new("window_12m_single_thread", windows.len()),
        |b| {
            b.iter(|| {
                for w in &windows {
                    black_box(localizer.candidate(black_box(w)));
                }
            })
        },
    );
    group.bench_function(
        BenchmarkId::new("window_12m_all_cores", windows.len()),
        |b| b.iter(|| black_box(localizer.candidate_batch(black_box(&windows)))),
    );
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
