//! The wgpu device, the compiled stages, buffers and the host-side
//! counters; recording and submitting is `gpu::recorder`.
//!
//! Every wgpu error (validation, out of memory, device lost, a failed map)
//! becomes [`Error::Gpu`]: an uncaptured-error handler records it and each
//! submission checks for it.

use super::kernel::Kernel;
use super::recorder::Lane;
use super::shaders;
use crate::error::{Error, Result};
use bytemuck::Pod;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Smallest buffer made: a binding must hold at least one element of its
/// array, and the largest element (MapNode) is 32 bytes.
pub(crate) const MIN_BUFFER: u64 = 64;

/// The compiled stages: one [`Kernel`] per entry point, a stage's phases in
/// order.
pub(crate) struct Kernels {
    /// `count_cells`, `scatter`, `rank`.
    pub(crate) feature_grid: [Kernel; 3],
    pub(crate) range_match: Kernel,
    pub(crate) vote: Kernel,
    /// `count_votes`, `cell_sizes`, `sort_by_cell`, `mark_core`,
    /// `mark_kept`, `keep_flags` (phases 0 to 5).
    pub(crate) grid_count: [Kernel; 6],
    /// `compact_votes`, `window_counts`.
    pub(crate) compact: [Kernel; 2],
    /// `scan_blocks`, `add_block_sums`.
    pub(crate) prefix_sum: [Kernel; 2],
}

/// A GPU device ready to run maght's stages.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    pub(crate) kernels: Kernels,
    errors: Arc<Mutex<Vec<String>>>,
    counters: Counters,
    /// Uniform rings, scratch and staging of finished submissions, for the
    /// next ones (one per submission in flight).
    lanes: Mutex<Vec<Lane>>,
}

/// The host-side operations that cost a round trip or an allocation on a
/// real driver, counted as they happen (issue C2: the benchmark reports
/// them so that a regression shows even where no GPU is there to time it).
#[derive(Debug, Default)]
pub(crate) struct Counters {
    /// Queue submissions.
    pub(crate) submits: AtomicU64,
    /// Buffers created.
    pub(crate) buffers: AtomicU64,
    /// Bind groups created.
    pub(crate) bind_groups: AtomicU64,
}

/// What a [`Gpu`] has done so far ([`Gpu::counts`]); the difference of two
/// ([`GpuCounts::since`]) is what a run between them did. Runs on other
/// threads sharing the device in between count too.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct GpuCounts {
    /// Queue submissions, each waited for.
    pub submits: u64,
    /// Buffers created (storage, uniform and read-back staging).
    pub buffers_created: u64,
    /// Bind groups created.
    pub bind_groups_created: u64,
}

impl GpuCounts {
    /// What happened between `earlier` and `self`.
    pub fn since(self, earlier: GpuCounts) -> GpuCounts {
        GpuCounts {
            submits: self.submits - earlier.submits,
            buffers_created: self.buffers_created - earlier.buffers_created,
            bind_groups_created: self.bind_groups_created - earlier.bind_groups_created,
        }
    }
}

/// Finds an adapter the way wgpu's own tools do: `WGPU_ADAPTER_NAME`,
/// `WGPU_BACKEND` and `WGPU_POWER_PREF` are honoured, otherwise the default
/// adapter. Fails with [`Error::Gpu`] when there is none.
pub fn find_adapter() -> Result<wgpu::Adapter> {
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    pollster::block_on(wgpu::util::initialize_adapter_from_env_or_default(
        &instance, None,
    ))
    .map_err(|e| Error::Gpu(format!("no GPU adapter found ({e})")))
}

/// A one-line description of an adapter: name, type, backend and driver.
pub fn describe_adapter(info: &wgpu::AdapterInfo) -> String {
    let driver = if info.driver.is_empty() {
        String::new()
    } else {
        format!(", driver {} {}", info.driver, info.driver_info)
    };
    format!(
        "{} ({:?}, {:?}{})",
        info.name, info.device_type, info.backend, driver
    )
    .trim_end()
    .to_string()
}

impl Gpu {
    /// Opens the adapter chosen by [`find_adapter`].
    pub fn new() -> Result<Gpu> {
        Gpu::from_adapter(&find_adapter()?)
    }

