//! DBSCAN alone on the votes of every window of the bench fixture room
//! (the 10 563-node map of `benches/localize.rs`) or of the simulated
//! corridor: `cargo run --release --example dbscan_probe -- [room|corridor]`.
//! Reports the best of `REPS` (default 7) repetitions, in ms per window, to
//! see through a noisy machine. For a repeatable measure run it under
//! `valgrind --tool=callgrind --toggle-collect=maght::cluster::Dbscan::votes`
//! with `REPS=1`: the instruction count then covers DBSCAN only.
use maght::cluster::Dbscan;
use maght::recording::Recording;
use maght::sim::room::random_transform;
use maght::sim::scene::SceneKind;
use maght::sim::{SimOptions, simulate};
use maght::testkit::room;
use maght::{Localizer, Params};
use nalgebra::UnitQuaternion;
use std::path::Path;

fn main() {
    let which = std::env::args().nth(1).unwrap_or_else(|| "corridor".into());
    let reps: usize = std::env::var("REPS")
        .map(|v| v.parse().expect("REPS is a count"))
        .unwrap_or(7);
    let params = Params::default();
    let (map, odo, mag) = if which == "room" {
        let s = room(1, 32.0, 120.0, random_transform(3, 50.0));
        (s.map, s.odometry, s.mag)
    } else {
        let mut o = SimOptions::new(SceneKind::Corridor, 1);
        o.mapping = false;
        o.duration = Some(300.0);
        let s = simulate(&o).unwrap();
        (s.map, s.query.odometry, s.query.mag)
    };
    let rec = Recording::new(
        &odo,
        &mag,
        &UnitQuaternion::identity(),
        params.lambda,
        Path::new("mag"),
    )
    .unwrap();
    let loc = Localizer::new(&map, &params).unwrap();
    let all: Vec<_> = rec
        .windows(&params.windows())
        .iter()
        .map(|w| loc.votes(&loc.prepare(w)))
        .collect();
    let votes: usize = all.iter().map(|v| v.len()).sum();
    let mut best = f64::INFINITY;
    let (mut clusters, mut members) = (0, 0);
    // One `Dbscan` for every window, as each localizer thread keeps one.
    let mut dbscan = Dbscan::default();
    for _ in 0..reps {
        let t = std::time::Instant::now();
        (clusters, members) = (0, 0);
        for v in &all {
            let c = std::hint::black_box(dbscan.votes(v, &loc.dbscan_params()));
            clusters += c.n_clusters;
            members += c
                .labels
                .iter()
                .filter(|&&l| l != maght::cluster::NOISE)
                .count();
        }
        best = best.min(t.elapsed().as_secs_f64() * 1e3 / all.len() as f64);
    }
    println!(
        "{which}: {} nodes, {} windows, {} votes/window, {clusters} clusters, {members} members, dbscan best {:.4} ms/window",
        map.len(),
        all.len(),
        votes / all.len(),
        best
    );
}
