//! Recording each stage into a submission (`gpu::recorder::Recorder`), and one-shot
//! runners that upload inputs, run one stage and read its output back — the
//! runners are what the parity tests compare with the CPU mirrors, and they
//! record the stages with the same functions as the batch driver.

use super::context::Gpu;
use super::feature_grid::{FeatureGrid, FeatureLevels, GridPlan, MAX_LEVELS};
use super::grid_count::{GridCountOutput, VoteGrid, window_layout};
use super::layout::{CountParams, Dispatch, GridParams, Slot};
use super::recorder::{Bind, Recorder};
use crate::error::{Error, Result};
use crate::layout::{MapNode, Sample, Vote};

/// The feature grid's levels and the map nodes, resident on the GPU.
pub struct GpuGrid {
    /// The coarsest level's geometry (reach δmax), which the host's checks
    /// of the samples use.
    pub params: GridParams,
    /// Every level's geometry, the `levels` uniform of `range_match` and
    /// `vote`; unused entries have reach −∞, so no sample picks them.
    pub(crate) levels: [GridParams; MAX_LEVELS],
    /// The levels' `start` arrays, one after the other.
    pub(crate) start: wgpu::Buffer,
    /// The levels' node indices (`n_grid` per level), one after the other.
    pub(crate) sorted: wgpu::Buffer,
    /// The levels' features, as `sorted`.
    pub(crate) feat: wgpu::Buffer,
    pub(crate) nodes: wgpu::Buffer,
}

/// Most nodes in one cell for which a level is built on the GPU: its rank
/// pass costs each node a scan of its cell, so a map whose features crowd
/// into a few cells (a 10⁶-node map's coarse levels) is built faster on the
/// CPU (linear in the nodes) and uploaded.
pub const GPU_RANK_CELL: u32 = 4096;

/// One level of the feature grid on the GPU, as its stage builds it.
struct GpuLevel {
    start: wgpu::Buffer,
    sorted: wgpu::Buffer,
    feat: wgpu::Buffer,
}

/// The vote grid's uniform block and yaw thresholds, resident on the GPU.
pub(crate) struct GpuVoteGrid {
    pub(crate) params: CountParams,
    pub(crate) thresholds: wgpu::Buffer,
}

/// The dispatch parameters of a pass over `n` items.
fn items(n: u32) -> Dispatch {
    Dispatch {
        n,
        begin: 0,
        base: 0,
        pad: 0,
    }
}

/// The buffers `grid_count` and `compact` work on for one run of windows.
/// The table, cell_start and flags buffers must start cleared.
pub(crate) struct CountBuffers<'a> {
    pub(crate) votes: &'a wgpu::Buffer,
    /// [`window_layout`] of the run.
    pub(crate) windows: &'a wgpu::Buffer,
    /// The hash tables: `n_slots` [`Slot`]s.
    pub(crate) table: &'a wgpu::Buffer,
    /// `n_slots + 2` u32.
    pub(crate) cell_start: &'a wgpu::Buffer,
    /// `n_votes` u32.
    pub(crate) by_cell: &'a wgpu::Buffer,
    /// `n_votes + 1` u32.
    pub(crate) flags: &'a wgpu::Buffer,
    /// `n_votes` u32: each vote's window, found once by the first phase.
    pub(crate) vote_window: &'a wgpu::Buffer,
    /// `n_votes` votes.
    pub(crate) compact: &'a wgpu::Buffer,
    /// `n_windows + 2` u32.
    pub(crate) window_kept: &'a wgpu::Buffer,
}

