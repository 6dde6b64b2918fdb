//! `maght campaign`: the paper's experiments on simulated buildings, swept
//! over window lengths, methods and seeds.

use super::common::{ParamArgs, Ui, set_jobs, write_json};
use anyhow::Result;
use clap::Args;
use maght::experiment::{Method, Trial, markdown_table, pool, run_trial, write_figures};
use maght::sim::scene::{Mode, SceneKind};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `maght campaign`.
#[derive(Args, Debug)]
pub struct CampaignArgs {
    /// Buildings (repeat or comma-separate).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "atrium")]
    pub scene: Vec<SceneKind>,
    /// What the queries meet.
    #[arg(long, value_enum, default_value_t = Mode::Normal)]
    pub mode: Mode,
    /// Simulation seeds: one trial per scene and seed.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub seeds: Vec<u64>,
    /// Window lengths (m).
    #[arg(long, value_delimiter = ',', default_value = "3,6,9,12,15,18")]
    pub lengths: Vec<f64>,
    /// Methods: maght, maght-plain (the paper's centroid), pfN (particle filter, N particles).
    #[arg(long, value_delimiter = ',', default_value = "maght,maght-plain")]
    pub methods: Vec<Method>,
    /// Query duration (s) [default: the scene's].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Error CDFs at this window length [default: 12 if swept].
    #[arg(long)]
    pub cdf_length: Option<f64>,
    /// Output folder: campaign.json, campaign.md and PNG figures.
    #[arg(long)]
    pub out: PathBuf,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    #[command(flatten)]
    pub params: ParamArgs,
}

/// Runs `maght campaign`.
pub fn run(args: CampaignArgs, ui: &Ui) -> Result<()> {
    set_jobs(args.jobs)?;
    let params = args.params.params()?;
    let start = Instant::now();
    let mut runs = Vec::new();
    for &scene in &args.scene {
        for &seed in &args.seeds {
            let trial = Trial {
                scene,
                seed,
                mode: args.mode,
                duration: args.duration,
                lambda: None,
                rate: None,
            };
            let t = Instant::now();
            let sim = trial.simulate()?;
            ui.info(format!(
                "{} seed {seed} ({:?}): {} map nodes, {:.0} m of query, simulated in {:.1} s",
                scene.name(),
                args.mode,
                sim.map.len(),
                sim.metadata.query.path_length,
                t.elapsed().as_secs_f64()
            ));
            let trial_runs = run_trial(&trial, &sim, &args.methods, &args.lengths, &params)?;
            for r in &trial_runs {
                ui.info(format!(
                    "  {:>12} {:>5} m: {:>4} windows, recall {:.3}, precision {:.3}, median {:.3} m / {:.2}°, {:.3} ms/window",
                    r.method, r.length, r.report.evaluated, r.report.recall, r.report.precision,
                    r.report.translation.median, r.report.yaw_deg.median, r.ms_per_window
                ));
            }
            runs.extend(trial_runs);
        }
    }
    let pooled = pool(&runs);
    std::fs::create_dir_all(&args.out)?;
    #[derive(serde::Serialize)]
    struct Output<'a> {
        command: String,
        params: maght::Params,
        pooled: &'a [maght::experiment::Pooled],
        runs: &'a [maght::experiment::Run],
    }
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    write_json(
        &args.out.join("campaign.json"),
        &Output {
            command: command.clone(),
            params,
            pooled: &pooled,
            runs: &runs,
        },
    )?;
    let table = markdown_table(&pooled);
    let md = format!("<!-- {command} -->\n\n{table}");
    maght::io::write_atomic(&args.out.join("campaign.md"), |w| {
        w.write_all(md.as_bytes())
            .map_err(|e| maght::Error::io(args.out.join("campaign.md"), e))
    })?;
    let cdf = args
        .cdf_length
        .or_else(|| args.lengths.iter().copied().find(|&l| l == 12.0))
        .or(args.lengths.first().copied());
    write_figures(&args.out, &pooled, &runs, cdf)?;
    if !ui.quiet {
        print!("{table}");
    }
    ui.info(format!(
        "campaign done in {:.1} s; wrote {}",
        start.elapsed().as_secs_f64(),
        args.out.display()
    ));
    Ok(())
}
