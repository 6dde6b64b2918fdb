// Stage vote (emit pass of range_match): every sample's matches, found again
// in the same (at most 3×3) feature-grid cells of the same level (`sample_level`, as in
// range_match.wgsl) with the same predicate, turned into
// votes and written at the sample's offset from the count pass. A 9-way merge
// of the cells' ascending node lists visits the candidates in increasing node
// index, so the votes come out in the canonical (window, sample, node) order.
// CPU mirror: `gpu::vote::vote`.
//
// A sample whose merge did not visit every candidate (a loop cut short, see
// range_match.wgsl) or did not write exactly its count of votes gets bit 1
// of `status`; the host then localizes its window on the CPU path.

@group(0) @binding(0) var<uniform> levels: array<GridParams, MAX_LEVELS>;
// n: samples in this dispatch; begin: first sample; base: offsets[begin].
@group(0) @binding(1) var<uniform> d: Dispatch;
@group(0) @binding(2) var<storage, read> samples: array<Sample>;
@group(0) @binding(3) var<storage, read> start: array<u32>;
@group(0) @binding(4) var<storage, read> grid_nodes: array<u32>;
@group(0) @binding(5) var<storage, read> feat: array<vec2<f32>>;
@group(0) @binding(6) var<storage, read> nodes: array<MapNode>;
// Exclusive prefix sum of the count pass (one more entry than samples).
@group(0) @binding(7) var<storage, read> offsets: array<u32>;
@group(0) @binding(8) var<storage, read_write> votes: array<Vote>;
@group(0) @binding(9) var<storage, read_write> status: array<u32>;

const NONE: u32 = 0xffffffffu;

// vote::cast_vote, with the products kept apart (see `opaque`).
fn cast_vote(s: Sample, n: MapNode, zero: u32) -> Vote {
    let c = opaque(n.hx * s.hx, zero) + opaque(n.hy * s.hy, zero);
    let sn = opaque(n.hy * s.hx, zero) - opaque(n.hx * s.hy, zero);
    let rx = opaque(c * s.px, zero) - opaque(sn * s.py, zero);
    let ry = opaque(sn * s.px, zero) + opaque(c * s.py, zero);
    return Vote(n.px - rx, n.py - ry, n.pz - s.pz, c, sn);
}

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
    if si >= arrayLength(&samples) || si + 1u >= arrayLength(&offsets) || si >= arrayLength(&status) {
        return;
    }
    let s = samples[si];
    if !(s.delta >= 0.0) {
        return;
    }
    let lv = sample_level(levels, s.delta);
    let grid = lv.grid;
    let b = neighbour_box(s.fxy, s.fz, s.delta, grid);
    if b.x > b.y || b.z > b.w {
        return;
    }
    // Up to 9 ascending lists, one per cell, each with its head cached;
    // unused lists hold NONE.
    var pos: array<u32, 9>;
    var end: array<u32, 9>;
    var head = array<u32, 9>(NONE, NONE, NONE, NONE, NONE, NONE, NONE, NONE, NONE);
    var m = 0u;
    var expected = 0u;
    // This level's entries: grid_nodes[nb..nb + n_grid] (and feat likewise),
    // clipped to the buffers.
    let nb = lv.node_base;
    let n_all = min(arrayLength(&grid_nodes), arrayLength(&feat));
    let n_grid = min(grid.n_grid, n_all - min(nb, n_all));
    // The last entry (for clamped reads; any entry when there are none).
    let last = max(n_grid, 1u) - 1u;
    for (var x = b.x; x <= b.y; x++) {
        for (var y = b.z; y <= b.w; y++) {
            let c = lv.start_base + u32(x) * grid.ny + u32(y);
            if c + 1u < arrayLength(&start) {
                let p = start[c];
                let e = min(start[c + 1u], n_grid);
                pos[m] = p;
                end[m] = e;
                head[m] = select(NONE, grid_nodes[nb + min(p, last)], p < e);
                expected += e - min(p, e);
                m++;
            }
        }
    }
    var out = offsets[si] - d.base;
    let out_end = min(offsets[si + 1u] - d.base, arrayLength(&votes));
    var visited = 0u;
    loop {
        // The smallest head, without an inner loop (fewer loop iterations).
        var best = head[0];
        var bk = 0u;
        if head[1] < best { best = head[1]; bk = 1u; }
        if head[2] < best { best = head[2]; bk = 2u; }
        if head[3] < best { best = head[3]; bk = 3u; }
        if head[4] < best { best = head[4]; bk = 4u; }
        if head[5] < best { best = head[5]; bk = 5u; }
        if head[6] < best { best = head[6]; bk = 6u; }
        if head[7] < best { best = head[7]; bk = 7u; }
        if head[8] < best { best = head[8]; bk = 8u; }
        if best == NONE {
            break;
        }
        visited++;
        let g = pos[bk];
        pos[bk] = g + 1u;
        head[bk] = select(NONE, grid_nodes[nb + min(g + 1u, last)], g + 1u < end[bk]);
        if best < arrayLength(&nodes) && out < out_end
            && is_match(s.fxy, s.fz, s.delta, feat[nb + g], grid.zero) {
            votes[out] = cast_vote(s, nodes[best], grid.zero);
            out++;
        }
    }
    if visited != expected || out != out_end {
        status[si] |= 2u;
    }
}
