//! The batch driver: chunking, the stage sequence per chunk, the CPU
//! refinement and the CPU path for the windows the GPU cannot take.

use super::context::{Gpu, GpuCounts};
use super::feature_grid::{FeatureLevels, GridPlan, grid_plan};
use super::grid_count::{HEADING_TOLERANCE, VoteGrid, table_size, window_layout};
use super::layout::Slot;
use super::recorder::BindCache;
use super::stages::{CountBuffers, GpuGrid, GpuVoteGrid};
use crate::cluster::Dbscan;
use crate::error::{Error, Result};
use crate::estimate::estimate;
use crate::layout::{Sample, Vote};
use crate::localizer::{BatchLocalizer, Candidate, Localizer, PreparedWindow};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, mpsc};
use std::time::Instant;

/// Positions beyond this (m) are routed to the CPU path: they are far
/// outside any building and would make the vote grid's rounding bound
/// meaningless.
const MAX_COORD: f32 = 1e15;
/// Default most samples per chunk (32 MiB of samples).
const DEFAULT_SAMPLES: usize = 1 << 20;
/// Default most votes per chunk (at most 100 bytes of buffers per vote:
/// about 400 MiB).
const DEFAULT_VOTES: usize = 1 << 22;
/// Most bytes of each of the feature grid's concatenated arrays (its levels'
/// cell starts; its levels' features): finer levels are left out beyond it
/// (8 levels of a 10⁶-node map).
const GRID_LEVEL_BYTES: u64 = 64 << 20;
const VOTE_BYTES: u64 = std::mem::size_of::<Vote>() as u64;
const SAMPLE_BYTES: u64 = std::mem::size_of::<Sample>() as u64;
const SLOT_BYTES: u64 = std::mem::size_of::<Slot>() as u64;

/// Limits on the chunks of the GPU backend. `None` means "as large as the
/// device limits and the default memory budget allow"; smaller values are
/// for tests and for sharing the GPU. They never change the results.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GpuOptions {
    /// Most samples per chunk; a window with more is localized on the CPU.
    pub max_samples_per_chunk: Option<usize>,
    /// Most votes per chunk; a window with more is localized on the CPU.
    pub max_votes_per_chunk: Option<usize>,
    /// Most windows per chunk.
    pub max_windows_per_chunk: Option<usize>,
}

/// The chunk sizes in force.
#[derive(Debug, Clone, Copy)]
struct Caps {
    samples: usize,
    votes: usize,
    windows: usize,
}

/// Where the time of a batch went, for `maght bench` and `examples/gpu_bench.rs`.
///
/// The GPU work is timed on the host around each submission and its wait
/// (three per vote chunk: matching, voting with the filter, the
/// candidates' read-back), so the times include the submission overhead;
/// they add up to the GPU thread's busy time. `refine_s` is the CPU time of DBSCAN + estimate on
/// the read-back candidates (wall time of the refinement thread), which runs
/// while the GPU works on the next chunk; `cpu_path_s` is the CPU path for
/// the windows the GPU could not take. `total_s` is the wall time of the
/// whole call.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    /// The adapter, in words.
    pub adapter: String,
    /// Windows in the batch.
    pub windows: usize,
    /// Windows localized on the CPU path (see [`GpuOptions`] and the
    /// module documentation).
    pub cpu_path_windows: usize,
    /// Sample chunks run.
    pub sample_chunks: usize,
    /// Vote chunks run.
    pub vote_chunks: usize,
    /// Samples uploaded.
    pub samples: u64,
    /// Votes cast on the GPU.
    pub votes: u64,
    /// Votes kept by grid_count and read back.
    pub candidates: u64,
    /// Map entries the matching examined, summed over the samples (the
    /// feature-grid cells around each sample at its level: the count pass
    /// and the vote pass each examine them once).
    pub nodes_scanned: u64,
    /// `nodes_scanned / samples`.
    pub nodes_scanned_per_sample: f64,
    /// `votes / samples`: the matches per sample.
    pub matches_per_sample: f64,
    /// Uploads of samples and per-chunk tables, and finding the pooled
    /// buffers (s).
    pub upload_s: f64,
    /// The sample chunks' submissions: range_match, its prefix sum and
    /// the offsets' read-back (s).
    pub match_s: f64,
    /// The vote chunks' main submissions: vote, grid_count (hashing,
    /// sorting by cell, the ε counts), its prefix sums, the compaction and
    /// the read-back of each window's kept count (s).
    pub vote_count_s: f64,
    /// The candidates' read-backs (s).
    pub readback_s: f64,
    /// DBSCAN, estimate and finish on the candidates (s, overlapping the GPU).
    pub refine_s: f64,
    /// The CPU path for windows the GPU could not take (s).
    pub cpu_path_s: f64,
    /// Wall time of the batch (s).
    pub total_s: f64,
    /// `windows / total_s`.
    pub windows_per_s: f64,
    /// Submissions, buffers and bind groups made during the batch.
    #[serde(flatten)]
    pub counts: GpuCounts,
    /// Vote chunks' mean submissions (`counts.submits / vote_chunks`).
    pub submits_per_vote_chunk: f64,
}

