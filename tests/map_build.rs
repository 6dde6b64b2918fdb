//! `maght map build`: the reduced-rank GP, its tiling and blending, the
//! lattice, the std filter, the hyperparameter fit and the command line.
//!
//! Run with `cargo test --release --test map_build`. The measurements of
//! `docs/map_build_results.md` are printed by `examples/map_build_report.rs`.

use maght::io::{mag_csv, map_csv, tum};
use maght::map::build::{BuildParams, MIN_AUTO_BASIS, TiledGp, Tiling, build_map, lattice_nodes};
use maght::map::fit::{FitOptions, fit_hyper};
use maght::map::gp::{Basis, Domain, Hyper, LINEAR_WEIGHTS, NormalEquations};
use maght::map::{MagneticMap, bco_index};
use maght::recording::PlacedSample;
use maght::testkit::map_check::{
    distance_to_data, exact_case, held_out, nearest, rmse, versus_exact,
};
use maght::testkit::{Survey, survey};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::process::{Command, Output};

/// The survey most tests use: a 12 m room with 15 dipoles, a 90 s walk,
/// magnetometer at 50 Hz with the paper's noise (σ² = 2 µT²).
fn room() -> Survey {
    survey(7, 12.0, 15, 90.0, 50.0, 2f64.sqrt())
}

/// The default parameters on the paper's tiles (5 × 5 × 2 m cores, 1, 1,
/// 0.5 m overlaps), which these tests of the tiling are written against;
/// the default tiles follow l.
fn paper_tiles() -> BuildParams {
    BuildParams {
        core: Some(Vector3::new(5.0, 5.0, 2.0)),
        overlap: Some(Vector3::new(1.0, 1.0, 0.5)),
        ..BuildParams::default()
    }
}

#[test]
fn recovers_dipole_field_near_the_walk() {
    let s = room();
    let gp = TiledGp::fit(&s.samples, &paper_tiles()).unwrap();
    let points = held_out(&s, 400, 0.2, 1);
    let gp_rmse = rmse(&points, |p| gp.predict(p).unwrap().0, &s);
    let nn_rmse = rmse(&points, |p| nearest(&s.samples, p), &s);
    // The noise floor is σ_noise = 1.41 µT per component; averaging many
    // nearby samples puts the GP well below it, and well below the
    // nearest noisy sample.
    assert!(
        gp_rmse < 0.5,
        "GP RMSE {gp_rmse:.3} µT (nearest neighbour {nn_rmse:.3})"
    );
    assert!(
        gp_rmse < 0.5 * nn_rmse,
        "GP {gp_rmse:.3} vs nearest neighbour {nn_rmse:.3}"
    );
    // The field varies by tens of µT over the room: the test is not trivial.
    let spread = rmse(&points, |_| s.field.background, &s);
    assert!(spread > 2.0, "field anomaly RMS {spread:.2} µT");
}

#[test]
fn basis_approximates_se_kernel_inside_the_domain() {
    let hyper = Hyper::default();
    // A tile's domain with the default tiling.
    let domain = Tiling::new(&paper_tiles()).domain([0, 0, 0]);
    for (m, tol_potential, tol_field) in [(512, 0.03, 0.10), (3000, 0.003, 0.01)] {
        let basis = Basis::new(domain, m).unwrap();
        let prior = basis.prior_variances(&hyper);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let inner = |rng: &mut ChaCha8Rng| {
            Vector3::new(
                rng.random_range(0.0..5.0),
                rng.random_range(0.0..5.0),
                rng.random_range(0.5..1.5),
            )
        };
        let (mut worst_k, mut worst_f) = (0.0f64, 0.0f64);
        for _ in 0..200 {
            let x = inner(&mut rng);
            // Pairs at all distances up to ~3 l.
            let y = x + (inner(&mut rng) - x) * rng.random_range(0.0..1.0);
            let (mut px, mut py) = (vec![0.0; m], vec![0.0; m]);
            basis.potential(&x, &mut px);
            basis.potential(&y, &mut py);
            let approx: f64 = (0..m)
                .map(|j| prior[LINEAR_WEIGHTS + j] * px[j] * py[j])
                .sum();
            worst_k = worst_k.max((approx - hyper.se_kernel(&x, &y)).abs() / hyper.sigma2_se);
            // The field covariance of the model (design blocks) against the
            // exact ∇∇ᵀ k, both including the linear part.
            let (mut dx, mut dy) = (
                vec![0.0; 3 * basis.weights()],
                vec![0.0; 3 * basis.weights()],
            );
            basis.design(&x, &mut dx);
            basis.design(&y, &mut dy);
            let mw = basis.weights();
            let exact = hyper.field_covariance(&x, &y);
            for a in 0..3 {
                for b in 0..3 {
                    let c: f64 = (0..mw)
                        .map(|j| prior[j] * dx[a * mw + j] * dy[b * mw + j])
                        .sum();
                    worst_f = worst_f.max((c - exact[(a, b)]).abs() / (hyper.sigma2_se / hyper.l2));
                }
            }
        }
        assert!(
            worst_k < tol_potential,
            "m = {m}: potential kernel error {worst_k:.4} σ²_SE"
        );
        assert!(
            worst_f < tol_field,
            "m = {m}: field covariance error {worst_f:.4} σ²_SE/l²"
        );
    }
}

