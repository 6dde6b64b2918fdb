//! Shared by the tests that run the `maght` binary: one way to run it and
//! to pass a temporary path to it.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// Runs the `maght` binary with `args` and returns what it did.
pub fn maght(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_maght"))
        .args(args)
        .output()
        .expect("the maght binary runs")
}

/// A temporary path as an argument.
pub fn p(path: &Path) -> &str {
    path.to_str().expect("temporary paths are UTF-8")
}
