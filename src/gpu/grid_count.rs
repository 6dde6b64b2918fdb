//! Stage `grid_count`: an exact filter that sends to the CPU only the votes
//! DBSCAN can put in a cluster; then stage `compact` writes them in order.
//!
//! Shaders: `shaders/grid_count.wgsl` and `shaders/compact.wgsl`;
//! [`grid_count`] and [`compact`] are their CPU mirrors (the same cells,
//! hashes, tests and budgets; only the order of the votes inside a cell
//! differs, which no output depends on).
//!
//! # The vote grid
//!
//! DBSCAN ([`cluster::dbscan`](crate::cluster::dbscan)) calls two votes
//! neighbours when [`dist2`](crate::cluster::dist2) of their f32 images
//! `(x, y, z, fl(r·c), fl(r·s))` is at most [`eps2`](crate::cluster::eps2)`(ε)`.
//! Neighbours therefore differ by at most `ε·(1 + 3·10⁻⁷)` in x, y and z,
//! and their `(c, s)` by a chord of at most `(ε/r)·(1 + 10⁻⁶) + 4·2⁻²⁴`
//! (the rounding of `fl(r·c)` adds at most `2·r·2⁻²⁴` per coordinate). Each
//! vote falls in a 4-D cell:
//!
//! - `x`, `y`, `z` in cells of side `h = (ε + 4·B·2⁻²⁴)·(1 + 10⁻⁶)`, where
//!   `B` bounds `|x|, |y|, |z|` over the batch: the cell coordinate is
//!   `floor(fl(x · fl(1/h)))`, whose rounding moves it by at most
//!   `|x|/h · 2⁻²³`, so the coordinates of two neighbours get cells equal or
//!   adjacent;
//! - the direction of `(c, s)` in one of `n_bins` equal angular bins. For
//!   two neighbours with chord d, since every
//!   `|(c, s)| ≥ ρ = 1 − 3·10⁻⁵` (the host checks that headings are unit to
//!   10⁻⁵, which with f32 rounding gives this bound), the angle between them
//!   is at most `θ = 2·asin(d/(2ρ))`: the chord between two vectors of norm
//!   at least ρ at angle φ is at least `2ρ·sin(φ/2)`. Bins at least
//!   `θ·(1 + 10⁻⁴) + 10⁻⁶` wide therefore put such votes in the same or
//!   cyclically adjacent bins. There are `8·k_sub` bins, `k_sub` per octant;
//!   the octant comes from signs and `|c|` vs `|s|` (exact), the bin inside
//!   it from comparisons `b ≥ fl(tan(k·w) · a)` against f32 thresholds —
//!   products and comparisons only, so the GPU and the CPU compute the same
//!   bin bit for bit and no atan2 is needed (the thresholds' rounding moves
//!   the bin edges by about 10⁻⁷ rad, well inside the margin). The bins
//!   wrap at yaw 0, not at ±π; either is fine since neighbours are taken
//!   modulo `n_bins`. When θ is too large for 8 bins there is a single bin.
//!
//! The neighbourhood of a cell is the 3⁴ = 81 cells at offsets −1, 0, 1 in
//! each coordinate, the yaw bin taken modulo `n_bins` (27 cells with a
//! single bin). The ε-ball of any vote lies in its cell's neighbourhood.
//! Each window has its own open-addressing hash table with linear probing
//! (a power of two of at least twice its vote count) keyed by a 32-bit hash
//! of the cell ([`cell_key`]); cells with equal hashes share a slot, which
//! only adds votes to examine. The votes are then sorted by slot (count →
//! prefix sum → write), so each cell's votes can be listed.
//!
//! # The filter
//!
//! [`near`] is DBSCAN's own neighbour test — the same f32 operations in the
//! same order, products kept apart from sums on the GPU so that no FMA
//! changes a rounding — against a threshold a few ulps above `eps2(ε)`, so
//! that it accepts every pair of neighbours even on a GPU whose rounding
//! differed slightly. For each vote v:
//!
//! - **CORE** when at least `min_pts` votes of its neighbourhood pass
//!   `near(v, ·)` — an upper bound of `|N(v)|` —, or when its neighbourhood
//!   holds more than `budget` votes (undecided: taken as CORE); a
//!   neighbourhood of fewer than `min_pts` votes decides "not CORE" at once;
//! - **KEEP** when CORE, or when a CORE vote u has `near(u, v)`: each CORE
//!   vote marks its neighbours (only the few CORE votes do any work), or,
//!   when its neighbourhood holds more than `budget` votes, marks all its
//!   neighbour cells KEEP_ALL, which keeps every vote in them.
//!
//! Scans stop early only on success and budgets depend on cell sizes only,
//! so the flags do not depend on the order of the votes inside a cell: GPU
//! and mirror agree exactly. The budget (and a loop cut short by the
//! implementation, as llvmpipe does after 65535 iterations) only ever keeps
//! more votes. Kept votes are compacted in their original order and read
//! back.
//!
//! A cell-level filter alone (keep the votes near a cell whose
//! neighbourhood holds `min_pts` votes) is exact too, but on a building-sized
//! map with many votes per window it kept about 90% of them, leaving the CPU
//! DBSCAN as much work as before; the per-vote test keeps little more than
//! the cluster members.
//!
//! # Why DBSCAN on the kept votes W gives the clusters of all votes V
//!
//! Write `N_V(v)` for the DBSCAN neighbours of v in V (v included). They lie
//! in v's neighbourhood and `near` accepts them, so a core vote of V
//! (`|N_V(v)| ≥ min_pts`) is CORE; v then marks every `u ∈ N_V(v)` KEEP
//! (`near(v, u)` holds), or marks all its neighbour cells, which hold
//! `N_V(v)`, KEEP_ALL. Hence
//! `core(V) ∪ N_V(core(V)) ⊆ W ⊆ V`, and for any such W:
//! 1. a core vote v of V has `N_V(v) ⊆ W`, so `N_W(v) = N_V(v)`: core in W;
//!    conversely `N_W(v) ⊆ N_V(v)`, so a core vote of W is core in V. The
//!    core sets are equal.
//! 2. Core votes are linked by the same distances in W and V, so the
//!    connected components are the same.
//! 3. A border vote of V (not core, within ε of a core vote u) is in
//!    `N_V(u) ⊆ W` with the same core neighbours, so it is a border of the
//!    same clusters in W. A vote of W that is noise in V has no core
//!    neighbour in V, hence none in W: noise in both. Votes left out are
//!    noise in V.
//! 4. W keeps the order of V, so the clusters, numbered by their smallest
//!    core vote, get the same numbers, and each border picks the same
//!    lowest-numbered cluster.
//!
//! So the labels on W are those on V restricted to W, and every non-noise
//! vote of V is in W: the cluster sizes, the largest cluster, the runner-up
//! and the centroid (summed in the same order) are identical
//! ([`estimate`](crate::estimate::estimate)). `tests/gpu_exactness.rs`
//! checks this on random clustered votes against the full DBSCAN.