#[test]
fn reduced_rank_posterior_matches_the_exact_gp() {
    let hyper = Hyper::default();
    let case = exact_case(&hyper);
    // (a) A box with a 2.5 l margin and a rich basis: the approximation
    // converges to the exact GP.
    let pad = Vector3::repeat(2.5 * hyper.length_scale() + 1.0);
    let rich = Domain::from_corners(case.lo - pad, case.hi + pad);
    let (mean, std) = versus_exact(&case, &hyper, rich, 2000);
    assert!(
        mean < 0.01 && std < 0.002,
        "m = 2000: mean {mean} µT, std {std}"
    );
    // (b) A default tile's domain with the paper's 512 functions.
    let tile = Domain {
        center: (case.lo + case.hi) / 2.0,
        half: Tiling::new(&paper_tiles()).domain([0, 0, 0]).half,
    };
    let (mean, std) = versus_exact(&case, &hyper, tile, 512);
    assert!(
        mean < 0.3 && std < 0.03,
        "m = 512: mean {mean} µT, std {std}"
    );
}

#[test]
fn linear_part_reproduces_a_constant_field() {
    let b0 = Vector3::new(19.0, 2.0, -44.0);
    let domain = Domain {
        center: Vector3::new(2.5, 2.5, 1.0),
        half: Vector3::new(7.1, 7.1, 4.1),
    };
    let basis = Basis::new(domain, 512).unwrap();
    // Exactly: weights (B₀, 0, …) give B₀ everywhere.
    let mut d = vec![0.0; 3 * basis.weights()];
    let mw = basis.weights();
    for p in [Vector3::new(0.3, 4.0, 1.2), Vector3::new(-4.0, 6.0, -2.0)] {
        basis.design(&p, &mut d);
        for c in 0..3 {
            let v: f64 = (0..3).map(|j| d[c * mw + j] * b0[j]).sum();
            assert_eq!(v, b0[c]);
        }
    }
    // Fitted to noiseless samples of a constant field with the SE part
    // switched off, the posterior is B₀ everywhere, far from the data too
    // (up to the prior's shrinkage, B₀·σ²_noise/(N σ²_lin) ≈ 10⁻⁴ µT).
    let s = survey(1, 6.0, 0, 20.0, 20.0, 0.0);
    assert!(s.field.dipoles.is_empty() && s.samples.len() > 300);
    let mut normal = NormalEquations::new(basis);
    for p in &s.samples {
        normal.push(&p.position, &b0);
    }
    let gram = normal.finish();
    let linear_only = Hyper {
        sigma2_se: 1e-9,
        ..Hyper::default()
    };
    let post = gram.posterior(&linear_only).unwrap();
    for p in held_out(&s, 50, 3.0, 4) {
        let e = (post.predict(&p).mean - b0).norm();
        assert!(e < 1e-3, "error {e} µT at {p:?}");
    }
    // With the paper's hyperparameters the SE part may take a share of a
    // constant field locally, but the linear part carries almost all of it
    // and the field is reproduced along the walk.
    let post = gram.posterior(&Hyper::default()).unwrap();
    let w = post.mean_weights();
    let lin = Vector3::new(w[0], w[1], w[2]);
    assert!((lin - b0).norm() < 0.05 * b0.norm(), "B0 {lin:?}");
    for p in s.samples.iter().step_by(7) {
        let e = (post.predict(&p.position).mean - b0).norm();
        assert!(e < 0.05, "error {e} µT at {:?}", p.position);
    }
}

