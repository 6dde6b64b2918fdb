//! DBSCAN alone on the votes of the simulated corridor's windows:
//! `cargo run --release --example dbscan_probe`. Reports the best of 7
//! repetitions (ms per window) to see through a noisy machine.
use maght::cluster::dbscan;
use maght::recording::Recording;
use maght::sim::scene::SceneKind;
use maght::sim::{SimOptions, simulate};
use maght::{Localizer, Params};
use nalgebra::UnitQuaternion;
use std::path::Path;

fn main() {
    let params = Params::default();
    let mut o = SimOptions::new(SceneKind::Corridor, 1);
    o.mapping = false;
    o.duration = Some(300.0);
    let s = simulate(&o).unwrap();
    let rec = Recording::new(
        &s.query.odometry,
        &s.query.mag,
        &UnitQuaternion::identity(),
        params.lambda,
        Path::new("mag"),
    )
    .unwrap();
    let loc = Localizer::new(&s.map, &params).unwrap();
    let all: Vec<_> = rec
        .windows(&params.windows())
        .iter()
        .map(|w| loc.votes(&loc.prepare(w)))
        .collect();
    let votes: usize = all.iter().map(|v| v.len()).sum();
    let mut best = f64::INFINITY;
    let mut clusters = 0;
    for _ in 0..7 {
        let t = std::time::Instant::now();
        clusters = 0;
        for v in &all {
            clusters += std::hint::black_box(dbscan(v, &loc.dbscan_params())).n_clusters;
        }
        best = best.min(t.elapsed().as_secs_f64() * 1e3 / all.len() as f64);
    }
    println!(
        "{} windows, {} votes/window, {clusters} clusters, dbscan best {:.4} ms/window",
        all.len(),
        votes / all.len(),
        best
    );
}
