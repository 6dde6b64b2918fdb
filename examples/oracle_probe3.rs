//! Accuracy and speed of the CPU localizer on the analytic room fixtures.
//! `cargo run --release --example oracle_probe3 -- [size]`
use maght::recording::Recording;
use maght::sim::room::random_transform;
use maght::testkit::room;
use maght::{Localizer, Params};
use nalgebra::UnitQuaternion;
use std::path::Path;

fn main() {
    let size: f64 = std::env::args()
        .nth(1)
        .map(|v| v.parse().unwrap())
        .unwrap_or(20.0);
    for seed in 0..8u64 {
        let truth = random_transform(seed, 50.0);
        let sc = room(seed, size, 120.0, truth);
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
        let windows: Vec<_> = rec
            .windows(&params.windows())
            .iter()
            .map(|w| loc.prepare(w))
            .collect();
        let t0 = std::time::Instant::now();
        let res: Vec<_> = windows.iter().map(|w| loc.candidate(w)).collect();
        let dt = t0.elapsed().as_secs_f64() / windows.len() as f64;
        let mut et = vec![];
        let mut ey = vec![];
        let mut correct = 0;
        for (w, r) in windows.iter().zip(&res) {
            if let Some(p) = r.cluster.map(|c| c.map_from_odom) {
                let c = w.origin;
                let e = (p.apply(c) - truth.apply(c)).norm();
                let y = maght::transform::angle_diff(p.yaw, truth.yaw)
                    .to_degrees()
                    .abs();
                if e < 1.0 && y < 12.0 {
                    correct += 1;
                    et.push(e);
                    ey.push(y);
                }
            }
        }
        et.sort_by(f64::total_cmp);
        ey.sort_by(f64::total_cmp);
        let votes = res.iter().map(|r| r.votes).sum::<usize>() / res.len();
        println!(
            "seed {seed} nodes {} votes/window {votes} {:.3} ms/window correct {correct}/{} median et {:.3} ey {:.2} p90 et {:.3} ey {:.2}",
            sc.map.len(),
            dt * 1e3,
            res.len(),
            et[et.len() / 2],
            ey[ey.len() / 2],
            et[et.len() * 9 / 10],
            ey[ey.len() * 9 / 10]
        );
    }
}
