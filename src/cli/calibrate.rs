//! `maght calibrate`: fit the confidence model on simulated buildings and
//! choose the rejection threshold, with held-out seeds to check both.

use super::common::{ParamArgs, Ui, set_jobs, write_json};
use anyhow::Result;
use clap::Args;
use maght::confidence::{ConfidenceModel, fit, reliability};
use maght::experiment::{Labelled, Trial, labelled_windows};
use maght::plot::{Scale, Series, line_chart};
use maght::sim::scene::{Mode, SceneKind};
use serde::Serialize;
use std::path::PathBuf;

/// Arguments of `maght calibrate`.
#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// Buildings.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "corridor,atrium,offices"
    )]
    pub scene: Vec<SceneKind>,
    /// Modes (every scene in every mode).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "normal,unmapped,changed"
    )]
    pub modes: Vec<Mode>,
    /// Seeds the model is fitted on.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub seeds: Vec<u64>,
    /// Held-out seeds the model is checked on.
    #[arg(long, value_delimiter = ',', default_value = "3")]
    pub test_seeds: Vec<u64>,
    /// Window lengths (m).
    #[arg(long, value_delimiter = ',', default_value = "12")]
    pub lengths: Vec<f64>,
    /// Query duration (s) [default: the scene's].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Largest false-positive rate on unmapped walks (fraction of windows).
    #[arg(long, default_value_t = 0.005)]
    pub max_unmapped_fp: f64,
    /// Smallest precision in mapped areas.
    #[arg(long, default_value_t = 0.95)]
    pub min_precision: f64,
    /// Ridge penalty of the logistic fit: larger gives softer, better
    /// calibrated probabilities when the features separate the classes.
    #[arg(long, default_value_t = 1.0)]
    pub ridge: f64,
    /// Output folder: model.json, calibration.json, calibration.md,
    /// windows.csv (every window with a cluster, its features and label), PNGs.
    #[arg(long)]
    pub out: PathBuf,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    #[command(flatten)]
    pub params: ParamArgs,
}

/// Windows of one (scene, mode) group.
struct Group {
    scene: SceneKind,
    mode: Mode,
    test: bool,
    windows: usize,
    inside: usize,
    labelled: Vec<Labelled>,
}

/// Counts of a set of groups at one threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
struct Rates {
    threshold: f64,
    windows: usize,
    inside: usize,
    found: usize,
    correct: usize,
    recall: f64,
    precision: f64,
    false_positive_rate: f64,
}

fn rates(groups: &[&Group], model: &ConfidenceModel, threshold: f64) -> Rates {
    let (mut windows, mut inside, mut found, mut correct) = (0, 0, 0, 0);
    for g in groups {
        windows += g.windows;
        inside += g.inside;
        for l in &g.labelled {
            if model.probability(&l.features) >= threshold {
                found += 1;
                correct += l.correct as usize;
            }
        }
    }
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    Rates {
        threshold,
        windows,
        inside,
        found,
        correct,
        recall: ratio(correct, inside),
        precision: if found == 0 {
            1.0
        } else {
            ratio(correct, found)
        },
        false_positive_rate: ratio(found - correct, windows),
    }
}

