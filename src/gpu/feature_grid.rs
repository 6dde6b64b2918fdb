//! Stage `feature_grid`: the map features binned into a uniform 2-D grid over
//! `(|m_xy|, m_z)`, stored as CSR (per-cell start offsets and the node
//! indices of each cell, ascending), for the range search of
//! [`range_match`](super::range_match) and [`vote`](super::vote).
//!
//! Shader: `shaders/feature_grid.wgsl`; [`feature_grid`] is its CPU mirror.
//!
//! # Why the 3×3 neighbourhood holds every match
//!
//! A sample with radius `δ ≤ reach` matches a node when the f32 predicate of
//! [`is_match`](crate::features::is_match) holds, which implies
//! `|f_sample − f_node| ≤ reach·(1 + 2⁻²²)` in each coordinate. Cells are
//! computed as `floor(fl(fl(f − lo) · inv_cell))` on both sides; each
//! rounding moves the cell coordinate `u` by at most `|u|·2⁻²⁴`. With the
//! cell side `h = (reach + (range + 2·reach)·2⁻²⁰)·(1 + 10⁻⁶)`, where `range`
//! is the larger extent of the node features, two features that close have
//! cell coordinates less than 1 apart, so their cells are equal or adjacent.
//! Samples farther than `2·reach` outside the node box cannot match anything
//! and are given `δ = −1` by the host before upload (no matches, exactly as
//! on the CPU), which also keeps every `u` small and finite.

use super::layout::GridParams;
use crate::layout::MapNode;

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

/// The grid's input: its geometry, the nodes to bin and the bounding box of
/// their features.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPlan {
    /// Grid geometry.
    pub params: GridParams,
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

/// Plans the grid for `nodes` and matching radii up to `delta_max`.
pub fn grid_plan(nodes: &[MapNode], delta_max: f64) -> GridPlan {
    let candidates: Vec<u32> = (0..nodes.len() as u32)
        .filter(|&i| {
            let n = &nodes[i as usize];
            n.fxy.is_finite() && n.fz.is_finite()
        })
        .collect();
    let reach = delta_max as f32;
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
    let reach64 = f64::from(reach);
    let mut h = (reach64 + (range + 2.0 * reach64) * 2f64.powi(-20)) * (1.0 + 1e-6);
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
        for &i in &candidates {
            let n = &nodes[i as usize];
            nx = nx.max(coords(n.fxy, lo[0]) + 1);
            ny = ny.max(coords(n.fz, lo[1]) + 1);
        }
        if nx.saturating_mul(ny) <= limit || !h.is_finite() {
            return GridPlan {
                params: GridParams {
                    lo_x: lo[0],
                    lo_y: lo[1],
                    inv_cell,
                    reach,
                    nx: nx as u32,
                    ny: ny as u32,
                    n_grid: candidates.len() as u32,
                    zero: 0,
                },
                candidates,
                hi,
            };
        }
        h *= 1.5;
    }
}

/// The cell coordinate of a feature value (`feature_coord` in
/// `shaders/layout.wgsl`): the same f32 operations in the same order.
#[inline]
pub fn cell_coord(f: f32, lo: f32, inv_cell: f32, n: u32) -> i32 {
    ((f - lo) * inv_cell).clamp(-2.0, n as f32 + 1.0).floor() as i32
}

/// The 3×3 block of cells around a feature, clipped to the grid, as
/// `[x0, x1, y0, y1]` inclusive (`neighbour_box` in `shaders/layout.wgsl`).
#[inline]
pub fn neighbour_box(fxy: f32, fz: f32, p: &GridParams) -> [i32; 4] {
    let cx = cell_coord(fxy, p.lo_x, p.inv_cell, p.nx);
    let cy = cell_coord(fz, p.lo_y, p.inv_cell, p.ny);
    [
        (cx - 1).max(0),
        (cx + 1).min(p.nx as i32 - 1),
        (cy - 1).max(0),
        (cy + 1).min(p.ny as i32 - 1),
    ]
}

/// The cell of node `n` (clamped into the grid as the shader does).
#[inline]
pub fn node_cell(n: &MapNode, p: &GridParams) -> u32 {
    let cx = cell_coord(n.fxy, p.lo_x, p.inv_cell, p.nx).clamp(0, p.nx as i32 - 1);
    let cy = cell_coord(n.fz, p.lo_y, p.inv_cell, p.ny).clamp(0, p.ny as i32 - 1);
    cx as u32 * p.ny + cy as u32
}

/// CPU mirror of `shaders/feature_grid.wgsl`: a stable counting sort of the
/// candidate nodes by cell.
pub fn feature_grid(nodes: &[MapNode], plan: &GridPlan) -> FeatureGrid {
    let p = plan.params;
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
