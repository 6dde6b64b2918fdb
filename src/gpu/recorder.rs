//! Recording a submission: dispatches with named bindings, uniforms in a
//! ring, bind groups made once, and every read-back of the submission in
//! one staging buffer.
//!
//! A real driver charges for each buffer and bind group made and for each
//! submit-and-wait. So a submission ([`Gpu::submit`]) leases a [`Lane`]: a
//! uniform ring (every `var<uniform>` of every dispatch is a slot of it,
//! bound at a dynamic offset), the prefix sums' scratch and one `MAP_READ`
//! staging buffer, all kept and reused by the next submission. With a
//! [`BindCache`] the bind groups of a pooled set of buffers are made on first
//! use and reused; the read-backs the encoder asks for
//! ([`Recorder::read_back`]) are copied into the staging buffer at the end of
//! the submission and mapped once. In the steady state of a batch nothing is
//! created at all (`maght bench` counts it: [`super::GpuCounts`]).

use super::context::Gpu;
use super::kernel::{BindingInfo, BindingKind, Kernel};
use super::layout::WORKGROUP;
use crate::error::{Error, Result};
use bytemuck::Pod;
use std::collections::HashMap;
use std::marker::PhantomData;
use std::sync::atomic::Ordering;

/// Uniform slots per lane: one per `var<uniform>` per dispatch of a
/// submission (the largest, `grid_count` with its prefix sums, uses about 30).
const RING_SLOTS: u64 = 1024;

/// Bytes of the largest uniform block: `range_match`'s and `vote`'s
/// `levels` (16 grid levels of 32 bytes).
const UNIFORM_SLOT: u64 = 512;
/// Smallest prefix-sum scratch per level: the block sums of 2^28 items (the
/// largest vote chunk), so that within the chunk caps a lane's scratch never
/// grows and the bind groups made of it stay valid.
const MIN_SCAN_SCRATCH: u64 = 1 << 20;
/// Bind groups a cache keeps before it starts over (buffers that grew leave
/// stale entries behind; this bounds what they hold on to).
const MAX_CACHED: usize = 256;

/// What a dispatch binds at one index: a uniform value (copied into the
/// ring) or a storage buffer, with the WGSL variable's name, which is
/// checked against the shader.
pub(crate) enum Bind<'a> {
    /// A `var<uniform>`'s value.
    Uniform(&'static str, &'a [u8]),
    /// A `var<storage>` buffer.
    Storage(&'static str, &'a wgpu::Buffer),
}

impl<'a> Bind<'a> {
    /// The uniform variable `name` holding `value`.
    pub(crate) fn uniform<T: Pod>(name: &'static str, value: &'a T) -> Bind<'a> {
        Bind::Uniform(name, bytemuck::bytes_of(value))
    }

    /// The storage variable `name` bound to the whole of `buffer`.
    pub(crate) fn storage(name: &'static str, buffer: &'a wgpu::Buffer) -> Bind<'a> {
        Bind::Storage(name, buffer)
    }

    fn name(&self) -> &'static str {
        match self {
            Bind::Uniform(n, _) | Bind::Storage(n, _) => n,
        }
    }
}