    /// Opens a device on `adapter` with the adapter's own limits (so big
    /// GPUs get big bindings) and compiles the stages.
    pub fn from_adapter(adapter: &wgpu::Adapter) -> Result<Gpu> {
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("maght"),
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .map_err(|e| Error::Gpu(format!("{}: cannot open a device: {e}", info.name)))?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&errors);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        let lost = Arc::clone(&errors);
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut v) = lost.lock() {
                v.push(format!("device lost ({reason:?}): {message}"));
            }
        });
        let limits = device.limits();
        let [range_match] =
            Kernel::stage(&device, "range_match", shaders::RANGE_MATCH, shaders::MAIN)?;
        let [vote] = Kernel::stage(&device, "vote", shaders::VOTE, shaders::MAIN)?;
        let kernels = Kernels {
            feature_grid: Kernel::stage(
                &device,
                "feature_grid",
                shaders::FEATURE_GRID,
                shaders::FEATURE_GRID_ENTRIES,
            )?,
            range_match,
            vote,
            grid_count: Kernel::stage(
                &device,
                "grid_count",
                shaders::GRID_COUNT,
                shaders::GRID_COUNT_ENTRIES,
            )?,
            compact: Kernel::stage(
                &device,
                "compact",
                shaders::COMPACT,
                shaders::COMPACT_ENTRIES,
            )?,
            prefix_sum: Kernel::stage(
                &device,
                "prefix_sum",
                shaders::PREFIX_SUM,
                shaders::PREFIX_SUM_ENTRIES,
            )?,
        };
        let gpu = Gpu {
            device,
            queue,
            info,
            limits,
            kernels,
            errors,
            counters: Counters::default(),
            lanes: Mutex::new(Vec::new()),
        };
        gpu.check("creating the pipelines")?;
        Ok(gpu)
    }

    /// The submissions, buffers and bind groups made on this device so far.
    pub fn counts(&self) -> GpuCounts {
        GpuCounts {
            submits: self.counters.submits.load(Ordering::Relaxed),
            buffers_created: self.counters.buffers.load(Ordering::Relaxed),
            bind_groups_created: self.counters.bind_groups.load(Ordering::Relaxed),
        }
    }

    /// The adapter's description (name, type, backend).
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// Whether the adapter is a software one (e.g. Mesa's llvmpipe): it gives
    /// the same results, much more slowly than the CPU backend.
    pub fn is_cpu(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// The device's limits, which the batch driver sizes its chunks by.
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    /// A one-line description of the adapter.
    pub fn describe(&self) -> String {
        describe_adapter(&self.info)
    }

    /// Fails with the first wgpu error recorded since the last check.
    pub(crate) fn check(&self, what: &str) -> Result<()> {
        let mut errors = self
            .errors
            .lock()
            .map_err(|_| Error::Gpu("the error log's lock is poisoned".into()))?;
        if errors.is_empty() {
            return Ok(());
        }
        let first = errors.remove(0);
        let more = errors.len();
        errors.clear();
        Err(Error::Gpu(if more == 0 {
            format!("{what}: {first}")
        } else {
            format!("{what}: {first} (and {more} more errors)")
        }))
    }

    /// Largest storage binding, in bytes.
    pub(crate) fn max_binding(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }

    /// The wgpu device.
    pub(crate) fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// The device's queue.
    pub(crate) fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// The host-side counters ([`Gpu::counts`] reads them).
    pub(crate) fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The lanes of finished submissions, for the next ones.
    pub(crate) fn lanes(&self) -> &Mutex<Vec<Lane>> {
        &self.lanes
    }

    /// A buffer, counted.
    pub(crate) fn create_counted(&self, desc: &wgpu::BufferDescriptor<'_>) -> wgpu::Buffer {
        self.counters.buffers.fetch_add(1, Ordering::Relaxed);
        self.device.create_buffer(desc)
    }

    /// A storage buffer of at least `bytes` bytes (rounded up to 16, at
    /// least 64: bindings may not be empty nor shorter than one element).
    pub(crate) fn storage(&self, label: &str, bytes: u64) -> wgpu::Buffer {
        self.create_counted(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes.max(MIN_BUFFER).next_multiple_of(16),
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// A storage buffer holding `data` (padded to at least 16 bytes).
    pub(crate) fn upload<T: Pod>(&self, label: &str, data: &[T]) -> wgpu::Buffer {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let buffer = self.storage(label, bytes.len() as u64);
        self.write(&buffer, data);
        buffer
    }

    /// Writes `data` at the start of `buffer` (done before the next
    /// submission's commands run).
    pub(crate) fn write<T: Pod>(&self, buffer: &wgpu::Buffer, data: &[T]) {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        if !bytes.is_empty() {
            self.queue.write_buffer(buffer, 0, bytes);
        }
    }

    /// A command encoder.
    pub(crate) fn encoder(&self) -> wgpu::CommandEncoder {
        self.device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("maght"),
            })
    }
}

/// The 2-D dispatch grid `(x, y)` for `workgroups` workgroups with at most
/// `max_dim` per dimension (the shaders flatten it with `flat_index`), or
/// `None` when even `max_dim²` is too few.
pub fn grid_for(workgroups: u64, max_dim: u32) -> Option<(u32, u32)> {
    let max = u64::from(max_dim.max(1));
    if workgroups <= max {
        return Some((workgroups as u32, 1));
    }
    let y = workgroups.div_ceil(max);
    (y <= max).then_some((max as u32, y as u32))
}
