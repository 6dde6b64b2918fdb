//! The GPU batch backend: MagHT for many windows at once with wgpu compute
//! shaders, with candidates equal to the CPU reference path's
//! ([`Localizer::candidate_batch`](crate::Localizer::candidate_batch)).
//!
//! # Stages
//!
//! Each stage is one `shaders/<stage>.wgsl` (after the shared
//! `shaders/layout.wgsl`; entry point `main`, or one entry point per phase
//! where a stage has several, named in [`shaders`]) and a CPU mirror of the
//! same name over the same buffers; `tests/gpu_stages.rs` runs both on the
//! same inputs.
//!
//! 1. [`feature_grid`]: the map features binned into uniform grids over
//!    `(|m_xy|, m_z)`, as CSR, at several levels: cells of about δmax, and
//!    finer ones for the smaller radii; built once per map.
//! 2. [`range_match`]: per sample, the matches among the nodes of the cells
//!    around it (at most 3×3) in the finest level that reaches its δ, with
//!    the exact predicate of [`is_match`](crate::features::is_match) (count
//!    pass).
//! 3. [`prefix_sum`]: the counts become offsets.
//! 4. [`vote`]: per sample, the matches again, merged in node order, cast
//!    into votes at the sample's offset: the canonical vote order.
//! 5. [`grid_count`]: votes hashed into ε-sized 4-D cells of per-window
//!    hash tables and sorted by cell; a conservative per-vote ε count marks
//!    the votes that may be core, and keeps those and their neighbours.
//!    The filter is exact (proof in [`grid_count`]).
//! 6. `compact` (in [`grid_count`]): the kept votes, in order, read back.
//! 7. On the CPU: [`cluster::dbscan`](crate::cluster::dbscan) on the kept
//!    votes, [`estimate`](crate::estimate::estimate) and the refinement,
//!    exactly as the CPU path does with all votes.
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
//! headings that are not unit vectors, δ beyond the coarsest grid's reach), and so
//! does a window on which the GPU gave up (every stage checks that its
//! loops ran to the end: Mesa's llvmpipe, for one, stops each invocation
//! after 65535 loop iterations). No window is ever dropped. The CPU
//! refinement of one run overlaps the GPU work of the next.
//!
//! # Host side
//!
//! A vote chunk costs three submissions: matching with its prefix sum and
//! the offsets' read-back (once per sample chunk), then voting, the
//! grid-count filter and the compaction with the kept counts' read-back,
//! then the candidates' read-back. Buffers come from a pool that grows to
//! the chunk sizes; uniforms go through a ring bound at dynamic offsets, and
//! the bind groups of pooled buffers are made once (`recorder`); each
//! stage's bindings are named and checked against the shader's own
//! declarations (`kernel`). After the first batch, a batch of the same size
//! creates no buffer and no bind group (`maght bench` counts them).
//!
//! # Example
//!
//! ```no_run
//! use maght::gpu::GpuLocalizer;
//! use maght::{BatchLocalizer, Localizer, Params};
//! # fn run(map: &maght::MagneticMap, recording: &maght::Recording, windows: &[maght::PreparedWindow]) -> maght::Result<()> {
//! let localizer = Localizer::new(map, &Params::default())?;
//! let gpu = GpuLocalizer::new(&localizer)?;
//! // Decided results, as on the CPU:
//! let results = gpu.locate_recording(recording)?;
//! // Or the candidates of prepared windows with stage timings:
//! let (candidates, times) = gpu.candidates_timed(windows)?;
//! println!("{}", serde_json::to_string(&times).unwrap_or_default());
//! # Ok(()) }
//! ```

mod batch;
#[doc(hidden)]
pub mod context;
#[doc(hidden)]
pub mod feature_grid;
#[doc(hidden)]
pub mod grid_count;
mod kernel;
#[doc(hidden)]
pub mod layout;
#[doc(hidden)]
pub mod prefix_sum;
#[doc(hidden)]
pub mod range_match;
mod recorder;
#[doc(hidden)]
pub mod shaders;
#[doc(hidden)]
pub mod stages;
#[doc(hidden)]
pub mod vote;

pub use batch::{GpuLocalizer, GpuOptions, StageTimes};
pub use context::{Gpu, GpuCounts, describe_adapter, find_adapter};