impl Gpu {
    /// Builds every level of the feature grid of `nodes` on the GPU
    /// (`shaders/feature_grid.wgsl`, level by level) and lays the levels
    /// out one after the other. `host` is the same plan built by the CPU
    /// mirror ([`FeatureLevels::build`]), which the caller needs anyway: a
    /// level whose largest cell holds more than [`GPU_RANK_CELL`] nodes, or
    /// that the GPU did not finish (a loop cut short, as llvmpipe does after
    /// 65535 iterations), is uploaded from it instead: the same grid either
    /// way.
    pub fn build_feature_grid(
        &self,
        nodes: &[MapNode],
        plan: &GridPlan,
        host: &FeatureLevels,
    ) -> Result<GpuGrid> {
        if plan.levels.is_empty()
            || plan.levels.len() > MAX_LEVELS
            || host.levels.len() != plan.levels.len()
        {
            return Err(Error::Gpu(format!(
                "feature grid: {} levels planned, {} built (1 to {MAX_LEVELS})",
                plan.levels.len(),
                host.levels.len()
            )));
        }
        let nodes_buf = self.upload("nodes", nodes);
        let mut built = Vec::with_capacity(plan.levels.len());
        for (k, level) in host.levels.iter().enumerate() {
            let largest = level.start.windows(2).map(|c| c[1] - c[0]).max();
            let on_gpu = if largest.unwrap_or(0) <= GPU_RANK_CELL {
                let (level, complete) = self.build_level_on_gpu(&nodes_buf, plan, k)?;
                complete.then_some(level)
            } else {
                None
            };
            built.push(if let Some(level) = on_gpu {
                level
            } else {
                let feat: Vec<f32> = level.feat.iter().flatten().copied().collect();
                GpuLevel {
                    start: self.upload("grid start", &level.start),
                    sorted: self.upload("grid nodes", &level.nodes),
                    feat: self.upload("grid features", &feat),
                }
            });
        }
        // Concatenate the levels: byte sizes of each level's three arrays.
        let n = plan.candidates.len() as u64;
        let start_bytes: Vec<u64> = plan
            .levels
            .iter()
            .map(|p| (u64::from(p.nx) * u64::from(p.ny) + 1) * 4)
            .collect();
        let levels_n = plan.levels.len() as u64;
        let start = self.storage("grid start", start_bytes.iter().sum());
        let sorted = self.storage("grid nodes", levels_n * n * 4);
        let feat = self.storage("grid features", levels_n * n * 8);
        self.submit("feature_grid levels", None, |rec| {
            let mut at = 0;
            for (k, level) in built.iter().enumerate() {
                let k = k as u64;
                rec.copy(&level.start, 0, &start, at, start_bytes[k as usize]);
                at += start_bytes[k as usize];
                if n > 0 {
                    rec.copy(&level.sorted, 0, &sorted, k * n * 4, n * 4);
                    rec.copy(&level.feat, 0, &feat, k * n * 8, n * 8);
                }
            }
            Ok(())
        })?;
        // Unused levels reach −∞: `reach >= δ` fails for every δ, the −1 of
        // a sanitised sample included.
        let unused = GridParams {
            reach: f32::NEG_INFINITY,
            ..GridParams::default()
        };
        let mut levels = [unused; MAX_LEVELS];
        levels[..plan.levels.len()].copy_from_slice(&plan.levels);
        Ok(GpuGrid {
            params: plan.levels[0],
            levels,
            start,
            sorted,
            feat,
            nodes: nodes_buf,
        })
    }

