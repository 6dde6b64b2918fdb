//! Which implementation runs the localizer: the CPU reference path or the
//! GPU batch path (`--backend cpu|gpu|auto`). Both implement
//! [`BatchLocalizer`] and give the same results; [`open`] picks one and
//! says what it picked. Without the `gpu` cargo feature only the CPU path
//! exists: `Gpu` is an error and `Auto` is the CPU.

use crate::error::Result;
use crate::localizer::{BatchLocalizer, Localizer};

/// Which implementation runs the localizer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The CPU reference path (all cores).
    Cpu,
    /// The GPU batch path (wgpu compute shaders).
    Gpu,
    /// The GPU when a hardware adapter exists, otherwise the CPU.
    #[default]
    Auto,
}

/// A backend opened by [`open`].
pub struct OpenedBackend<'a> {
    /// The backend.
    pub localizer: Box<dyn BatchLocalizer + 'a>,
    /// What the user should be told on stderr: which adapter `Auto` picked
    /// or why it fell back to the CPU, or that a `Gpu` adapter is a slow
    /// software one.
    pub notice: Option<String>,
}

/// Opens the backend a command asked for:
///
/// - `Cpu`: the CPU reference path;
/// - `Gpu`: the GPU backend on the adapter of
///   [`find_adapter`](crate::gpu::find_adapter), any kind;
///   [`Error::Gpu`](crate::Error::Gpu) when there is none or it fails;
/// - `Auto`: the GPU backend when a hardware adapter exists and works,
///   otherwise the CPU path. A software adapter (llvmpipe, lavapipe, WARP)
///   is not used by `Auto`: it gives the same results, but more slowly than
///   the CPU path.
///
/// The notice says what was chosen and why; the commands print it.
pub fn open(backend: Backend, localizer: &Localizer) -> Result<OpenedBackend<'_>> {
    let cpu = |notice: Option<String>| OpenedBackend {
        localizer: Box::new(localizer),
        notice,
    };
    match backend {
        Backend::Cpu => Ok(cpu(None)),
        Backend::Gpu => open_gpu(localizer),
        Backend::Auto => Ok(open_auto(localizer).unwrap_or_else(|why| cpu(Some(why)))),
    }
}

#[cfg(feature = "gpu")]
fn open_gpu(localizer: &Localizer) -> Result<OpenedBackend<'_>> {
    let gpu = crate::gpu::GpuLocalizer::new(localizer)?;
    let notice = gpu.gpu().is_cpu().then(|| {
        format!(
            "warning: the GPU adapter {} is a software (CPU) one: results are the same, \
             but slower than --backend cpu",
            gpu.gpu().describe()
        )
    });
    Ok(OpenedBackend {
        localizer: Box::new(gpu),
        notice,
    })
}

#[cfg(not(feature = "gpu"))]
fn open_gpu(_: &Localizer) -> Result<OpenedBackend<'_>> {
    Err(crate::Error::Gpu(
        "this maght was built without the `gpu` feature".into(),
    ))
}

/// The GPU backend on a hardware adapter, or why not (the notice of the
/// CPU fallback).
#[cfg(feature = "gpu")]
fn open_auto(localizer: &Localizer) -> std::result::Result<OpenedBackend<'_>, String> {
    use crate::gpu::{Gpu, GpuLocalizer, GpuOptions, describe_adapter, find_adapter};
    let adapter = find_adapter().map_err(|e| format!("{e}; using the CPU backend"))?;
    let info = adapter.get_info();
    if info.device_type == wgpu::DeviceType::Cpu {
        return Err(format!(
            "only a software GPU adapter was found ({}); using the CPU backend \
             (--backend gpu would use it)",
            describe_adapter(&info)
        ));
    }
    let gpu = Gpu::from_adapter(&adapter)
        .and_then(|g| {
            GpuLocalizer::with_gpu(localizer, std::sync::Arc::new(g), GpuOptions::default())
        })
        .map_err(|e| {
            format!(
                "the GPU {} cannot be used ({e}); using the CPU backend",
                describe_adapter(&info)
            )
        })?;
    let notice = format!("using the GPU backend on {}", gpu.gpu().describe());
    Ok(OpenedBackend {
        localizer: Box::new(gpu),
        notice: Some(notice),
    })
}

#[cfg(not(feature = "gpu"))]
fn open_auto(_: &Localizer) -> std::result::Result<OpenedBackend<'_>, String> {
    Err("this maght was built without the `gpu` feature; using the CPU backend".into())
}