#[test]
fn tiles_blend_without_seams_and_agree_with_one_domain() {
    let s = survey(11, 10.0, 8, 60.0, 25.0, 2f64.sqrt());
    let tiled_params = BuildParams {
        basis: Some(512),
        ..paper_tiles()
    };
    let tiled = TiledGp::fit(&s.samples, &tiled_params).unwrap();
    assert!(tiled.tiles().len() >= 4);
    // Weights are a partition of unity where all neighbours are solved.
    let tiling = Tiling::new(&tiled_params);
    for x in [4.0, 4.5, 5.0, 5.5, 6.0] {
        let p = Vector3::new(x, 5.3, 1.2);
        let sum: f64 = tiled
            .tiles()
            .iter()
            .map(|(k, _)| tiling.weight(*k, &p))
            .sum();
        assert!((sum - 1.0).abs() < 1e-12, "weights sum to {sum} at {p:?}");
    }
    // Cross the core face x = 5 near the walk in 1 mm steps: the blended
    // map changes no faster than the true field does, while the two tiles on
    // either side disagree by much more than that (a hard switch would jump).
    let crossing = s
        .samples
        .iter()
        .min_by(|a, b| {
            (a.position.x - 5.0)
                .abs()
                .total_cmp(&(b.position.x - 5.0).abs())
        })
        .unwrap()
        .position;
    let line: Vec<Vector3<f64>> = (0..=2000)
        .map(|i| Vector3::new(4.0 + i as f64 * 1e-3, crossing.y, crossing.z))
        .collect();
    let blended: Vec<Vector3<f64>> = line.iter().map(|p| tiled.predict(p).unwrap().0).collect();
    let truth: Vec<Vector3<f64>> = line.iter().map(|p| s.field.field_at(p)).collect();
    let max_step = |v: &[Vector3<f64>]| {
        v.windows(2)
            .map(|w| (w[1] - w[0]).amax())
            .fold(0.0, f64::max)
    };
    let (step, true_step) = (max_step(&blended), max_step(&truth));
    let key_of = |x: f64| {
        [
            (x / 5.0).floor() as i64,
            (crossing.y / 5.0).floor() as i64,
            0,
        ]
    };
    let find = |k: [i64; 3]| &tiled.tiles().iter().find(|(key, _)| *key == k).unwrap().1;
    let face = Vector3::new(5.0, crossing.y, crossing.z);
    let (left, right) = (find(key_of(4.9)), find(key_of(5.1)));
    let seam = (left.predict(&face).mean - right.predict(&face).mean).amax();
    assert!(
        step < 2.0 * true_step + 1e-3,
        "step {step} vs true {true_step}"
    );
    assert!(
        seam > 10.0 * step,
        "tiles disagree by {seam}, blended step {step}"
    );

    println!("step {step:.2e} (true {true_step:.2e}), seam {seam:.3}");

    // One domain holding all the data (core 10×10×2, no overlap) with the
    // same basis density per volume: the tiled map agrees with it where both
    // are valid (near the walk).
    let volume = |t: &Tiling| t.domain([0, 0, 0]).half.product();
    let mut single_params = BuildParams {
        core: Some(Vector3::new(10.0, 10.0, 2.0)),
        overlap: Some(Vector3::zeros()),
        ..paper_tiles()
    };
    let ratio = volume(&Tiling::new(&single_params)) / volume(&tiling);
    single_params.basis = Some((512.0 * ratio).round() as usize);
    let single = TiledGp::fit(&s.samples, &single_params).unwrap();
    assert_eq!(single.tiles().len(), 1);
    let points = held_out(&s, 300, 0.3, 9);
    let (mut d2, mut s2) = (0.0, 0.0);
    for p in &points {
        let (a, b) = (tiled.predict(p).unwrap(), single.predict(p).unwrap());
        d2 += (a.0 - b.0).norm_squared();
        s2 += (a.1 - b.1).powi(2);
    }
    let diff = (d2 / (3.0 * points.len() as f64)).sqrt();
    let std_diff = (s2 / points.len() as f64).sqrt();
    let err_single = rmse(&points, |p| single.predict(p).unwrap().0, &s);
    println!(
        "basis {:?} diff {diff:.3} std diff {std_diff:.3} single error {err_single:.3}",
        single_params.basis
    );
    assert!(
        diff < 0.1,
        "tiled vs single-domain RMS difference {diff:.3} µT (single error {err_single:.3})"
    );
    assert!(
        std_diff < 0.1,
        "tiled vs single-domain std RMS difference {std_diff:.3} µT"
    );
}

/// The std threshold of the tests of the std filter (µT).
const MAX_STD: f64 = 2.0;

/// A map of the room built with the default parameters except `max_std`
/// (`None`: the default) and, with `everywhere`, a survey support reaching
/// 20 m (so that only the std filter decides).
fn room_map(s: &Survey, max_std: Option<f64>, everywhere: bool) -> MagneticMap {
    let reach = everywhere.then_some(20.0);
    let params = BuildParams {
        max_std,
        max_distance: reach,
        height_band: reach,
        ..paper_tiles()
    };
    build_map(&s.samples, &params, &()).unwrap().map
}

