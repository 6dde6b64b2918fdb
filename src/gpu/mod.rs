//! The GPU batch backend: MagHT for many windows at once with wgpu compute
//! shaders, with results equal to the CPU reference path
//! ([`Localizer::locate_batch`]).
//!
//! # Stages
//!
//! Each stage is one `shaders/<stage>.wgsl` (entry point `main`, after the
//! shared `shaders/layout.wgsl`) and a CPU mirror of the same name over the
//! same buffers; `tests/gpu_stages.rs` runs both on the same inputs.
//!
//! 1. [`feature_grid`]: the map features binned into a uniform grid over
//!    `(|m_xy|, m_z)` with cells of about δmax, as CSR; built once per map.
//! 2. [`range_match`]: per sample, the matches among the nodes of the 3×3
//!    cells around it, with the exact predicate of
//!    [`is_match`](crate::features::is_match) (count pass).
//! 3. [`prefix_sum`]: the counts become offsets.
//! 4. [`vote`]: per sample, the matches again, merged in node order, cast
//!    into votes at the sample's offset: the canonical vote order.
//! 5. [`grid_count`]: votes hashed into ε-sized 4-D cells of per-window
//!    hash tables and sorted by cell; a conservative per-vote ε count marks
//!    the votes that may be core, and keeps those and their neighbours.
//!    The filter is exact (proof in [`grid_count`]).
//! 6. `compact` (in [`grid_count`]): the kept votes, in order, read back.
//! 7. On the CPU: [`cluster::dbscan`](crate::cluster::dbscan) on the kept
//!    votes, [`estimate`](crate::estimate::estimate) and
//!    [`Localizer::finish`], exactly as the CPU path does with all votes.
//!
//! Products in the shaders go through `opaque` (`shaders/layout.wgsl`) so
//! that no compiler fuses them into FMAs: on IEEE 754 hardware the matches,
//! votes, cells and flags are bit for bit those of the CPU mirrors, and the
//! results equal the CPU path's exactly (the tests allow 1e-3 m / 1e-4 rad
//! in case a driver rounds differently).
//!
//! # Chunking
//!
//! Windows are processed in chunks sized from the device's limits
//! (`max_storage_buffer_binding_size`, `max_buffer_size`,
//! `max_compute_workgroups_per_dimension`) and a fixed memory budget, so a
//! batch of any size runs in bounded GPU memory (about 400 MiB at most by default). A
//! chunk of samples is counted first; from the counts the host splits it into
//! runs of windows whose votes fit one vote chunk. A window that alone has
//! more votes (or samples) than a chunk holds is localized on the CPU path,
//! which gives the reference result by definition; so does a window whose
//! input breaks an assumption of the shaders (non-finite or huge positions,
//! headings that are not unit vectors, δ beyond the grid's reach), and so
//! does a window on which the GPU gave up (every stage checks that its
//! loops ran to the end: Mesa's llvmpipe, for one, stops each invocation
//! after 65535 loop iterations). No window is ever dropped. The CPU
//! refinement of one run overlaps the GPU work of the next.
//!
//! # Example
//!
//! ```no_run
//! use maght::gpu::{GpuLocalizer, open_backend};
//! use maght::localizer::BatchLocalizer;
//! use maght::{Backend, Localizer, Params};
//! # fn run(map: &maght::MagneticMap, windows: &[maght::PreparedWindow]) -> maght::Result<()> {
//! let localizer = Localizer::new(map, &Params::default())?;
//! // Whatever backend the user asked for:
//! let opened = open_backend(Backend::Auto, &localizer)?;
//! if let Some(notice) = &opened.notice {
//!     eprintln!("{notice}");
//! }
//! let results = opened.localizer.locate_batch(windows)?;
//! // Or the GPU with stage timings:
//! let gpu = GpuLocalizer::new(&localizer)?;
//! let (results, times) = gpu.locate_batch_timed(windows)?;
//! println!("{}", serde_json::to_string(&times).unwrap_or_default());
//! # Ok(()) }
//! ```

mod batch;
pub mod context;
pub mod feature_grid;
pub mod grid_count;
pub mod layout;
pub mod prefix_sum;
pub mod range_match;
pub mod shaders;
pub mod stages;
pub mod vote;

pub use batch::{GpuLocalizer, GpuOptions, StageTimes};
pub use context::{Gpu, describe_adapter, find_adapter};

use crate::error::Result;
use crate::localizer::{Backend, BatchLocalizer, Localizer, PreparedWindow, WindowResult};

/// The CPU reference path behind the [`BatchLocalizer`] trait object that
/// [`open_backend`] returns.
pub struct CpuBackend<'a>(pub &'a Localizer);

impl BatchLocalizer for CpuBackend<'_> {
    fn locate_batch(&self, windows: &[PreparedWindow]) -> Result<Vec<WindowResult>> {
        Ok(self.0.locate_batch(windows))
    }

    fn describe(&self) -> String {
        BatchLocalizer::describe(self.0)
    }
}

/// A backend opened by [`open_backend`].
pub struct OpenedBackend<'a> {
    /// The backend.
    pub localizer: Box<dyn BatchLocalizer + 'a>,
    /// What the user should be told on stderr: which adapter `auto` picked
    /// or why it fell back to the CPU, or that a `gpu` adapter is a slow
    /// software one.
    pub notice: Option<String>,
}

/// Opens the backend a command asked for (`--backend cpu|gpu|auto`):
///
/// - `Cpu`: the CPU reference path;
/// - `Gpu`: the GPU backend on the adapter of [`find_adapter`], any kind;
///   [`Error::Gpu`](crate::Error::Gpu) when there is none or it fails;
/// - `Auto`: the GPU backend when a hardware adapter exists and works,
///   otherwise the CPU path. A software adapter (llvmpipe, lavapipe, WARP)
///   is not used by `Auto`: it gives the same results, but more slowly than
///   the CPU path.
///
/// The notice says what was chosen and why; the commands print it.
pub fn open_backend(backend: Backend, localizer: &Localizer) -> Result<OpenedBackend<'_>> {
    let cpu = |notice: Option<String>| OpenedBackend {
        localizer: Box::new(CpuBackend(localizer)),
        notice,
    };
    match backend {
        Backend::Cpu => Ok(cpu(None)),
        Backend::Gpu => {
            let gpu = GpuLocalizer::new(localizer)?;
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
        Backend::Auto => {
            let adapter = match find_adapter() {
                Ok(a) => a,
                Err(e) => return Ok(cpu(Some(format!("{e}; using the CPU backend")))),
            };
            let info = adapter.get_info();
            if info.device_type == wgpu::DeviceType::Cpu {
                return Ok(cpu(Some(format!(
                    "only a software GPU adapter was found ({}); using the CPU backend \
                     (--backend gpu would use it)",
                    describe_adapter(&info)
                ))));
            }
            match Gpu::from_adapter(&adapter).and_then(|g| {
                GpuLocalizer::with_gpu(localizer, std::sync::Arc::new(g), GpuOptions::default())
            }) {
                Ok(gpu) => {
                    let notice = format!("using the GPU backend on {}", gpu.gpu().describe());
                    Ok(OpenedBackend {
                        localizer: Box::new(gpu),
                        notice: Some(notice),
                    })
                }
                Err(e) => Ok(cpu(Some(format!(
                    "the GPU {} cannot be used ({e}); using the CPU backend",
                    describe_adapter(&info)
                )))),
            }
        }
    }
}
