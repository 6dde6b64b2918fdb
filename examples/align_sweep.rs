//! Success rate, error and time of the map alignment search
//! ([`maght::align`]) against overlap fraction and map noise, on simulated
//! pairs of maps of one building
//! ([`maght::testkit::align_pairs::overlapping_pair`]: A a 20 m square, B a disc
//! of radius 9 m, each on its own BCO lattice in a random frame), plus
//! pairs that do not overlap (another building, the floor above), plus the
//! time per alignment against the number of probes.
//!
//! ```sh
//! cargo run --release --example align_sweep -- [--trials 10] [--probes 256] [--verbose]
//!     [--overlaps 0.2,0.3,0.45,0.6,0.8,1] [--noises 0,0.5,1,2] [--only-overlaps]
//! cargo run --release --example align_sweep -- --scene atrium|corridor [--trials 3]
//!     [--overlaps 0.1,0.2,0.3,0.45,0.6,0.8,1] [--noises 0,1,2] [--only-overlaps] [--no-gpu]
//!     [--max-residual-ratio 0.3]
//! ```
//!
//! With `--scene` the pairs come from the building simulator instead
//! ([`maght::testkit::align_pairs::scene_pair`]: the scene's true field over the
//! volume `maght simulate` maps, A its west 60 %, B a slab of 40 % of its
//! nodes across A's cut, each on its own lattice in a random frame); the
//! negatives are the atrium against the corridor building and the
//! corridor's storeys 1 and 2; the timing compares the CPU backend with
//! `--backend gpu` on one pair (a software adapter such as lavapipe where
//! there is no GPU).
//!
//! A trial succeeds when `overlap` is true and the transform is within
//! 0.1 m (at B's centroid) and 0.5° of the truth. Prints Markdown tables.

use maght::align::{AlignOptions, Alignment, PreparedMap, probes, solve};
use maght::sim::scene::{Scene, SceneKind};
use maght::testkit::align_pairs::{
    BAND, FLOOR_HEIGHT, MapPair, PAIR_BUILDING, SceneRegion, building, overlapping_pair,
    pair_at_heights, pair_disc, scene_pair, scene_pair_from, two_floor_building,
};
use maght::transform::angle_diff;
use maght::{Backend, GravityTransform, MagneticMap, Params};
use std::time::Instant;

struct Trial {
    alignment: Alignment,
    /// Reading nothing: preparing both maps, the localizer, probes, batch,
    /// consensus, refinement, statistics (ms).
    total_ms: f64,
    /// The batch of probes through the localizer (ms).
    localize_ms: f64,
    truth: GravityTransform,
    pivot: nalgebra::Vector3<f64>,
}

fn run(a: MagneticMap, b: MagneticMap, truth: GravityTransform, options: &AlignOptions) -> Trial {
    run_on(a, b, truth, options, Backend::Cpu).expect("the CPU backend runs")
}

/// [`run`] on `backend`; the total time includes opening the backend (for
/// the GPU: the device, the shaders and A's tables).
fn run_on(
    a: MagneticMap,
    b: MagneticMap,
    truth: GravityTransform,
    options: &AlignOptions,
    backend: Backend,
) -> maght::Result<Trial> {
    let params = Params::default();
    let t0 = Instant::now();
    let a = PreparedMap::new(a, params.lambda).expect("fixture maps are valid");
    let b = PreparedMap::new(b, params.lambda).expect("fixture maps are valid");
    let localizer = a.localizer(&params).expect("fixture maps are valid");
    let opened = maght::backend::open(backend, &localizer)?;
    let windows = probes(&localizer, &b, options);
    let t1 = Instant::now();
    let candidates = opened.localizer.candidates(&windows)?;
    let localize_ms = t1.elapsed().as_secs_f64() * 1e3;
    let alignment = solve(&a, &b, &windows, &candidates, &params, options);
    Ok(Trial {
        alignment,
        total_ms: t0.elapsed().as_secs_f64() * 1e3,
        localize_ms,
        truth,
        pivot: b.centroid(),
    })
}

fn errors(t: &Trial) -> Option<(f64, f64)> {
    let est = t.alignment.a_from_b()?;
    Some((
        (est.apply(t.pivot) - t.truth.apply(t.pivot)).norm(),
        angle_diff(est.yaw, t.truth.yaw).abs().to_degrees(),
    ))
}

fn median(v: Vec<f64>) -> f64 {
    maght::stats::median(&v).unwrap_or(f64::NAN)
}

fn max(v: &[f64]) -> f64 {
    v.iter().cloned().fold(f64::NAN, f64::max)
}

fn min(v: &[f64]) -> f64 {
    v.iter().cloned().fold(f64::NAN, f64::min)
}

