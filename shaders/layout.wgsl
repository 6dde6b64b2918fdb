// Buffer layouts shared by every GPU stage of maght.
//
// KEEP IN SYNC with `src/layout.rs` (MapNode, Sample, Vote) and
// `src/gpu/layout.rs` (the uniform blocks and the hash-table slot): the same
// structs, the same field order, the same sizes. `tests/gpu_stages.rs` checks
// member names, offsets, types and sizes against naga's reflection of this
// file; `build.rs` validates it concatenated with each stage.
//
// Every stage's WGSL is this file followed by `shaders/<stage>.wgsl`; the
// helpers below are the ones whose CPU mirrors live in `src/gpu/`.

// One map node (src/layout.rs MapNode), 32 bytes.
struct MapNode {
    px: f32,
    py: f32,
    pz: f32,
    hx: f32,
    hy: f32,
    fxy: f32,
    fz: f32,
    pad: f32,
}

// One window measurement (src/layout.rs Sample), 32 bytes.
struct Sample {
    px: f32,
    py: f32,
    pz: f32,
    hx: f32,
    hy: f32,
    fxy: f32,
    fz: f32,
    delta: f32,
}

// One pose vote (src/layout.rs Vote), 20 bytes.
struct Vote {
    x: f32,
    y: f32,
    z: f32,
    c: f32,
    s: f32,
}

// The uniform feature grid over (|m_xy|, m_z) (src/gpu/layout.rs GridParams).
struct GridParams {
    lo_x: f32,
    lo_y: f32,
    inv_cell: f32,
    reach: f32,
    nx: u32,
    ny: u32,
    n_grid: u32,
    // Always 0; see `opaque`.
    zero: u32,
}

// Most feature-grid levels (gpu::feature_grid::MAX_LEVELS).
const MAX_LEVELS: u32 = 16u;

// The level of the feature grid a sample is matched in (`sample_level`):
// its geometry, where its cells begin in the concatenated `start` array, and
// where its entries begin in the concatenated node and feature arrays.
struct Level {
    grid: GridParams,
    start_base: u32,
    node_base: u32,
}

// The level a sample of radius `delta` is matched in: the finest whose reach
// is at least δ (unused levels reach −∞), with where its cells and entries
// begin. `grid_levels` is the stage's `levels` uniform, passed by value (a
// function cannot take a uniform by pointer); range_match.wgsl and vote.wgsl
// call it once per sample. CPU mirror: `gpu::feature_grid::level_of`.
fn sample_level(grid_levels: array<GridParams, MAX_LEVELS>, delta: f32) -> Level {
    var k = 0u;
    for (var j = 1u; j < MAX_LEVELS; j++) {
        if grid_levels[j].reach >= delta {
            k = j;
        }
    }
    var start_base = 0u;
    for (var j = 0u; j < k; j++) {
        start_base += grid_levels[j].nx * grid_levels[j].ny + 1u;
    }
    return Level(grid_levels[k], start_base, k * grid_levels[0].n_grid);
}

// What one dispatch works on (src/gpu/layout.rs Dispatch).
struct Dispatch {
    // Number of items (invocations that do work).
    n: u32,
    // Index of the first item in its buffer.
    begin: u32,
    // A value subtracted from output offsets (the first output of the range).
    base: u32,
    // Padding to 16 bytes (each pass of a stage has its own entry point).
    pad: u32,
}

// The vote grid of the grid_count stage (src/gpu/layout.rs CountParams).
struct CountParams {
    n_windows: u32,
    min_pts: u32,
    n_bins: u32,
    k_sub: u32,
    inv_cell: f32,
    n_votes: u32,
    // r (m per rad, as f32: the yaw scale of vote::embed) and the squared
    // radius of the neighbour test (see gpu::grid_count).
    yaw_scale: f32,
    t2: f32,
    // Most candidate neighbours one vote may examine in one phase.
    budget: u32,
    // Always 0; see `opaque`.
    zero: u32,
    pad0: u32,
    pad1: u32,
}

