//! Subcommands of `maght`.

mod align;
mod batch;
mod common;
mod eval;
mod locate;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// maght: indoor place recognition from the magnetic field (Magnetic Hough Transform).
#[derive(Parser)]
#[command(name = "maght", version, about, long_about = None)]
struct Cli {
    /// Print nothing but errors.
    #[arg(short, long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Localize every window of a recording in a magnetic map.
    #[command(allow_negative_numbers = true)]
    Locate(locate::LocateArgs),
    /// Localize many recordings (a manifest) against one map, resumably.
    #[command(allow_negative_numbers = true)]
    Batch(batch::BatchArgs),
    /// Find the transform between two magnetic maps (or arrange all maps
    /// of a folder in one frame).
    #[command(allow_negative_numbers = true)]
    Align(align::AlignArgs),
    /// Score a results file against ground truth.
    #[command(allow_negative_numbers = true)]
    Eval(eval::EvalArgs),
}

/// Runs the command line and maps errors to exit codes: 2 for bad input
/// (including usage errors, as clap does), 1 for anything else.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let ui = common::Ui { quiet: cli.quiet };
    let result = match cli.command {
        Command::Locate(args) => locate::run(args, &ui).map(|()| ExitCode::SUCCESS),
        Command::Batch(args) => batch::run(args, &ui),
        Command::Eval(args) => eval::run(args, &ui).map(|()| ExitCode::SUCCESS),
        Command::Align(args) => align::run(args, &ui).map(|()| ExitCode::SUCCESS),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            let input = e
                .chain()
                .find_map(|c| c.downcast_ref::<maght::Error>())
                .is_some_and(maght::Error::is_input_error);
            ExitCode::from(if input { 2 } else { 1 })
        }
    }
}