/// Bind groups already made, by stage and bound buffers. Owned by whoever
/// owns the buffers (the batch driver's pool), and cleared when they change.
#[derive(Default)]
pub(crate) struct BindCache {
    groups: HashMap<(&'static str, Vec<wgpu::Buffer>), wgpu::BindGroup>,
}

impl BindCache {
    /// Forgets the bind groups that bind `buffer` (which is being replaced),
    /// so that they no longer keep it alive.
    pub(crate) fn forget(&mut self, buffer: &wgpu::Buffer) {
        self.groups
            .retain(|(_, buffers), _| !buffers.contains(buffer));
    }
}

/// What one submission at a time uses and the next one reuses.
pub(crate) struct Lane {
    ring: wgpu::Buffer,
    /// Prefix-sum block sums, one buffer per recursion level.
    scan: Vec<wgpu::Buffer>,
    staging: Option<wgpu::Buffer>,
}

/// A read-back asked for during recording, to be taken from the
/// submission's [`ReadBack`].
#[must_use = "a read-back is only useful once taken from the ReadBack"]
pub(crate) struct Pending<T> {
    offset: usize,
    len: usize,
    _item: PhantomData<T>,
}

/// The bytes read back by one submission.
#[derive(Default)]
pub(crate) struct ReadBack {
    bytes: Vec<u8>,
}

impl ReadBack {
    /// The items of a read-back of this submission.
    pub(crate) fn take<T: Pod>(&self, pending: Pending<T>) -> Result<Vec<T>> {
        let end = pending.offset + pending.len * std::mem::size_of::<T>();
        self.bytes
            .get(pending.offset..end)
            .map(bytemuck::pod_collect_to_vec)
            .ok_or_else(|| Error::Gpu("a read-back of another submission".into()))
    }
}

/// A copy of part of a buffer into the staging buffer, recorded at the end.
struct StagedCopy {
    buffer: wgpu::Buffer,
    offset: u64,
    bytes: u64,
    at: u64,
}

/// The commands of one submission being recorded (see the module
/// documentation).
pub(crate) struct Recorder<'a> {
    gpu: &'a Gpu,
    encoder: wgpu::CommandEncoder,
    lane: Lane,
    /// The ring's contents, written once before the submission.
    uniforms: Vec<u8>,
    stride: u64,
    copies: Vec<StagedCopy>,
    staged: u64,
    cache: Option<&'a mut BindCache>,
}

