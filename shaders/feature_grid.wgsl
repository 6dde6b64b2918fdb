// Stage feature_grid: the map features binned into the uniform grid over
// (|m_xy|, m_z), stored as CSR with the node indices of each cell ascending.
// CPU mirror: `gpu::feature_grid::feature_grid`.
//
// phase 0 (count_cells, per node): its cell, and a count per cell (`cursor`).
// Between 0 and 1 the host turns the counts into `start` (prefix_sum) and
// copies `start` into `cursor`.
// phase 1 (scatter, per node): claims a slot of its cell; the order within a cell
// depends on the scheduling, so
// phase 2 (rank, per node): ranks itself among its cell's nodes by index and writes
// itself, and its feature, at that rank: the output is deterministic. When
// the ranking loop was cut short (llvmpipe stops loops after 65535
// iterations), node_cell[k] becomes NONE and the host uses the CPU-built grid.

@group(0) @binding(0) var<uniform> grid: GridParams;
@group(0) @binding(1) var<uniform> d: Dispatch;
@group(0) @binding(2) var<storage, read> nodes: array<MapNode>;
// Indices of the nodes with finite features, ascending.
@group(0) @binding(3) var<storage, read> cand: array<u32>;
@group(0) @binding(4) var<storage, read_write> node_cell: array<u32>;
@group(0) @binding(5) var<storage, read_write> cursor: array<atomic<u32>>;
@group(0) @binding(6) var<storage, read> start: array<u32>;
@group(0) @binding(7) var<storage, read_write> scratch: array<u32>;
@group(0) @binding(8) var<storage, read_write> sorted: array<u32>;
@group(0) @binding(9) var<storage, read_write> feat: array<vec2<f32>>;

// The candidate of invocation `k` and its node index, or NONE.
fn candidate(k: u32) -> u32 {
    if k >= d.n || k >= arrayLength(&cand) || k >= arrayLength(&node_cell) {
        return NO_NODE;
    }
    let i = cand[k];
    return select(NO_NODE, i, i < arrayLength(&nodes));
}

// phase 0: each node's cell, and the cells' sizes.
@compute @workgroup_size(256)
fn count_cells(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let k = flat_index(wid, nwg, lid);
    let i = candidate(k);
    if i == NO_NODE {
        return;
    }
    let node = nodes[i];
    let cx = clamp(feature_coord(node.fxy, grid.lo_x, grid.inv_cell, grid.nx), 0, i32(grid.nx) - 1);
    let cy = clamp(feature_coord(node.fz, grid.lo_y, grid.inv_cell, grid.ny), 0, i32(grid.ny) - 1);
    let cell = u32(cx) * grid.ny + u32(cy);
    node_cell[k] = cell;
    if cell < arrayLength(&cursor) {
        atomicAdd(&cursor[cell], 1u);
    }
}

// phase 1: each node into its cell's range, in any order.
@compute @workgroup_size(256)
fn scatter(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let k = flat_index(wid, nwg, lid);
    let i = candidate(k);
    if i == NO_NODE {
        return;
    }
    let cell = node_cell[k];
    if cell < arrayLength(&cursor) {
        let slot = atomicAdd(&cursor[cell], 1u);
        if slot < arrayLength(&scratch) {
            scratch[slot] = i;
        }
    }
}

// phase 2: each node at its rank in its cell (ascending node index).
@compute @workgroup_size(256)
fn rank(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let k = flat_index(wid, nwg, lid);
    let i = candidate(k);
    if i == NO_NODE {
        return;
    }
    let n_cells = grid.nx * grid.ny;
    let cell = node_cell[k];
    if cell + 1u >= arrayLength(&start) || cell >= n_cells {
        return;
    }
    let a = start[cell];
    let b = min(start[cell + 1u], arrayLength(&scratch));
    var r = 0u;
    var visited = 0u;
    for (var t = a; t < b; t++) {
        visited++;
        if scratch[t] < i {
            r++;
        }
    }
    if visited != b - min(a, b) {
        node_cell[k] = 0xffffffffu;
        return;
    }
    let out = a + r;
    if out < arrayLength(&sorted) && out < arrayLength(&feat) {
        sorted[out] = i;
        feat[out] = vec2<f32>(nodes[i].fxy, nodes[i].fz);
    }
}

const NO_NODE: u32 = 0xffffffffu;