/// Reusable device buffers, grown on demand up to the chunk caps, and the
/// bind groups made of them.
#[derive(Default)]
struct Pool {
    buffers: HashMap<&'static str, wgpu::Buffer>,
    binds: BindCache,
}

impl Pool {
    fn get(&mut self, gpu: &Gpu, name: &'static str, bytes: u64) -> wgpu::Buffer {
        let bytes = bytes.max(super::context::MIN_BUFFER).next_multiple_of(16);
        if let Some(b) = self.buffers.get(name)
            && b.size() >= bytes
        {
            return b.clone();
        }
        // Grow geometrically (within the binding limit) to avoid reallocating
        // for every slightly larger chunk.
        let size = bytes.next_power_of_two().min(gpu.max_binding()).max(bytes);
        let b = gpu.storage(name, size);
        if let Some(old) = self.buffers.insert(name, b.clone()) {
            // Its bind groups would keep it alive.
            self.binds.forget(&old);
        }
        b
    }
}

/// The GPU batch localizer (see the [module documentation](super)).
pub struct GpuLocalizer<'a> {
    localizer: &'a Localizer,
    gpu: Arc<Gpu>,
    grid: GpuGrid,
    plan: GridPlan,
    /// The same feature grid on the host, to count what the matching scans.
    host_grid: FeatureLevels,
    /// Largest |coordinate| of a gridded node (m).
    node_bound: f64,
    /// Why every window goes to the CPU path, if it does.
    cpu_only: Option<String>,
    caps: Caps,
    pool: Mutex<Pool>,
}

/// Windows whose candidates were read back, for the refinement.
struct Job {
    /// Per window: its index in the batch, its vote count, and the range of
    /// its candidates in `candidates`.
    windows: Vec<(usize, u32, std::ops::Range<usize>)>,
    candidates: Vec<Vote>,
}

impl<'a> GpuLocalizer<'a> {
    /// The GPU backend for `localizer` on the adapter of
    /// [`find_adapter`](super::find_adapter).
    pub fn new(localizer: &'a Localizer) -> Result<GpuLocalizer<'a>> {
        Self::with_gpu(localizer, Arc::new(Gpu::new()?), GpuOptions::default())
    }

    /// The GPU backend for `localizer` on an opened device, with chunk limits.
    /// The map's feature grid is built here, once.
    pub fn with_gpu(
        localizer: &'a Localizer,
        gpu: Arc<Gpu>,
        options: GpuOptions,
    ) -> Result<GpuLocalizer<'a>> {
        let nodes = localizer.nodes();
        let plan = grid_plan(
            nodes,
            localizer.params().delta_max,
            gpu.max_binding().min(GRID_LEVEL_BYTES),
        );
        let host_grid = FeatureLevels::build(nodes, &plan);
        let grid = gpu.build_feature_grid(nodes, &plan, &host_grid)?;
        let mut node_bound = 0f64;
        let mut cpu_only = None;
        for &i in &plan.candidates {
            let n = &nodes[i as usize];
            let pos_ok = [n.px, n.py, n.pz]
                .iter()
                .all(|v| v.is_finite() && v.abs() <= MAX_COORD);
            let h2 = f64::from(n.hx).powi(2) + f64::from(n.hy).powi(2);
            let unit = (h2 - 1.0).abs() <= HEADING_TOLERANCE;
            if !pos_ok || !unit {
                cpu_only = Some(format!(
                    "map node {i} has a non-finite position or a heading that is not a unit vector"
                ));
                break;
            }
            node_bound = node_bound.max(f64::from(n.px.abs().max(n.py.abs()).max(n.pz.abs())));
        }
        let caps = caps(&gpu, &options, plan.candidates.len());
        Ok(GpuLocalizer {
            localizer,
            gpu,
            grid,
            plan,
            host_grid,
            node_bound,
            cpu_only,
            caps,
            pool: Mutex::new(Pool::default()),
        })
    }