    /// The GPU build of level `level` of the feature grid, and whether it
    /// completed.
    fn build_level_on_gpu(
        &self,
        nodes_buf: &wgpu::Buffer,
        plan: &GridPlan,
        level: usize,
    ) -> Result<(GpuLevel, bool)> {
        let p = plan.levels[level];
        let n_cells =
            p.nx.checked_mul(p.ny)
                .filter(|&c| c < u32::MAX)
                .ok_or_else(|| Error::Gpu("feature grid too large".into()))?;
        let n = plan.candidates.len() as u64;
        let cells_bytes = (u64::from(n_cells) + 1) * 4;
        let cand = self.upload("grid candidates", &plan.candidates);
        let node_cell = self.storage("node cells", n * 4);
        let cursor = self.storage("grid cursor", cells_bytes);
        let start = self.storage("grid start", cells_bytes);
        let scratch = self.storage("grid scratch", n * 4);
        let sorted = self.storage("grid nodes", n * 4);
        let feat = self.storage("grid features", n * 8);
        let k = &self.kernels.feature_grid;
        let (cells, readback) = self.submit("feature_grid", None, |rec| {
            let phase = |rec: &mut Recorder<'_>, phase: usize| {
                let d = items(n as u32);
                rec.dispatch(
                    &k[phase],
                    n,
                    &[
                        Bind::uniform("grid", &p),
                        Bind::uniform("d", &d),
                        Bind::storage("nodes", nodes_buf),
                        Bind::storage("cand", &cand),
                        Bind::storage("node_cell", &node_cell),
                        Bind::storage("cursor", &cursor),
                        Bind::storage("start", &start),
                        Bind::storage("scratch", &scratch),
                        Bind::storage("sorted", &sorted),
                        Bind::storage("feat", &feat),
                    ],
                )
            };
            phase(rec, 0)?;
            rec.copy(&cursor, 0, &start, 0, cells_bytes);
            rec.prefix_sum(&start, n_cells + 1)?;
            rec.copy(&start, 0, &cursor, 0, cells_bytes);
            phase(rec, 1)?;
            phase(rec, 2)?;
            rec.read_back::<u32>(&node_cell, 0, n as usize)
        })?;
        // Phase 2 marks the nodes it could not place.
        let cells = readback.take(cells)?;
        let complete = cells.iter().all(|&c| c != u32::MAX);
        Ok((
            GpuLevel {
                start,
                sorted,
                feat,
            },
            complete,
        ))
    }

    /// Runs `feature_grid` on the GPU for level `level` of `plan` and reads
    /// the grid back; an error if the GPU could not finish it.
    pub fn feature_grid(
        &self,
        nodes: &[MapNode],
        plan: &GridPlan,
        level: usize,
    ) -> Result<FeatureGrid> {
        let p = *plan
            .levels
            .get(level)
            .ok_or_else(|| Error::Gpu(format!("feature_grid: no level {level}")))?;
        let nodes_buf = self.upload("nodes", nodes);
        let (grid, complete) = self.build_level_on_gpu(&nodes_buf, plan, level)?;
        if !complete {
            return Err(Error::Gpu("feature_grid: a loop was cut short".into()));
        }
        let n = p.n_grid as usize;
        let what = "feature_grid read-back";
        let feat: Vec<f32> = self.read(&grid.feat, 2 * n, what)?;
        Ok(FeatureGrid {
            params: p,
            start: self.read(&grid.start, (p.nx * p.ny) as usize + 1, what)?,
            nodes: self.read(&grid.sorted, n, what)?,
            feat: feat.chunks_exact(2).map(|f| [f[0], f[1]]).collect(),
        })
    }

    /// Runs `range_match` on the GPU: the match count of every sample.
    pub fn range_match(&self, grid: &GpuGrid, samples: &[Sample]) -> Result<Vec<u32>> {
        let n = u32::try_from(samples.len()).map_err(|_| Error::Gpu("too many samples".into()))?;
        let samples_buf = self.upload("samples", samples);
        let counts = self.storage("counts", (u64::from(n) + 1) * 4);
        let status = self.storage("status", u64::from(n) * 4);
        let ((st, ct), rb) = self.submit("range_match", None, |rec| {
            rec.encode_range_match(grid, &samples_buf, &counts, &status, 0, n)?;
            Ok((
                rec.read_back::<u32>(&status, 0, samples.len())?,
                rec.read_back::<u32>(&counts, 0, samples.len())?,
            ))
        })?;
        check_status(&rb.take(st)?, "range_match")?;
        rb.take(ct)
    }

    /// Runs `vote` on the GPU; `offsets` as for [`super::vote::vote`].
    pub fn vote(&self, grid: &GpuGrid, samples: &[Sample], offsets: &[u32]) -> Result<Vec<Vote>> {
        if offsets.len() != samples.len() + 1 || offsets.windows(2).any(|w| w[1] < w[0]) {
            return Err(Error::Gpu(
                "vote: offsets must be non-decreasing, one entry more than samples".into(),
            ));
        }
        let n = samples.len() as u32;
        let base = offsets[0];
        let total = offsets[samples.len()] - base;
        let samples_buf = self.upload("samples", samples);
        let offsets_buf = self.upload("offsets", offsets);
        let votes = self.storage("votes", u64::from(total) * 20);
        let status = self.storage("status", u64::from(n) * 4);
        let ((st, vt), rb) = self.submit("vote", None, |rec| {
            rec.encode_vote(
                grid,
                &samples_buf,
                &offsets_buf,
                &votes,
                &status,
                0,
                n,
                base,
            )?;
            Ok((
                rec.read_back::<u32>(&status, 0, samples.len())?,
                rec.read_back::<Vote>(&votes, 0, total as usize)?,
            ))
        })?;
        check_status(&rb.take(st)?, "vote")?;
        rb.take(vt)
    }

    /// Uploads the vote grid's thresholds.
    pub(crate) fn upload_vote_grid(&self, grid: &VoteGrid) -> GpuVoteGrid {
        GpuVoteGrid {
            params: grid.params,
            thresholds: self.upload("yaw thresholds", &grid.upload_thresholds()),
        }
    }

    /// Runs `grid_count` and `compact` on the GPU for windows whose votes
    /// are `votes[window_votes[w]..window_votes[w + 1]]`.
    pub fn grid_count(
        &self,
        grid: &VoteGrid,
        votes: &[Vote],
        window_votes: &[u32],
    ) -> Result<GridCountOutput> {
        let n_windows = window_votes.len().saturating_sub(1) as u32;
        let n_votes = votes.len() as u32;
        if window_votes.last().copied().unwrap_or(0) != n_votes
            || window_votes.first().is_some_and(|&v| v != 0)
            || window_votes.windows(2).any(|w| w[1] < w[0])
        {
            return Err(Error::Gpu(
                "grid_count: window offsets must rise from 0 to the number of votes".into(),
            ));
        }
        let counts: Vec<u32> = window_votes.windows(2).map(|w| w[1] - w[0]).collect();
        let layout = window_layout(&counts);
        let n_slots = layout.last().copied().unwrap_or(0);
        let vg = self.upload_vote_grid(grid);
        let votes_buf = self.upload("votes", votes);
        let windows = self.upload("windows", &layout);
        let slots = u64::from(n_slots);
        let nv = u64::from(n_votes);
        let table = self.storage("table", slots * std::mem::size_of::<Slot>() as u64);
        let cell_start = self.storage("cell start", (slots + 2) * 4);
        let by_cell = self.storage("by cell", nv * 4);
        let flags = self.storage("flags", (nv + 1) * 4);
        let vote_window = self.storage("vote window", nv * 4);
        let compact = self.storage("compact", nv * 20);
        let window_kept = self.storage("window kept", (u64::from(n_windows) + 2) * 4);
        let bufs = CountBuffers {
            votes: &votes_buf,
            windows: &windows,
            table: &table,
            cell_start: &cell_start,
            by_cell: &by_cell,
            flags: &flags,
            vote_window: &vote_window,
            compact: &compact,
            window_kept: &window_kept,
        };
        let ((kt, ft), rb) = self.submit("grid_count", None, |rec| {
            rec.encode_grid_count(&vg, &bufs, n_votes, n_windows, n_slots)?;
            Ok((
                rec.read_back::<u32>(&window_kept, 0, n_windows as usize + 2)?,
                rec.read_back::<u32>(&flags, 0, n_votes as usize + 1)?,
            ))
        })?;
        let kept = rb.take(kt)?;
        if kept[n_windows as usize + 1] != 0 {
            return Err(Error::Gpu(
                "grid_count: a hash-table insertion failed".into(),
            ));
        }
        let scan = rb.take(ft)?;
        let total = kept[n_windows as usize];
        Ok(GridCountOutput {
            keep: scan.windows(2).map(|w| w[1] - w[0]).collect(),
            window_kept: kept[..=n_windows as usize].to_vec(),
            compact: self.read(&compact, total as usize, "grid_count read-back")?,
        })
    }

    /// Runs `prefix_sum` on the GPU: the exclusive prefix sum of `data`.
    pub fn prefix_sum(&self, data: &[u32]) -> Result<Vec<u32>> {
        let n = u32::try_from(data.len()).map_err(|_| Error::Gpu("too many items".into()))?;
        let buf = self.upload("scan data", data);
        let (pending, rb) = self.submit("prefix_sum", None, |rec| {
            rec.prefix_sum(&buf, n)?;
            rec.read_back::<u32>(&buf, 0, data.len())
        })?;
        rb.take(pending)
    }
}

