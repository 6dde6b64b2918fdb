//! `maght demo`: the whole pipeline on a built-in building, no input files.

use super::common::{Ui, open_backend, write_json};
use anyhow::Result;
use clap::Args;
use maght::experiment::{Method, Trial, localize, score};
use maght::io::{results, tum};
use maght::plot::{TopView, cdf_chart, top_view};
use maght::sim::scene::{Mode, SceneKind};
use maght::{Backend, Localizer, Params};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `maght demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Where to write the simulated files, results and plots.
    #[arg(long, default_value = "demo-out")]
    pub out: PathBuf,
    /// Which implementation runs MagHT.
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    pub backend: Backend,
    /// Simulation seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Query duration (s): about one 12 m window per second of walking.
    #[arg(long, default_value_t = 360.0)]
    pub duration: f64,
    /// Skip the particle-filter comparison on the atrium.
    #[arg(long)]
    pub no_pf: bool,
}

#[derive(serde::Serialize)]
struct Row {
    what: String,
    windows: usize,
    found: usize,
    recall: f64,
    precision: f64,
    median_translation: f64,
    median_yaw_deg: f64,
    ms_per_window: f64,
}

/// Runs `maght demo`.
pub fn run(args: DemoArgs, ui: &Ui) -> Result<()> {
    let start = Instant::now();
    let params = Params::default();
    let trial = Trial {
        scene: SceneKind::Corridor,
        seed: args.seed,
        mode: Mode::Normal,
        duration: Some(args.duration),
        lambda: None,
        rate: None,
    };
    ui.info(format!(
        "simulating the corridor building (3 floors, staircases) and a {:.0} s walk ...",
        args.duration
    ));
    let sim = trial.simulate()?;
    // A walk too short for one window is an error of --duration, found
    // before any file is written.
    let recording = sim.query_recording(params.lambda)?;
    let n = match recording.require_windows(&params.windows()) {
        Ok(n) => n,
        Err(maght::Error::Input { .. }) => {
            return Err(maght::Error::param(
                "duration",
                format!(
                    "{} s walks {:.1} m, less than one {} m window: give a longer walk",
                    args.duration,
                    recording.path_length(),
                    params.length
                ),
            )
            .into());
        }
        Err(e) => return Err(e.into()),
    };
    std::fs::create_dir_all(&args.out)?;
    let data = args.out.join("corridor");
    sim.write(&data)?;
    ui.info(format!(
        "  map {} nodes, query {:.0} m; files in {}",
        sim.map.len(),
        sim.metadata.query.path_length,
        data.display()
    ));

    // MagHT on the chosen backend, timed as a batch (throughput).
    let localizer = Localizer::new(&sim.map, &params)?;
    let backend = open_backend(args.backend, &localizer, ui)?;
    let t = Instant::now();
    let found = backend.localizer.locate_recording(&recording)?;
    let batch_s = t.elapsed().as_secs_f64();
    results::write_results(&args.out.join("results.csv"), &found)?;
    tum::write_tum(
        &args.out.join("found.tum"),
        &results::found_poses_in_map(&found, &sim.query.odometry),
    )?;
    let (report, evals) = score(&sim, &found, Method::Maght);
    write_json(&args.out.join("eval.json"), &report)?;

    // The same windows with the paper's plain centroid and the particle
    // filter, each window timed on one thread.
    let mut rows = Vec::new();
    let mut cdf = Vec::new();
    for method in [Method::Maght, Method::MaghtPlain] {
        ui.info(format!("localizing {n} windows with {method} ..."));
        let (res, ms) = localize(&sim, method, &params)?;
        let (r, ev) = score(&sim, &res, method);
        cdf.push((
            method.to_string(),
            ev.iter()
                .filter(|e| e.correct)
                .filter_map(|e| e.translation_error)
                .collect::<Vec<_>>(),
        ));
        rows.push(Row {
            what: format!("corridor, {method}"),
            windows: r.evaluated,
            found: r.found,
            recall: r.recall,
            precision: r.precision,
            median_translation: r.translation.median,
            median_yaw_deg: r.yaw_deg.median,
            ms_per_window: ms,
        });
    }

    // Walking where the map has no data: every `found` is a false positive.
    ui.info("simulating a walk on an unmapped floor ...");
    let unmapped = Trial {
        mode: Mode::Unmapped,
        ..trial
    }
    .simulate()?;
    let (res, ms) = localize(&unmapped, Method::Maght, &params)?;
    let (r, _) = score(&unmapped, &res, Method::Maght);
    rows.push(Row {
        what: "corridor, maght, unmapped floor".into(),
        windows: r.evaluated,
        found: r.found,
        recall: f64::NAN,
        precision: if r.found == 0 { f64::NAN } else { r.precision },
        median_translation: f64::NAN,
        median_yaw_deg: f64::NAN,
        ms_per_window: ms,
    });

    // The particle filter is a 2-D method (the paper compares on the
    // atrium only): MagHT against it on the open hall, same windows.
    if !args.no_pf {
        ui.info("simulating the atrium and comparing with the particle filter ...");
        let atrium = Trial {
            scene: SceneKind::Atrium,
            mode: Mode::Normal,
            duration: Some(150.0),
            lambda: None,
            rate: None,
            ..trial
        }
        .simulate()?;
        for method in [Method::Maght, Method::Pf(1600)] {
            let (res, ms) = localize(&atrium, method, &params)?;
            let (r, _) = score(&atrium, &res, method);
            rows.push(Row {
                what: format!("atrium, {method}"),
                windows: r.evaluated,
                found: r.found,
                recall: r.recall,
                precision: r.precision,
                median_translation: r.translation.median,
                median_yaw_deg: r.yaw_deg.median,
                ms_per_window: ms,
            });
        }
    }

    // Pictures: the walk, the windows found (at their barycentre, mapped by
    // the estimate), and the error distributions.
    let nodes: Vec<(f64, f64, f64)> = sim
        .map
        .positions
        .iter()
        .zip(&sim.map.fields)
        .map(|(p, b)| (p.x, p.y, b.norm()))
        .collect();
    let gt: Vec<(f64, f64)> = sim
        .query
        .ground_truth
        .poses
        .iter()
        .step_by(10)
        .map(|p| (p.position.x, p.position.y))
        .collect();
    let (mut good, mut bad) = (Vec::new(), Vec::new());
    for (r, e) in found.iter().zip(&evals) {
        // Each found window at its middle sample, mapped by its estimate.
        let mid = sim.query.odometry.interpolate(0.5 * (r.t_start + r.t_end));
        if let (Some(p), Some(mid)) = (r.pose, mid) {
            let c = p.apply(mid.position);
            if e.correct {
                good.push((c.x, c.y))
            } else {
                bad.push((c.x, c.y))
            }
        }
    }
    top_view(
        &args.out.join("top_view.png"),
        "Corridor building: map (grey: |B|), walk, windows found (at their middle)",
        &TopView {
            nodes: &nodes,
            tracks: vec![("ground truth".into(), gt, 0)],
            markers: vec![
                ("found, correct".into(), good, 2),
                ("found, wrong".into(), bad, 1),
            ],
        },
    )?;
    cdf_chart(
        &args.out.join("error_cdf.png"),
        "Translation error of correct 12 m windows",
        "error (m)",
        &cdf,
    )?;
    write_json(&args.out.join("summary.json"), &rows)?;

    if !ui.quiet {
        println!(
            "\nmaght demo: corridor building, seed {}, {n} windows of 12 m\n",
            args.seed
        );
        println!(
            "| method | windows | found | recall | precision | median error | median yaw | ms/window (1 thread) |"
        );
        println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
        let num = |v: f64, d: usize| {
            if v.is_nan() {
                "–".to_string()
            } else {
                format!("{v:.d$}")
            }
        };
        for r in &rows {
            println!(
                "| {} | {} | {} | {} | {} | {} m | {}° | {:.3} |",
                r.what,
                r.windows,
                r.found,
                num(r.recall, 3),
                num(r.precision, 3),
                num(r.median_translation, 3),
                num(r.median_yaw_deg, 2),
                r.ms_per_window
            );
        }
        println!(
            "\npaper (real corridor data): recall 0.89, precision 1.00, median 0.16 m / 1.08°, 4.6 ms/window"
        );
        println!(
            "throughput: {n} windows in {:.3} s on {} = {:.0} windows/s",
            batch_s,
            backend.localizer.describe(),
            n as f64 / batch_s.max(1e-9)
        );
        println!(
            "wrote {}: results.csv, found.tum, eval.json, summary.json, top_view.png, error_cdf.png",
            args.out.display()
        );
        println!("total {:.1} s", start.elapsed().as_secs_f64());
    }
    Ok(())
}
