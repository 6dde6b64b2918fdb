//! The WGSL source of each stage: `shaders/layout.wgsl` followed by
//! `shaders/<stage>.wgsl`, the same concatenation `build.rs` validates.

macro_rules! stage {
    ($file:literal) => {
        concat!(
            include_str!("../../shaders/layout.wgsl"),
            include_str!(concat!("../../shaders/", $file))
        )
    };
}

/// `shaders/feature_grid.wgsl`.
pub const FEATURE_GRID: &str = stage!("feature_grid.wgsl");
/// Its entry points, one per phase, in order.
pub const FEATURE_GRID_ENTRIES: [&str; 3] = ["count_cells", "scatter", "rank"];
/// `shaders/range_match.wgsl`.
pub const RANGE_MATCH: &str = stage!("range_match.wgsl");
/// `shaders/vote.wgsl`.
pub const VOTE: &str = stage!("vote.wgsl");
/// `shaders/grid_count.wgsl`.
pub const GRID_COUNT: &str = stage!("grid_count.wgsl");
/// Its entry points, one per phase, in order.
pub const GRID_COUNT_ENTRIES: [&str; 6] = [
    "count_votes",
    "cell_sizes",
    "sort_by_cell",
    "mark_core",
    "mark_kept",
    "keep_flags",
];
/// `shaders/compact.wgsl`.
pub const COMPACT: &str = stage!("compact.wgsl");
/// Its entry points, one per phase, in order.
pub const COMPACT_ENTRIES: [&str; 2] = ["compact_votes", "window_counts"];
/// `shaders/prefix_sum.wgsl`.
pub const PREFIX_SUM: &str = stage!("prefix_sum.wgsl");
/// Its entry points, one per phase, in order.
pub const PREFIX_SUM_ENTRIES: [&str; 2] = ["scan_blocks", "add_block_sums"];
/// The entry point of the single-phase stages.
pub const MAIN: [&str; 1] = ["main"];
