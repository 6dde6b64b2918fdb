// Stage prefix_sum: exclusive prefix sum of u32 in place, in blocks of
// 1024 (256 invocations × 4 items). CPU mirror: `gpu::prefix_sum::prefix_sum`.
//
// phase 0 (per block): scan the block in place, write its total to sums[block].
// The host scans `sums` the same way (recursively) when there is more than
// one block, then
// phase 1 (per block): add sums[block] to every item of the block.
//
// The stages size their count arrays one longer than the items and leave the
// last entry 0, so the scanned array ends with the total.

@group(0) @binding(0) var<uniform> d: Dispatch;
@group(0) @binding(1) var<storage, read_write> data: array<u32>;
@group(0) @binding(2) var<storage, read_write> sums: array<u32>;

const ITEMS: u32 = 4u;
const BLOCK: u32 = 1024u;

var<workgroup> partial: array<u32, 256>;

@compute @workgroup_size(256)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let block = wid.y * nwg.x + wid.x;
    // The same for the whole workgroup, so the barriers below stay uniform.
    if block * BLOCK >= d.n {
        return;
    }
    let n = min(d.n, arrayLength(&data));
    let first = block * BLOCK + lid.x * ITEMS;
    if d.phase == 1u {
        let add = sums[min(block, arrayLength(&sums) - 1u)];
        for (var k = 0u; k < ITEMS; k++) {
            let i = first + k;
            if i < n {
                data[i] += add;
            }
        }
        return;
    }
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