#[test]
fn lattice_is_bco_aligned_to_the_origin_with_std_column() {
    let s = room();
    let lambda = 0.5;
    let map = room_map(&s, None, false);
    let max_std = paper_tiles().max_std();
    let std = map.std.as_ref().expect("std column");
    assert_eq!(std.len(), map.len());
    assert!(map.len() > 80, "{} nodes", map.len());
    for (p, sd) in map.positions.iter().zip(std) {
        assert!(*sd >= 0.0 && *sd < max_std);
        // On the BCO lattice anchored at 0: x, y multiples of λ, z a
        // multiple of λ, shifted by λ/2 on columns with odd i + j.
        let (i, j, k) = bco_index(*p, Vector3::zeros(), lambda);
        let shift = if (i + j).rem_euclid(2) == 1 { 0.5 } else { 0.0 };
        let q = Vector3::new(i as f64, j as f64, k as f64 + shift) * lambda;
        assert_eq!(*p, q, "node off the lattice");
    }
    // Nearest neighbours are λ apart (vertical) and no closer.
    let first = map.positions[0];
    let nn = map.positions[1..]
        .iter()
        .map(|q| (q - first).norm())
        .fold(f64::INFINITY, f64::min);
    assert!(nn >= lambda - 1e-12);
    // A run on part of the walk puts its nodes exactly on the same positions.
    let half = Survey {
        samples: s.samples[..s.samples.len() / 3].to_vec(),
        ..s.clone()
    };
    let part = room_map(&half, None, false);
    let all: std::collections::HashSet<[u64; 3]> = map
        .positions
        .iter()
        .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
        .collect();
    let shared = part
        .positions
        .iter()
        .filter(|p| all.contains(&[p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]))
        .count();
    assert!(
        shared as f64 > 0.9 * part.len() as f64,
        "{shared} of {}",
        part.len()
    );
    // lattice_nodes over any box is exactly the brute-force set of global
    // lattice nodes inside it (boxes with corners of either column parity).
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for _ in 0..20 {
        let lo = Vector3::new(
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
            rng.random_range(-1.0..1.0),
        );
        let hi = lo
            + Vector3::new(
                rng.random_range(0.2..3.0),
                rng.random_range(0.2..3.0),
                rng.random_range(0.2..2.0),
            );
        let got: Vec<[i64; 3]> = lattice_nodes(lo, hi, lambda)
            .into_iter()
            .map(|(k, _)| k)
            .collect();
        let mut want = Vec::new();
        for i in -20..20i64 {
            for j in -20..20i64 {
                for k in -20..20i64 {
                    let shift = if (i + j).rem_euclid(2) == 1 { 0.5 } else { 0.0 };
                    let q = Vector3::new(i as f64, j as f64, k as f64 + shift) * lambda;
                    if (0..3).all(|d| q[d] >= lo[d] && q[d] <= hi[d]) {
                        want.push([i, j, k]);
                    }
                }
            }
        }
        assert_eq!(got, want, "box {lo:?} – {hi:?}");
    }
    // lattice_nodes agrees with itself on overlapping boxes of odd corners.
    let a = lattice_nodes(
        Vector3::new(-1.3, 0.7, -0.2),
        Vector3::new(2.0, 3.0, 1.0),
        lambda,
    );
    let b = lattice_nodes(
        Vector3::new(0.2, -2.0, 0.0),
        Vector3::new(3.0, 2.2, 2.0),
        lambda,
    );
    for (ka, pa) in &a {
        if let Some((_, pb)) = b.iter().find(|(kb, _)| kb == ka) {
            assert_eq!(pa, pb);
        }
        let shift = if (ka[0] + ka[1]).rem_euclid(2) == 1 {
            0.25
        } else {
            0.0
        };
        assert!((pa.z - (ka[2] as f64 * lambda + shift)).abs() < 1e-12);
    }
}

#[test]
fn max_std_drops_nodes_far_from_data() {
    let s = room();
    let everything = room_map(&s, Some(f64::INFINITY), true);
    let kept = room_map(&s, Some(MAX_STD), true);
    assert!(
        kept.len() < everything.len() / 4,
        "{} of {}",
        kept.len(),
        everything.len()
    );
    let std = everything.std.as_ref().unwrap();
    let dist: Vec<f64> = everything
        .positions
        .iter()
        .map(|p| distance_to_data(&s.samples, p))
        .collect();
    let err2 = |m: &MagneticMap, i: usize| {
        (m.fields[i] - s.field.field_at(&m.positions[i])).norm_squared()
    };
    // Far nodes exist in the unfiltered map, all with a large std.
    let far: Vec<usize> = (0..everything.len()).filter(|&i| dist[i] > 1.5).collect();
    assert!(far.len() > everything.len() / 2);
    assert!(
        far.iter().all(|&i| std[i] > MAX_STD),
        "a node 1.5 m from data has a small std"
    );
    // Nodes on the walk are sure.
    let near: Vec<usize> = (0..everything.len()).filter(|&i| dist[i] < 0.15).collect();
    assert!(!near.is_empty());
    let worst = near.iter().map(|&i| std[i]).fold(0.0, f64::max);
    assert!(worst < 1.5, "a node on the walk has a std of {worst:.2} µT");
    // The kept nodes are the ones near the walk, and accurate.
    let kdist: Vec<f64> = kept
        .positions
        .iter()
        .map(|p| distance_to_data(&s.samples, p))
        .collect();
    assert!(
        kdist.iter().all(|&d| d < 1.2),
        "kept a node {:.2} m from data",
        kdist.iter().cloned().fold(0.0, f64::max)
    );
    let kept_rmse =
        ((0..kept.len()).map(|i| err2(&kept, i)).sum::<f64>() / (3.0 * kept.len() as f64)).sqrt();
    let dropped: Vec<usize> = (0..everything.len())
        .filter(|&i| std[i] >= MAX_STD)
        .collect();
    let dropped_rmse = (dropped.iter().map(|&i| err2(&everything, i)).sum::<f64>()
        / (3.0 * dropped.len() as f64))
        .sqrt();
    assert!(kept_rmse < 2.0, "map RMSE on kept nodes {kept_rmse:.3} µT");
    assert!(
        dropped_rmse > 3.0 * kept_rmse,
        "dropped {dropped_rmse:.3} vs kept {kept_rmse:.3} µT"
    );
}

