//! Runs the bench fixture's windows single-threaded, for profilers.
use maght::fixtures::{random_transform, room};
use maght::recording::Recording;
use maght::{Localizer, Params};
use nalgebra::UnitQuaternion;
use std::path::Path;

fn main() {
    let scenario = room(1, 32.0, 120.0, random_transform(3, 50.0));
    let params = Params::default();
    let rec = Recording::new(
        &scenario.odometry,
        &scenario.mag,
        &UnitQuaternion::identity(),
        params.lambda,
        Path::new("mag"),
    )
    .unwrap();
    let localizer = Localizer::new(&scenario.map, &params).unwrap();
    let windows: Vec<_> = rec
        .windows(&params)
        .iter()
        .map(|w| localizer.prepare(w))
        .collect();
    let reps: usize = std::env::var("REPS")
        .map(|v| v.parse().unwrap())
        .unwrap_or(1);
    let t = std::time::Instant::now();
    let mut found = 0;
    for _ in 0..reps {
        for w in &windows {
            found += localizer.locate_one(w).pose.is_some() as usize;
        }
    }
    println!(
        "{found} found, {:.3} ms/window",
        t.elapsed().as_secs_f64() * 1e3 / (reps * windows.len()) as f64
    );
}
