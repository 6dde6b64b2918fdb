//! Time DBSCAN alone on the votes of realistic windows:
//! `N=20 cargo run --release --example dbscan_probe`
use maght::cluster::dbscan;
use maght::fixtures::{random_transform, room};
use maght::recording::Recording;
use maght::{Localizer, Params};
use nalgebra::UnitQuaternion;
use std::path::Path;

fn main() {
    let seed = 5u64;
    let truth = random_transform(seed, 50.0);
    let sc = room(seed, 32.0, 120.0, truth);
    let params = Params::default();
    let rec = Recording::new(
        &sc.odometry,
        &sc.mag,
        &UnitQuaternion::identity(),
        params.lambda,
        Path::new("mag"),
    )
    .unwrap();
    let loc = Localizer::new(&sc.map, &params).unwrap();
    let n: usize = std::env::var("N")
        .map(|v| v.parse().unwrap())
        .unwrap_or(usize::MAX);
    let windows: Vec<_> = rec
        .windows(&params)
        .iter()
        .take(n)
        .map(|w| loc.prepare(w))
        .collect();
    let all: Vec<_> = windows.iter().map(|w| loc.votes(w)).collect();
    let votes: usize = all.iter().map(|v| v.len()).sum();
    let t = std::time::Instant::now();
    let mut clusters = 0;
    for votes in &all {
        clusters += std::hint::black_box(dbscan(votes, &loc.dbscan_params())).n_clusters;
    }
    println!(
        "{} windows, {} votes/window, {clusters} clusters, dbscan {:.3} ms/window",
        all.len(),
        votes / all.len(),
        t.elapsed().as_secs_f64() * 1e3 / all.len() as f64
    );
}