#[test]
fn fit_recovers_the_noise_and_ends_above_its_starts() {
    // Noise of σ² = 0.5 µT², started from the paper's σ² = 2.
    let s = survey(5, 10.0, 10, 60.0, 25.0, 0.5f64.sqrt());
    let report = fit_hyper(&s.samples, &paper_tiles(), &FitOptions::default()).unwrap();
    assert!(
        report.log_likelihood >= report.initial_log_likelihood,
        "{report:?}"
    );
    // Every run ends at least as high as the best start.
    assert!(
        report
            .runs
            .iter()
            .all(|r| r.2 >= report.initial_log_likelihood - 1e-6)
    );
    let noise = report.hyper.sigma2_noise;
    assert!(
        (0.35..0.75).contains(&noise),
        "fitted σ²_noise {noise} for a true 0.5: {report:?}"
    );
    assert_eq!(report.hyper.sigma2_lin, Hyper::default().sigma2_lin);
}

/// The normal equations of `samples` on `domain` with `m` basis functions.
fn gram_of(samples: &[PlacedSample], domain: Domain, m: usize) -> maght::map::gp::Gram {
    let mut normal = NormalEquations::new(Basis::new(domain, m).unwrap());
    for s in samples {
        normal.push(&s.position, &s.field);
    }
    normal.finish()
}

#[test]
fn likelihood_gradient_matches_finite_differences() {
    let s = survey(4, 6.0, 6, 20.0, 10.0, 1.0);
    let domain = Domain::from_corners(Vector3::new(-1.5, -1.5, -1.0), Vector3::new(7.5, 7.5, 3.5));
    let gram = gram_of(&s.samples, domain, 150);
    for hyper in [
        Hyper::default(),
        Hyper {
            sigma2_lin: 100.0,
            sigma2_se: 8.0,
            l2: 0.4,
            sigma2_noise: 0.7,
        },
    ] {
        let (value, g) = gram.log_marginal_likelihood_and_gradient(&hyper).unwrap();
        assert!((value - gram.log_marginal_likelihood(&hyper).unwrap()).abs() < 1e-9 * value.abs());
        let h = 1e-5;
        let at = |d: usize, step: f64| {
            let mut x = hyper;
            let f = step.exp();
            match d {
                0 => x.sigma2_lin *= f,
                1 => x.sigma2_se *= f,
                2 => x.l2 *= f,
                _ => x.sigma2_noise *= f,
            }
            gram.log_marginal_likelihood(&x).unwrap()
        };
        let analytic = [g.sigma2_lin, g.sigma2_se, g.l2, g.sigma2_noise];
        for (d, a) in analytic.iter().enumerate() {
            let numeric = (at(d, h) - at(d, -h)) / (2.0 * h);
            assert!(
                (a - numeric).abs() <= 1e-5 * numeric.abs().max(1.0),
                "parameter {d}: analytic {a} numeric {numeric} ({hyper:?})"
            );
        }
    }
}

/// A lawnmower walk at one height `z` over `[0, size]²` (lanes `gap` m
/// apart, a sample every 5 cm) in the field `f`, with white noise `noise`.
fn planar_walk(
    f: &dyn Fn(&Vector3<f64>) -> Vector3<f64>,
    size: f64,
    gap: f64,
    z: f64,
    noise: f64,
    seed: u64,
) -> Vec<PlacedSample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = rand_distr::Normal::new(0.0, noise).unwrap();
    let mut out = Vec::new();
    let lanes = (size / gap).round() as usize;
    for lane in 0..=lanes {
        let y = lane as f64 * gap;
        for i in 0..=(size / 0.05).round() as usize {
            let x = if lane % 2 == 0 {
                i as f64 * 0.05
            } else {
                size - i as f64 * 0.05
            };
            let position = Vector3::new(x, y, z);
            let e = Vector3::from_fn(|_, _| rng.sample(normal));
            out.push(PlacedSample {
                t: out.len() as f64 * 0.02,
                position,
                field: f(&position) + e,
                path: out.len() as f64 * 0.05,
            });
        }
    }
    out
}

