//! Stage `grid_count`: an exact filter that sends to the CPU only the votes
//! DBSCAN can put in a cluster.
//!
//! Shader: `shaders/grid_count.wgsl`; [`grid_count`] is its CPU mirror (the
//! same cells, hashes and table layout, filled sequentially).
//!
//! # The vote grid
//!
//! DBSCAN ([`cluster::dbscan`](crate::cluster::dbscan)) works in R⁵ on
//! `(x, y, z, r·c, r·s)` with radius ε. Each vote falls in a 4-D cell:
//!
//! - `x`, `y`, `z` in cells of side `h = (ε + 4·B·2⁻²⁴)·(1 + 10⁻⁶)`, where
//!   `B` bounds `|x|, |y|, |z|` over the batch: the cell coordinate is
//!   `floor(fl(x · fl(1/h)))`, whose rounding moves it by at most
//!   `|x|/h · 2⁻²³`, so two coordinates within ε (plus f64 rounding) get
//!   cells equal or adjacent;
//! - the direction of `(c, s)` in one of `n_bins` equal angular bins. Two
//!   votes within ε have `|(c, s)₁ − (c, s)₂| ≤ ε/r`, and since every
//!   `|(c, s)| ≥ ρ = 1 − 3·10⁻⁵` (the host checks that headings are unit to
//!   10⁻⁵, which with f32 rounding gives this bound), the angle between them
//!   is at most `θ = 2·asin(ε/(2rρ))`, because the chord between two vectors
//!   of norm at least ρ at angle φ is at least `2ρ·sin(φ/2)`. Bins at least
//!   `θ·(1 + 10⁻⁴) + 10⁻⁶` wide therefore put such votes in the same or
//!   cyclically adjacent bins. There are `8·k_sub` bins, `k_sub` per octant;
//!   the octant comes from signs and `|c|` vs `|s|` (exact), the bin inside
//!   it from comparisons `b ≥ fl(tan(k·w) · a)` against f32 thresholds
//!   (products and comparisons only, so the GPU and the CPU compute the same
//!   bin bit for bit, and no atan2 is needed; the thresholds' rounding moves
//!   the bin edges by about 10⁻⁷ rad, well inside the margin). When θ is
//!   too large for 8 bins, there is a single bin and yaw does not filter.
//!
//! The neighbourhood of a cell is the 3⁴ = 81 cells at offsets −1, 0, 1 in
//! each coordinate, the yaw bin taken modulo `n_bins` (27 cells with a
//! single bin). The ε-ball of any vote lies in its cell's neighbourhood.
//!
//! Each window has its own open-addressing hash table with linear probing,
//! a power of two of at least twice its vote count, keyed by a 32-bit hash of
//! the cell ([`cell_key`]). Distinct cells with equal hashes share a slot:
//! that only adds to the counts, which therefore stay upper bounds.
//!
//! # The filter
//!
//! `S(C)`, computed by any vote of cell C, is the sum of the slot counts of
//! C's neighbour cells; a cell is a **candidate** when `S(C) ≥ min_pts`. A
//! vote is **kept** when a cell of its neighbourhood is a candidate (that is,
//! it lies in a candidate cell or in a neighbour of one). Kept votes are
//! compacted in their original order (count → prefix sum → write).
//!
//! # Why DBSCAN on the kept votes W gives the clusters of all votes V
//!
//! Write `N_V(v)` for the votes of V within ε of v (v included).
//! 1. `N_V(v)` lies in the neighbourhood of `cell(v)`, so
//!    `|N_V(v)| ≤ S(cell(v))`. Hence a core vote of V (`|N_V(v)| ≥ min_pts`)
//!    is in a candidate cell, so it is kept, and so is all of `N_V(v)` (every
//!    vote there has `cell(v)`, a candidate, in its neighbourhood):
//!    `N_W(v) = N_V(v)` and v is core in W.
//! 2. Conversely `N_W(v) ⊆ N_V(v)`, so a core vote of W is core in V. The
//!    core sets are equal, and all of them are in W.
//! 3. Core votes are linked by the same distances in W and V, so the
//!    connected components are the same.
//! 4. A border vote of V (not core, within ε of a core vote u) is in
//!    `N_V(u) ⊆ W` with the same core neighbours, so it is a border of the
//!    same clusters in W. A vote of W that is noise in V has no core
//!    neighbour in V, hence none in W: noise in both. Votes left out are
//!    noise in V.
//! 5. W keeps the order of V, so the clusters, numbered by their smallest
//!    core vote, get the same numbers, and each border picks the same
//!    lowest-numbered cluster.
//!
//! So the labels on W are those on V restricted to W, and every non-noise
//! vote of V is in W: the cluster sizes, the largest cluster, the runner-up
//! and the centroid (summed in the same order) are identical
//! ([`estimate`](crate::estimate::estimate)). `tests/gpu_exactness.rs`
//! checks this on random clustered votes against the full DBSCAN.

use super::layout::{CANDIDATE, CountParams, EMPTY, Slot};
use crate::layout::Vote;
use std::f64::consts::FRAC_PI_4;