    /// The device.
    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// Why this backend sends every window to the CPU path, if it does (a
    /// map node that breaks the shaders' assumptions).
    pub fn cpu_only_reason(&self) -> Option<&str> {
        self.cpu_only.as_deref()
    }

    /// Whether the shaders can take `window` (see the module documentation);
    /// the others go to the CPU path.
    fn fits_gpu(&self, window: &PreparedWindow) -> bool {
        let reach = self.grid.params.reach;
        window.samples.len() <= self.caps.samples
            && window.samples.iter().all(|s| {
                let pos_ok = [s.px, s.py, s.pz]
                    .iter()
                    .all(|v| v.is_finite() && v.abs() <= MAX_COORD);
                let h2 = f64::from(s.hx).powi(2) + f64::from(s.hy).powi(2);
                pos_ok
                    && (h2 - 1.0).abs() <= HEADING_TOLERANCE
                    && (s.delta.is_nan() || s.delta <= reach)
            })
    }

    /// The sample as uploaded: one that cannot match any node (NaN δ,
    /// non-finite feature, or farther than 2·reach outside the nodes'
    /// feature box) gets δ = −1, which the shaders skip — the same empty
    /// match set as on the CPU, and no huge cell coordinates on the GPU.
    fn sanitize(&self, s: &Sample) -> Sample {
        let p = &self.grid.params;
        let margin = 2.0 * p.reach;
        let inside = |f: f32, lo: f32, hi: f32| f >= lo - margin && f <= hi + margin;
        let matchable = s.delta >= 0.0
            && inside(s.fxy, p.lo_x, self.plan.hi[0])
            && inside(s.fz, p.lo_y, self.plan.hi[1]);
        if matchable {
            *s
        } else {
            Sample {
                fxy: 0.0,
                fz: 0.0,
                delta: -1.0,
                ..*s
            }
        }
    }