// One slot of a per-window open-addressing hash table (src/gpu/layout.rs Slot).
struct Slot {
    key: atomic<u32>,
    // Number of votes whose cell hashes to `key`; bit 31 marks a candidate.
    count: atomic<u32>,
}

const WG: u32 = 256u;

// The flat index of this invocation in a dispatch laid out by
// `gpu::context::grid_for` (x first, then y, so more than 65535 workgroups fit).
fn flat_index(wid: vec3<u32>, nwg: vec3<u32>, lid: vec3<u32>) -> u32 {
    return (wid.y * nwg.x + wid.x) * WG + lid.x;
}

// Returns x unchanged, but through an operation the shader compiler cannot see
// through (`zero` is a uniform that is always 0). A product passed through
// `opaque` is rounded on its own, so a following + or − cannot be fused with
// it into an FMA: the GPU then evaluates exactly the same f32 expression as
// the Rust code (`features::is_match`, `vote::cast_vote`), which Rust never
// contracts. SPIR-V's NoContraction would say the same, but naga cannot emit it.
fn opaque(x: f32, zero: u32) -> f32 {
    return bitcast<f32>(bitcast<u32>(x) | zero);
}

// features::is_match, with the products kept apart (see `opaque`).
fn is_match(fxy: f32, fz: f32, delta: f32, feat: vec2<f32>, zero: u32) -> bool {
    let dx = fxy - feat.x;
    let dy = fz - feat.y;
    return opaque(dx * dx, zero) + opaque(dy * dy, zero) <= delta * delta;
}

// The feature-grid cell coordinate of a feature value (gpu::feature_grid::cell_coord).
// Clamping first keeps the conversion in range; it is monotone and
// 1-Lipschitz, so neighbours stay neighbours.
fn feature_coord(f: f32, lo: f32, inv_cell: f32, n: u32) -> i32 {
    return i32(floor(clamp((f - lo) * inv_cell, -2.0, f32(n) + 1.0)));
}

// The block of feature-grid cells that can hold a match of a sample of radius
// `delta`, clipped to the grid, as (x0, x1, y0, y1) inclusive; empty when
// x0 > x1 or y0 > y1 (gpu::feature_grid::neighbour_box, the same f32
// operations): the sample's cell and the neighbouring columns and rows it
// lies within `delta` of, so at most 3×3 cells. Every node within `delta` of
// the feature lies in it (see gpu::feature_grid for the rounding argument).
fn neighbour_box(fxy: f32, fz: f32, delta: f32, grid: GridParams) -> vec4<i32> {
    let r = reach_in_cells(delta, grid);
    let x = feature_span(fxy, grid.lo_x, grid.inv_cell, grid.nx, r);
    let y = feature_span(fz, grid.lo_y, grid.inv_cell, grid.ny, r);
    return vec4<i32>(x.x, x.y, y.x, y.y);
}

// The columns (or rows) of `neighbour_box` along one feature axis.
fn feature_span(f: f32, lo: f32, inv_cell: f32, n: u32, r: f32) -> vec2<i32> {
    let u = clamp((f - lo) * inv_cell, -2.0, f32(n) + 1.0);
    let c = floor(u);
    let lower = select(0, 1, u - c <= r);
    let upper = select(0, 1, c + 1.0 - u <= r);
    return vec2<i32>(max(i32(c) - lower, 0), min(i32(c) + upper, i32(n) - 1));
}

// `delta` in cell units, raised so that rounding can only make the block
// larger (gpu::feature_grid::reach_in_cells); products kept apart as in the
// mirror.
fn reach_in_cells(delta: f32, grid: GridParams) -> f32 {
    let cells = opaque(delta * grid.inv_cell, grid.zero);
    return opaque(cells * 1.0001, grid.zero) + f32(max(grid.nx, grid.ny) + 2u) * 9.5367431640625e-7;
}