#[test]
fn a_planar_survey_maps_a_band_around_its_height() {
    let s = room();
    let f = |p: &Vector3<f64>| s.field.field_at(p);
    // At the walking height of the fixture's field (its dipoles lie a
    // metre or more below it).
    let z = 1.25;
    let samples = planar_walk(&f, 6.0, 0.5, z, 1.0, 1);
    let lambda = 0.1;
    // The default reach is the larger of 1.5 λ and 3 l (3.9 m at the
    // paper's l = 1.3 m); here a reach of 0.65 m, so that every node kept
    // can be checked against the fixture's field.
    let default_reach = BuildParams {
        lambda,
        ..paper_tiles()
    }
    .max_distance();
    assert!(
        (default_reach - 3.0 * 1.69f64.sqrt()).abs() < 1e-12,
        "{default_reach}"
    );
    let params = BuildParams {
        lambda,
        max_std: Some(f64::INFINITY),
        max_distance: Some(0.65),
        ..paper_tiles()
    };
    let built = build_map(&samples, &params, &()).unwrap();
    let map = &built.map;
    let (reach, band) = (params.max_distance(), params.height_band());
    assert!((band - 0.05).abs() < 1e-12 && (reach - 0.65).abs() < 1e-12);
    assert!(map.len() > 1000, "{} nodes", map.len());
    let mut rms = 0.0;
    for p in &map.positions {
        // No node off the surveyed plane by more than the band...
        assert!((p.z - z).abs() <= band + 1e-9, "node {p:?} off the plane");
        // ... nor farther than the reach from the walk.
        let d = samples
            .iter()
            .map(|q| (q.position - p).xy().norm())
            .fold(f64::INFINITY, f64::min);
        assert!(d <= reach + 1e-9, "node {p:?} {d} m from the walk");
    }
    for (p, m) in map.positions.iter().zip(&map.fields) {
        rms += (m - f(p)).norm_squared();
    }
    let rms = (rms / (3.0 * map.len() as f64)).sqrt();
    // Both layers of the BCO lattice at the survey height: z = 0.3 (even
    // columns) and 0.25, 0.35 (odd columns).
    for layer in [1.2, 1.25, 1.3] {
        assert!(
            map.positions.iter().any(|p| (p.z - layer).abs() < 1e-9),
            "no node at {layer}"
        );
    }
    println!("{} nodes, field RMS error {rms:.3} µT", map.len());
    assert!(rms < 1.0, "field RMS error {rms:.3} µT on the band");
    // The metadata says what was kept.
    let note = |k: &str| {
        map.meta
            .notes
            .iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.clone())
    };
    assert_eq!(note("height_band").as_deref(), Some("0.05"));
    assert_eq!(note("max_distance").as_deref(), Some("0.65"));
    assert_eq!(map.meta.lambda, Some(lambda));
    // A band of 1 m lets nodes a metre above the plane in; its default keeps
    // them out, whatever their std.
    let wide = BuildParams {
        height_band: Some(1.0),
        ..params
    };
    let above = build_map(&samples, &wide, &()).unwrap().map;
    assert!(above.positions.iter().any(|p| p.z >= z + 0.95));
}

#[test]
fn the_basis_follows_the_length_scale() {
    let domain = Domain::from_corners(Vector3::zeros(), Vector3::new(8.0, 8.0, 2.0));
    let at = |l: f64| {
        BuildParams {
            hyper: Hyper {
                l2: l * l,
                ..Hyper::default()
            },
            ..paper_tiles()
        }
        .basis_for(&domain)
    };
    let (long, mid, short) = (at(0.8), at(0.5), at(0.4));
    // Modes below 3.5 / l: about (3.5 / l)³ · 8 L₁L₂L₃ / (6π²), and never
    // fewer than the floor (about 150 modes at l = 0.8 m here).
    let estimate = |l: f64| (3.5f64 / l).powi(3) * 128.0 / (6.0 * std::f64::consts::PI.powi(2));
    assert_eq!(long, MIN_AUTO_BASIS);
    assert!(short > 3 * mid / 2, "{short} vs {mid}");
    for (got, l) in [(mid, 0.5), (short, 0.4)] {
        let e = estimate(l);
        assert!(
            (got as f64) > 0.5 * e && (got as f64) < 1.5 * e,
            "l {l}: {got} vs ≈{e:.0}"
        );
        let b = Basis::new(domain, got).unwrap();
        assert!(*b.frequencies().last().unwrap() <= 3.5 / l + 1e-9);
    }
    // A given basis size wins.
    let given = BuildParams {
        basis: Some(300),
        ..paper_tiles()
    };
    assert_eq!(given.basis_for(&domain), 300);
}