impl Gpu {
    /// Runs one step: `encode` records commands, they are submitted and
    /// waited for, and the read-backs `encode` asked for are returned.
    /// Bind groups come from `cache` when given. Every wgpu error raised
    /// meanwhile on this thread is caught by error scopes and returned as
    /// [`Error::Gpu`] naming `what`, so that no output of a failed step is
    /// ever used, and errors of other threads sharing the device are not
    /// mistaken for ours.
    pub(crate) fn submit<T>(
        &self,
        what: &str,
        cache: Option<&mut BindCache>,
        encode: impl FnOnce(&mut Recorder<'_>) -> Result<T>,
    ) -> Result<(T, ReadBack)> {
        let scopes = [
            self.device()
                .push_error_scope(wgpu::ErrorFilter::Validation),
            self.device()
                .push_error_scope(wgpu::ErrorFilter::OutOfMemory),
            self.device().push_error_scope(wgpu::ErrorFilter::Internal),
        ];
        let result = (|| {
            let lane = self.lease_lane()?;
            let mut rec = Recorder {
                gpu: self,
                encoder: self.encoder(),
                lane,
                uniforms: Vec::new(),
                stride: self.uniform_stride(),
                copies: Vec::new(),
                staged: 0,
                cache,
            };
            let value = encode(&mut rec)?;
            let (lane, readback) = rec.finish(what)?;
            self.return_lane(lane);
            Ok((value, readback))
        })();
        // Pop in reverse order of pushing.
        let mut caught = None;
        for scope in scopes.into_iter().rev() {
            if let Some(e) = pollster::block_on(scope.pop()) {
                caught.get_or_insert(e);
            }
        }
        if let Some(e) = caught {
            return Err(Error::Gpu(format!("{what}: {e}")));
        }
        self.check(what)?;
        result
    }

    /// Reads `len` items of type `T` from the start of `buffer`.
    pub(crate) fn read<T: Pod>(
        &self,
        buffer: &wgpu::Buffer,
        len: usize,
        what: &str,
    ) -> Result<Vec<T>> {
        self.read_at(buffer, 0, len, what)
    }

    /// Reads items `first..first + len` of type `T` from `buffer` (one
    /// submission of its own).
    pub(crate) fn read_at<T: Pod>(
        &self,
        buffer: &wgpu::Buffer,
        first: usize,
        len: usize,
        what: &str,
    ) -> Result<Vec<T>> {
        let (pending, readback) =
            self.submit(what, None, |rec| rec.read_back::<T>(buffer, first, len))?;
        readback.take(pending)
    }

    fn lease_lane(&self) -> Result<Lane> {
        let reused = self
            .lanes()
            .lock()
            .map_err(|_| Error::Gpu("the lane pool's lock is poisoned".into()))?
            .pop();
        Ok(reused.unwrap_or_else(|| Lane {
            ring: self.create_counted(&wgpu::BufferDescriptor {
                label: Some("uniform ring"),
                size: RING_SLOTS * self.uniform_stride(),
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            scan: Vec::new(),
            staging: None,
        }))
    }

    fn return_lane(&self, lane: Lane) {
        if let Ok(mut lanes) = self.lanes().lock() {
            lanes.push(lane);
        }
    }

    /// Bytes between two uniform slots: the device's offset alignment, at
    /// least the largest uniform block.
    fn uniform_stride(&self) -> u64 {
        u64::from(self.limits().min_uniform_buffer_offset_alignment)
            .max(UNIFORM_SLOT)
            .next_power_of_two()
    }
}

impl<'a> Recorder<'a> {
    /// The device.
    pub(crate) fn gpu(&self) -> &'a Gpu {
        self.gpu
    }

    /// Records one dispatch of `kernel` over `items` invocations (rounded up
    /// to workgroups). Nothing is recorded for zero items.
    pub(crate) fn dispatch(
        &mut self,
        kernel: &Kernel,
        items: u64,
        binds: &[Bind<'_>],
    ) -> Result<()> {
        self.dispatch_workgroups(kernel, items.div_ceil(u64::from(WORKGROUP)), binds)
    }

    /// Like [`Recorder::dispatch`], with the number of workgroups given.
    /// `binds` must name the shader's bindings 0, 1, ... in order.
    pub(crate) fn dispatch_workgroups(
        &mut self,
        kernel: &Kernel,
        workgroups: u64,
        binds: &[Bind<'_>],
    ) -> Result<()> {
        if workgroups == 0 {
            return Ok(());
        }
        let max_dim = self.gpu.limits().max_compute_workgroups_per_dimension;
        let (x, y) = super::context::grid_for(workgroups, max_dim).ok_or_else(|| {
            Error::Gpu(format!(
                "{} ({}): {workgroups} workgroups exceed the device's dispatch limits",
                kernel.name, kernel.entry
            ))
        })?;
        check_binds(kernel.name, &kernel.bindings, binds)?;
        let mut offsets = Vec::new();
        for b in binds {
            if let Bind::Uniform(_, bytes) = b {
                offsets.push(self.push_uniform(kernel, bytes)?);
            }
        }
        let group = self.bind_group(kernel, binds);
        let mut pass = self
            .encoder
            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(kernel.entry),
                timestamp_writes: None,
            });
        pass.set_pipeline(&kernel.pipeline);
        pass.set_bind_group(0, &group, &offsets);
        pass.dispatch_workgroups(x, y, 1);
        Ok(())
    }

    /// Records zeroing the first `bytes` bytes of `buffer`.
    pub(crate) fn clear(&mut self, buffer: &wgpu::Buffer, bytes: u64) {
        self.encoder.clear_buffer(buffer, 0, Some(bytes));
    }

    /// Records a buffer-to-buffer copy.
    pub(crate) fn copy(
        &mut self,
        from: &wgpu::Buffer,
        from_offset: u64,
        to: &wgpu::Buffer,
        to_offset: u64,
        bytes: u64,
    ) {
        self.encoder
            .copy_buffer_to_buffer(from, from_offset, to, to_offset, bytes);
    }

    /// Asks for items `first..first + len` of type `T` of `buffer` as they
    /// are at the end of the submission (the copy is recorded last).
    pub(crate) fn read_back<T: Pod>(
        &mut self,
        buffer: &wgpu::Buffer,
        first: usize,
        len: usize,
    ) -> Result<Pending<T>> {
        let item = std::mem::size_of::<T>() as u64;
        if item % wgpu::COPY_BUFFER_ALIGNMENT != 0 {
            return Err(Error::Gpu(
                "read-backs are of 32-bit fields (a multiple of 4 bytes)".into(),
            ));
        }
        let bytes = len as u64 * item;
        let at = self.staged;
        if bytes > 0 {
            self.copies.push(StagedCopy {
                buffer: buffer.clone(),
                offset: first as u64 * item,
                bytes,
                at,
            });
            self.staged += bytes;
        }
        Ok(Pending {
            offset: at as usize,
            len,
            _item: PhantomData,
        })
    }

    /// A scratch buffer of at least `bytes` bytes for recursion level
    /// `level` of a prefix sum; kept by the lane.
    pub(crate) fn scan_scratch(&mut self, level: usize, bytes: u64) -> wgpu::Buffer {
        let bytes = bytes.max(MIN_SCAN_SCRATCH).next_multiple_of(16);
        while self.lane.scan.len() <= level {
            self.lane.scan.push(self.gpu.storage("scan sums", bytes));
        }
        if self.lane.scan[level].size() < bytes {
            // Earlier dispatches of this submission keep the old one alive.
            self.lane.scan[level] = self.gpu.storage("scan sums", bytes.next_power_of_two());
        }
        self.lane.scan[level].clone()
    }

    /// Copies a uniform value into the next ring slot; its dynamic offset.
    fn push_uniform(&mut self, kernel: &Kernel, bytes: &[u8]) -> Result<u32> {
        let offset = self.uniforms.len() as u64;
        if bytes.len() as u64 > self.stride {
            return Err(Error::Gpu(format!(
                "{}: a uniform block of {} bytes exceeds the ring's slot",
                kernel.name,
                bytes.len()
            )));
        }
        if offset / self.stride >= RING_SLOTS {
            return Err(Error::Gpu(format!(
                "{}: more than {RING_SLOTS} uniform values in one submission",
                kernel.name
            )));
        }
        self.uniforms.extend_from_slice(bytes);
        self.uniforms.resize((offset + self.stride) as usize, 0);
        Ok(offset as u32)
    }

    /// The bind group for `binds` (uniforms bound to the ring): from the
    /// cache when there is one, else made now.
    fn bind_group(&mut self, kernel: &Kernel, binds: &[Bind<'_>]) -> wgpu::BindGroup {
        let ring = &self.lane.ring;
        let buffers: Vec<wgpu::Buffer> = binds
            .iter()
            .map(|b| match b {
                Bind::Uniform(..) => ring.clone(),
                Bind::Storage(_, buffer) => (*buffer).clone(),
            })
            .collect();
        let make = |buffers: &[wgpu::Buffer]| {
            let entries: Vec<wgpu::BindGroupEntry> = buffers
                .iter()
                .zip(binds)
                .enumerate()
                .map(|(i, (buffer, b))| wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource: match b {
                        Bind::Uniform(_, bytes) => {
                            wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                                buffer,
                                offset: 0,
                                size: wgpu::BufferSize::new(bytes.len() as u64),
                            })
                        }
                        Bind::Storage(..) => buffer.as_entire_binding(),
                    },
                })
                .collect();
            self.gpu
                .counters()
                .bind_groups
                .fetch_add(1, Ordering::Relaxed);
            self.gpu
                .device()
                .create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some(kernel.name),
                    layout: &kernel.layout,
                    entries: &entries,
                })
        };
        match self.cache.as_deref_mut() {
            None => make(&buffers),
            Some(cache) => {
                let key = (kernel.name, buffers);
                if let Some(group) = cache.groups.get(&key) {
                    return group.clone();
                }
                if cache.groups.len() >= MAX_CACHED {
                    cache.groups.clear();
                }
                let group = make(&key.1);
                cache.groups.insert(key, group.clone());
                group
            }
        }
    }

    /// Records the read-back copies, writes the ring, submits, waits and
    /// maps the staging buffer once.
    fn finish(mut self, what: &str) -> Result<(Lane, ReadBack)> {
        let gpu = self.gpu;
        let staged = self.staged;
        if staged > 0 {
            let big_enough = self
                .lane
                .staging
                .as_ref()
                .is_some_and(|s| s.size() >= staged);
            if !big_enough {
                self.lane.staging = Some(gpu.create_counted(&wgpu::BufferDescriptor {
                    label: Some("read-back"),
                    size: staged.next_power_of_two(),
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                }));
            }
        }
        if let Some(staging) = &self.lane.staging {
            for c in &self.copies {
                self.encoder
                    .copy_buffer_to_buffer(&c.buffer, c.offset, staging, c.at, c.bytes);
            }
        }
        if !self.uniforms.is_empty() {
            gpu.queue().write_buffer(&self.lane.ring, 0, &self.uniforms);
        }
        gpu.counters().submits.fetch_add(1, Ordering::Relaxed);
        let index = gpu.queue().submit([self.encoder.finish()]);
        gpu.device()
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| Error::Gpu(format!("{what}: {e}")))?;
        let mut readback = ReadBack::default();
        if let (Some(staging), true) = (&self.lane.staging, staged > 0) {
            let slice = staging.slice(..staged);
            let (tx, rx) = std::sync::mpsc::channel();
            slice.map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
            gpu.device()
                .poll(wgpu::PollType::wait_indefinitely())
                .map_err(|e| Error::Gpu(format!("{what}: {e}")))?;
            rx.recv()
                .map_err(|_| Error::Gpu(format!("{what}: the read-back was dropped")))?
                .map_err(|e| Error::Gpu(format!("{what}: {e}")))?;
            {
                let view = slice
                    .get_mapped_range()
                    .map_err(|e| Error::Gpu(format!("{what}: {e}")))?;
                readback.bytes = view.to_vec();
            }
            staging.unmap();
        }
        Ok((self.lane, readback))
    }
}

