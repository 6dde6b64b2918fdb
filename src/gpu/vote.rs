//! Stage `vote` (emit pass of [`range_match`](super::range_match)): every
//! sample's matches, in increasing node index, turned into votes by
//! [`cast_vote`] and written from the sample's offset in the prefix sum of
//! the counts. The output is the canonical vote order of
//! [`Localizer::votes`](crate::Localizer::votes): window by window, sample
//! by sample, matched nodes ascending.
//!
//! Shader: `shaders/vote.wgsl` (a 9-way merge of the cells' ascending node
//! lists); [`vote`] is its CPU mirror (collect and sort). The shader keeps
//! each product apart from the following sum (`opaque` in
//! `shaders/layout.wgsl`), so where the GPU rounds f32 as IEEE 754 asks, its
//! votes are bit for bit those of [`cast_vote`].

use super::feature_grid::FeatureLevels;
use super::range_match::candidate_cells;
use crate::features::is_match;
use crate::layout::{MapNode, Sample, Vote};
use crate::vote::cast_vote;

/// The nodes a sample matches, ascending, found through the feature grid
/// at the sample's level.
pub fn grid_matches(levels: &FeatureLevels, nodes: &[MapNode], sample: &Sample) -> Vec<u32> {
    let grid = levels.for_sample(sample);
    let mut found: Vec<u32> = candidate_cells(grid, sample)
        .flatten()
        .map(|g| grid.nodes[g])
        .filter(|&j| is_match(sample, &nodes[j as usize]))
        .collect();
    found.sort_unstable();
    found
}

/// CPU mirror of `shaders/vote.wgsl`: all votes of `samples`, sample `i`'s
/// written from `offsets[i] − offsets[0]` (`offsets` is the exclusive prefix
/// sum of [`range_match`](super::range_match::range_match), one entry longer
/// than `samples`).
pub fn vote(
    levels: &FeatureLevels,
    nodes: &[MapNode],
    samples: &[Sample],
    offsets: &[u32],
) -> Vec<Vote> {
    let base = offsets.first().copied().unwrap_or(0);
    let total = offsets.last().copied().unwrap_or(0) - base;
    let mut votes = vec![<Vote as bytemuck::Zeroable>::zeroed(); total as usize];
    for (i, s) in samples.iter().enumerate() {
        let at = (offsets[i] - base) as usize;
        for (k, j) in grid_matches(levels, nodes, s).into_iter().enumerate() {
            votes[at + k] = cast_vote(s, &nodes[j as usize]);
        }
    }
    votes
}