impl Recorder<'_> {
    /// Records `range_match` for samples `begin..begin + n` of `samples`,
    /// writing their counts (and status) at the same indices of `counts`
    /// (and `status`).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn encode_range_match(
        &mut self,
        grid: &GpuGrid,
        samples: &wgpu::Buffer,
        counts: &wgpu::Buffer,
        status: &wgpu::Buffer,
        begin: u32,
        n: u32,
    ) -> Result<()> {
        let d = Dispatch {
            n,
            begin,
            base: 0,
            pad: 0,
        };
        let binds = [
            Bind::uniform("levels", &grid.levels),
            Bind::uniform("d", &d),
            Bind::storage("samples", samples),
            Bind::storage("start", &grid.start),
            Bind::storage("feat", &grid.feat),
            Bind::storage("counts", counts),
            Bind::storage("status", status),
        ];
        let gpu = self.gpu();
        self.dispatch(&gpu.kernels.range_match, u64::from(n), &binds)
    }

    /// Records `vote` for samples `begin..begin + n`, whose votes start at
    /// `offsets[begin] = base` and are written from `votes[0]`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn encode_vote(
        &mut self,
        grid: &GpuGrid,
        samples: &wgpu::Buffer,
        offsets: &wgpu::Buffer,
        votes: &wgpu::Buffer,
        status: &wgpu::Buffer,
        begin: u32,
        n: u32,
        base: u32,
    ) -> Result<()> {
        let d = Dispatch {
            n,
            begin,
            base,
            pad: 0,
        };
        let binds = [
            Bind::uniform("levels", &grid.levels),
            Bind::uniform("d", &d),
            Bind::storage("samples", samples),
            Bind::storage("start", &grid.start),
            Bind::storage("grid_nodes", &grid.sorted),
            Bind::storage("feat", &grid.feat),
            Bind::storage("nodes", &grid.nodes),
            Bind::storage("offsets", offsets),
            Bind::storage("votes", votes),
            Bind::storage("status", status),
        ];
        let gpu = self.gpu();
        self.dispatch(&gpu.kernels.vote, u64::from(n), &binds)
    }

    /// Records `grid_count` (its six phases and two prefix sums) and
    /// `compact` for `n_votes` votes of `n_windows` windows whose tables
    /// have `n_slots` slots in all.
    pub(crate) fn encode_grid_count(
        &mut self,
        grid: &GpuVoteGrid,
        b: &CountBuffers<'_>,
        n_votes: u32,
        n_windows: u32,
        n_slots: u32,
    ) -> Result<()> {
        let cp = CountParams {
            n_windows,
            n_votes,
            ..grid.params
        };
        let count = |rec: &mut Recorder<'_>, phase: usize, n: u32| -> Result<()> {
            let d = items(n);
            let binds = [
                Bind::uniform("cp", &cp),
                Bind::uniform("d", &d),
                Bind::storage("votes", b.votes),
                Bind::storage("windows", b.windows),
                Bind::storage("table", b.table),
                Bind::storage("thresholds", &grid.thresholds),
                Bind::storage("cell_start", b.cell_start),
                Bind::storage("by_cell", b.by_cell),
                Bind::storage("flags", b.flags),
                Bind::storage("vote_window", b.vote_window),
            ];
            let gpu = rec.gpu();
            rec.dispatch(&gpu.kernels.grid_count[phase], u64::from(n), &binds)
        };
        if n_votes > 0 {
            count(self, 0, n_votes)?;
            count(self, 1, n_slots)?;
            self.prefix_sum(b.cell_start, n_slots + 1)?;
            for phase in 2..=5 {
                count(self, phase, n_votes)?;
            }
        }
        self.prefix_sum(b.flags, n_votes + 1)?;
        let compact = |rec: &mut Recorder<'_>, phase: usize, n: u32| -> Result<()> {
            let d = items(n);
            let binds = [
                Bind::uniform("cp", &cp),
                Bind::uniform("d", &d),
                Bind::storage("votes", b.votes),
                Bind::storage("flags", b.flags),
                Bind::storage("windows", b.windows),
                Bind::storage("cell_start", b.cell_start),
                Bind::storage("compact", b.compact),
                Bind::storage("window_kept", b.window_kept),
            ];
            let gpu = rec.gpu();
            rec.dispatch(&gpu.kernels.compact[phase], u64::from(n), &binds)
        };
        compact(self, 0, n_votes)?;
        compact(self, 1, n_windows + 1)
    }

    /// Records an exclusive prefix sum of the first `n` u32 of `data`
    /// (`shaders/prefix_sum.wgsl`, recursively over the block sums, whose
    /// buffers the lane keeps).
    pub(crate) fn prefix_sum(&mut self, data: &wgpu::Buffer, n: u32) -> Result<()> {
        self.prefix_sum_level(data, n, 0)
    }

    fn prefix_sum_level(&mut self, data: &wgpu::Buffer, n: u32, level: usize) -> Result<()> {
        if n == 0 {
            return Ok(());
        }
        let block = super::layout::SCAN_BLOCK;
        let blocks = n.div_ceil(block);
        let sums = self.scan_scratch(level, u64::from(blocks) * 4);
        let gpu = self.gpu();
        let k = &gpu.kernels.prefix_sum;
        let binds = |d| {
            [
                Bind::uniform("d", d),
                Bind::storage("data", data),
                Bind::storage("sums", &sums),
            ]
        };
        let d = items(n);
        self.dispatch_workgroups(&k[0], u64::from(blocks), &binds(&d))?;
        if blocks > 1 {
            self.prefix_sum_level(&sums, blocks, level + 1)?;
            self.dispatch_workgroups(&k[1], u64::from(blocks), &binds(&d))?;
        }
        Ok(())
    }
}

/// An error when a stage flagged samples it could not finish.
fn check_status(status: &[u32], stage: &str) -> Result<()> {
    match status.iter().filter(|&&s| s != 0).count() {
        0 => Ok(()),
        n => Err(Error::Gpu(format!(
            "{stage}: a loop was cut short for {n} samples"
        ))),
    }
}
