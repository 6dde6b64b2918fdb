//! Diagnoses a GP map built from a simulated survey against the true field:
//!
//! ```sh
//! maght simulate --scene corridor --seed 1 --out DIR
//! cargo run --release --example gp_diagnose -- corridor 1 DIR [KEY=VALUE ...]
//! ```
//!
//! KEY=VALUE overrides the build parameters: `l2`, `se`, `noise`, `lin`,
//! `basis`, `margin`, `max_std`, and `holdout=0|1` (skip/run the held-out
//! fits, default 1), `exact=0|1` (the exact-GP check, default 1).
//!
//! Prints: the survey's frame check (placed samples against the true field
//! at their positions), the training residual, the held-out RMSE (every 10th
//! sample, and every 10th 2-second block), and, at the nodes of `DIR/map.csv`
//! (the lattice of the true map), the GP map's error against the true field
//! and its posterior std, binned by distance to the nearest survey sample
//! and by vertical offset from it, with the std calibration and what the
//! `max_std` filter keeps. Finally the reduced-rank posterior of one small
//! patch against the exact GP on the same samples.

use maght::io::{mag_csv, map_csv, tum};
use maght::map::build::{BuildParams, TiledGp};
use maght::map::gp::{Basis, Domain, NormalEquations};
use maght::recording::{PlacedSample, Recording};
use maght::sim::scene::{Scene, SceneKind};
use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};
use std::collections::HashMap;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Instant;

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn pct(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

/// Per-component RMS error (µT) of `tgp` at `samples` against `truth`.
fn residual(tgp: &TiledGp, pts: &[Vector3<f64>], truth: &[Vector3<f64>]) -> (f64, f64) {
    let mut e = Vec::new();
    let mut s = Vec::new();
    for (p, t) in pts.iter().zip(truth) {
        if let Some((m, sd)) = tgp.predict(p) {
            e.push((m - t).norm() / 3f64.sqrt());
            s.push(sd);
        }
    }
    (rms(&e), pct(&s, 0.5))
}

/// Nearest survey point (grid hash with cell `c`), brute force over
/// neighbouring cells growing until found.
struct Nearest {
    c: f64,
    cells: HashMap<[i64; 3], Vec<Vector3<f64>>>,
}

impl Nearest {
    fn new(points: &[Vector3<f64>], c: f64) -> Self {
        let mut cells: HashMap<[i64; 3], Vec<Vector3<f64>>> = HashMap::new();
        for p in points {
            cells.entry(Self::key(p, c)).or_default().push(*p);
        }
        Nearest { c, cells }
    }
    fn key(p: &Vector3<f64>, c: f64) -> [i64; 3] {
        [0, 1, 2].map(|d| (p[d] / c).floor() as i64)
    }
    fn nearest(&self, p: &Vector3<f64>) -> Option<Vector3<f64>> {
        let k = Self::key(p, self.c);
        for r in 1..8i64 {
            let mut best: Option<(f64, Vector3<f64>)> = None;
            for i in -r..=r {
                for j in -r..=r {
                    for l in -r..=r {
                        if let Some(v) = self.cells.get(&[k[0] + i, k[1] + j, k[2] + l]) {
                            for q in v {
                                let d = (q - p).norm();
                                if best.is_none_or(|b| d < b.0) {
                                    best = Some((d, *q));
                                }
                            }
                        }
                    }
                }
            }
            if let Some((d, q)) = best
                && d <= (r as f64) * self.c
            {
                return Some(q);
            }
        }
        None
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let kind = SceneKind::from_str(&args[1]).map_err(|e| format!("{e:?}"))?;
    let seed: u64 = args[2].parse()?;
    let dir = PathBuf::from(&args[3]);
    let mut params = BuildParams::default();
    let (mut holdout, mut exact) = (true, true);
    for kv in &args[4..] {
        let (k, v) = kv.split_once('=').ok_or("KEY=VALUE")?;
        let x: f64 = v.parse()?;
        match k {
            "l2" => params.hyper.l2 = x,
            "se" => params.hyper.sigma2_se = x,
            "noise" => params.hyper.sigma2_noise = x,
            "lin" => params.hyper.sigma2_lin = x,
            "basis" => params.basis = Some(x as usize),
            "margin" => params.margin = Some(x),
            "max_std" => params.max_std = Some(x),
            "holdout" => holdout = x != 0.0,
            "exact" => exact = x != 0.0,
            _ => return Err(format!("unknown key {k}").into()),
        }
    }
    println!(
        "params: {:?} basis {:?} margin {:.2}",
        params.hyper,
        params.basis,
        params.margin()
    );
    let scene = Scene::build(kind, seed);
    let poses = tum::read_tum(&dir.join("mapping/gt.tum"))?;
    let mag = mag_csv::read_mag(&dir.join("mapping/mag.csv"))?;
    let rec = Recording::new(
        &poses,
        &mag,
        &UnitQuaternion::identity(),
        0.5,
        &dir.join("mapping/mag.csv"),
    )?;
    let path_length = rec.path_length();
    let samples = rec.samples;
    let spos: Vec<Vector3<f64>> = samples.iter().map(|s| s.position).collect();
    let strue = scene.field.field_at_many(&spos);
    let zs: Vec<f64> = spos.iter().map(|p| p.z).collect();
    println!(
        "survey: {} samples, {:.0} m; z p5 {:.2} p50 {:.2} p95 {:.2}",
        samples.len(),
        path_length,
        pct(&zs, 0.05),
        pct(&zs, 0.5),
        pct(&zs, 0.95)
    );

    // 4. Frame check: measured field rotated to w against the truth there.
    let fe: Vec<f64> = samples
        .iter()
        .zip(&strue)
        .map(|(s, t)| (s.field - t).norm() / 3f64.sqrt())
        .collect();
    let mean_err: Vector3<f64> = samples
        .iter()
        .zip(&strue)
        .map(|(s, t)| s.field - t)
        .sum::<Vector3<f64>>()
        / samples.len() as f64;
    println!(
        "frame check: placed sample - true field, per-component RMS {:.3} µT (p90 {:.3}), mean {:?}",
        rms(&fe),
        pct(&fe, 0.9),
        mean_err.as_slice()
    );
    let tv: Vec<f64> = strue.iter().map(|b| b.norm()).collect();
    println!(
        "true field at survey: |B| p5 {:.1} p50 {:.1} p95 {:.1}",
        pct(&tv, 0.05),
        pct(&tv, 0.5),
        pct(&tv, 0.95)
    );

    // 1. Training residual.
    let t0 = Instant::now();
    let tgp = TiledGp::fit(&samples, &params)?;
    println!(
        "fit: {} tiles in {:.1} s",
        tgp.tiles().len(),
        t0.elapsed().as_secs_f64()
    );
    let sub: Vec<usize> = (0..samples.len()).step_by(7).collect();
    let pts: Vec<Vector3<f64>> = sub.iter().map(|&i| spos[i]).collect();
    let meas: Vec<Vector3<f64>> = sub.iter().map(|&i| samples[i].field).collect();
    let tru: Vec<Vector3<f64>> = sub.iter().map(|&i| strue[i]).collect();
    let (r_meas, sd_train) = residual(&tgp, &pts, &meas);
    let (r_true, _) = residual(&tgp, &pts, &tru);
    println!(
        "training residual (per component): vs measured {r_meas:.3} µT, vs true {r_true:.3} µT, median std {sd_train:.3}"
    );

    // Held-out fits.
    if holdout {
        for (name, hold) in [
            (
                "every 10th sample",
                Box::new(|i: usize, _s: &PlacedSample| i % 10 == 0)
                    as Box<dyn Fn(usize, &PlacedSample) -> bool>,
            ),
            (
                "every 10th 2 s block",
                Box::new(|_i: usize, s: &PlacedSample| (s.t / 2.0).floor() as i64 % 10 == 0),
            ),
        ] {
            let (train, test): (Vec<usize>, Vec<usize>) =
                (0..samples.len()).partition(|&i| !hold(i, &samples[i]));
            let tr: Vec<PlacedSample> = train.iter().map(|&i| samples[i]).collect();
            let g = TiledGp::fit(&tr, &params)?;
            let test: Vec<usize> = test.into_iter().step_by(3).collect();
            let pts: Vec<Vector3<f64>> = test.iter().map(|&i| spos[i]).collect();
            let tru: Vec<Vector3<f64>> = test.iter().map(|&i| strue[i]).collect();
            let (r, sd) = residual(&g, &pts, &tru);
            println!(
                "held-out ({name}, {} points): RMSE vs true {r:.3} µT per component, median std {sd:.3}",
                pts.len()
            );
        }
    }

    // 2. Lattice nodes of the true map.
    let truemap = map_csv::read_map(&dir.join("map.csv"))?;
    let nodes = truemap.positions.clone();
    let ntrue = scene.field.field_at_many(&nodes);
    let near = Nearest::new(&spos, 0.5);
    struct Node {
        d: f64,
        dh: f64,
        dz: f64,
        err: f64,
        std: f64,
    }
    let mut rows = Vec::new();
    for (p, t) in nodes.iter().zip(&ntrue) {
        let Some((m, sd)) = tgp.predict(p) else {
            continue;
        };
        let q = near.nearest(p).unwrap_or(Vector3::repeat(f64::INFINITY));
        let r = p - q;
        rows.push(Node {
            d: r.norm(),
            dh: r.xy().norm(),
            dz: r.z,
            err: (m - t).norm() / 3f64.sqrt(),
            std: sd,
        });
    }
    let err: Vec<f64> = rows.iter().map(|r| r.err).collect();
    println!(
        "lattice: {} of {} true-map nodes covered; per-component error median {:.2} p90 {:.2} RMS {:.2} µT; std median {:.2}",
        rows.len(),
        nodes.len(),
        pct(&err, 0.5),
        pct(&err, 0.9),
        rms(&err),
        pct(&rows.iter().map(|r| r.std).collect::<Vec<_>>(), 0.5)
    );
    let report = |title: &str, key: &dyn Fn(&Node) -> f64, edges: &[f64]| {
        println!("  by {title}:");
        println!(
            "    bin            n   err_med  err_p90  err_rms  std_med  z_rms  kept(std<max)  kept_err_rms"
        );
        for w in edges.windows(2) {
            let b: Vec<&Node> = rows
                .iter()
                .filter(|r| key(r) >= w[0] && key(r) < w[1])
                .collect();
            if b.is_empty() {
                continue;
            }
            let e: Vec<f64> = b.iter().map(|r| r.err).collect();
            let z: Vec<f64> = b.iter().map(|r| r.err / r.std).collect();
            let kept: Vec<f64> = b
                .iter()
                .filter(|r| r.std < params.max_std())
                .map(|r| r.err)
                .collect();
            println!(
                "    [{:5.2},{:5.2}) {:6} {:8.2} {:8.2} {:8.2} {:8.2} {:6.2} {:8} {:12.2}",
                w[0],
                w[1],
                b.len(),
                pct(&e, 0.5),
                pct(&e, 0.9),
                rms(&e),
                pct(&b.iter().map(|r| r.std).collect::<Vec<_>>(), 0.5),
                rms(&z),
                kept.len(),
                rms(&kept)
            );
        }
    };
    report(
        "3-D distance to nearest survey sample (m)",
        &|r| r.d,
        &[0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.5, 2.0, 3.0, 1e9],
    );
    report(
        "horizontal distance to it (m)",
        &|r| r.dh,
        &[0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.5, 2.0, 1e9],
    );
    report(
        "node z minus its z (m)",
        &|r| r.dz,
        &[-9.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 9.0],
    );
    // The query walk: what the localizer will look the map up at.
    let q = tum::read_tum(&dir.join("gt.tum"))?;
    let qp: Vec<Vector3<f64>> = q.poses.iter().step_by(15).map(|p| p.position).collect();
    let qt = scene.field.field_at_many(&qp);
    let (mut qd, mut qe, mut qs, mut qz) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (p, t) in qp.iter().zip(&qt) {
        let n = near.nearest(p).unwrap_or(Vector3::repeat(f64::INFINITY));
        qd.push((p - n).norm());
        qz.push(p.z - n.z);
        if let Some((m, sd)) = tgp.predict(p) {
            qe.push((m - t).norm() / 3f64.sqrt());
            qs.push(sd);
        }
    }
    println!(
        "query walk ({} poses): distance to survey median {:.2} p90 {:.2}; z - survey z median {:.2}; GP error there median {:.2} p90 {:.2} RMS {:.2}; std median {:.2}, {:.0}% below max_std",
        qp.len(),
        pct(&qd, 0.5),
        pct(&qd, 0.9),
        pct(&qz, 0.5),
        pct(&qe, 0.5),
        pct(&qe, 0.9),
        rms(&qe),
        pct(&qs, 0.5),
        100.0 * qs.iter().filter(|&&s| s < params.max_std()).count() as f64
            / qs.len().max(1) as f64
    );
    let kept: Vec<&Node> = rows.iter().filter(|r| r.std < params.max_std()).collect();
    let ke: Vec<f64> = kept.iter().map(|r| r.err).collect();
    println!(
        "kept by max_std {}: {} nodes, error median {:.2} p90 {:.2} RMS {:.2}",
        params.max_std(),
        kept.len(),
        pct(&ke, 0.5),
        pct(&ke, 0.9),
        rms(&ke)
    );

    // Exact GP against the reduced-rank one on a small patch.
    if exact {
        let c = spos[spos.len() / 3];
        let patch: Vec<usize> = (0..samples.len())
            .filter(|&i| (spos[i] - c).xy().norm() < 2.0 && (spos[i] - c).z.abs() < 1.0)
            .step_by(4)
            .take(300)
            .collect();
        let n = patch.len();
        let h = params.hyper;
        let mut k = DMatrix::zeros(3 * n, 3 * n);
        for (a, &i) in patch.iter().enumerate() {
            for (b, &j) in patch.iter().enumerate() {
                let kk = h.field_covariance(&spos[i], &spos[j]);
                k.view_mut((3 * a, 3 * b), (3, 3)).copy_from(&kk);
            }
        }
        let mut ky = k.clone();
        for d in 0..3 * n {
            ky[(d, d)] += h.sigma2_noise;
        }
        let chol = ky.cholesky().ok_or("exact GP not PD")?;
        let y = DVector::from_iterator(
            3 * n,
            patch
                .iter()
                .flat_map(|&i| samples[i].field.iter().cloned().collect::<Vec<_>>()),
        );
        let alpha = chol.solve(&y);
        // Reduced-rank GP of the same samples on one box around them.
        let half = Vector3::new(2.0, 2.0, 1.0) + Vector3::repeat(params.margin());
        let basis = Basis::new(Domain { center: c, half }, params.basis.unwrap_or(512))?;
        let mut ne = NormalEquations::new(basis);
        for &i in &patch {
            ne.push(&spos[i], &samples[i].field);
        }
        let post = ne.finish().posterior(&h)?;
        println!(
            "exact GP vs reduced-rank on {n} samples within 2 m of {:?}:",
            c.as_slice()
        );
        println!(
            "    offset (m)        exact std  rr std  exact err  rr err (per component, vs true)"
        );
        for off in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.3, 0.0, 0.0),
            Vector3::new(0.0, 0.6, 0.0),
            Vector3::new(0.0, 0.0, -0.5),
            Vector3::new(0.0, 1.2, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
        ] {
            let x = c + off;
            let mut kx = DMatrix::zeros(3 * n, 3);
            for (a, &i) in patch.iter().enumerate() {
                kx.view_mut((3 * a, 0), (3, 3))
                    .copy_from(&h.field_covariance(&spos[i], &x));
            }
            let mean = kx.transpose() * &alpha;
            let v = chol.solve(&kx);
            let cov = h.field_covariance(&x, &x) - kx.transpose() * v;
            let std = (cov.trace() / 3.0).sqrt();
            let t = scene.field.field_at(&x);
            let em = (Vector3::new(mean[0], mean[1], mean[2]) - t).norm() / 3f64.sqrt();
            let p = post.predict(&x);
            let er = (p.mean - t).norm() / 3f64.sqrt();
            println!(
                "    {:?} {:9.3} {:7.3} {:10.3} {:7.3}",
                off.as_slice(),
                std,
                p.std(),
                em,
                er
            );
        }
    }
    Ok(())
}