    /// The candidates of the windows, like [`Localizer::candidate_batch`],
    /// and where the time went. Candidates are in window order.
    pub fn candidates_timed(
        &self,
        windows: &[PreparedWindow],
    ) -> Result<(Vec<Candidate>, StageTimes)> {
        let t_total = Instant::now();
        let counts_before = self.gpu.counts();
        let mut times = StageTimes {
            adapter: self.gpu.describe(),
            windows: windows.len(),
            ..StageTimes::default()
        };
        let mut cpu_path: Vec<usize> = Vec::new();
        let mut on_gpu: Vec<usize> = Vec::new();
        for (i, w) in windows.iter().enumerate() {
            if self.cpu_only.is_none() && self.fits_gpu(w) {
                on_gpu.push(i);
            } else {
                cpu_path.push(i);
            }
        }
        // Bound on the votes' coordinates, for the vote grid's cell size.
        let sample_bound = on_gpu
            .iter()
            .flat_map(|&i| &windows[i].samples)
            .map(|s| {
                let (x, y, z) = (f64::from(s.px), f64::from(s.py), f64::from(s.pz));
                (x * x + y * y + z * z).sqrt()
            })
            .fold(0.0, f64::max);
        let bound = (self.node_bound + 1.0001 * sample_bound) * (1.0 + 1e-6) + 1.0;
        let dp = self.localizer.dbscan_params();
        let vote_grid = VoteGrid::new(dp.eps, dp.yaw_scale, dp.min_pts, bound);

        let mut results: Vec<Option<Candidate>> = vec![None; windows.len()];
        let mut pool = self
            .pool
            .lock()
            .map_err(|_| Error::Gpu("the buffer pool's lock is poisoned".into()))?;
        let thresholds = vote_grid.upload_thresholds();
        let thresholds_buf = pool.get(&self.gpu, "yaw thresholds", thresholds.len() as u64 * 4);
        self.gpu.write(&thresholds_buf, &thresholds);
        let gpu_vote_grid = GpuVoteGrid {
            params: vote_grid.params,
            thresholds: thresholds_buf,
        };
        let refined = std::thread::scope(|scope| -> Result<Vec<(usize, Candidate)>> {
            let (tx, rx) = mpsc::sync_channel::<Job>(2);
            let refiner = scope.spawn(move || {
                let mut out = Vec::new();
                let mut busy = 0.0;
                for job in rx {
                    let t = Instant::now();
                    let done: Vec<(usize, Candidate)> = job
                        .windows
                        .par_iter()
                        .map_init(Dbscan::default, |dbscan, (i, votes, range)| {
                            let cand = &job.candidates[range.clone()];
                            let est = estimate(cand, dbscan.votes(cand, &dp));
                            (
                                *i,
                                self.localizer
                                    .candidate_from(&windows[*i], *votes as usize, est),
                            )
                        })
                        .collect();
                    out.extend(done);
                    busy += t.elapsed().as_secs_f64();
                }
                (out, busy)
            });
            let mut gpu_run = || -> Result<()> {
                let mut start = 0;
                while start < on_gpu.len() {
                    // A chunk: consecutive GPU windows up to the sample and window caps.
                    let mut end = start;
                    let mut n_samples = 0;
                    while end < on_gpu.len()
                        && end - start < self.caps.windows
                        && n_samples + windows[on_gpu[end]].samples.len() <= self.caps.samples
                    {
                        n_samples += windows[on_gpu[end]].samples.len();
                        end += 1;
                    }
                    self.run_chunk(
                        windows,
                        &on_gpu[start..end],
                        &gpu_vote_grid,
                        &mut pool,
                        &tx,
                        &mut times,
                        &mut cpu_path,
                    )?;
                    start = end;
                }
                Ok(())
            };
            let gpu_result = gpu_run();
            drop(tx);
            let (out, busy) = refiner
                .join()
                .map_err(|_| Error::Gpu("the refinement thread panicked".into()))?;
            times.refine_s = busy;
            gpu_result.map(|()| out)
        })?;
        drop(pool);
        for (i, r) in refined {
            results[i] = Some(r);
        }

        let t = Instant::now();
        cpu_path.sort_unstable();
        let cpu_results: Vec<(usize, Candidate)> = cpu_path
            .par_iter()
            .flat_map_iter(|&i| {
                let r = self
                    .localizer
                    .candidate_batch(std::slice::from_ref(&windows[i]));
                r.into_iter().map(move |r| (i, r))
            })
            .collect();
        times.cpu_path_s = t.elapsed().as_secs_f64();
        times.cpu_path_windows = cpu_results.len();
        for (i, r) in cpu_results {
            results[i] = Some(r);
        }
        let results = results
            .into_iter()
            .enumerate()
            .map(|(i, r)| r.ok_or_else(|| Error::Gpu(format!("window {i} was not localized"))))
            .collect::<Result<Vec<_>>>()?;
        times.total_s = t_total.elapsed().as_secs_f64();
        times.windows_per_s = windows.len() as f64 / times.total_s.max(1e-12);
        times.counts = self.gpu.counts().since(counts_before);
        times.submits_per_vote_chunk =
            times.counts.submits as f64 / times.vote_chunks.max(1) as f64;
        let samples = times.samples.max(1) as f64;
        times.nodes_scanned_per_sample = times.nodes_scanned as f64 / samples;
        times.matches_per_sample = times.votes as f64 / samples;
        Ok((results, times))
    }