/// Smallest norm of `(c, s)` the yaw bins are built for (see the module
/// documentation); the host routes windows whose headings are not unit to
/// 10⁻⁵ to the CPU path.
pub const MIN_YAW_NORM: f64 = 1.0 - 3e-5;
/// Largest deviation of `hx² + hy²` from 1 accepted for a heading.
pub const HEADING_TOLERANCE: f64 = 1e-5;
/// Most yaw bins per octant.
pub const MAX_BINS_PER_OCTANT: u32 = 4096;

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
    /// The grid for DBSCAN radius `eps`, yaw scale `r` and `min_pts`, for
    /// votes whose `|x|, |y|, |z|` are at most `coord_bound`.
    pub fn new(eps: f64, yaw_scale: f64, min_pts: usize, coord_bound: f64) -> VoteGrid {
        let bound = if coord_bound.is_finite() {
            coord_bound.abs()
        } else {
            1e15
        };
        let cell = (eps + 4.0 * bound * 2f64.powi(-24)) * (1.0 + 1e-6);
        // The chord between two votes within ε is at most ε/r.
        let chord = eps / yaw_scale * (1.0 + 1e-9);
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
        VoteGrid {
            params: CountParams {
                n_windows: 0,
                min_pts: min_pts.min(u32::MAX as usize) as u32,
                n_bins,
                k_sub,
                inv_cell: (1.0 / cell) as f32,
                n_votes: 0,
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

/// The result of `grid_count` for a run of windows.
#[derive(Debug, Clone, PartialEq)]
pub struct GridCountOutput {
    /// 1 for a kept vote, 0 otherwise, per vote.
    pub keep: Vec<u32>,
    /// For `w` in `0..=W`: the first kept vote of window `w` in
    /// [`Self::compact`] (the last entry is the number kept).
    pub window_kept: Vec<u32>,
    /// The kept votes, in their original order.
    pub compact: Vec<Vote>,
}

fn lookup(table: &[Slot], key: u32) -> Option<usize> {
    let mask = table.len() - 1;
    let mut slot = key as usize & mask;
    for _ in 0..table.len() {
        match table[slot].key {
            k if k == key => return Some(slot),
            EMPTY => return None,
            _ => slot = (slot + 1) & mask,
        }
    }
    None
}

/// CPU mirror of `shaders/grid_count.wgsl`: the kept votes of the windows
/// whose votes are `votes[window_votes[w]..window_votes[w + 1]]`.
pub fn grid_count(grid: &VoteGrid, votes: &[Vote], window_votes: &[u32]) -> GridCountOutput {
    let min_pts = grid.params.min_pts;
    let mut keep = vec![0u32; votes.len()];
    for w in 0..window_votes.len().saturating_sub(1) {
        let range = window_votes[w] as usize..window_votes[w + 1] as usize;
        let size = table_size(range.len() as u32) as usize;
        if size == 0 {
            continue;
        }
        let mut table = vec![Slot::default(); size];
        let cells: Vec<[i32; 4]> = votes[range.clone()]
            .iter()
            .map(|v| grid.vote_cell(v))
            .collect();
        // phase 0: count.
        let mut own = Vec::with_capacity(cells.len());
        for &c in &cells {
            let key = cell_key(c);
            let mut slot = key as usize & (size - 1);
            while table[slot].key != EMPTY && table[slot].key != key {
                slot = (slot + 1) & (size - 1);
            }
            table[slot].key = key;
            table[slot].count += 1;
            own.push(slot);
        }
        // phase 1: candidate cells (reading counts only, as on the GPU).
        let mut candidate = vec![false; size];
        for (&c, &slot) in cells.iter().zip(&own) {
            let mut total = table[slot].count & !CANDIDATE;
            for t in 0..81 {
                if total >= min_pts {
                    break;
                }
                if t == 40 {
                    continue;
                }
                if let Some(n) = grid.neighbour(c, t)
                    && let Some(s) = lookup(&table, cell_key(n))
                {
                    total += table[s].count & !CANDIDATE;
                }
            }
            if total >= min_pts {
                candidate[slot] = true;
            }
        }
        for (slot, &cand) in table.iter_mut().zip(&candidate) {
            if cand {
                slot.count |= CANDIDATE;
            }
        }
        // phase 2: keep.
        for (k, (&c, &slot)) in cells.iter().zip(&own).enumerate() {
            let kept = table[slot].count & CANDIDATE != 0
                || (0..81).any(|t| {
                    t != 40
                        && grid.neighbour(c, t).is_some_and(|n| {
                            lookup(&table, cell_key(n))
                                .is_some_and(|s| table[s].count & CANDIDATE != 0)
                        })
                });
            keep[range.start + k] = u32::from(kept);
        }
    }
    // Prefix sum and the two writes.
    let mut scan = keep.clone();
    scan.push(0);
    super::prefix_sum::prefix_sum(&mut scan);
    let compact = votes
        .iter()
        .zip(&keep)
        .filter(|&(_, &k)| k == 1)
        .map(|(v, _)| *v)
        .collect();
    let window_kept = window_votes.iter().map(|&v| scan[v as usize]).collect();
    GridCountOutput {
        keep,
        window_kept,
        compact,
    }
}
