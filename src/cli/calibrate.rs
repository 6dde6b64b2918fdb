//! `maght calibrate`: fit the confidence model on simulated buildings and
//! choose the rejection threshold, with held-out seeds to check both.

use super::common::{ParamArgs, Ui, set_jobs, write_json};
use anyhow::Result;
use clap::Args;
use maght::confidence::ConfidenceModel;
use maght::confidence::calibration::{Calibration, Goals, Group, GroupReport, ReliabilityBin};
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

/// The labelled windows of one (scene, mode, fit or held out) group, with
/// their trial for `windows.csv`.
struct Labels {
    group: Group,
    windows: Vec<Labelled>,
}

/// The name a mode is known by on the command line and in the reports.
fn mode_name(mode: Mode) -> String {
    format!("{mode:?}").to_lowercase()
}

/// Runs `maght calibrate`.
pub fn run(args: CalibrateArgs, ui: &Ui) -> Result<()> {
    set_jobs(args.jobs)?;
    let params = args.params.params()?;
    let mut groups: Vec<Labels> = Vec::new();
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
                    let (name, kind) = (scene.name().to_string(), mode_name(mode));
                    let pairs = labelled.iter().map(|l| (l.features, l.correct));
                    match groups.iter_mut().find(|g| {
                        g.group.scene == name && g.group.mode == kind && g.group.held_out == test
                    }) {
                        Some(g) => {
                            g.group.windows += windows;
                            g.group.inside += inside;
                            g.group.labelled.extend(pairs);
                            g.windows.extend(labelled);
                        }
                        None => groups.push(Labels {
                            group: Group {
                                scene: name,
                                mode: kind,
                                unmapped: mode == Mode::Unmapped,
                                held_out: test,
                                windows,
                                inside,
                                labelled: pairs.collect(),
                            },
                            windows: labelled,
                        }),
                    }
                }
            }
        }
    }
    let all: Vec<Group> = groups.iter().map(|g| g.group.clone()).collect();
    let goals = Goals {
        max_unmapped_fp: args.max_unmapped_fp,
        min_precision: args.min_precision,
    };
    let calibration = Calibration::run(&all, &goals, args.ridge);
    let (model, threshold) = (calibration.model, calibration.min_confidence);
    ui.info(format!(
        "fitted on {} windows: {model:?}",
        all.iter()
            .filter(|g| !g.held_out)
            .map(|g| g.labelled.len())
            .sum::<usize>()
    ));
    ui.info(format!("operating point: min-confidence {threshold:.2}"));

    std::fs::create_dir_all(&args.out)?;
    let csv_path = args.out.join("windows.csv");
    maght::io::write_atomic(&csv_path, |w| {
        let io = |e| maght::Error::io(&csv_path, e);
        writeln!(w, "scene,mode,seed,held_out,length,correct,inside,probability,inlier_fraction,residual_rms,coverage,cluster_per_sample,runner_up_ratio,log_votes_per_sample,agreement,variation").map_err(io)?;
        for g in &groups {
            for l in &g.windows {
                let f = &l.features;
                writeln!(
                    w,
                    "{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                    g.group.scene,
                    g.group.mode,
                    l.trial.seed,
                    g.group.held_out,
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
    let pr_series: Vec<Series> = calibration
        .precision_recall
        .iter()
        .map(|(scene, points)| Series {
            name: scene.clone(),
            points: points.iter().map(|r| (r.recall, r.precision)).collect(),
        })
        .collect();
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
                points: calibration
                    .reliability
                    .iter()
                    .map(|b| (b.predicted, b.observed))
                    .collect(),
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
        reliability: &'a [ReliabilityBin],
    }
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    write_json(
        &args.out.join("calibration.json"),
        &Report {
            command: command.clone(),
            model,
            min_confidence: threshold,
            groups: &calibration.groups,
            reliability: &calibration.reliability,
        },
    )?;
    let md = calibration.markdown(&command);
    maght::io::write_atomic(&args.out.join("calibration.md"), |w| {
        w.write_all(md.as_bytes())
            .map_err(|e| maght::Error::io(args.out.join("calibration.md"), e))
    })?;
    if !ui.quiet {
        print!("{md}");
    }
    Ok(())
}