use super::layout::{CountParams, EMPTY};
use crate::layout::Vote;
use crate::vote::embed;
use rustc_hash::FxHashMap;
use std::f64::consts::FRAC_PI_4;

/// Smallest norm of `(c, s)` the yaw bins are built for (see the module
/// documentation); the host routes windows whose headings are not unit to
/// 10⁻⁵ to the CPU path.
pub const MIN_YAW_NORM: f64 = 1.0 - 3e-5;
/// Largest deviation of `hx² + hy²` from 1 accepted for a heading.
pub const HEADING_TOLERANCE: f64 = 1e-5;
/// Most yaw bins per octant.
pub const MAX_BINS_PER_OCTANT: u32 = 4096;
/// Default most votes a vote's neighbourhood may hold for its scans; more
/// makes it CORE and KEEP undecided. It keeps every invocation far below the
/// 65535 loop iterations llvmpipe allows (81 cells × 64 probes + this).
pub const DEFAULT_BUDGET: u32 = 16_384;

/// The geometry of the vote grid: uniform parameters and yaw thresholds.
#[derive(Debug, Clone, PartialEq)]
pub struct VoteGrid {
    /// The uniform block (its `n_windows` and `n_votes` are set per dispatch).
    pub params: CountParams,
    /// `tan(k·w)` for `k = 1..k_sub` (empty when `k_sub ≤ 1`).
    pub thresholds: Vec<f32>,
    /// The side of the x, y, z cells (m), before rounding `1/h` to f32.
    pub cell: f64,
}