/// Runs `maght calibrate`.
pub fn run(args: CalibrateArgs, ui: &Ui) -> Result<()> {
    set_jobs(args.jobs)?;
    let params = args.params.params()?;
    let mut groups: Vec<Group> = Vec::new();
    for &scene in &args.scene {
        for &mode in &args.modes {
            for (&seed, test) in args
                .seeds
                .iter()
                .map(|s| (s, false))
                .chain(args.test_seeds.iter().map(|s| (s, true)))
            {
                let trial = Trial {
                    scene,
                    seed,
                    mode,
                    duration: args.duration,
                };
                let sim = trial.simulate()?;
                for &length in &args.lengths {
                    let (labelled, windows, inside) =
                        labelled_windows(&trial, &sim, &params, length)?;
                    ui.info(format!(
                        "{} {:?} seed {seed} {length} m: {windows} windows, {inside} inside, {} with a cluster, {} correct",
                        scene.name(),
                        mode,
                        labelled.len(),
                        labelled.iter().filter(|l| l.correct).count()
                    ));
                    match groups
                        .iter_mut()
                        .find(|g| g.scene == scene && g.mode == mode && g.test == test)
                    {
                        Some(g) => {
                            g.windows += windows;
                            g.inside += inside;
                            g.labelled.extend(labelled);
                        }
                        None => groups.push(Group {
                            scene,
                            mode,
                            test,
                            windows,
                            inside,
                            labelled,
                        }),
                    }
                }
            }
        }
    }
    let train: Vec<(maght::confidence::Features, bool)> = groups
        .iter()
        .filter(|g| !g.test)
        .flat_map(|g| g.labelled.iter().map(|l| (l.features, l.correct)))
        .collect();
    let model = fit(&train, args.ridge);
    ui.info(format!("fitted on {} windows: {model:?}", train.len()));

    // The operating point: the lowest threshold meeting both goals in every
    // scene on the training seeds (not only pooled: a quiet scene must not
    // hide a noisy one).
    let thresholds: Vec<f64> = (0..=99).map(|i| i as f64 / 100.0).collect();
    let fit_groups: Vec<&Group> = groups.iter().filter(|g| !g.test).collect();
    let meets = |t: f64| {
        fit_groups.iter().all(|g| {
            let r = rates(&[g], &model, t);
            if g.mode == Mode::Unmapped {
                r.false_positive_rate <= args.max_unmapped_fp
            } else {
                r.precision >= args.min_precision
            }
        })
    };
    let threshold = thresholds
        .iter()
        .copied()
        .find(|&t| meets(t))
        .unwrap_or(0.99);
    ui.info(format!("operating point: min-confidence {threshold:.2}"));

    #[derive(Serialize)]
    struct GroupReport {
        scene: &'static str,
        mode: Mode,
        held_out: bool,
        without_rejection: Rates,
        with_rejection: Rates,
    }
    let mut table = Vec::new();
    for g in &groups {
        table.push(GroupReport {
            scene: g.scene.name(),
            mode: g.mode,
            held_out: g.test,
            without_rejection: rates(&[g], &model, 0.0),
            with_rejection: rates(&[g], &model, threshold),
        });
    }
    let test_pred: Vec<(f64, bool)> = groups
        .iter()
        .filter(|g| g.test)
        .flat_map(|g| {
            g.labelled
                .iter()
                .map(|l| (model.probability(&l.features), l.correct))
        })
        .collect();
    let bins = reliability(&test_pred, 10);

    // Precision-recall curves over the threshold, per scene (mapped modes,
    // held-out seeds).
    let mut pr_series = Vec::new();
    let mut pr_rows = Vec::new();
    for &scene in &args.scene {
        let gs: Vec<&Group> = groups
            .iter()
            .filter(|g| g.test && g.scene == scene && g.mode != Mode::Unmapped)
            .collect();
        let points: Vec<Rates> = thresholds
            .iter()
            .step_by(5)
            .map(|&t| rates(&gs, &model, t))
            .collect();
        pr_series.push(Series {
            name: scene.name().into(),
            points: points.iter().map(|r| (r.recall, r.precision)).collect(),
        });
        pr_rows.push((scene.name(), points));
    }
    std::fs::create_dir_all(&args.out)?;
    let csv_path = args.out.join("windows.csv");
    maght::io::write_atomic(&csv_path, |w| {
        let io = |e| maght::Error::io(&csv_path, e);
        writeln!(w, "scene,mode,seed,held_out,length,correct,inside,probability,inlier_fraction,residual_rms,coverage,cluster_per_sample,runner_up_ratio,log_votes_per_sample,agreement,variation").map_err(io)?;
        for g in &groups {
            for l in &g.labelled {
                let f = &l.features;
                writeln!(
                    w,
                    "{},{:?},{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                    g.scene.name(),
                    g.mode,
                    l.trial.seed,
                    g.test,
                    l.length,
                    l.correct,
                    l.inside,
                    model.probability(f),
                    f.inlier_fraction,
                    f.residual_rms,
                    f.coverage,
                    f.cluster_per_sample,
                    f.runner_up_ratio,
                    f.log_votes_per_sample,
                    f.agreement,
                    f.variation
                )
                .map_err(io)?;
            }
        }
        Ok(())
    })?;
    line_chart(
        &args.out.join("precision_recall.png"),
        "Precision-recall over --min-confidence (held-out seeds)",
        "recall",
        "precision",
        &pr_series,
        (Scale::Linear, Scale::Linear),
        None,
    )?;
    line_chart(
        &args.out.join("reliability.png"),
        "Reliability of the confidence (held-out seeds)",
        "predicted probability",
        "observed fraction correct",
        &[
            Series {
                name: "maght".into(),
                points: bins.iter().map(|b| (b.predicted, b.observed)).collect(),
            },
            Series {
                name: "ideal".into(),
                points: vec![(0.0, 0.0), (1.0, 1.0)],
            },
        ],
        (Scale::Linear, Scale::Linear),
        Some((0.0, 1.02)),
    )?;

    #[derive(Serialize)]
    struct ModelFile {
        model: ConfidenceModel,
        min_confidence: f64,
    }
    write_json(
        &args.out.join("model.json"),
        &ModelFile {
            model,
            min_confidence: threshold,
        },
    )?;
    // `--confidence-model` takes the model alone.
    write_json(&args.out.join("confidence_model.json"), &model)?;
    #[derive(Serialize)]
    struct Report<'a> {
        command: String,
        model: ConfidenceModel,
        min_confidence: f64,
        groups: &'a [GroupReport],
        reliability: &'a [maght::confidence::ReliabilityBin],
    }
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    write_json(
        &args.out.join("calibration.json"),
        &Report {
            command: command.clone(),
            model,
            min_confidence: threshold,
            groups: &table,
            reliability: &bins,
        },
    )?;

    let mut md =
        format!("<!-- {command} -->\n\nOperating point: `--min-confidence {threshold:.2}`.\n\n");
    md.push_str("| scene | mode | seeds | windows | inside | recall before → after | precision before → after | FP rate before → after |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for r in &table {
        let (a, b) = (&r.without_rejection, &r.with_rejection);
        md.push_str(&format!(
            "| {} | {:?} | {} | {} | {} | {:.3} → {:.3} | {:.3} → {:.3} | {:.4} → {:.4} |\n",
            r.scene,
            r.mode,
            if r.held_out { "held out" } else { "fit" },
            a.windows,
            a.inside,
            a.recall,
            b.recall,
            a.precision,
            b.precision,
            a.false_positive_rate,
            b.false_positive_rate
        ));
    }
    md.push_str("\nReliability (held-out seeds):\n\n| predicted | windows | mean predicted | observed |\n| --- | --- | --- | --- |\n");
    for b in &bins {
        md.push_str(&format!(
            "| {:.1}–{:.1} | {} | {:.3} | {:.3} |\n",
            b.lo, b.hi, b.count, b.predicted, b.observed
        ));
    }
    md.push_str("\nPrecision–recall over the threshold (held-out seeds, mapped modes):\n\n| scene | threshold | recall | precision |\n| --- | --- | --- | --- |\n");
    for (scene, points) in &pr_rows {
        for r in points.iter().step_by(2) {
            md.push_str(&format!(
                "| {scene} | {:.2} | {:.3} | {:.3} |\n",
                r.threshold, r.recall, r.precision
            ));
        }
    }
    maght::io::write_atomic(&args.out.join("calibration.md"), |w| {
        w.write_all(md.as_bytes())
            .map_err(|e| maght::Error::io(args.out.join("calibration.md"), e))
    })?;
    if !ui.quiet {
        print!("{md}");
    }
    Ok(())
}