/// Whether `binds` are the bindings of stage `name` in order: the same
/// names, uniforms of the block's size where the shader has uniforms,
/// buffers where it has storage.
fn check_binds(name: &str, bindings: &[BindingInfo], binds: &[Bind<'_>]) -> Result<()> {
    let wrong = |what: String| Err(Error::Gpu(format!("{}: {what}", name)));
    if binds.len() != bindings.len() {
        return wrong(format!(
            "{} bindings given, the shader has {}",
            binds.len(),
            bindings.len()
        ));
    }
    for (i, (b, info)) in binds.iter().zip(bindings).enumerate() {
        if b.name() != info.name {
            return wrong(format!(
                "binding {i} is `{}` in the shader, `{}` given",
                info.name,
                b.name()
            ));
        }
        match (b, info.kind) {
            (Bind::Uniform(_, bytes), BindingKind::Uniform { size })
                if bytes.len() as u64 == size => {}
            (Bind::Storage(..), BindingKind::Storage { .. }) => {}
            _ => {
                return wrong(format!(
                    "binding {i} (`{}`) has the wrong kind or size",
                    info.name
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::feature_grid::MAX_LEVELS;
    use crate::gpu::kernel::reflect;
    use crate::gpu::layout::{Dispatch, GridParams};

    #[test]
    fn bindings_are_checked_by_name_kind_and_size() {
        let bindings = reflect("range_match", crate::gpu::shaders::RANGE_MATCH).unwrap();
        let (one, d) = (GridParams::default(), Dispatch::default());
        let grid = [one; MAX_LEVELS];
        // Too few.
        let two = [Bind::uniform("levels", &grid), Bind::uniform("d", &d)];
        assert!(check_binds("range_match", &bindings, &two).is_err());
        // Right count, but swapped names, and a uniform where a buffer goes.
        let mut wrong: Vec<Bind<'_>> = vec![Bind::uniform("d", &d), Bind::uniform("levels", &grid)];
        wrong.extend((2..bindings.len()).map(|_| Bind::uniform("d", &d)));
        let e = check_binds("range_match", &bindings, &wrong)
            .unwrap_err()
            .to_string();
        assert!(e.contains("binding 0 is `levels`"), "{e}");
        let mut kinds: Vec<Bind<'_>> = vec![Bind::uniform("levels", &grid), Bind::uniform("d", &d)];
        kinds.extend(
            ["samples", "start", "feat", "counts", "status"].map(|name| Bind::uniform(name, &d)),
        );
        let e = check_binds("range_match", &bindings, &kinds)
            .unwrap_err()
            .to_string();
        assert!(e.contains("binding 2 (`samples`)"), "{e}");
        // A uniform of the wrong size (one level where all are bound).
        let sized = [Bind::uniform("levels", &one)];
        assert!(check_binds("x", &bindings[..1], &sized).is_err());
        assert!(check_binds("x", &bindings[..1], &[Bind::uniform("levels", &grid)]).is_ok());
    }
}