/// One line on an alignment's decision, for `--verbose`: the reason, the
/// probe counts, the residual ratio the decision uses (median residual over
/// the field spread) beside the RMS one, and the confidence.
fn describe(al: &Alignment) -> String {
    format!(
        "{:?} found {} agreeing {} ({} of {} inside) competing {} ratio {:?} (rms {:?}) conf {:.3}",
        al.rejection.map(|r| r.to_string()),
        al.probes.found,
        al.probes.agreeing,
        al.probes.agreeing_inside,
        al.probes.probes_inside,
        al.probes.competing,
        al.fit.residual_ratio,
        al.fit
            .residual_rms
            .zip(al.fit.field_spread)
            .map(|(r, s)| r / s),
        al.confidence
    )
}

/// The statistics of one no-overlap cell (case × noise) over its seeds.
#[derive(Default)]
struct NegativeCell {
    false_positives: usize,
    inside: Vec<f64>,
    fraction: Vec<f64>,
    ratio: Vec<f64>,
    conf: Vec<f64>,
    found: Vec<f64>,
    ms: Vec<f64>,
}

impl NegativeCell {
    fn add(&mut self, t: &Trial) {
        let al = &t.alignment;
        if al.overlap() {
            self.false_positives += 1;
        }
        self.inside.push(al.probes.agreeing_inside as f64);
        self.fraction
            .push(al.probes.agreeing_fraction.unwrap_or(0.0));
        if let Some(r) = al.fit.residual_ratio {
            self.ratio.push(r);
        }
        self.conf.push(al.confidence);
        self.found.push(al.probes.found as f64);
        self.ms.push(t.total_ms);
    }