#[test]
fn fit_recovers_the_hyperparameters_of_a_prior_draw() {
    // A field drawn from the reduced-rank prior itself (l = 0.5 m, field
    // variation 5 µT, noise 0.5 µT), walked at one height.
    let truth = Hyper {
        sigma2_lin: 650.0,
        sigma2_se: 25.0 * 0.25,
        l2: 0.25,
        sigma2_noise: 0.25,
    };
    let domain = Domain::from_corners(Vector3::new(-2.0, -2.0, -1.7), Vector3::new(8.0, 8.0, 2.3));
    let basis = Basis::new(domain, 6000).unwrap();
    assert!(*basis.frequencies().last().unwrap() * 0.5 > 4.0);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let normal = rand_distr::StandardNormal;
    let weights: Vec<f64> = basis
        .prior_variances(&truth)
        .iter()
        .map(|v| v.sqrt() * rng.sample::<f64, _>(normal))
        .collect();
    let mw = basis.weights();
    let f = |p: &Vector3<f64>| {
        let mut d = vec![0.0; 3 * mw];
        basis.design(p, &mut d);
        Vector3::from_fn(|c, _| (0..mw).map(|j| d[c * mw + j] * weights[j]).sum::<f64>())
    };
    let samples = planar_walk(&f, 6.0, 0.4, 0.3, 0.5, 2);
    let report = fit_hyper(&samples, &paper_tiles(), &FitOptions::default()).unwrap();
    let h = report.hyper;
    println!("{report:?}");
    assert!(!report.l2_at_bound(), "{report:?}");
    assert!(
        (h.length_scale() - 0.5).abs() < 0.1,
        "l {} for 0.5",
        h.length_scale()
    );
    assert!(
        (h.sigma2_noise.sqrt() - 0.5).abs() < 0.08,
        "noise {}",
        h.sigma2_noise.sqrt()
    );
    let xi = (h.sigma2_se / h.l2).sqrt();
    assert!((2.5..10.0).contains(&xi), "field variation {xi} for 5");
    assert!(report.log_likelihood >= report.initial_log_likelihood);
    assert_eq!(h.sigma2_lin, truth.sigma2_lin);
}

// ---------------------------------------------------------------- CLI ----

fn maght(args: &[&str], threads: Option<&str>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_maght"));
    cmd.args(args);
    if let Some(t) = threads {
        cmd.env("RAYON_NUM_THREADS", t);
    }
    cmd.output().unwrap()
}

/// Writes a small survey's poses and magnetometer files into `dir`.
fn write_inputs(dir: &Path) -> (String, String) {
    let s = survey(3, 8.0, 6, 30.0, 20.0, 1.0);
    let poses = dir.join("gt.tum");
    let mag = dir.join("mag.csv");
    tum::write_tum(&poses, &s.poses.poses).unwrap();
    mag_csv::write_mag(&mag, &s.mag).unwrap();
    (poses.display().to_string(), mag.display().to_string())
}

#[test]
fn cli_builds_a_deterministic_map_with_std_column() {
    let dir = tempfile::tempdir().unwrap();
    let (poses, mag) = write_inputs(dir.path());
    let out1 = dir.path().join("map1.csv").display().to_string();
    let out2 = dir.path().join("map2.csv").display().to_string();
    let base = [
        "map", "build", "--poses", &poses, "--mag", &mag, "--lambda", "0.5",
    ];
    let run = |out: &str, threads: &str| {
        let mut args = base.to_vec();
        args.extend(["--out", out]);
        let o = maght(&args, Some(threads));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&out1, "1");
    run(&out2, "2");
    let (a, b) = (std::fs::read(&out1).unwrap(), std::fs::read(&out2).unwrap());
    assert!(a == b, "1 and 2 threads give different maps");
    run(&out2, "2");
    assert!(a == std::fs::read(&out2).unwrap(), "two runs differ");
    let text = String::from_utf8(a).unwrap();
    // The metadata line (the lattice step and how the map was built), then
    // the contract's header.
    let mut lines = text.lines();
    let meta = lines.next().unwrap();
    assert!(
        meta.starts_with("# maght-map lambda=0.5 builder=gp sigma2_lin=650 "),
        "{meta}"
    );
    assert_eq!(lines.next(), Some("x,y,z,mx,my,mz,std"));
    let map = map_csv::read_map(Path::new(&out1)).unwrap();
    assert!(map.len() > 20 && map.std.is_some(), "{} nodes", map.len());
    assert_eq!(map.meta.lambda, Some(0.5));
    assert!(map.meta.notes.contains(&("builder".into(), "gp".into())));
}

