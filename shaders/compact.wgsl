// Stage compact: the votes grid_count kept, written in their original
// order (count → prefix sum → write), and each window's first kept vote.
// CPU mirror: `gpu::grid_count::compact`.
//
// phase 0 (compact_votes, per vote): flags is the exclusive prefix sum of the keep flags;
//                     a kept vote v goes to compact[flags[v]].
// phase 1 (window_counts, per window, and one past the last): window_kept[w] = first kept
//                     vote of window w; window_kept[n_windows + 1] = the
//                     error word of grid_count.

@group(0) @binding(0) var<uniform> cp: CountParams;
@group(0) @binding(1) var<uniform> d: Dispatch;
@group(0) @binding(2) var<storage, read> votes: array<Vote>;
@group(0) @binding(3) var<storage, read> flags: array<u32>;
@group(0) @binding(4) var<storage, read> windows: array<u32>;
@group(0) @binding(5) var<storage, read> cell_start: array<u32>;
@group(0) @binding(6) var<storage, read_write> compact: array<Vote>;
@group(0) @binding(7) var<storage, read_write> window_kept: array<u32>;

// Per vote: a kept vote copied to its place.
@compute @workgroup_size(256)
fn compact_votes(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let v = flat_index(wid, nwg, lid);
    let n_votes = min(cp.n_votes, arrayLength(&flags) - 1u);
    if v >= d.n || v >= n_votes || v >= arrayLength(&votes) {
        return;
    }
    let at = flags[v];
    if flags[v + 1u] != at && at < arrayLength(&compact) {
        compact[at] = votes[v];
    }
}

// Per window (and one past the last): its first kept vote; invocation 0
// also copies the error word.
@compute @workgroup_size(256)
fn window_counts(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let w = flat_index(wid, nwg, lid);
    if w >= d.n {
        return;
    }
    let n_votes = min(cp.n_votes, arrayLength(&flags) - 1u);
    if w <= cp.n_windows && 2u * w < arrayLength(&windows) && w < arrayLength(&window_kept) {
        window_kept[w] = flags[min(windows[2u * w], n_votes)];
    }
    if w == 0u && cp.n_windows + 1u < arrayLength(&window_kept) {
        let n_slots = windows[min(2u * cp.n_windows + 1u, arrayLength(&windows) - 1u)];
        window_kept[cp.n_windows + 1u] = cell_start[min(n_slots + 1u, arrayLength(&cell_start) - 1u)];
    }
}
