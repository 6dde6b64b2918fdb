//! Stage `feature_grid`: the map features binned into uniform 2-D grids over
//! `(|m_xy|, m_z)`, stored as CSR (per-cell start offsets and the node
//! indices of each cell, ascending), for the range search of
//! [`range_match`](super::range_match) and [`vote`](super::vote).
//!
//! Shader: `shaders/feature_grid.wgsl` (one level); [`feature_grid`] is its
//! CPU mirror.
//!
//! # Levels
//!
//! A sample scans the cells around its feature (at most 3×3), so what it
//! scans grows with the square of the cell side while what it matches grows
//! with the square of its own radius δ, which the adaptive radius makes much
//! smaller than δmax for most samples. So the map is gridded at several
//! levels ([`GridPlan::levels`]), level `k` for radii up to
//! `reach_k = δmax · LEVEL_RATIO^k`, and a sample is matched in the finest
//! level whose reach is at least its δ ([`level_of`]): its 3×3 block is then
//! at most `9 · (h_k)² ≈ 9 · (δ / LEVEL_RATIO)²` against the `π δ²` of its
//! matching disc (about 3.6× on average instead of 9/π · (δmax/δ)²), and
//! the columns and rows it does not come within δ of are left out. A step
//! is kept only where its cells are smaller than the last kept level's (the
//! cell budget of [`max_cells`] can keep them as large) and more than one;
//! levels stop when their arrays would pass the byte limit.
//!
//! # Why the block around a sample holds every match
//!
//! A sample with radius `δ ≤ reach_k` matches a node when the f32 predicate of
//! [`is_match`](crate::features::is_match) holds, which implies
//! `|f_sample − f_node| ≤ δ·(1 + 2⁻²²)` in each coordinate (or, where `δ²`
//! underflows, a difference below about 2⁻⁷⁵, which the absolute term of
//! `reach_in_cells` below covers). Cells are
//! computed as `floor(fl(fl(f − lo) · inv_cell))` on both sides; each
//! rounding moves the cell coordinate `u` by at most `|u|·2⁻²⁴`. With the
//! cell side `h_k = (reach_k + (range + 2·reach_0)·2⁻²⁰)·(1 + 10⁻⁶)`, where
//! `range` is the larger extent of the node features, two features that
//! close have cell coordinates less than 1 apart (`|u| · h_k` is at most
//! `range + 2·reach_0` for every matchable sample), so their cells are equal
//! or adjacent: the 3×3 block holds every match. Samples farther than
//! `2·reach_0` outside the node box cannot match anything and are given
//! `δ = −1` by the host before upload (no matches, exactly as on the CPU),
//! which also keeps every `u` small and finite.
//!
//! Within the 3×3 block, a node of the column left of the sample's cell `c`
//! has `u_node < c`, so it can match only if `u_sample − c` is at most
//! `δ·inv_cell·(1 + 2⁻²²)` plus the rounding of the two coordinates, and
//! likewise for the column to the right and the rows. [`neighbour_box`]
//! keeps a side column or row only when that bound, raised generously
//! (`reach_in_cells`), allows it; a sample well inside its cell scans that
//! cell alone.

use super::layout::GridParams;
use crate::layout::{MapNode, Sample};

/// The feature grid: its parameters and CSR arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureGrid {
    /// Grid geometry (uploaded as a uniform).
    pub params: GridParams,
    /// `start[c]..start[c + 1]` are cell `c`'s entries in [`Self::nodes`];
    /// `nx · ny + 1` entries. Cell `(x, y)` is `c = x · ny + y`.
    pub start: Vec<u32>,
    /// Node indices, by cell, ascending within each cell.
    pub nodes: Vec<u32>,
    /// The features `(|m_xy|, m_z)` of [`Self::nodes`], in the same order.
    pub feat: Vec<[f32; 2]>,
}

/// Most levels of a grid ([`GridPlan::levels`]): the size of the `levels`
/// uniform of `shaders/range_match.wgsl` and `shaders/vote.wgsl`.
pub const MAX_LEVELS: usize = 16;

/// The reach of a level over that of the next coarser one: `2^(−1/3)`.
pub const LEVEL_RATIO: f64 = 0.793_700_525_984_099_7;

/// The grids' input: their geometries, the nodes to bin and the bounding
/// box of their features.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPlan {
    /// The levels' geometries, coarsest first: level 0 reaches δmax, each
    /// next one [`LEVEL_RATIO`] times less, with strictly smaller cells.
    /// Never empty, at most [`MAX_LEVELS`].
    pub levels: Vec<GridParams>,
    /// Indices of the nodes with finite features, ascending: the others can
    /// never match ([`is_match`](crate::features::is_match) is false for
    /// them), so they are left out of the grid.
    pub candidates: Vec<u32>,
    /// Largest `|m_xy|` and `m_z` of the candidates.
    pub hi: [f32; 2],
}

