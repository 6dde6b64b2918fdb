//! Benchmarks of map building (`maght map build`): the streamed
//! accumulation of the normal equations, the per-tile solve, the lattice
//! predictions and a whole build, on the shared survey fixture.
//!
//! `cargo bench --bench map_build`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use maght::map::build::{BuildParams, Tiling, build_map};
use maght::map::gp::{Basis, Hyper, NormalEquations};
use maght::testkit::survey;
use nalgebra::Vector3;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let s = survey(7, 12.0, 15, 40.0, 50.0, 2f64.sqrt());
    let params = BuildParams::default();
    let domain = Tiling::new(&params).domain([0, 0, 0]);
    let basis = Basis::new(domain, params.basis.unwrap_or(512)).expect("valid domain");
    let mut group = c.benchmark_group("map_build");
    group.sample_size(10);

    group.throughput(Throughput::Elements(s.samples.len() as u64));
    group.bench_function("accumulate_512", |b| {
        b.iter(|| {
            let mut normal = NormalEquations::new(basis.clone());
            for p in &s.samples {
                normal.push(&p.position, &p.field);
            }
            black_box(normal.finish())
        })
    });

    let mut normal = NormalEquations::new(basis.clone());
    for p in &s.samples {
        normal.push(&p.position, &p.field);
    }
    let gram = normal.finish();
    group.throughput(Throughput::Elements(1));
    group.bench_function("solve_512", |b| {
        b.iter(|| {
            black_box(
                gram.posterior(&Hyper::default())
                    .expect("positive definite"),
            )
        })
    });

    let posterior = gram
        .posterior(&Hyper::default())
        .expect("positive definite");
    let nodes: Vec<Vector3<f64>> = (0..1000)
        .map(|i| {
            Vector3::new(
                (i % 10) as f64 * 0.5,
                ((i / 10) % 10) as f64 * 0.5,
                1.0 + (i / 100) as f64 * 0.1,
            )
        })
        .collect();
    group.throughput(Throughput::Elements(nodes.len() as u64));
    group.bench_function("predict_512", |b| {
        b.iter(|| black_box(posterior.predict_many(&nodes)))
    });

    group.throughput(Throughput::Elements(s.samples.len() as u64));
    group.bench_function("build_map_room", |b| {
        b.iter(|| black_box(build_map(&s.samples, &params, &()).expect("valid build")))
    });
    group.finish();
}

criterion_group!(map_build, benches);
criterion_main!(map_build);
