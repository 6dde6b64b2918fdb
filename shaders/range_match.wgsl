// Stage range_match (count pass): for every sample, the number of map nodes
// whose feature matches it (`features::is_match`), found among the nodes of
// the (at most 3×3) feature-grid cells around the sample's feature, in the grid level
// its δ picks (`sample_level`).
// CPU mirror: `gpu::range_match::range_match`.
//
// The levels' arrays are concatenated: level k's cells start at
// `sample_level(..).start_base` in `start`, whose values count from the
// level's first entry, `k · n_grid`, in `feat`.
//
// The emit pass is the vote stage, which visits the same cells in node order.
//
// Some implementations cut long loops short (Mesa's llvmpipe stops every
// invocation after 65535 loop iterations); a sample whose scan did not
// finish gets bit 0 of `status`, and the host localizes its window on the
// CPU path instead.

@group(0) @binding(0) var<uniform> levels: array<GridParams, MAX_LEVELS>;
@group(0) @binding(1) var<uniform> d: Dispatch;
@group(0) @binding(2) var<storage, read> samples: array<Sample>;
@group(0) @binding(3) var<storage, read> start: array<u32>;
@group(0) @binding(4) var<storage, read> feat: array<vec2<f32>>;
@group(0) @binding(5) var<storage, read_write> counts: array<u32>;
@group(0) @binding(6) var<storage, read_write> status: array<u32>;

@compute @workgroup_size(256)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let idx = flat_index(wid, nwg, lid);
    if idx >= d.n {
        return;
    }
    let si = d.begin + idx;
    if si >= arrayLength(&samples) || si >= arrayLength(&counts) || si >= arrayLength(&status) {
        return;
    }
    let s = samples[si];
    var count = 0u;
    // Candidates to visit, and visited: equal unless a loop was cut short.
    var expected = 0u;
    var visited = 0u;
    // Samples that cannot match anything carry a negative δ (the host maps
    // NaN δ and unmatchable features to -1), as `FeatureIndex::matches`.
    if s.delta >= 0.0 {
        let lv = sample_level(levels, s.delta);
        let grid = lv.grid;
        let b = neighbour_box(s.fxy, s.fz, s.delta, grid);
        // Entries past the end of `feat` are never visited.
        let n_feat = min(grid.n_grid, arrayLength(&feat) - min(lv.node_base, arrayLength(&feat)));
        if b.x <= b.y && b.z <= b.w {
            for (var x = b.x; x <= b.y; x++) {
                // The cells (x, y0..=y1) are consecutive in the CSR.
                let row = lv.start_base + u32(x) * grid.ny;
                let c0 = row + u32(b.z);
                let c1 = row + u32(b.w) + 1u;
                if c1 >= arrayLength(&start) {
                    continue;
                }
                let g1 = min(start[c1], n_feat);
                expected += g1 - min(start[c0], g1);
                for (var g = start[c0]; g < g1; g++) {
                    visited++;
                    if is_match(s.fxy, s.fz, s.delta, feat[lv.node_base + g], grid.zero) {
                        count++;
                    }
                }
            }
        }
    }
    counts[si] = count;
    status[si] = select(1u, 0u, visited == expected);
}
