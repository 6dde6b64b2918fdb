//! The `maght` command line: argument parsing, progress and output
//! formatting only; the work is done by the library.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    cli::main()
}
