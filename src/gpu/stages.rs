//! Recording each stage into a command encoder, and one-shot runners that
//! upload inputs, run one stage and read its output back — the runners are
//! what the parity tests compare with the CPU mirrors, and they record the
//! stages with the same functions as the batch driver.

use super::context::Gpu;
use super::feature_grid::{FeatureGrid, GridPlan};
use super::grid_count::{GridCountOutput, VoteGrid, window_layout};
use super::layout::{CountParams, Dispatch, GridParams, Slot};
use crate::error::{Error, Result};
use crate::layout::{MapNode, Sample, Vote};

/// The feature grid and the map nodes, resident on the GPU.
pub struct GpuGrid {
    /// The grid geometry.
    pub params: GridParams,
    pub(crate) params_buf: wgpu::Buffer,
    pub(crate) start: wgpu::Buffer,
    pub(crate) sorted: wgpu::Buffer,
    pub(crate) feat: wgpu::Buffer,
    pub(crate) nodes: wgpu::Buffer,
    n_cells: u32,
}

/// The vote grid's uniform block and yaw thresholds, resident on the GPU.
pub(crate) struct GpuVoteGrid {
    pub(crate) params: CountParams,
    pub(crate) thresholds: wgpu::Buffer,
}

/// The buffers `grid_count` works on for one run of windows.
pub(crate) struct CountBuffers<'a> {
    pub(crate) votes: &'a wgpu::Buffer,
    pub(crate) windows: &'a wgpu::Buffer,
    pub(crate) table: &'a wgpu::Buffer,
    pub(crate) keep: &'a wgpu::Buffer,
    pub(crate) compact: &'a wgpu::Buffer,
    pub(crate) window_kept: &'a wgpu::Buffer,
}

