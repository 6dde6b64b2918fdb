// Stage prefix_sum: exclusive prefix sum of u32 in place, in blocks of
// 1024 (256 invocations × 4 items). CPU mirror: `gpu::prefix_sum::prefix_sum`.
//
// phase 0 (scan_blocks, per block): scan the block in place, write its total to sums[block].
// The host scans `sums` the same way (recursively) when there is more than
// one block, then
// phase 1 (add_block_sums, per block): add sums[block] to every item of the block.
//
// The stages size their count arrays one longer than the items and leave the
// last entry 0, so the scanned array ends with the total.

@group(0) @binding(0) var<uniform> d: Dispatch;
@group(0) @binding(1) var<storage, read_write> data: array<u32>;
@group(0) @binding(2) var<storage, read_write> sums: array<u32>;

const ITEMS: u32 = 4u;
const BLOCK: u32 = 1024u;

var<workgroup> partial: array<u32, 256>;

// The block of invocation `wid` (the same for the whole workgroup, so the
// barriers below stay uniform).
fn block_of(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.y * nwg.x + wid.x;
}

// Pass 1: adds its block's scanned sum to every item of a block.
@compute @workgroup_size(256)
fn add_block_sums(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let block = block_of(wid, nwg);
    if block * BLOCK >= d.n {
        return;
    }
    let n = min(d.n, arrayLength(&data));
    let first = block * BLOCK + lid.x * ITEMS;
    let add = sums[min(block, arrayLength(&sums) - 1u)];
    for (var k = 0u; k < ITEMS; k++) {
        let i = first + k;
        if i < n {
            data[i] += add;
        }
    }
}

// Pass 0: the exclusive scan of each block, and each block's total.
@compute @workgroup_size(256)
fn scan_blocks(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let block = block_of(wid, nwg);
    if block * BLOCK >= d.n {
        return;
    }
    let n = min(d.n, arrayLength(&data));
    let first = block * BLOCK + lid.x * ITEMS;
    var v: array<u32, 4>;
    var total = 0u;
    for (var k = 0u; k < ITEMS; k++) {
        let i = first + k;
        var x = 0u;
        if i < n {
            x = data[i];
        }
        v[k] = total;
        total += x;
    }
    partial[lid.x] = total;
    workgroupBarrier();
    // Hillis–Steele inclusive scan of the 256 partial sums.
    for (var off = 1u; off < WG; off <<= 1u) {
        var t = 0u;
        if lid.x >= off {
            t = partial[lid.x - off];
        }
        workgroupBarrier();
        partial[lid.x] += t;
        workgroupBarrier();
    }
    let before = partial[lid.x] - total;
    for (var k = 0u; k < ITEMS; k++) {
        let i = first + k;
        if i < n {
            data[i] = before + v[k];
        }
    }
    if lid.x == WG - 1u && block < arrayLength(&sums) {
        sums[block] = partial[WG - 1u];
    }
}
