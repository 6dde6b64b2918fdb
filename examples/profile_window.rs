//! Per-stage CPU time of MagHT on one thread, on the bench fixture room or
//! the simulated corridor: `cargo run --release --example profile_window -- [room|corridor]`.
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
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let reps: usize = std::env::var("REPS")
        .map(|v| v.parse().unwrap())
        .unwrap_or(3);
    for _ in 0..reps {
        let t = std::time::Instant::now();
        let (res, st) = pool.install(|| localizer.candidate_batch_timed(&windows));
        let n = windows.len() as f64;
        println!(
            "{which}: {} nodes, {} windows, {} with a cluster, {:.0} votes/window; ms/window: total {:.3} = match {:.3} + vote {:.3} + cluster {:.3} + estimate {:.3}",
            map.len(),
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