impl VoteGrid {
    /// [`Self::thresholds`] as uploaded: a storage binding cannot be empty,
    /// so one unused entry when there are none (the shader reads none then).
    pub fn upload_thresholds(&self) -> Vec<f32> {
        if self.thresholds.is_empty() {
            vec![0.0]
        } else {
            self.thresholds.clone()
        }
    }

    /// The grid for DBSCAN radius `eps`, yaw scale `r` and `min_pts`, for
    /// votes whose `|x|, |y|, |z|` are at most `coord_bound`.
    pub fn new(eps: f64, yaw_scale: f64, min_pts: usize, coord_bound: f64) -> VoteGrid {
        let bound = if coord_bound.is_finite() {
            coord_bound.abs()
        } else {
            1e15
        };
        let cell = (eps + 4.0 * bound * 2f64.powi(-24)) * (1.0 + 1e-6);
        // The largest chord between the (c, s) of two neighbours.
        let chord = eps / yaw_scale * (1.0 + 1e-6) + 4.0 * 2f64.powi(-24);
        let half = chord / (2.0 * MIN_YAW_NORM);
        let k_sub = if half.is_finite() && half < 1.0 {
            let width = 2.0 * half.asin() * (1.0 + 1e-4) + 1e-6;
            if width <= FRAC_PI_4 {
                ((FRAC_PI_4 / width).floor() as u32).clamp(1, MAX_BINS_PER_OCTANT)
            } else {
                0
            }
        } else {
            0
        };
        let (n_bins, k_sub) = if k_sub == 0 {
            (1, 1)
        } else {
            (8 * k_sub, k_sub)
        };
        let w = FRAC_PI_4 / f64::from(k_sub);
        let thresholds = if n_bins == 1 {
            Vec::new()
        } else {
            (1..k_sub)
                .map(|k| (f64::from(k) * w).tan() as f32)
                .collect()
        };
        // DBSCAN's threshold, raised by a few ulps (see the module
        // documentation). Where it is not a normal f32 (a GPU may flush
        // subnormals to zero), everything in the neighbourhood counts as
        // near: still exact, only less selective.
        let eps2 = crate::cluster::eps2(eps);
        let t2 = if eps2.is_normal() && eps2 < 1e30 {
            eps2 * (1.0 + 1e-6)
        } else {
            f32::INFINITY
        };
        VoteGrid {
            params: CountParams {
                n_windows: 0,
                min_pts: min_pts.min(u32::MAX as usize) as u32,
                n_bins,
                k_sub,
                inv_cell: (1.0 / cell) as f32,
                n_votes: 0,
                yaw_scale: yaw_scale as f32,
                t2,
                budget: DEFAULT_BUDGET,
                zero: 0,
                pad0: 0,
                pad1: 0,
            },
            thresholds,
            cell,
        }
    }

    /// The yaw bin of the direction of `(c, s)` (`yaw_bin` in the shader).
    #[inline]
    pub fn yaw_bin(&self, c: f32, s: f32) -> u32 {
        let p = &self.params;
        if p.n_bins <= 1 {
            return 0;
        }
        // Rotate by a multiple of 90° (exact) into the first quadrant.
        let (q, a, b) = if c > 0.0 && s >= 0.0 {
            (0, c, s)
        } else if c <= 0.0 && s > 0.0 {
            (1, s, -c)
        } else if c < 0.0 && s <= 0.0 {
            (2, -c, -s)
        } else {
            (3, -s, c)
        };
        let k = p.k_sub;
        if b < a {
            2 * q * k + self.count_edges(b, a)
        } else {
            (2 * q + 1) * k + (k - 1 - self.count_edges(a, b))
        }
    }

