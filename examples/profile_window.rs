//! Per-stage CPU time of MagHT on one thread, on the bench fixture room, the
//! simulated corridor, or a `maght bench` room of about NODES map nodes
//! (its first WINDOWS windows, default 20):
//! `cargo run --release --example profile_window -- [room|corridor|bench NODES [WINDOWS]]`.
use maght::localizer::PreparedWindow;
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
    let params = Params::default();
    if which == "bench" {
        let nodes: usize = std::env::args()
            .nth(2)
            .and_then(|v| v.parse().ok())
            .unwrap_or(1_000_000);
        let windows: usize = std::env::args()
            .nth(3)
            .and_then(|v| v.parse().ok())
            .unwrap_or(20);
        let scene = maght::bench::scene(nodes, 1, &params, windows).unwrap();
        report("bench", scene.map.len(), &scene.localizer, &scene.windows);
        return;
    }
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
    let localizer = Localizer::new(&map, &params).unwrap();
    localizer.fit_field_models();
    let windows: Vec<_> = rec
        .windows(&params.windows())
        .iter()
        .map(|w| localizer.prepare(w))
        .collect();
    report(&which, map.len(), &localizer, &windows);
}

/// Localizes `windows` `REPS` times (default 3) on `THREADS` threads
/// (default 1) and prints each stage's time per window (summed over the
/// threads) and the wall time per window.
fn report(which: &str, nodes: usize, localizer: &Localizer, windows: &[PreparedWindow]) {
    let threads: usize = std::env::var("THREADS")
        .map(|v| v.parse().unwrap())
        .unwrap_or(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let reps: usize = std::env::var("REPS")
        .map(|v| v.parse().unwrap())
        .unwrap_or(3);
    for _ in 0..reps {
        let t = std::time::Instant::now();
        let (res, st) = pool.install(|| localizer.candidate_batch_timed(windows));
        let n = windows.len() as f64;
        println!(
            "{which}: {} nodes, {} windows, {} with a cluster, {:.0} votes/window, {threads} thread(s); ms/window: wall {:.3}; CPU match {:.3} + vote {:.3} + cluster {:.3} + estimate {:.3}",
            nodes,
            windows.len(),
            res.iter().filter(|r| r.cluster.is_some()).count(),
            st.votes as f64 / n,
            t.elapsed().as_secs_f64() * 1e3 / n,
            st.matching * 1e3 / n,
            st.voting * 1e3 / n,
            st.clustering * 1e3 / n,
            st.estimation * 1e3 / n
        );
    }
}
