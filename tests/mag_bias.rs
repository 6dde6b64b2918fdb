//! The magnetometer-offset estimator ([R3]) on the real handheld walks of
//! Kok & Solin (2024): the iPad's magnetometer as published, the ARKit poses
//! as odometry, against the reference offsets of the data's README (fitted on
//! each whole walk's revisits with the ground-truth positions). The iPad is
//! held upright, so its body y axis points up and is weakly observable: the
//! target is 1.5 µT on the two horizontal body axes, x and z.
//!
//! Reads the contract files of `tests/data/kok2024` (converted by `maght
//! import kok2024` on the kok branch; see the README there): the survey
//! (`mapping/gt.tum`, `mapping/mag_raw.csv`: the first loop) and the query
//! (`odo.tum`, `mag_raw.csv`: the rest, odometry in a random gravity frame),
//! magnetometer as published. The query is what `--mag-bias auto` will see:
//! it must be within 1.5 µT; the survey and the query's halves (15–80 s of
//! walking) are printed, for the transfer between parts of a walk, and must
//! be within 2.5 µT.

use maght::io::{mag_csv::read_mag, tum::read_tum};
use maght::mag_bias::{BiasOptions, BiasOutcome, Observability, estimate};
use maght::recording::MagSample;
use maght::trajectory::Trajectory;
use nalgebra::{UnitQuaternion, Vector3};
use std::path::PathBuf;

/// The README's offsets are *added* to the published samples; the estimator's
/// offset is the one of `y = m + b`, so `b = −reference`.
const REFERENCE: [(&str, [f64; 3]); 3] = [
    ("eight", [13.5, 0.9, -1.2]),
    ("square", [-2.8, -0.8, 4.0]),
    ("library", [0.4, -0.6, 2.0]),
];

fn walk_dir(walk: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/kok2024")
        .join(walk)
}

fn read(walk: &str, odometry: &str, mag: &str) -> (Trajectory, Vec<MagSample>) {
    let dir = walk_dir(walk);
    (
        read_tum(&dir.join(odometry)).unwrap(),
        read_mag(&dir.join(mag)).unwrap(),
    )
}

/// The part of a recording with `t0 <= t < t1`.
fn part(odo: &Trajectory, mag: &[MagSample], t0: f64, t1: f64) -> (Trajectory, Vec<MagSample>) {
    let inside = |t: f64| t >= t0 && t < t1;
    (
        Trajectory::new(odo.poses.iter().copied().filter(|p| inside(p.t)).collect()),
        mag.iter().copied().filter(|m| inside(m.t)).collect(),
    )
}

#[test]
fn real_walks_are_within_1_5_ut_of_the_reference_on_the_horizontal_axes() {
    let options = BiasOptions::default();
    let identity = UnitQuaternion::identity();
    println!(
        "| walk | part | samples | b_x | b_y | b_z | err x | err z | σ x | σ z | up: joint fit | time |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for (walk, reference) in REFERENCE {
        let reference = Vector3::from(reference);
        let survey = read(walk, "mapping/gt.tum", "mapping/mag_raw.csv");
        let (odo, mag) = read(walk, "odo.tum", "mag_raw.csv");
        let (t0, t1) = odo.span().unwrap();
        let half = t0 + (t1 - t0) / 2.0;
        let parts = [
            ("survey", survey),
            ("query", (odo.clone(), mag.clone())),
            ("query 1st half", part(&odo, &mag, t0, half)),
            ("query 2nd half", part(&odo, &mag, half, t1 + 1.0)),
        ];
        for (name, (o, m)) in parts {
            let started = std::time::Instant::now();
            let outcome = estimate(&o, &m, &identity, &options).unwrap();
            let seconds = started.elapsed().as_secs_f64();
            let e = match outcome {
                BiasOutcome::Estimated(e) => e,
                BiasOutcome::Insufficient(i) => panic!("{walk} {name}: {i}"),
            };
            let err = e.offset - reference;
            let weak = e
                .weak
                .iter()
                .map(|w| format!("{:.1} ± {:.1}", w.estimate, w.sigma))
                .collect::<Vec<_>>()
                .join(", ");
            println!(
                "| {walk} | {name} | {} | {:.2} | {:.2} | {:.2} | {:+.2} | {:+.2} | {:.2} | {:.2} | {weak} | {seconds:.2} s |",
                e.samples,
                e.offset.x,
                e.offset.y,
                e.offset.z,
                err.x,
                err.z,
                e.axes[0].sigma,
                e.axes[2].sigma
            );
            // Body x and z are horizontal, y points up: reported, not failed on.
            assert_eq!(
                e.axes[0].observability,
                Observability::Observed,
                "{walk} {name}"
            );
            assert_eq!(
                e.axes[2].observability,
                Observability::Observed,
                "{walk} {name}"
            );
            assert_eq!(
                e.axes[1].observability,
                Observability::Unobserved,
                "{walk} {name}"
            );
            assert_eq!(e.weak.len(), 1, "{walk} {name}");
            assert!(e.weak[0].direction.y > 0.9, "{walk} {name}: {:?}", e.weak);
            let bound = if name == "query" { 1.5 } else { 2.5 };
            assert!(
                err.x.abs() < bound && err.z.abs() < bound,
                "{walk} {name}: offset {:?} vs reference {:?}",
                e.offset,
                reference
            );
        }
    }
}

#[test]
fn a_few_seconds_of_a_real_walk_are_insufficient() {
    let (odo, mag) = read("eight", "odo.tum", "mag_raw.csv");
    let t0 = odo.span().unwrap().0;
    let (o, m) = part(&odo, &mag, t0, t0 + 4.0);
    let outcome = estimate(&o, &m, &UnitQuaternion::identity(), &BiasOptions::default()).unwrap();
    assert!(
        matches!(outcome, BiasOutcome::Insufficient(_)),
        "{outcome:?}"
    );
}