/// Most cells a grid may have before its cells are made larger (larger cells
/// only add candidates to check, never lose a match).
pub fn max_cells(n_nodes: usize) -> u64 {
    (4 * n_nodes as u64).clamp(4096, 1 << 22)
}

/// Plans the grid levels for `nodes` and matching radii up to `delta_max`:
/// the levels' `start` arrays together, and their feature arrays together
/// (8 bytes per node and level), stay within `max_bytes` bytes each (level
/// 0 is always planned).
pub fn grid_plan(nodes: &[MapNode], delta_max: f64, max_bytes: u64) -> GridPlan {
    let candidates: Vec<u32> = (0..nodes.len() as u32)
        .filter(|&i| {
            let n = &nodes[i as usize];
            n.fxy.is_finite() && n.fz.is_finite()
        })
        .collect();
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for &i in &candidates {
        let n = &nodes[i as usize];
        lo = [lo[0].min(n.fxy), lo[1].min(n.fz)];
        hi = [hi[0].max(n.fxy), hi[1].max(n.fz)];
    }
    if candidates.is_empty() {
        lo = [0.0; 2];
        hi = [0.0; 2];
    }
    let range = f64::from(hi[0] - lo[0]).max(f64::from(hi[1] - lo[1]));
    let outer = f64::from(delta_max as f32);
    let n = candidates.len() as u64;
    let mut levels: Vec<GridParams> = Vec::new();
    let (mut start_bytes, mut node_bytes) = (0u64, 0u64);
    for k in 0..MAX_LEVELS {
        let reach = (delta_max * LEVEL_RATIO.powi(k as i32)) as f32;
        let params = plan_level(nodes, &candidates, lo, range, reach, outer);
        let cells = u64::from(params.nx) * u64::from(params.ny);
        // A level helps only with smaller cells than the last one kept (the
        // cell budget can undo a step, and a later one be finer again) and
        // more than one cell.
        let finer = levels
            .last()
            .is_none_or(|coarser| params.inv_cell > coarser.inv_cell && cells > 1);
        if !finer {
            continue;
        }
        let fits = levels.is_empty()
            || (start_bytes + 4 * (cells + 1) <= max_bytes && node_bytes + 8 * n <= max_bytes);
        if !fits {
            break;
        }
        start_bytes += 4 * (cells + 1);
        node_bytes += 8 * n;
        levels.push(params);
    }
    GridPlan {
        levels,
        candidates,
        hi,
    }
}

/// The geometry of one level: cells of side `h = (reach + (range +
/// 2·outer)·2⁻²⁰)·(1 + 10⁻⁶)` (see the module documentation), made larger
/// until the grid has at most [`max_cells`] cells.
fn plan_level(
    nodes: &[MapNode],
    candidates: &[u32],
    lo: [f32; 2],
    range: f64,
    reach: f32,
    outer: f64,
) -> GridParams {
    let mut h = (f64::from(reach) + (range + 2.0 * outer) * 2f64.powi(-20)) * (1.0 + 1e-6);
    if !(h > 0.0 && h.is_finite()) {
        h = 1.0;
    }
    let limit = max_cells(candidates.len());
    loop {
        let inv_cell = (1.0 / h) as f32;
        let coords = |f: f32, lo: f32| {
            // Cells of the nodes themselves: never negative, and the clamp
            // bound does not matter for them.
            ((f - lo) * inv_cell).floor().max(0.0) as u64
        };
        let (mut nx, mut ny) = (1u64, 1u64);
        for &i in candidates {
            let n = &nodes[i as usize];
            nx = nx.max(coords(n.fxy, lo[0]) + 1);
            ny = ny.max(coords(n.fz, lo[1]) + 1);
        }
        if nx.saturating_mul(ny) <= limit || !h.is_finite() {
            return GridParams {
                lo_x: lo[0],
                lo_y: lo[1],
                inv_cell,
                reach,
                nx: nx as u32,
                ny: ny as u32,
                n_grid: candidates.len() as u32,
                zero: 0,
            };
        }
        h *= 1.5;
    }
}

/// The level a sample of radius `delta` is matched in, given the levels'
/// reaches (coarsest first): the finest whose reach is at least `delta` (0
/// when none is, which only a radius above δmax could cause).
/// `sample_level` in `shaders/layout.wgsl` (called by the range-match and vote
/// stages), with the same comparisons.
pub fn level_of(reaches: impl IntoIterator<Item = f32>, delta: f32) -> usize {
    let mut level = 0;
    for (k, reach) in reaches.into_iter().enumerate() {
        if reach >= delta {
            level = k;
        }
    }
    level
}