    /// One chunk of windows: count their matches, split them into runs whose
    /// votes fit a vote chunk, and for each run cast, filter and read back
    /// the candidates, handing them to the refinement thread.
    #[allow(clippy::too_many_arguments)]
    fn run_chunk(
        &self,
        windows: &[PreparedWindow],
        chunk: &[usize],
        vote_grid: &GpuVoteGrid,
        pool: &mut Pool,
        tx: &mpsc::SyncSender<Job>,
        times: &mut StageTimes,
        cpu_path: &mut Vec<usize>,
    ) -> Result<()> {
        let gpu = &*self.gpu;
        // Samples of the chunk and each window's first sample.
        let mut samples: Vec<Sample> = Vec::new();
        let mut first: Vec<u32> = Vec::with_capacity(chunk.len() + 1);
        for &i in chunk {
            first.push(samples.len() as u32);
            samples.extend(windows[i].samples.iter().map(|s| self.sanitize(s)));
        }
        first.push(samples.len() as u32);
        let n_samples = samples.len() as u32;
        times.sample_chunks += 1;
        times.samples += u64::from(n_samples);
        times.nodes_scanned += samples
            .iter()
            .map(|s| super::range_match::nodes_scanned(self.host_grid.for_sample(s), s) as u64)
            .sum::<u64>();

        let t = Instant::now();
        let samples_buf = pool.get(gpu, "samples", u64::from(n_samples) * SAMPLE_BYTES);
        let counts_bytes = (u64::from(n_samples) + 1) * 4;
        let status_bytes = u64::from(n_samples) * 4;
        let counts = pool.get(gpu, "counts", counts_bytes);
        let status = pool.get(gpu, "status", status_bytes);
        gpu.write(&samples_buf, &samples);
        times.upload_s += t.elapsed().as_secs_f64();

        // One submission: clear, count the matches, turn the counts into
        // offsets, read the offsets back.
        let t = Instant::now();
        let (pending, readback) = gpu.submit("range_match", Some(&mut pool.binds), |rec| {
            rec.clear(&counts, counts_bytes);
            rec.clear(&status, status_bytes);
            rec.encode_range_match(&self.grid, &samples_buf, &counts, &status, 0, n_samples)?;
            rec.prefix_sum(&counts, n_samples + 1)?;
            rec.read_back::<u32>(&counts, 0, n_samples as usize + 1)
        })?;
        let offsets = readback.take(pending)?;
        times.match_s += t.elapsed().as_secs_f64();

        // Split into runs of consecutive windows that fit one vote chunk.
        // The offsets come from the GPU: check them before trusting them.
        if offsets.windows(2).any(|w| w[1] < w[0]) {
            return Err(Error::Gpu("range_match: the match offsets decrease".into()));
        }
        let n_votes: Vec<u32> = (0..chunk.len())
            .map(|k| offsets[first[k + 1] as usize] - offsets[first[k] as usize])
            .collect();
        let mut runs: Vec<std::ops::Range<usize>> = Vec::new();
        let mut run_start = 0;
        let mut run_votes = 0usize;
        for k in 0..chunk.len() {
            let n = n_votes[k] as usize;
            if n > self.caps.votes {
                // Too big for any chunk: the CPU path takes it.
                if run_start < k {
                    runs.push(run_start..k);
                }
                cpu_path.push(chunk[k]);
                run_start = k + 1;
                run_votes = 0;
                continue;
            }
            if run_votes + n > self.caps.votes || k - run_start >= self.caps.windows {
                runs.push(run_start..k);
                run_start = k;
                run_votes = 0;
            }
            run_votes += n;
        }
        if run_start < chunk.len() {
            runs.push(run_start..chunk.len());
        }

        let bufs = SampleBuffers {
            samples: &samples_buf,
            offsets: &counts,
            status: &status,
        };
        for run in runs {
            let job = self.run_votes(
                &bufs, &offsets, &first, &n_votes, chunk, run, vote_grid, pool, times, cpu_path,
            )?;
            tx.send(job)
                .map_err(|_| Error::Gpu("the refinement thread stopped".into()))?;
        }
        Ok(())
    }

