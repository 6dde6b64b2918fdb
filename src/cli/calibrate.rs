//! `maght calibrate`: fit the confidence model on simulated buildings and
//! choose the rejection threshold, with held-out seeds to check both.

use super::common::{ParamArgs, Ui, set_jobs, write_json};
use anyhow::Result;
use clap::Args;
use maght::confidence::ConfidenceModel;
use maght::confidence::calibration::{Calibration, Goals, Group, GroupReport, ReliabilityBin};
use maght::experiment::{Labelled, LabelledRecording, Trial, label_recording, labelled_windows};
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
    /// Map lattice steps (m) the buildings are simulated with [default: each
    /// scene's own: 0.5, the lab 0.1].
    #[arg(long, value_delimiter = ',')]
    pub lambdas: Vec<f64>,
    /// Magnetometer rates (Hz) the buildings are simulated with.
    #[arg(long, value_delimiter = ',', default_value = "100")]
    pub rates: Vec<f64>,
    /// Recordings with ground truth to fit on as well: folders holding
    /// `map.csv`, `odo.tum`, `mag.csv` and `gt.tum` (as `maght simulate` and
    /// `maght import` write them).
    #[arg(long, value_delimiter = ',')]
    pub fit_dirs: Vec<PathBuf>,
    /// Recordings with ground truth (folders as for `--fit-dirs`) that the
    /// model is checked on only: the transfer to data it has not seen.
    #[arg(long, value_delimiter = ',')]
    pub check_dirs: Vec<PathBuf>,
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

/// A recording folder's name in the reports: its last two components
/// (`kok2024/eight`).
fn recording_name(dir: &std::path::Path) -> String {
    let parts: Vec<String> = dir
        .components()
        .rev()
        .take(2)
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    parts.into_iter().rev().collect::<Vec<_>>().join("/")
}

/// The name a mode is known by on the command line and in the reports.
fn mode_name(mode: Mode) -> String {
    format!("{mode:?}").to_lowercase()
}

/// Runs `maght calibrate`.
pub fn run(args: CalibrateArgs, ui: &Ui) -> Result<()> {
    set_jobs(args.jobs)?;
    let params = args.params.params()?;
    // Bad goals fail before any work (NaN, negative or infinite values
    // would otherwise give a zero or NaN model without a word).
    maght::validate::fraction("max_unmapped_fp", args.max_unmapped_fp)?;
    maght::validate::fraction("min_precision", args.min_precision)?;
    maght::validate::non_negative("ridge", args.ridge)?;
    let mut groups: Vec<Labels> = Vec::new();
    let mut add =
        |name: String, mode: &str, unmapped: bool, held_out: bool, l: LabelledRecording| {
            ui.info(format!(
                "{name} {mode}{}: {} windows, {} inside, {} with a cluster, {} correct",
                if held_out { " (held out)" } else { "" },
                l.evaluated,
                l.inside,
                l.windows.len(),
                l.windows.iter().filter(|w| w.correct).count()
            ));
            let pairs = l.windows.iter().map(|w| (w.features, w.correct));
            match groups.iter_mut().find(|g| {
                g.group.scene == name && g.group.mode == mode && g.group.held_out == held_out
            }) {
                Some(g) => {
                    g.group.windows += l.evaluated;
                    g.group.inside += l.inside;
                    g.group.labelled.extend(pairs);
                    g.windows.extend(l.windows);
                }
                None => groups.push(Labels {
                    group: Group {
                        scene: name,
                        mode: mode.to_string(),
                        unmapped,
                        held_out,
                        windows: l.evaluated,
                        inside: l.inside,
                        labelled: pairs.collect(),
                    },
                    windows: l.windows,
                }),
            }
        };
    let many = args.lambdas.len() > 1 || args.rates.len() > 1 || args.lengths.len() > 1;
    for &scene in &args.scene {
        let lambdas = if args.lambdas.is_empty() {
            vec![scene.default_lambda()]
        } else {
            args.lambdas.clone()
        };
        for &mode in &args.modes {
            for (&seed, test) in args
                .seeds
                .iter()
                .map(|s| (s, false))
                .chain(args.test_seeds.iter().map(|s| (s, true)))
            {
                for &lambda in &lambdas {
                    for &rate in &args.rates {
                        let trial = Trial {
                            scene,
                            seed,
                            mode,
                            duration: args.duration,
                            lambda: Some(lambda),
                            rate: Some(rate),
                        };
                        let sim = trial.simulate()?;
                        for &length in &args.lengths {
                            // One group per condition when conditions vary, so
                            // that the report shows where the model transfers.
                            let name = if many {
                                format!("{} λ{lambda} {length}m {rate}Hz", scene.name())
                            } else {
                                scene.name().to_string()
                            };
                            let labelled = labelled_windows(&sim, &params, length)?;
                            add(
                                name,
                                &mode_name(mode),
                                mode == Mode::Unmapped,
                                test,
                                labelled,
                            );
                        }
                    }
                }
            }
        }
    }
    for (dir, held_out) in args
        .fit_dirs
        .iter()
        .map(|d| (d, false))
        .chain(args.check_dirs.iter().map(|d| (d, true)))
    {
        let map = maght::io::map_csv::read_map(&dir.join("map.csv"))?;
        let odometry = maght::io::tum::read_tum(&dir.join("odo.tum"))?;
        let mag = maght::io::mag_csv::read_mag(&dir.join("mag.csv"))?;
        let truth = maght::io::tum::read_tum(&dir.join("gt.tum"))?;
        let name = recording_name(dir);
        for &length in &args.lengths {
            let labelled = label_recording(
                &map,
                &odometry,
                &mag,
                &truth,
                &nalgebra::UnitQuaternion::identity(),
                &maght::params::Params { length, ..params },
            )?;
            let name = if many {
                format!("{name} {length}m")
            } else {
                name.clone()
            };
            add(name, "real", false, held_out, labelled);
        }
    }
    let all: Vec<Group> = groups.iter().map(|g| g.group.clone()).collect();
    let fitted: usize = all
        .iter()
        .filter(|g| !g.held_out)
        .map(|g| g.labelled.len())
        .sum();
    if fitted == 0 {
        return Err(maght::Error::param(
            "seeds",
            "no fitted window had a cluster: there is nothing to fit the confidence model \
             to (longer recordings, mapped modes or more seeds)",
        )
        .into());
    }
    let goals = Goals {
        max_unmapped_fp: args.max_unmapped_fp,
        min_precision: args.min_precision,
    };
    let calibration = Calibration::run(&all, &goals, args.ridge);
    let (model, threshold) = (calibration.model, calibration.min_confidence);
    ui.info(format!("fitted on {fitted} windows: {model:?}"));
    ui.info(format!("operating point: min-confidence {threshold:.2}"));

    std::fs::create_dir_all(&args.out)?;
    let csv_path = args.out.join("windows.csv");
    maght::io::write_atomic(&csv_path, |w| {
        let io = |e| maght::Error::io(&csv_path, e);
        writeln!(w, "group,mode,window,held_out,length,correct,inside,probability,inlier_fraction,residual_rms,coverage,cluster_per_sample,runner_up_ratio,log_votes_per_sample,agreement,variation,vote_share,relative_inliers").map_err(io)?;
        for g in &groups {
            for l in &g.windows {
                let f = &l.features;
                writeln!(
                    w,
                    "{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                    g.group.scene,
                    g.group.mode,
                    l.window,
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
                    f.variation,
                    f.vote_share,
                    f.relative_inliers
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