/// The cell coordinate of a feature value (`feature_coord` in
/// `shaders/layout.wgsl`): the same f32 operations in the same order.
#[inline]
pub fn cell_coord(f: f32, lo: f32, inv_cell: f32, n: u32) -> i32 {
    ((f - lo) * inv_cell).clamp(-2.0, n as f32 + 1.0).floor() as i32
}

/// The block of cells that can hold a match of a sample of radius `delta`
/// (at most the grid's reach), clipped to the grid, as `[x0, x1, y0, y1]`
/// inclusive (`neighbour_box` in `shaders/layout.wgsl`, the same f32
/// operations): the sample's cell, and each neighbouring column or row only
/// where the sample lies within `delta` of that side of its cell (see the
/// module documentation), so at most 3×3 cells.
#[inline]
pub fn neighbour_box(fxy: f32, fz: f32, delta: f32, p: &GridParams) -> [i32; 4] {
    let r = reach_in_cells(delta, p);
    let span = |f: f32, lo: f32, n: u32| {
        let u = ((f - lo) * p.inv_cell).clamp(-2.0, n as f32 + 1.0);
        let c = u.floor();
        let lower = i32::from(u - c <= r);
        let upper = i32::from(c + 1.0 - u <= r);
        (
            (c as i32 - lower).max(0),
            (c as i32 + upper).min(n as i32 - 1),
        )
    };
    let (x0, x1) = span(fxy, p.lo_x, p.nx);
    let (y0, y1) = span(fz, p.lo_y, p.ny);
    [x0, x1, y0, y1]
}

/// `delta` in cell units, raised so that rounding can only make the block
/// larger: by 10⁻⁴ relative, and by `(max(nx, ny) + 2) · 2⁻²⁰` cells, more
/// than the rounding of any cell coordinate of the grid
/// (`reach_in_cells` in `shaders/layout.wgsl`).
#[inline]
fn reach_in_cells(delta: f32, p: &GridParams) -> f32 {
    (delta * p.inv_cell) * 1.0001 + (p.nx.max(p.ny) + 2) as f32 * 2f32.powi(-20)
}

/// The cell of node `n` (clamped into the grid as the shader does).
#[inline]
pub fn node_cell(n: &MapNode, p: &GridParams) -> u32 {
    let cx = cell_coord(n.fxy, p.lo_x, p.inv_cell, p.nx).clamp(0, p.nx as i32 - 1);
    let cy = cell_coord(n.fz, p.lo_y, p.inv_cell, p.ny).clamp(0, p.ny as i32 - 1);
    cx as u32 * p.ny + cy as u32
}

/// CPU mirror of `shaders/feature_grid.wgsl`: a stable counting sort of the
/// candidate nodes by cell of level `level` of `plan` (which must exist:
/// panics otherwise).
pub fn feature_grid(nodes: &[MapNode], plan: &GridPlan, level: usize) -> FeatureGrid {
    let p = plan.levels[level];
    let n_cells = (p.nx * p.ny) as usize;
    let cells: Vec<u32> = plan
        .candidates
        .iter()
        .map(|&i| node_cell(&nodes[i as usize], &p))
        .collect();
    let mut start = vec![0u32; n_cells + 1];
    for &c in &cells {
        start[c as usize] += 1;
    }
    super::prefix_sum::prefix_sum(&mut start);
    let mut fill = start.clone();
    let mut sorted = vec![0u32; plan.candidates.len()];
    for (&i, &c) in plan.candidates.iter().zip(&cells) {
        sorted[fill[c as usize] as usize] = i;
        fill[c as usize] += 1;
    }
    let feat = sorted
        .iter()
        .map(|&i| [nodes[i as usize].fxy, nodes[i as usize].fz])
        .collect();
    FeatureGrid {
        params: p,
        start,
        nodes: sorted,
        feat,
    }
}

/// Every level of a plan, built on the CPU.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureLevels {
    /// The grids, coarsest first (as [`GridPlan::levels`]).
    pub levels: Vec<FeatureGrid>,
}

impl FeatureLevels {
    /// Builds every level of `plan` ([`feature_grid`]).
    pub fn build(nodes: &[MapNode], plan: &GridPlan) -> FeatureLevels {
        FeatureLevels {
            levels: (0..plan.levels.len())
                .map(|k| feature_grid(nodes, plan, k))
                .collect(),
        }
    }

    /// The grid `sample` is matched in ([`level_of`] its δ). Panics on an
    /// empty `levels` (never built: a plan has at least one level).
    pub fn for_sample(&self, sample: &Sample) -> &FeatureGrid {
        let k = level_of(self.levels.iter().map(|g| g.params.reach), sample.delta);
        &self.levels[k]
    }
}
