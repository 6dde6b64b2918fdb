//! The uniform blocks and table slots of the GPU stages.
//!
//! **Keep in sync with `shaders/layout.wgsl`**: the same structs, the same
//! field order, the same sizes (the buffer structs `MapNode`, `Sample` and
//! `Vote` are in [`crate::layout`], mirrored in the same WGSL file).
//! Every struct is made of 32-bit scalars and is a multiple of 16 bytes long,
//! so the WGSL uniform layout rules add no padding.

use bytemuck::{Pod, Zeroable};

/// The uniform feature grid over `(|m_xy|, m_z)` (see
/// [`crate::gpu::feature_grid`]).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable)]
pub struct GridParams {
    /// Smallest `|m_xy|` of the gridded nodes (µT).
    pub lo_x: f32,
    /// Smallest `m_z` of the gridded nodes (µT).
    pub lo_y: f32,
    /// Inverse of the cell side (1/µT).
    pub inv_cell: f32,
    /// The largest matching radius δ for which the block of cells around a
    /// sample (at most 3×3) is guaranteed to hold every match (µT); −∞ for
    /// an unused entry of the `levels` uniform, which no δ picks.
    pub reach: f32,
    /// Number of cells along `|m_xy|`.
    pub nx: u32,
    /// Number of cells along `m_z`.
    pub ny: u32,
    /// Number of nodes in the grid (those with finite features).
    pub n_grid: u32,
    /// Always 0: the shaders OR it into products so that the compiler
    /// cannot fuse them into FMAs (see `opaque` in `shaders/layout.wgsl`).
    pub zero: u32,
}

/// What one dispatch works on; the meaning of each field is given by the
/// stage (see the header of each `shaders/<stage>.wgsl`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Pod, Zeroable)]
pub struct Dispatch {
    /// Number of items.
    pub n: u32,
    /// Index of the first item in its buffer.
    pub begin: u32,
    /// A value subtracted from output offsets.
    pub base: u32,
    /// Always 0: padding to 16 bytes (each pass of a multi-pass stage has
    /// its own entry point).
    pub pad: u32,
}

/// The vote grid of the `grid_count` stage (see [`crate::gpu::grid_count`]).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable)]
pub struct CountParams {
    /// Number of windows in the dispatch.
    pub n_windows: u32,
    /// DBSCAN's `min_pts`.
    pub min_pts: u32,
    /// Number of yaw bins: 1, or `8 · k_sub`.
    pub n_bins: u32,
    /// Yaw bins per octant (1 when `n_bins` is 1).
    pub k_sub: u32,
    /// Inverse of the side of the x, y, z cells (1/m).
    pub inv_cell: f32,
    /// Number of votes in the dispatch.
    pub n_votes: u32,
    /// `r` as f32, the yaw scale of the embedding ([`crate::vote::embed`]).
    pub yaw_scale: f32,
    /// Squared radius of the neighbour test: `eps2(ε)` raised by a few ulps.
    pub t2: f32,
    /// Most candidate neighbours a vote examines per phase before it is
    /// kept undecided (conservatively).
    pub budget: u32,
    /// Always 0 (see [`GridParams::zero`]).
    pub zero: u32,
    /// Padding to 48 bytes.
    pub pad0: u32,
    /// Padding to 48 bytes.
    pub pad1: u32,
}

/// One slot of a per-window hash table of `grid_count`: the key (a cell
/// hash, 0 for an empty slot) and the number of votes with that key.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Pod, Zeroable)]
pub struct Slot {
    /// Cell hash; [`EMPTY`] when unused.
    pub key: u32,
    /// Vote count (then, while votes are sorted by cell, a fill cursor).
    pub count: u32,
}

/// The key of an empty [`Slot`].
pub const EMPTY: u32 = 0;
/// Invocations per workgroup of every stage (`WG` in `shaders/layout.wgsl`).
pub const WORKGROUP: u32 = 256;
/// Items per workgroup of `prefix_sum` (`BLOCK` in `shaders/prefix_sum.wgsl`).
pub const SCAN_BLOCK: u32 = 1024;