    /// Casts, filters and reads back the votes of the chunk's windows `run`.
    /// Windows the GPU could not finish go to `cpu_path`.
    #[allow(clippy::too_many_arguments)]
    fn run_votes(
        &self,
        sb: &SampleBuffers<'_>,
        offsets: &[u32],
        first: &[u32],
        n_votes: &[u32],
        chunk: &[usize],
        run: std::ops::Range<usize>,
        vote_grid: &GpuVoteGrid,
        pool: &mut Pool,
        times: &mut StageTimes,
        cpu_path: &mut Vec<usize>,
    ) -> Result<Job> {
        let gpu = &*self.gpu;
        let votes_of_run = &n_votes[run.clone()];
        let n_windows = run.len() as u32;
        let s0 = first[run.start];
        let s1 = first[run.end];
        let base = offsets[s0 as usize];
        let nv = offsets[s1 as usize] - base;
        if nv == 0 {
            // Nothing to cast (the count pass may still have given up on a
            // sample, which its status says).
            let status: Vec<u32> = gpu.read_at(
                sb.status,
                s0 as usize,
                (s1 - s0) as usize,
                "status read-back",
            )?;
            let mut job = Job {
                windows: Vec::new(),
                candidates: Vec::new(),
            };
            for k in run {
                let own = (first[k] - s0) as usize..(first[k + 1] - s0) as usize;
                if status[own].iter().any(|&s| s != 0) {
                    cpu_path.push(chunk[k]);
                } else {
                    job.windows.push((chunk[k], 0, 0..0));
                }
            }
            return Ok(job);
        }
        times.vote_chunks += 1;
        times.votes += u64::from(nv);

        let t = Instant::now();
        let layout = window_layout(votes_of_run);
        let n_slots = layout[layout.len() - 1];
        debug_assert_eq!(
            u64::from(n_slots),
            votes_of_run
                .iter()
                .map(|&n| u64::from(table_size(n)))
                .sum::<u64>()
        );
        let votes = pool.get(gpu, "votes", u64::from(nv) * VOTE_BYTES);
        let windows_buf = pool.get(gpu, "windows", layout.len() as u64 * 4);
        gpu.write(&windows_buf, &layout);
        let slots = u64::from(n_slots);
        let table_bytes = slots * SLOT_BYTES;
        let cell_bytes = (slots + 2) * 4;
        let flags_bytes = (u64::from(nv) + 1) * 4;
        let kept_bytes = (u64::from(n_windows) + 2) * 4;
        let table = pool.get(gpu, "table", table_bytes);
        let cell_start = pool.get(gpu, "cell start", cell_bytes);
        let by_cell = pool.get(gpu, "by cell", u64::from(nv) * 4);
        let flags = pool.get(gpu, "flags", flags_bytes);
        let vote_window = pool.get(gpu, "vote window", u64::from(nv) * 4);
        let compact = pool.get(gpu, "compact", u64::from(nv) * VOTE_BYTES);
        let window_kept = pool.get(gpu, "window kept", kept_bytes);
        times.upload_s += t.elapsed().as_secs_f64();
        let bufs = CountBuffers {
            votes: &votes,
            windows: &windows_buf,
            table: &table,
            cell_start: &cell_start,
            by_cell: &by_cell,
            flags: &flags,
            vote_window: &vote_window,
            compact: &compact,
            window_kept: &window_kept,
        };
        // One submission: cast the votes, filter them, compact the kept
        // ones, and read back how many each window kept and the status.
        let t = Instant::now();
        let ((kept, status), readback) =
            gpu.submit("vote and grid_count", Some(&mut pool.binds), |rec| {
                rec.encode_vote(
                    &self.grid,
                    sb.samples,
                    sb.offsets,
                    &votes,
                    sb.status,
                    s0,
                    s1 - s0,
                    base,
                )?;
                rec.clear(&table, table_bytes);
                rec.clear(&cell_start, cell_bytes);
                rec.clear(&flags, flags_bytes);
                rec.encode_grid_count(vote_grid, &bufs, nv, n_windows, n_slots)?;
                Ok((
                    rec.read_back::<u32>(&window_kept, 0, n_windows as usize + 2)?,
                    rec.read_back::<u32>(sb.status, s0 as usize, (s1 - s0) as usize)?,
                ))
            })?;
        let kept = readback.take(kept)?;
        let status = readback.take(status)?;
        times.vote_count_s += t.elapsed().as_secs_f64();

        let t = Instant::now();
        let mut job = Job {
            windows: Vec::with_capacity(run.len()),
            candidates: Vec::new(),
        };
        if kept[n_windows as usize + 1] != 0 {
            // A hash-table insertion failed: nothing of this run can be
            // trusted, so all of it goes to the CPU path.
            cpu_path.extend(&chunk[run]);
            return Ok(job);
        }
        let total = kept[n_windows as usize];
        if total > 0 {
            job.candidates = gpu.read(&compact, total as usize, "candidates read-back")?;
        }
        times.readback_s += t.elapsed().as_secs_f64();
        times.candidates += u64::from(total);
        for (j, k) in run.enumerate() {
            let own = (first[k] - s0) as usize..(first[k + 1] - s0) as usize;
            if status[own].iter().any(|&s| s != 0) {
                // The GPU gave up on a sample of this window (see range_match.wgsl).
                cpu_path.push(chunk[k]);
            } else {
                job.windows
                    .push((chunk[k], n_votes[k], kept[j] as usize..kept[j + 1] as usize));
            }
        }
        Ok(job)
    }
}