    /// The table columns from "false positives" to "time ms (median)".
    fn columns(self, trials: u64) -> String {
        format!(
            "{}/{trials} | {} | {:.2} | {:.2} | {:.3} | {} | {:.0}",
            self.false_positives,
            max(&self.inside),
            max(&self.fraction),
            min(&self.ratio),
            max(&self.conf),
            median(self.found),
            median(self.ms)
        )
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let flag = |name: &str, default: usize| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let trials = flag("--trials", 10) as u64;
    let verbose = args.iter().any(|a| a == "--verbose");
    let list = |name: &str, default: &[f64]| -> Vec<f64> {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .map(|v| v.split(',').filter_map(|x| x.parse().ok()).collect())
            .unwrap_or_else(|| default.to_vec())
    };
    let overlaps = list("--overlaps", &[0.2, 0.3, 0.45, 0.6, 0.8, 1.0]);
    let noises = list("--noises", &[0.0, 0.5, 1.0, 2.0]);
    let only_overlaps = args.iter().any(|a| a == "--only-overlaps");
    let options = AlignOptions {
        probes: flag("--probes", AlignOptions::default().probes),
        max_residual_ratio: args
            .iter()
            .position(|a| a == "--max-residual-ratio")
            .and_then(|i| args.get(i + 1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(AlignOptions::default().max_residual_ratio),
        ..AlignOptions::default()
    };
    if let Some(i) = args.iter().position(|a| a == "--scene") {
        let kind: SceneKind = args
            .get(i + 1)
            .and_then(|v| v.parse().ok())
            .expect("--scene atrium|corridor|offices");
        let has = |name: &str| args.iter().any(|a| a == name);
        let trials = flag("--trials", 3) as u64;
        let overlaps = list("--overlaps", &[0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0]);
        let noises = list("--noises", &[0.0, 1.0, 2.0]);
        scene_sweep(
            kind,
            trials,
            &overlaps,
            &noises,
            &options,
            verbose,
            has("--only-overlaps"),
            !has("--no-gpu"),
        );
        return;
    }
    println!(
        "probes per alignment: {}; {trials} trials per cell (seeds 1..={trials}); \
         errors at B's centroid\n",
        options.probes
    );
    overlap_table(
        &overlaps,
        &noises,
        trials,
        &options,
        verbose,
        &|seed, overlap, noise| overlapping_pair(seed, overlap, noise, false),
    );
    if only_overlaps {
        return;
    }
    println!("\nNo overlap (a false positive is `overlap` true):\n");
    println!(
        "| case | noise µT | false positives | agreeing inside A (max) | agreeing fraction (max) | residual ratio (min) | confidence (max) | found (median) | time ms (median) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for case in ["other building", "floor above"] {
        for &noise in &[0.0, 1.0, 2.0] {
            let mut cell = NegativeCell::default();
            for seed in 1..=trials {
                let pair = if case == "other building" {
                    pair_at_heights(
                        &building(seed, PAIR_BUILDING),
                        &building(seed + 1000, PAIR_BUILDING),
                        pair_disc(1.0),
                        BAND,
                        seed,
                        noise,
                        false,
                    )
                } else {
                    let field = two_floor_building(seed, PAIR_BUILDING);
                    pair_at_heights(
                        &field,
                        &field,
                        pair_disc(1.0),
                        (BAND.0 + FLOOR_HEIGHT, BAND.1 + FLOOR_HEIGHT),
                        seed,
                        noise,
                        false,
                    )
                };
                let t = run(pair.a, pair.b, pair.a_from_b, &options);
                if verbose {
                    eprintln!(
                        "{case} noise {noise} seed {seed}: {}",
                        describe(&t.alignment)
                    );
                }
                cell.add(&t);
            }
            println!("| {case} | {noise} | {} |", cell.columns(trials));
        }
    }

    println!(
        "\nTime per alignment against the number of probes (60 % overlap, 0.5 µT, seed 1; median of 5 runs):\n"
    );
    println!(
        "| probes | found | agreeing | localize ms | ms per probe | total ms | error m | yaw error ° |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for &n in &[32, 64, 128, 256, 512, 1024] {
        let options = AlignOptions {
            probes: n,
            ..AlignOptions::default()
        };
        let (mut loc, mut tot) = (vec![], vec![]);
        let mut last = None;
        for _ in 0..5 {
            let pair = overlapping_pair(1, 0.6, 0.5, false);
            let t = run(pair.a, pair.b, pair.a_from_b, &options);
            loc.push(t.localize_ms);
            tot.push(t.total_ms);
            last = Some(t);
        }
        let Some(t) = last else { continue };
        let (e, y) = errors(&t).unwrap_or((f64::NAN, f64::NAN));
        let probes_run = t.alignment.probes.probes;
        let localize = median(loc);
        println!(
            "| {probes_run} | {} | {} | {localize:.1} | {:.3} | {:.0} | {e:.4} | {y:.3} |",
            t.alignment.probes.found,
            t.alignment.probes.agreeing,
            localize / probes_run as f64,
            median(tot)
        );
    }
}

/// The `--scene` sweep (module documentation).
#[allow(clippy::too_many_arguments)]
fn scene_sweep(
    kind: SceneKind,
    trials: u64,
    overlaps: &[f64],
    noises: &[f64],
    options: &AlignOptions,
    verbose: bool,
    only_overlaps: bool,
    gpu: bool,
) {
    let t = Instant::now();
    let scene = Scene::build(kind, 1);
    let pair = scene_pair(&scene, 1.0, 0.0, 1);
    println!(
        "scene {} (seed 1, built in {:.1} s); map A {} nodes, B about {} nodes; probes per \
         alignment: {}; {trials} trials per cell (pair seeds 1..={trials}); errors at B's \
         centroid\n",
        kind.name(),
        t.elapsed().as_secs_f64(),
        pair.a.len(),
        pair.b.len(),
        options.probes
    );
    overlap_table(
        overlaps,
        noises,
        trials,
        options,
        verbose,
        &|seed, overlap, noise| scene_pair(&scene, overlap, noise, seed),
    );
    if !only_overlaps {
        scene_negatives(trials, noises, options, verbose);
    }
    if gpu {
        scene_timing(&scene, options);
    }
}

/// The simulator's negatives: another building, another storey.
fn scene_negatives(trials: u64, noises: &[f64], options: &AlignOptions, verbose: bool) {
    let atrium = Scene::build(SceneKind::Atrium, 1);
    let corridor = Scene::build(SceneKind::Corridor, 1);
    let storey = |f: usize| SceneRegion {
        floor: Some(f),
        ..SceneRegion::ALL
    };
    println!("\nNo overlap (a false positive is `overlap` true):\n");
    println!(
        "| case | noise µT | nodes A / B | false positives | agreeing inside A (max) | agreeing fraction (max) | residual ratio (min) | confidence (max) | found (median) | time ms (median) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for case in ["atrium vs corridor", "corridor storey 1 vs 2"] {
        for &noise in noises {
            let mut cell = NegativeCell::default();
            let mut sizes = (0, 0);
            for seed in 1..=trials {
                let pair: MapPair = if case == "atrium vs corridor" {
                    scene_pair_from(
                        &atrium,
                        &SceneRegion::ALL,
                        &corridor,
                        &storey(0),
                        noise,
                        seed,
                    )
                } else {
                    scene_pair_from(&corridor, &storey(1), &corridor, &storey(2), noise, seed)
                };
                sizes = (pair.a.len(), pair.b.len());
                let t = run(pair.a, pair.b, pair.a_from_b, options);
                if verbose {
                    eprintln!(
                        "{case} noise {noise} seed {seed}: {}",
                        describe(&t.alignment)
                    );
                }
                cell.add(&t);
            }
            println!(
                "| {case} | {noise} | {} / {} | {} |",
                sizes.0,
                sizes.1,
                cell.columns(trials)
            );
        }
    }
}

/// CPU against `--backend gpu` on one pair (60 %, 1 µT, seed 1): median of
/// three runs each, and whether the two give the same alignment.
fn scene_timing(scene: &Scene, options: &AlignOptions) {
    println!(
        "\nTime per alignment, CPU against GPU backend (60 % overlap, 1 µT, seed 1; median of 3 runs; total includes opening the backend):\n"
    );
    println!("| backend | total ms | localize ms | found | agreeing | error m | yaw error ° |");
    println!("|---|---|---|---|---|---|---|");
    let mut results = Vec::new();
    for (name, backend) in [("cpu", Backend::Cpu), ("gpu", Backend::Gpu)] {
        let (mut loc, mut tot) = (vec![], vec![]);
        let mut last = None;
        for _ in 0..3 {
            let pair = scene_pair(scene, 0.6, 1.0, 1);
            match run_on(pair.a, pair.b, pair.a_from_b, options, backend) {
                Ok(t) => {
                    loc.push(t.localize_ms);
                    tot.push(t.total_ms);
                    last = Some(t);
                }
                Err(e) => {
                    println!("| {name} | unavailable: {e} | | | | | |");
                    break;
                }
            }
        }
        let Some(t) = last else { continue };
        let (e, y) = errors(&t).unwrap_or((f64::NAN, f64::NAN));
        println!(
            "| {name} | {:.0} | {:.0} | {} | {} | {e:.4} | {y:.3} |",
            median(tot),
            median(loc),
            t.alignment.probes.found,
            t.alignment.probes.agreeing
        );
        results.push(t.alignment.a_from_b());
    }
    if results.len() == 2 {
        println!(
            "\nCPU and GPU transforms identical: {}",
            results[0] == results[1]
        );
    }
}

/// One row per (overlap, noise) cell of the pairs `pair_of(seed, overlap,
/// noise)` for seeds `1..=trials`: success (accepted and within 0.1 m and
/// 0.5°), acceptance, errors of the accepted trials and the decision's
/// statistics.
fn overlap_table(
    overlaps: &[f64],
    noises: &[f64],
    trials: u64,
    options: &AlignOptions,
    verbose: bool,
    pair_of: &dyn Fn(u64, f64, f64) -> MapPair,
) {
    println!(
        "| overlap (target) | overlap (B's nodes) | noise µT | success | overlap=true | median err m | max err m | median yaw err ° | max yaw err ° | agreeing (median) | found (median) | agreeing fraction (min) | residual ratio (max) | confidence (median) | time ms (median) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for &overlap in overlaps {
        for &noise in noises {
            let (mut ok, mut accepted) = (0, 0);
            let (mut et, mut ey, mut agreeing, mut found, mut fraction) =
                (vec![], vec![], vec![], vec![], vec![]);
            let (mut ratio, mut conf, mut ms, mut frac) = (vec![], vec![], vec![], vec![]);
            for seed in 1..=trials {
                let pair = pair_of(seed, overlap, noise);
                frac.push(pair.overlap);
                let t = run(pair.a, pair.b, pair.a_from_b, options);
                let al = &t.alignment;
                if verbose {
                    eprintln!(
                        "overlap {overlap} noise {noise} seed {seed}: err {:?} {}",
                        errors(&t),
                        describe(al)
                    );
                }
                if al.overlap() {
                    accepted += 1;
                    fraction.push(al.probes.agreeing_fraction.unwrap_or(f64::NAN));
                    ratio.push(al.fit.residual_ratio.unwrap_or(f64::NAN));
                    if let Some((e, y)) = errors(&t) {
                        et.push(e);
                        ey.push(y);
                        if e < 0.1 && y < 0.5 {
                            ok += 1;
                        }
                    }
                }
                agreeing.push(al.probes.agreeing as f64);
                found.push(al.probes.found as f64);
                conf.push(al.confidence);
                ms.push(t.total_ms);
            }
            println!(
                "| {:.0} % | {:.0} % | {noise} | {ok}/{trials} | {accepted}/{trials} | {:.4} | {:.4} | {:.3} | {:.3} | {} | {} | {:.2} | {:.3} | {:.2} | {:.0} |",
                overlap * 100.0,
                median(frac) * 100.0,
                median(et.clone()),
                max(&et),
                median(ey.clone()),
                max(&ey),
                median(agreeing),
                median(found),
                min(&fraction),
                max(&ratio),
                median(conf),
                median(ms),
            );
        }
    }
}
