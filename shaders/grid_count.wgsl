// Stage grid_count: the exact candidate filter in front of DBSCAN.
// CPU mirror: `gpu::grid_count::grid_count`; the exactness proof is in
// `src/gpu/grid_count.rs`.
//
// Every vote falls in a 4-D cell (x, y, z of side 1/inv_cell, and a yaw bin).
// Each window has its own open-addressing hash table keyed by a 32-bit hash
// of the cell; two cells with the same hash share a slot, which only makes
// the counts larger, so they stay upper bounds.
//
// phase 0 (per vote): count the vote in its cell's slot.
// phase 1 (per vote): a cell whose 3^4 neighbourhood holds at least min_pts
//                     votes may hold a core point: mark its slot candidate.
// phase 2 (per vote): keep the vote when a cell of its neighbourhood is a
//                     candidate (keep[v] = 0 or 1).
// The host turns keep into its exclusive prefix sum (prefix_sum), then
// phase 3 (per vote): write the kept votes, in order, to `compact`;
// phase 4 (per window, and one past the last): window_kept[w] = first kept
//                     vote of window w.

@group(0) @binding(0) var<uniform> cp: CountParams;
@group(0) @binding(1) var<uniform> d: Dispatch;
@group(0) @binding(2) var<storage, read> votes: array<Vote>;
// For w in 0..=n_windows: windows[2w] = first vote of w, windows[2w+1] =
// first table slot of w; w's table has windows[2w+3] - windows[2w+1] slots
// (zero or a power of two at least twice its vote count).
@group(0) @binding(3) var<storage, read> windows: array<u32>;
@group(0) @binding(4) var<storage, read_write> table: array<Slot>;
// tan(k·w) for k = 1..k_sub-1 (the yaw bins' edges inside an octant).
@group(0) @binding(5) var<storage, read> thresholds: array<f32>;
@group(0) @binding(6) var<storage, read_write> keep: array<u32>;
@group(0) @binding(7) var<storage, read_write> compact: array<Vote>;
// n_windows + 2 entries: the offsets, then an error flag.
@group(0) @binding(8) var<storage, read_write> window_kept: array<u32>;

const NONE: u32 = 0xffffffffu;
const EMPTY: u32 = 0u;
const CAND: u32 = 0x80000000u;
const COUNT: u32 = 0x7fffffffu;

fn coord(x: f32) -> i32 {
    return i32(floor(clamp(x * cp.inv_cell, -1073741824.0, 1073741824.0)));
}