    /// `#{j : num ≥ thresholds[j] · den}`, by the same bisection as the shader.
    #[inline]
    fn count_edges(&self, num: f32, den: f32) -> u32 {
        let (mut lo, mut hi) = (0u32, self.params.k_sub - 1);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if num >= self.thresholds[mid as usize] * den {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// The x, y or z cell coordinate (`coord` in the shader).
    #[inline]
    pub fn coord(&self, x: f32) -> i32 {
        (x * self.params.inv_cell)
            .clamp(-1_073_741_824.0, 1_073_741_824.0)
            .floor() as i32
    }

    /// The 4-D cell of a vote.
    #[inline]
    pub fn vote_cell(&self, v: &Vote) -> [i32; 4] {
        [
            self.coord(v.x),
            self.coord(v.y),
            self.coord(v.z),
            self.yaw_bin(v.c, v.s) as i32,
        ]
    }

    /// The neighbour of `cell` at offset `t` in `0..81` (40 is `cell`
    /// itself), or `None` when `t` steps in yaw and there are fewer than 3
    /// bins.
    #[inline]
    pub fn neighbour(&self, cell: [i32; 4], t: u32) -> Option<[i32; 4]> {
        let nb = self.params.n_bins as i32;
        if nb < 3 && t / 27 != 1 {
            return None;
        }
        let d = |k: u32| ((t / k) % 3) as i32 - 1;
        Some([
            cell[0] + d(1),
            cell[1] + d(3),
            cell[2] + d(9),
            (cell[3] + d(27) + nb) % nb,
        ])
    }

    /// The neighbour test (`near` in the shader; see the module
    /// documentation): [`dist2`](crate::cluster::dist2) of the votes'
    /// [`embed`](crate::vote::embed)dings against the raised threshold.
    #[inline]
    pub fn near(&self, a: &Vote, b: &Vote) -> bool {
        let r = self.params.yaw_scale;
        crate::cluster::dist2(&embed(a, r), &embed(b, r)) <= self.params.t2
    }
}

/// The neighbour test of `grid` (see [`VoteGrid::near`]).
pub fn near(grid: &VoteGrid, a: &Vote, b: &Vote) -> bool {
    grid.near(a, b)
}

fn fmix(mut h: u32) -> u32 {
    h ^= h >> 16;
    h = h.wrapping_mul(0x85eb_ca6b);
    h ^= h >> 13;
    h = h.wrapping_mul(0xc2b2_ae35);
    h ^= h >> 16;
    h
}

/// A 32-bit hash of a cell, never [`EMPTY`] (`cell_key` in the shader).
#[inline]
pub fn cell_key(c: [i32; 4]) -> u32 {
    let h = fmix(
        (c[0] as u32).wrapping_mul(0x8da6_b343)
            ^ (c[1] as u32).wrapping_mul(0xd816_3841)
            ^ (c[2] as u32).wrapping_mul(0xcb1a_b31f)
            ^ (c[3] as u32).wrapping_mul(0x1656_67b1),
    );
    if h == EMPTY { 1 } else { h }
}

/// Slots of a window's hash table: 0 for no votes, else the smallest power
/// of two at least twice the vote count (a load of at most one half).
pub fn table_size(n_votes: u32) -> u32 {
    if n_votes == 0 {
        0
    } else {
        (2 * n_votes).next_power_of_two()
    }
}

/// The `windows` buffer of the shader: for `w` in `0..=W`, the first vote
/// and the first table slot of window `w`, interleaved. `vote_counts` are
/// the windows' vote counts.
pub fn window_layout(vote_counts: &[u32]) -> Vec<u32> {
    let mut out = Vec::with_capacity(2 * vote_counts.len() + 2);
    let (mut v, mut t) = (0u32, 0u32);
    for &n in vote_counts {
        out.push(v);
        out.push(t);
        v += n;
        t += table_size(n);
    }
    out.push(v);
    out.push(t);
    out
}

/// The result of the filter for a run of windows.
#[derive(Debug, Clone, PartialEq)]
pub struct GridCountOutput {
    /// 1 for a kept vote, 0 otherwise, per vote (the output of `grid_count`).
    pub keep: Vec<u32>,
    /// For `w` in `0..=W`: the first kept vote of window `w` in
    /// [`Self::compact`] (the last entry is the number kept).
    pub window_kept: Vec<u32>,
    /// The kept votes, in their original order.
    pub compact: Vec<Vote>,
}

const CORE: u8 = 1;
const KEEP: u8 = 2;

/// CPU mirror of `shaders/grid_count.wgsl`: the keep flag (0 or 1) of every
/// vote of the windows whose votes are
/// `votes[window_votes[w]..window_votes[w + 1]]`.
pub fn grid_count(grid: &VoteGrid, votes: &[Vote], window_votes: &[u32]) -> Vec<u32> {
    let p = &grid.params;
    let mut flags = vec![0u8; votes.len()];
    for w in 0..window_votes.len().saturating_sub(1) {
        let range = window_votes[w] as usize..window_votes[w + 1] as usize;
        let cells: Vec<[i32; 4]> = votes[range.clone()]
            .iter()
            .map(|v| grid.vote_cell(v))
            .collect();
        // The slots: votes by cell key (cells with equal keys share one).
        let mut members: FxHashMap<u32, Vec<usize>> = FxHashMap::default();
        for (k, &c) in cells.iter().enumerate() {
            members
                .entry(cell_key(c))
                .or_default()
                .push(range.start + k);
        }
        // The neighbour cells of each vote (as keys present in the window)
        // and the number of votes they hold.
        let around: Vec<(Vec<u32>, usize)> = cells
            .iter()
            .map(|&c| {
                let keys: Vec<u32> = (0..81)
                    .filter_map(|t| grid.neighbour(c, t))
                    .map(cell_key)
                    .filter(|k| members.contains_key(k))
                    .collect();
                let total = keys.iter().map(|k| members[k].len()).sum();
                (keys, total)
            })
            .collect();
        let budget = p.budget as usize;
        // phase 3: CORE.
        for (k, (keys, total)) in around.iter().enumerate() {
            let v = range.start + k;
            if *total < p.min_pts as usize {
                continue;
            }
            let core = *total > budget
                || keys
                    .iter()
                    .flat_map(|key| &members[key])
                    .filter(|&&u| grid.near(&votes[v], &votes[u]))
                    .take(p.min_pts as usize)
                    .count()
                    >= p.min_pts as usize;
            if core {
                flags[v] |= CORE | KEEP;
            }
        }
        // phase 4: CORE votes keep their neighbours.
        let mut keep_all: rustc_hash::FxHashSet<u32> = Default::default();
        for (k, (keys, total)) in around.iter().enumerate() {
            let v = range.start + k;
            if flags[v] & CORE == 0 {
                continue;
            }
            if *total > budget {
                keep_all.extend(keys);
                continue;
            }
            for key in keys {
                for &u in &members[key] {
                    if grid.near(&votes[v], &votes[u]) {
                        flags[u] |= KEEP;
                    }
                }
            }
        }
        // phase 5.
        for (k, &c) in cells.iter().enumerate() {
            if keep_all.contains(&cell_key(c)) {
                flags[range.start + k] |= KEEP;
            }
        }
    }
    flags.iter().map(|&f| u32::from(f & KEEP != 0)).collect()
}

/// CPU mirror of `shaders/compact.wgsl`: the kept votes in order, and the
/// first kept vote of each window (`window_kept`, one entry per window and
/// one past the last).
pub fn compact(votes: &[Vote], keep: &[u32], window_votes: &[u32]) -> (Vec<u32>, Vec<Vote>) {
    let mut scan = keep.to_vec();
    scan.push(0);
    super::prefix_sum::prefix_sum(&mut scan);
    let kept = votes
        .iter()
        .zip(keep)
        .filter(|&(_, &k)| k == 1)
        .map(|(v, _)| *v)
        .collect();
    (
        window_votes.iter().map(|&v| scan[v as usize]).collect(),
        kept,
    )
}

/// The whole filter on the CPU: [`grid_count`] then [`compact`].
pub fn candidate_filter(grid: &VoteGrid, votes: &[Vote], window_votes: &[u32]) -> GridCountOutput {
    let keep = grid_count(grid, votes, window_votes);
    let (window_kept, compact) = compact(votes, &keep, window_votes);
    GridCountOutput {
        keep,
        window_kept,
        compact,
    }
}
