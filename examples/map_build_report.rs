//! The measurements of `docs/map_build_results.md`:
//!
//! ```text
//! cargo run --release --example map_build_report -- accuracy
//! cargo run --release --example map_build_report -- basis
//! cargo run --release --example map_build_report -- write-survey DIR SAMPLES [SIZE]
//! ```
//!
//! `accuracy` compares the GP map (paper and fitted hyperparameters) with
//! nearest-neighbour, inverse-distance and local-linear interpolation on
//! held-out points, and the nodes' errors against their std; `basis` the
//! reduced-rank posterior against the exact GP for basis sizes, margins and
//! overlaps; `write-survey` writes survey inputs for timing `maght map build`.

use maght::io::{mag_csv, tum};
use maght::map::build::{BuildParams, TiledGp, Tiling, build_map};
use maght::map::fit::{FitOptions, fit_hyper};
use maght::map::gp::{Domain, Hyper};
use maght::recording::PlacedSample;
use maght::testkit::map_check::{
    distance_to_data, exact_case, idw, local_linear, nearest, rmse, versus_exact,
};
use maght::testkit::survey;
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("accuracy") => report_accuracy(),
        Some("basis") => report_basis_tradeoff(),
        Some("write-survey") if args.len() >= 3 => {
            let n: f64 = args[2].parse().expect("SAMPLES is a number");
            let size = args
                .get(3)
                .map_or(20.0, |s| s.parse().expect("SIZE is a number"));
            write_survey(&args[1], n, size);
        }
        _ => {
            eprintln!("usage: map_build_report accuracy | basis | write-survey DIR SAMPLES [SIZE]")
        }
    }
}

/// A map evaluated at a point, for the comparison table.
type Predictor<'a> = Box<dyn Fn(&Vector3<f64>) -> Vector3<f64> + 'a>;

/// Prints the accuracy comparison of `docs/map_build_results.md`.
fn report_accuracy() {
    let s = survey(7, 20.0, 40, 120.0, 100.0, 2f64.sqrt());
    println!(
        "survey: 20 m room, 40 dipoles, 120 s walk, 100 Hz, noise σ² = 2 µT²; {} samples",
        s.samples.len()
    );
    // Hold out one 4 s block of the walk (5 m of path) in four: the maps
    // are built from the rest and scored where they never saw data.
    let block = |t: f64| ((t / 4.0).floor() as i64) % 4 == 1;
    let train: Vec<PlacedSample> = s.samples.iter().filter(|p| !block(p.t)).cloned().collect();
    let test_on_path: Vec<Vector3<f64>> = s
        .samples
        .iter()
        .filter(|p| block(p.t))
        .step_by(25)
        .map(|p| p.position)
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let offsets: Vec<Vector3<f64>> = train
        .iter()
        .step_by(50)
        .map(|p| {
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            p.position + Vector3::new(a.cos(), a.sin(), 0.0) * 0.25
        })
        .collect();
    let gp = TiledGp::fit(&train, &BuildParams::default()).unwrap();
    let t = std::time::Instant::now();
    let fit = fit_hyper(&train, &BuildParams::default(), &FitOptions::default()).unwrap();
    println!("fit in {:.2} s: {fit:?}", t.elapsed().as_secs_f64());
    let fitted_params = BuildParams {
        hyper: fit.hyper,
        ..BuildParams::default()
    };
    let gp_fit = TiledGp::fit(&train, &fitted_params).unwrap();
    println!(
        "train {} samples, {} tiles; held-out: {} points in held-out walk blocks, {} points 0.25 m beside the training walk",
        train.len(),
        gp.tiles().len(),
        test_on_path.len(),
        offsets.len()
    );
    let s_ref = &s;
    for (name, points) in [
        ("held-out blocks", &test_on_path),
        ("0.25 m beside walk", &offsets),
    ] {
        let rows: [(&str, Predictor); 5] = [
            (
                "GP (paper hyperparameters)",
                Box::new(|p| gp.predict(p).unwrap().0),
            ),
            (
                "GP (--fit hyperparameters)",
                Box::new(|p| gp_fit.predict(p).unwrap().0),
            ),
            ("nearest neighbour", Box::new(|p| nearest(&train, p))),
            ("IDW k=8 p=2", Box::new(|p| idw(&train, p, 8))),
            (
                "local linear k=32",
                Box::new(|p| local_linear(&train, p, 32)),
            ),
        ];
        for (label, f) in rows.iter() {
            println!("| {name} | {label} | {:.3} |", rmse(points, f, s_ref));
        }
    }
    // Map nodes: error against std and distance to data.
    for hyper in [BuildParams::default().hyper, fit.hyper] {
        println!("nodes with {hyper:?}");
        let params = BuildParams {
            max_std: Some(f64::INFINITY),
            hyper,
            ..BuildParams::default()
        };
        let map = build_map(&s.samples, &params, &()).unwrap().map;
        let std = map.std.as_ref().unwrap();
        println!("nodes predicted: {}", map.len());
        for (lo, hi) in [
            (0.0, 0.25),
            (0.25, 0.5),
            (0.5, 1.0),
            (1.0, 1.5),
            (1.5, 2.0),
            (2.0, 3.0),
            (3.0, 5.0),
            (5.0, f64::INFINITY),
        ] {
            let idx: Vec<usize> = (0..map.len())
                .filter(|&i| std[i] >= lo && std[i] < hi)
                .collect();
            if idx.is_empty() {
                continue;
            }
            let err = (idx
                .iter()
                .map(|&i| (map.fields[i] - s.field.field_at(&map.positions[i])).norm_squared())
                .sum::<f64>()
                / (3.0 * idx.len() as f64))
                .sqrt();
            let dist = idx
                .iter()
                .map(|&i| distance_to_data(&s.samples, &map.positions[i]))
                .sum::<f64>()
                / idx.len() as f64;
            println!(
                "| std [{lo}, {hi}) | {} nodes | RMSE {err:.3} µT | mean distance to data {dist:.2} m |",
                idx.len()
            );
        }
        for t in [1.0, 1.5, 2.0, 2.5, 3.0, 4.0] {
            let idx: Vec<usize> = (0..map.len()).filter(|&i| std[i] < t).collect();
            let err = (idx
                .iter()
                .map(|&i| (map.fields[i] - s.field.field_at(&map.positions[i])).norm_squared())
                .sum::<f64>()
                / (3.0 * idx.len() as f64))
                .sqrt();
            let dmax = idx
                .iter()
                .map(|&i| distance_to_data(&s.samples, &map.positions[i]))
                .fold(0.0, f64::max);
            println!(
                "| max-std {t} | {} nodes | RMSE {err:.3} µT | farthest node from data {dmax:.2} m |",
                idx.len()
            );
        }
    }
}