#[test]
fn cli_fit_reports_the_fitted_hyperparameters() {
    let dir = tempfile::tempdir().unwrap();
    let (poses, mag) = write_inputs(dir.path());
    let out = dir.path().join("map.csv");
    let out_s = out.display().to_string();
    let args = [
        "map",
        "build",
        "--poses",
        &poses,
        "--mag",
        &mag,
        "--out",
        &out_s,
        "--fit",
        "--fit-samples",
        "2000",
    ];
    let o = maght(&args, None);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("fit (") && stderr.contains("sigma2-noise"),
        "{stderr}"
    );
    assert!(map_csv::read_map(&out).unwrap().std.is_some());
}

#[test]
fn cli_fits_by_default_and_writes_the_fit_into_the_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let (poses, mag) = write_inputs(dir.path());
    let build = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let out_s = out.display().to_string();
        let mut args = vec![
            "map", "build", "--poses", &poses, "--mag", &mag, "--out", &out_s, "--lambda", "0.25",
        ];
        args.extend(extra);
        let o = maght(&args, None);
        let stderr = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(o.status.success(), "{stderr}");
        (map_csv::read_map(&out).unwrap(), stderr)
    };
    let note = |m: &MagneticMap, k: &str| {
        m.meta
            .notes
            .iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.clone())
            .unwrap_or_default()
    };
    let (fitted, stderr) = build("fitted.csv", &[]);
    assert!(
        stderr.contains("fit (") && stderr.contains("l2"),
        "{stderr}"
    );
    assert_eq!(note(&fitted, "fit"), "lbfgs");
    assert_eq!(fitted.meta.lambda, Some(0.25));
    let l2: f64 = note(&fitted, "l2").parse().unwrap();
    // The printed value is the one written.
    assert!(stderr.contains(&format!("l2 {l2:.4}")), "{stderr}");
    // Given hyperparameters are not fitted, and are written as given.
    let (given, stderr) = build("given.csv", &["--l2", "1.69"]);
    assert!(!stderr.contains("fit ("), "{stderr}");
    assert_eq!(note(&given, "fit"), "none");
    assert_eq!(note(&given, "l2"), "1.69");
    assert_eq!(note(&given, "sigma2_se"), "200");
    assert!((l2 - 1.69).abs() > 0.01, "the fit kept the paper's l2");
    let (_, stderr) = build("forced.csv", &["--l2", "1.69", "--fit"]);
    assert!(stderr.contains("fit ("), "{stderr}");
    let (paper, _) = build("paper.csv", &["--no-fit"]);
    assert_eq!(note(&paper, "l2"), "1.69");
}

#[test]
fn cli_bad_input_exits_2_naming_file_and_line_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let (poses, mag) = write_inputs(dir.path());
    let out = dir.path().join("map.csv");
    let out_s = out.display().to_string();
    let check = |poses: &str, mag: &str, extra: &[&str], expect: &str| {
        let mut args = vec![
            "map", "build", "--poses", poses, "--mag", mag, "--out", &out_s,
        ];
        args.extend(extra);
        let o = maght(&args, None);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(expect), "expected '{expect}' in: {stderr}");
        assert!(!out.exists(), "an output file was left behind");
    };
    // A malformed magnetometer line: file and line named.
    let text = std::fs::read_to_string(&mag).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[4] = "1.0,abc,2,3".into();
    let bad_mag = dir.path().join("bad_mag.csv");
    std::fs::write(&bad_mag, lines.join("\n")).unwrap();
    check(&poses, &bad_mag.display().to_string(), &[], "bad_mag.csv:5");
    // A NaN in the poses.
    let text = std::fs::read_to_string(&poses).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[2] = "0.0666 NaN 1 1 0 0 0 1".into();
    let bad_poses = dir.path().join("bad_gt.tum");
    std::fs::write(&bad_poses, lines.join("\n")).unwrap();
    check(&bad_poses.display().to_string(), &mag, &[], "bad_gt.tum:3");
    // An empty magnetometer file (header only).
    let empty = dir.path().join("empty.csv");
    std::fs::write(&empty, "t,mx,my,mz\n").unwrap();
    check(&poses, &empty.display().to_string(), &[], "empty.csv");
    // Samples outside the poses' time span, and too few inside it.
    let late = dir.path().join("late.csv");
    std::fs::write(&late, "t,mx,my,mz\n1000,1,2,3\n1001,1,2,3\n").unwrap();
    check(&poses, &late.display().to_string(), &[], "late.csv");
    let few = dir.path().join("few.csv");
    std::fs::write(&few, "t,mx,my,mz\n1,1,2,3\n2,1,2,3\n").unwrap();
    check(&poses, &few.display().to_string(), &[], "at least 10");
    // Bad parameters.
    check(&poses, &mag, &["--l2=-1"], "l2");
    check(&poses, &mag, &["--lambda", "0"], "lambda");
    check(&poses, &mag, &["--overlap", "6,1,1"], "overlap");
    check(&poses, &mag, &["--domain", "5,5"], "domain");
    check(&poses, &mag, &["--max-std", "1e-9"], "max-std");
}