// #{j < k_sub - 1 : num >= thresholds[j] · den}, by bisection (the
// thresholds increase, so the predicate holds on a prefix).
fn count_edges(num: f32, den: f32) -> u32 {
    var lo = 0u;
    var hi = cp.k_sub - 1u;
    while lo < hi {
        let mid = (lo + hi) / 2u;
        if num >= thresholds[min(mid, arrayLength(&thresholds) - 1u)] * den {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    return lo;
}

// gpu::grid_count::yaw_bin: the bin of the direction of (c, s) among
// n_bins = 8·k_sub equal angular bins, with comparisons and products only.
fn yaw_bin(c: f32, s: f32) -> u32 {
    if cp.n_bins <= 1u {
        return 0u;
    }
    // Rotate by a multiple of 90° (exact) into the first quadrant.
    var q = 3u;
    var a = -s;
    var b = c;
    if c > 0.0 && s >= 0.0 {
        q = 0u;
        a = c;
        b = s;
    } else if c <= 0.0 && s > 0.0 {
        q = 1u;
        a = s;
        b = -c;
    } else if c < 0.0 && s <= 0.0 {
        q = 2u;
        a = -c;
        b = -s;
    }
    let k = cp.k_sub;
    if b < a {
        return 2u * q * k + count_edges(b, a);
    }
    return (2u * q + 1u) * k + (k - 1u - count_edges(a, b));
}

fn vote_cell(v: Vote) -> vec4<i32> {
    return vec4<i32>(coord(v.x), coord(v.y), coord(v.z), i32(yaw_bin(v.c, v.s)));
}

fn fmix(h0: u32) -> u32 {
    var h = h0;
    h ^= h >> 16u;
    h *= 0x85ebca6bu;
    h ^= h >> 13u;
    h *= 0xc2b2ae35u;
    h ^= h >> 16u;
    return h;
}

// gpu::grid_count::cell_key: a 32-bit hash of the cell, never EMPTY.
fn cell_key(c: vec4<i32>) -> u32 {
    let h = fmix((bitcast<u32>(c.x) * 0x8da6b343u) ^ (bitcast<u32>(c.y) * 0xd8163841u)
        ^ (bitcast<u32>(c.z) * 0xcb1ab31fu) ^ (bitcast<u32>(c.w) * 0x165667b1u));
    return select(h, 1u, h == EMPTY);
}

// The neighbour of `c` at offset t in 0..81 (t = 40 is c itself), or
// (false, _) when t steps in yaw but there are fewer than 3 bins.
fn neighbour(c: vec4<i32>, t: u32) -> vec4<i32> {
    let dx = i32(t % 3u) - 1;
    let dy = i32((t / 3u) % 3u) - 1;
    let dz = i32((t / 9u) % 3u) - 1;
    let db = i32(t / 27u) - 1;
    let nb = i32(cp.n_bins);
    return vec4<i32>(c.x + dx, c.y + dy, c.z + dz, (c.w + db + nb) % nb);
}

fn yaw_step_allowed(t: u32) -> bool {
    return cp.n_bins >= 3u || t / 27u == 1u;
}

// The slot holding `key` in the table [toff, toff + size), or NONE.
fn lookup(toff: u32, size: u32, key: u32) -> u32 {
    let mask = size - 1u;
    var slot = key & mask;
    for (var probe = 0u; probe < size; probe++) {
        let i = toff + slot;
        if i >= arrayLength(&table) {
            return NONE;
        }
        let k = atomicLoad(&table[i].key);
        if k == key {
            return i;
        }
        if k == EMPTY {
            return NONE;
        }
        slot = (slot + 1u) & mask;
    }
    return NONE;
}

// Largest w < n_windows with windows[2w] <= v: the window of vote v.
fn find_window(v: u32) -> u32 {
    var lo = 0u;
    var hi = cp.n_windows;
    while hi - lo > 1u {
        let mid = (lo + hi) / 2u;
        if windows[2u * mid] <= v {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    return lo;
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
    // keep has at least n_votes + 1 entries (the pool may hold more).
    let n_votes = min(cp.n_votes, arrayLength(&keep) - 1u);
    if d.phase == 4u {
        if idx <= cp.n_windows && 2u * idx < arrayLength(&windows) && idx < arrayLength(&window_kept) {
            window_kept[idx] = keep[min(windows[2u * idx], n_votes)];
        }
        return;
    }
    let v = idx;
    if v >= n_votes || v >= arrayLength(&votes) || cp.n_windows == 0u {
        return;
    }
    if d.phase == 3u {
        let at = keep[v];
        if keep[v + 1u] != at && at < arrayLength(&compact) {
            compact[at] = votes[v];
        }
        return;
    }
    let w = find_window(v);
    if 2u * w + 3u >= arrayLength(&windows) {
        return;
    }
    let toff = windows[2u * w + 1u];
    let size = windows[2u * w + 3u] - toff;
    if size == 0u {
        return;
    }
    let cell = vote_cell(votes[v]);
    let key = cell_key(cell);
    if d.phase == 0u {
        let mask = size - 1u;
        var slot = key & mask;
        // A table at most half full has a free slot within `size` probes; the
        // bound only guards against a broken invariant (reported as an error).
        var tries = 0u;
        loop {
            if tries >= 4u * size + 64u || toff + slot >= arrayLength(&table) {
                window_kept[min(cp.n_windows + 1u, arrayLength(&window_kept) - 1u)] = 1u;
                return;
            }
            tries++;
            let r = atomicCompareExchangeWeak(&table[toff + slot].key, EMPTY, key);
            if r.exchanged || r.old_value == key {
                break;
            }
            if r.old_value != EMPTY {
                slot = (slot + 1u) & mask;
            }
            // else: a spurious failure of the weak exchange; try the same slot.
        }
        atomicAdd(&table[toff + slot].count, 1u);
        return;
    }
    let own = lookup(toff, size, key);
    if own == NONE {
        window_kept[min(cp.n_windows + 1u, arrayLength(&window_kept) - 1u)] = 1u;
        return;
    }
    if d.phase == 1u {
        var total = atomicLoad(&table[own].count) & COUNT;
        for (var t = 0u; t < 81u && total < cp.min_pts; t++) {
            if t == 40u || !yaw_step_allowed(t) {
                continue;
            }
            let slot = lookup(toff, size, cell_key(neighbour(cell, t)));
            if slot != NONE {
                total += atomicLoad(&table[slot].count) & COUNT;
            }
        }
        if total >= cp.min_pts {
            atomicOr(&table[own].count, CAND);
        }
        return;
    }
    // phase 2
    var kept = (atomicLoad(&table[own].count) & CAND) != 0u;
    for (var t = 0u; t < 81u && !kept; t++) {
        if t == 40u || !yaw_step_allowed(t) {
            continue;
        }
        let slot = lookup(toff, size, cell_key(neighbour(cell, t)));
        if slot != NONE && (atomicLoad(&table[slot].count) & CAND) != 0u {
            kept = true;
        }
    }
    keep[v] = select(0u, 1u, kept);
}
