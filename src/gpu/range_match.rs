//! Stage `range_match` (count pass): the number of map nodes each sample
//! matches, searched in the (at most 3×3) cells of the [feature grid](super::feature_grid)
//! around the sample's feature, at the grid level its δ picks
//! ([`FeatureLevels::for_sample`]), and decided by the exact predicate
//! [`is_match`](crate::features::is_match) — so the match set is the one the
//! CPU path's [`FeatureIndex`](crate::features::FeatureIndex) finds.
//!
//! Shader: `shaders/range_match.wgsl`; [`range_match`] is its CPU mirror.
//! The emit pass is the [`vote`](super::vote) stage.

use super::feature_grid::{FeatureGrid, FeatureLevels, neighbour_box};
use crate::features::is_match;
use crate::layout::{MapNode, Sample};

/// The entries of `grid` (positions in [`FeatureGrid::nodes`]) that may
/// match a sample: for each column of the block around its feature
/// ([`neighbour_box`]), the run of that column's consecutive cells in the
/// CSR, as the shader walks them. Empty for a sample with a negative or NaN
/// δ, which matches nothing. Complete when the sample's δ is at most the
/// grid's reach.
pub fn candidate_cells<'a>(
    grid: &'a FeatureGrid,
    sample: &Sample,
) -> impl Iterator<Item = std::ops::Range<usize>> + 'a {
    let p = &grid.params;
    // `!(δ >= 0)`: negative or NaN.
    let [x0, x1, y0, y1] = if sample.delta >= 0.0 {
        neighbour_box(sample.fxy, sample.fz, sample.delta, p)
    } else {
        [0, -1, 0, -1]
    };
    (x0..=x1).filter(move |_| y0 <= y1).map(move |x| {
        let row = x as u32 * p.ny;
        let c0 = (row + y0 as u32) as usize;
        let c1 = (row + y1 as u32 + 1) as usize;
        grid.start[c0] as usize..grid.start[c1] as usize
    })
}

/// How many entries of `grid` the shader examines for `sample` when it
/// matches it there (the sizes of [`candidate_cells`]): the work of the
/// count pass, and again of the vote pass, for one sample.
pub fn nodes_scanned(grid: &FeatureGrid, sample: &Sample) -> usize {
    candidate_cells(grid, sample).map(|run| run.len()).sum()
}

/// CPU mirror of `shaders/range_match.wgsl`: the match count of every sample.
pub fn range_match(levels: &FeatureLevels, nodes: &[MapNode], samples: &[Sample]) -> Vec<u32> {
    samples
        .iter()
        .map(|s| {
            let grid = levels.for_sample(s);
            candidate_cells(grid, s)
                .flatten()
                .filter(|&g| is_match(s, &nodes[grid.nodes[g] as usize]))
                .count() as u32
        })
        .collect()
}
