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
/// `shaders/range_match.wgsl`.
pub const RANGE_MATCH: &str = stage!("range_match.wgsl");
/// `shaders/vote.wgsl`.
pub const VOTE: &str = stage!("vote.wgsl");
/// `shaders/grid_count.wgsl`.
pub const GRID_COUNT: &str = stage!("grid_count.wgsl");
/// `shaders/compact.wgsl`.
pub const COMPACT: &str = stage!("compact.wgsl");
/// `shaders/prefix_sum.wgsl`.
pub const PREFIX_SUM: &str = stage!("prefix_sum.wgsl");
