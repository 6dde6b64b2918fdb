//! The particle-filter baseline against MagHT on the same 12 m windows of the
//! 32 m room (10 563 map nodes, the size of the paper's corridor map), one
//! window at a time on one thread, as the paper times both methods (its
//! Fig. 7d: the filter about 10⁴ times slower). The filter runs with the
//! paper's 1600 and 6400 particles.
//!
//! `cargo bench --bench pf`

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use maght::pf::{ParticleFilter, PfParams};
use maght::recording::{Recording, Window};
use maght::sim::room::random_transform;
use maght::testkit::room;
use maght::{Localizer, Params};
use nalgebra::UnitQuaternion;
use std::hint::black_box;
use std::path::Path;

/// Eight windows spread over a 2-minute walk, with the map they lie in.
fn setup() -> (maght::MagneticMap, Params, Vec<Window>) {
    let scenario = room(1, 32.0, 120.0, random_transform(3, 50.0));
    let params = Params::default();
    let rec = Recording::new(
        &scenario.odometry,
        &scenario.mag,
        &UnitQuaternion::identity(),
        params.lambda,
        Path::new("mag"),
    )
    .expect("fixture recording");
    let n = rec.window_count(&params.windows());
    let windows = (0..8)
        .map(|i| rec.window(i * n / 8, &params.windows()))
        .collect();
    (scenario.map, params, windows)
}

fn bench(c: &mut Criterion) {
    let (map, params, windows) = setup();
    let mut group = c.benchmark_group("pf_vs_maght");
    group.sample_size(10);
    group.throughput(Throughput::Elements(windows.len() as u64));
    let localizer = Localizer::new(&map, &params).expect("fixture map");
    let prepared: Vec<_> = windows.iter().map(|w| localizer.prepare(w)).collect();
    group.bench_function(BenchmarkId::new("maght_window_12m", windows.len()), |b| {
        b.iter(|| {
            for w in &prepared {
                black_box(localizer.candidate(black_box(w)));
            }
        })
    });
    for particles in [1600, 6400] {
        let pf = PfParams {
            particles,
            ..PfParams::default()
        };
        let filter = ParticleFilter::new(&map, &params, pf).expect("fixture map");
        group.bench_function(
            BenchmarkId::new(format!("pf{particles}_window_12m"), windows.len()),
            |b| {
                b.iter(|| {
                    for w in &windows {
                        black_box(filter.locate(black_box(w)));
                    }
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