/// The per-sample buffers of a chunk.
struct SampleBuffers<'a> {
    samples: &'a wgpu::Buffer,
    /// The prefix sum of the match counts.
    offsets: &'a wgpu::Buffer,
    /// Per sample: nonzero when the GPU gave up on it.
    status: &'a wgpu::Buffer,
}

/// The chunk caps from the options and the device limits: every buffer of a
/// chunk fits one storage binding, prefix sums fit u32, and the dispatches
/// fit the workgroup-count limits (a 2-D grid of up to 65535² workgroups).
fn caps(gpu: &Gpu, options: &GpuOptions, n_grid: usize) -> Caps {
    let binding = gpu.max_binding();
    // Each sample matches at most every gridded node: the chunk's vote total
    // must fit u32.
    let by_count = (u64::from(u32::MAX) / (n_grid as u64 + 1)).max(1);
    let samples = (options.max_samples_per_chunk.unwrap_or(DEFAULT_SAMPLES) as u64)
        .min(binding / SAMPLE_BYTES)
        .min(binding / 4 - 1)
        .min(by_count)
        .max(1);
    // Votes: the vote and compact buffers, the flags, by_cell, the tables
    // and cell starts (fewer than 4 slots per vote, see table_size).
    let votes = (options.max_votes_per_chunk.unwrap_or(DEFAULT_VOTES) as u64)
        .min(binding / VOTE_BYTES)
        .min(binding / (4 * SLOT_BYTES))
        .min(binding / 4 - 1)
        // 2^28 keeps table sizes (a power of two ≥ 2n per window) far from
        // u32 overflow.
        .clamp(1, 1 << 28);
    let windows = (options.max_windows_per_chunk.unwrap_or(DEFAULT_SAMPLES) as u64)
        .min(binding / 8 - 2)
        .max(1);
    Caps {
        samples: samples as usize,
        votes: votes as usize,
        windows: windows as usize,
    }
}

impl BatchLocalizer for GpuLocalizer<'_> {
    fn localizer(&self) -> &Localizer {
        self.localizer
    }

    fn candidates(&self, windows: &[PreparedWindow]) -> Result<Vec<Candidate>> {
        self.candidates_timed(windows).map(|(r, _)| r)
    }

    fn describe(&self) -> String {
        format!("gpu ({})", self.gpu.describe())
    }
}
