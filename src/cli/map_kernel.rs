//! `maght map build --method kernel`: the kernel-regression map of
//! `maght::map::kernel`, the simple baseline beside the default GP.

use super::common::Ui;
use anyhow::Result;
use clap::{Args, ValueEnum};
use maght::io::map_csv;
use maght::map::kernel::{KernelParams, build_kernel_map};
use maght::recording::PlacedSample;
use std::path::Path;
use std::time::Instant;

/// How `map build` estimates the field at the lattice nodes.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// The reduced-rank GP on tiles (the paper's map).
    Gp,
    /// Nadaraya–Watson kernel regression (Gaussian kernel).
    Kernel,
}

/// The method flag and the kernel method's parameters.
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "Method")]
pub struct KernelArgs {
    /// Field estimate at the nodes: the GP, or kernel regression (nodes
    /// within --max-distance horizontally and --height-band vertically of a
    /// sample; the GP flags do not apply).
    #[arg(long, value_enum, default_value_t = Method::Gp)]
    pub method: Method,
    /// Kernel: Gaussian bandwidth h (m) [default: = lambda].
    #[arg(long)]
    pub bandwidth: Option<f64>,
}

/// Builds and writes the kernel map of `samples` (in `w`), its nodes within
/// `max_distance` (default 1.5 × bandwidth) horizontally and `height_band`
/// (default λ/2) vertically of a sample: `map build`'s own flags of those
/// names, which both methods honour.
#[allow(clippy::too_many_arguments)]
pub fn build(
    args: &KernelArgs,
    lambda: f64,
    max_distance: Option<f64>,
    height_band: Option<f64>,
    samples: &[PlacedSample],
    out: &Path,
    ui: &Ui,
    start: Instant,
) -> Result<()> {
    let params = KernelParams {
        bandwidth: args.bandwidth,
        max_distance,
        height_band,
        ..KernelParams::new(lambda)
    };
    params.validate()?;
    let built = build_kernel_map(samples, &params)?;
    if built.map.is_empty() {
        anyhow::bail!(maght::Error::param(
            "max_distance",
            format!(
                "{} m (and the height band {} m) keep no lattice node: raise them",
                params.max_distance(),
                params.height_band()
            ),
        ));
    }
    map_csv::write_map(out, &built.map)?;
    ui.info(format!(
        "kernel map (h {} m, reach {} m, band {} m): kept {} of {} nodes; total {:.2} s; wrote {}",
        params.bandwidth(),
        params.max_distance(),
        params.height_band(),
        built.map.len(),
        built.candidates,
        start.elapsed().as_secs_f64(),
        out.display()
    ));
    Ok(())
}