impl Gpu {
    /// Builds the feature grid of `nodes` on the GPU (`shaders/feature_grid.wgsl`).
    pub fn build_feature_grid(&self, nodes: &[MapNode], plan: &GridPlan) -> Result<GpuGrid> {
        let p = plan.params;
        let n_cells =
            p.nx.checked_mul(p.ny)
                .filter(|&c| c < u32::MAX)
                .ok_or_else(|| Error::Gpu("feature grid too large".into()))?;
        let n = plan.candidates.len() as u64;
        let cells_bytes = (u64::from(n_cells) + 1) * 4;
        let params_buf = self.uniform(&p);
        let nodes_buf = self.upload("nodes", nodes);
        let cand = self.upload("grid candidates", &plan.candidates);
        let node_cell = self.storage("node cells", n * 4);
        let cursor = self.storage("grid cursor", cells_bytes);
        let start = self.storage("grid start", cells_bytes);
        let scratch = self.storage("grid scratch", n * 4);
        let sorted = self.storage("grid nodes", n * 4);
        let feat = self.storage("grid features", n * 8);
        let k = &self.kernels.feature_grid;
        self.run("feature_grid", |enc| {
            let phase = |phase| {
                self.uniform(&Dispatch {
                    n: n as u32,
                    begin: 0,
                    base: 0,
                    phase,
                })
            };
            let bufs = |d: &'_ wgpu::Buffer| {
                [
                    &params_buf,
                    d,
                    &nodes_buf,
                    &cand,
                    &node_cell,
                    &cursor,
                    &start,
                    &scratch,
                    &sorted,
                    &feat,
                ]
                .map(Clone::clone)
            };
            let (d0, d1, d2) = (phase(0), phase(1), phase(2));
            self.dispatch(enc, k, n, &bufs(&d0).each_ref())?;
            enc.copy_buffer_to_buffer(&cursor, 0, &start, 0, cells_bytes);
            self.encode_prefix_sum(enc, &start, n_cells + 1)?;
            enc.copy_buffer_to_buffer(&start, 0, &cursor, 0, cells_bytes);
            self.dispatch(enc, k, n, &bufs(&d1).each_ref())?;
            self.dispatch(enc, k, n, &bufs(&d2).each_ref())?;
            Ok(())
        })?;
        Ok(GpuGrid {
            params: p,
            params_buf,
            start,
            sorted,
            feat,
            nodes: nodes_buf,
            n_cells,
        })
    }

    /// Reads a resident feature grid back.
    pub fn read_feature_grid(&self, grid: &GpuGrid) -> Result<FeatureGrid> {
        let n = grid.params.n_grid as usize;
        let feat: Vec<f32> = self.read(&grid.feat, 2 * n, "feature_grid read-back")?;
        Ok(FeatureGrid {
            params: grid.params,
            start: self.read(
                &grid.start,
                grid.n_cells as usize + 1,
                "feature_grid read-back",
            )?,
            nodes: self.read(&grid.sorted, n, "feature_grid read-back")?,
            feat: feat.chunks_exact(2).map(|f| [f[0], f[1]]).collect(),
        })
    }

    /// Runs `feature_grid` on the GPU and reads the grid back.
    pub fn feature_grid(&self, nodes: &[MapNode], plan: &GridPlan) -> Result<FeatureGrid> {
        let grid = self.build_feature_grid(nodes, plan)?;
        self.read_feature_grid(&grid)
    }

    /// Records `range_match` for samples `begin..begin + n` of `samples`,
    /// writing their counts at the same indices of `counts`.
    pub(crate) fn encode_range_match(
        &self,
        enc: &mut wgpu::CommandEncoder,
        grid: &GpuGrid,
        samples: &wgpu::Buffer,
        counts: &wgpu::Buffer,
        begin: u32,
        n: u32,
    ) -> Result<()> {
        let d = self.uniform(&Dispatch {
            n,
            begin,
            base: 0,
            phase: 0,
        });
        let bufs = [
            &grid.params_buf,
            &d,
            samples,
            &grid.start,
            &grid.feat,
            counts,
        ];
        self.dispatch(enc, &self.kernels.range_match, u64::from(n), &bufs)
    }

    /// Records `vote` for samples `begin..begin + n`, whose votes start at
    /// `offsets[begin] = base` and are written from `votes[0]`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn encode_vote(
        &self,
        enc: &mut wgpu::CommandEncoder,
        grid: &GpuGrid,
        samples: &wgpu::Buffer,
        offsets: &wgpu::Buffer,
        votes: &wgpu::Buffer,
        begin: u32,
        n: u32,
        base: u32,
    ) -> Result<()> {
        let d = self.uniform(&Dispatch {
            n,
            begin,
            base,
            phase: 0,
        });
        let bufs = [
            &grid.params_buf,
            &d,
            samples,
            &grid.start,
            &grid.sorted,
            &grid.feat,
            &grid.nodes,
            offsets,
            votes,
        ];
        self.dispatch(enc, &self.kernels.vote, u64::from(n), &bufs)
    }

    /// Records all of `grid_count` for `n_votes` votes of `n_windows`
    /// windows: the five phases and the prefix sum of the keep flags. The
    /// table, keep and window_kept buffers must have been cleared.
    pub(crate) fn encode_grid_count(
        &self,
        enc: &mut wgpu::CommandEncoder,
        grid: &GpuVoteGrid,
        b: &CountBuffers<'_>,
        n_votes: u32,
        n_windows: u32,
    ) -> Result<()> {
        let cp = self.uniform(&CountParams {
            n_windows,
            n_votes,
            ..grid.params
        });
        let k = &self.kernels.grid_count;
        let run = |enc: &mut wgpu::CommandEncoder, phase: u32, n: u32| -> Result<()> {
            let d = self.uniform(&Dispatch {
                n,
                begin: 0,
                base: 0,
                phase,
            });
            let bufs = [
                &cp,
                &d,
                b.votes,
                b.windows,
                b.table,
                &grid.thresholds,
                b.keep,
                b.compact,
                b.window_kept,
            ];
            self.dispatch(enc, k, u64::from(n), &bufs)
        };
        if n_votes > 0 {
            run(enc, 0, n_votes)?;
            run(enc, 1, n_votes)?;
            run(enc, 2, n_votes)?;
        }
        self.encode_prefix_sum(enc, b.keep, n_votes + 1)?;
        if n_votes > 0 {
            run(enc, 3, n_votes)?;
        }
        run(enc, 4, n_windows + 1)
    }

    /// Runs `range_match` on the GPU: the match count of every sample.
    pub fn range_match(&self, grid: &GpuGrid, samples: &[Sample]) -> Result<Vec<u32>> {
        let n = u32::try_from(samples.len()).map_err(|_| Error::Gpu("too many samples".into()))?;
        let samples_buf = self.upload("samples", samples);
        let counts = self.storage("counts", (u64::from(n) + 1) * 4);
        self.run("range_match", |enc| {
            self.encode_range_match(enc, grid, &samples_buf, &counts, 0, n)?;
            Ok(())
        })?;
        self.read(&counts, samples.len(), "range_match read-back")
    }

    /// Runs `vote` on the GPU; `offsets` as for [`super::vote::vote`].
    pub fn vote(&self, grid: &GpuGrid, samples: &[Sample], offsets: &[u32]) -> Result<Vec<Vote>> {
        if offsets.len() != samples.len() + 1 {
            return Err(Error::Gpu(
                "vote: offsets must have one entry more than samples".into(),
            ));
        }
        let n = samples.len() as u32;
        let base = offsets[0];
        let total = offsets[samples.len()] - base;
        let samples_buf = self.upload("samples", samples);
        let offsets_buf = self.upload("offsets", offsets);
        let votes = self.storage("votes", u64::from(total) * 20);
        self.run("vote", |enc| {
            self.encode_vote(enc, grid, &samples_buf, &offsets_buf, &votes, 0, n, base)?;
            Ok(())
        })?;
        self.read(&votes, total as usize, "vote read-back")
    }

    /// Uploads the vote grid's thresholds.
    pub(crate) fn upload_vote_grid(&self, grid: &VoteGrid) -> GpuVoteGrid {
        let thresholds = if grid.thresholds.is_empty() {
            vec![0.0f32]
        } else {
            grid.thresholds.clone()
        };
        GpuVoteGrid {
            params: grid.params,
            thresholds: self.upload("yaw thresholds", &thresholds),
        }
    }

    /// Runs `grid_count` on the GPU for windows whose votes are
    /// `votes[window_votes[w]..window_votes[w + 1]]`.
    pub fn grid_count(
        &self,
        grid: &VoteGrid,
        votes: &[Vote],
        window_votes: &[u32],
    ) -> Result<GridCountOutput> {
        let n_windows = window_votes.len().saturating_sub(1) as u32;
        let n_votes = votes.len() as u32;
        if window_votes.last().copied().unwrap_or(0) != n_votes {
            return Err(Error::Gpu(
                "grid_count: window offsets do not cover the votes".into(),
            ));
        }
        let counts: Vec<u32> = window_votes.windows(2).map(|w| w[1] - w[0]).collect();
        let layout = window_layout(&counts);
        let slots = u64::from(layout.last().copied().unwrap_or(0));
        let vg = self.upload_vote_grid(grid);
        let votes_buf = self.upload("votes", votes);
        let windows = self.upload("windows", &layout);
        let table = self.storage("table", slots * std::mem::size_of::<Slot>() as u64);
        let keep = self.storage("keep", (u64::from(n_votes) + 1) * 4);
        let compact = self.storage("compact", u64::from(n_votes) * 20);
        let window_kept = self.storage("window kept", (u64::from(n_windows) + 2) * 4);
        self.run("grid_count", |enc| {
            let bufs = CountBuffers {
                votes: &votes_buf,
                windows: &windows,
                table: &table,
                keep: &keep,
                compact: &compact,
                window_kept: &window_kept,
            };
            self.encode_grid_count(enc, &vg, &bufs, n_votes, n_windows)?;
            Ok(())
        })?;
        let kept: Vec<u32> =
            self.read(&window_kept, n_windows as usize + 2, "grid_count read-back")?;
        if kept[n_windows as usize + 1] != 0 {
            return Err(Error::Gpu("grid_count: a hash table overflowed".into()));
        }
        let scan: Vec<u32> = self.read(&keep, n_votes as usize + 1, "grid_count read-back")?;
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
        self.run("prefix_sum", |enc| {
            self.encode_prefix_sum(enc, &buf, n)?;
            Ok(())
        })?;
        self.read(&buf, data.len(), "prefix_sum read-back")
    }
}