/// Prints the basis size / margin / overlap trade-off of the results doc:
/// the reduced-rank posterior on one tile's domain against the exact GP,
/// with the walk in the middle of the tile's data box and at its edge.
fn report_basis_tradeoff() {
    let hyper = Hyper::default();
    let l = hyper.length_scale();
    let case = exact_case(&hyper);
    println!(
        "| overlap (xy) | margin | m | mean diff, walk centred (µT) | std diff, centred | mean diff, walk at data-box edge | std diff, edge |"
    );
    for (ov, mg) in [
        (2.0, 2.0 * l),
        (1.0, 2.0 * l),
        (1.5, 1.5 * l),
        (1.0, 1.5 * l),
        (1.0, 1.0 * l),
    ] {
        for m in [512, 768, 1024] {
            let params = BuildParams {
                overlap: Some(Vector3::new(ov, ov, 0.5)),
                margin: Some(mg),
                ..BuildParams::default()
            };
            let half = Tiling::new(&params).domain([0, 0, 0]).half;
            let centre = (case.lo + case.hi) / 2.0;
            let edge = centre + Vector3::new(2.5 + ov - (case.hi.x - case.lo.x) / 2.0, 0.0, 0.0);
            let (mc, sc) = versus_exact(
                &case,
                &hyper,
                Domain {
                    center: centre,
                    half,
                },
                m,
            );
            let (me, se) = versus_exact(&case, &hyper, Domain { center: edge, half }, m);
            println!(
                "| {ov} | {mg:.2} | {m} | {mc:.3} | {:.1} % | {me:.3} | {:.1} % |",
                100.0 * sc,
                100.0 * se
            );
        }
    }
}

/// Writes survey inputs of about `n` samples of a `size` m room into `dir`
/// for timing the command line (see the results doc).
fn write_survey(dir: &str, n: f64, size: f64) {
    // 100 Hz magnetometer; the walk's length sets the sample count.
    let seconds = n / 100.0;
    let s = survey(
        21,
        size,
        (size * size / 10.0) as usize,
        seconds,
        100.0,
        2f64.sqrt(),
    );
    let dir = Path::new(&dir);
    std::fs::create_dir_all(dir).unwrap();
    tum::write_tum(&dir.join("gt.tum"), &s.poses.poses).unwrap();
    mag_csv::write_mag(&dir.join("mag.csv"), &s.mag).unwrap();
    println!(
        "wrote {} samples, {} poses to {}",
        s.mag.len(),
        s.poses.poses.len(),
        dir.display()
    );
}
