// Stage grid_count: the exact candidate filter in front of DBSCAN.
// CPU mirror: `gpu::grid_count::grid_count`; the design and the exactness
// proof are in `src/gpu/grid_count.rs`.
//
// Every vote falls in a 4-D cell (x, y, z of side 1/inv_cell, and a yaw
// bin). Each window has its own open-addressing hash table keyed by a 32-bit
// hash of the cell (two cells with the same hash share a slot: a slot then
// holds both cells' votes, which only adds candidates to examine).
//
// Each phase is its own entry point (count_votes, cell_sizes, sort_by_cell,
// mark_core, mark_kept, keep_flags), dispatched in this order:
// phase 0 (per vote): find the vote's window once (vote_window); count the
//                     vote in its cell's slot.
// phase 1 (per slot): cell_start[s] = the slot's count; the count is reset.
// The host turns cell_start into its exclusive prefix sum (prefix_sum), then
// phase 2 (per vote): write the vote's index into its slot's range of
//                     `by_cell` (in any order: only sets are used below).
// phase 3 (per vote): CORE | KEEP when at least min_pts votes of the
//                     neighbour cells pass the neighbour test `near` (which
//                     accepts at least the vote's DBSCAN neighbours), or
//                     when that cannot be decided within `budget` candidates.
// phase 4 (per CORE vote): KEEP every vote of the neighbour cells that is
//                     `near`; when the neighbour cells hold more than
//                     `budget` votes, mark them all KEEP_ALL instead.
// phase 5 (per vote): flags[v] = 1 when KEEP or in a KEEP_ALL cell, else 0
//                     (for the compaction).
//
// A failure that would lose a vote (an insertion that fails, a neighbour
// cell that cannot be found in phase 4 — a broken invariant or a loop cut
// short by the implementation) sets cell_start[n_slots + 1]; the host then
// localizes the whole run on the CPU path.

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
// n_slots + 2 entries: the cells' starts in `by_cell`, then the error word.
@group(0) @binding(6) var<storage, read_write> cell_start: array<u32>;
@group(0) @binding(7) var<storage, read_write> by_cell: array<u32>;
// n_votes + 1 entries.
@group(0) @binding(8) var<storage, read_write> flags: array<atomic<u32>>;
// n_votes entries: each vote's window (phase 0 finds it, the others read it).
@group(0) @binding(9) var<storage, read_write> vote_window: array<u32>;

const NONE: u32 = 0xffffffffu;
// A lookup that gave up (a probe chain longer than MAX_PROBES).
const UNSURE: u32 = 0xfffffffeu;
const EMPTY: u32 = 0u;
const CORE: u32 = 2u;
const KEEP: u32 = 4u;
// Bit of Slot.count (a cell size after phase 2) marking a KEEP_ALL cell.
const KEEP_ALL: u32 = 0x80000000u;
const MAX_PROBES: u32 = 64u;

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

// gpu::grid_count::VoteGrid::yaw_bin: the bin of the direction of (c, s)
// among n_bins = 8·k_sub equal angular bins, with comparisons and products
// only (the same on every IEEE 754 implementation, and no atan2).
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

// The neighbour of `c` at offset t in 0..81 (t = 40 is c itself).
fn neighbour(c: vec4<i32>, t: u32) -> vec4<i32> {
    let dx = i32(t % 3u) - 1;
    let dy = i32((t / 3u) % 3u) - 1;
    let dz = i32((t / 9u) % 3u) - 1;
    let db = i32(t / 27u) - 1;
    let nb = i32(cp.n_bins);
    return vec4<i32>(c.x + dx, c.y + dy, c.z + dz, (c.w + db + nb) % nb);
}

// Whether offset t is used: with fewer than 3 yaw bins only db = 0 is.
fn offset_used(t: u32) -> bool {
    return cp.n_bins >= 3u || t / 27u == 1u;
}

// The slot holding `key` in the table [toff, toff + size), NONE when it is
// absent, UNSURE when the probe chain is too long to follow.
fn lookup(toff: u32, size: u32, key: u32) -> u32 {
    let mask = size - 1u;
    var slot = key & mask;
    for (var probe = 0u; probe < min(size, MAX_PROBES); probe++) {
        let i = toff + slot;
        if i >= arrayLength(&table) {
            return UNSURE;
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
    return select(UNSURE, NONE, size <= MAX_PROBES);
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

// The neighbour test (gpu::grid_count::VoteGrid::near): cluster::dist2 of
// the votes' embeddings (x, y, z, r·c, r·s), the same f32 operations in the
// same order, against a threshold a few ulps above DBSCAN's. The products go
// through `opaque` so that no implementation fuses them into FMAs, which
// keeps the GPU and the mirror bit-identical.
fn near(a: Vote, b: Vote) -> bool {
    let z = cp.zero;
    let r = cp.yaw_scale;
    let d0 = a.x - b.x;
    let d1 = a.y - b.y;
    let d2 = a.z - b.z;
    let d3 = opaque(r * a.c, z) - opaque(r * b.c, z);
    let d4 = opaque(r * a.s, z) - opaque(r * b.s, z);
    let e = ((opaque(d0 * d0, z) + opaque(d1 * d1, z)) + opaque(d2 * d2, z))
        + (opaque(d3 * d3, z) + opaque(d4 * d4, z));
    return e <= cp.t2;
}

fn fail() {
    let n_slots = windows[min(2u * cp.n_windows + 1u, arrayLength(&windows) - 1u)];
    cell_start[min(n_slots + 1u, arrayLength(&cell_start) - 1u)] = 1u;
}

// The vote an invocation works on, with its window's table and its cell.
struct At {
    ok: bool,
    v: u32,
    toff: u32,
    size: u32,
    me: Vote,
    cell: vec4<i32>,
    key: u32,
}

// The vote of invocation `idx` of a per-vote phase (ok is false when there
// is none, or its window has no table). `w` is its window.
fn vote_at(idx: u32, w: u32) -> At {
    var at: At;
    at.ok = false;
    at.v = idx;
    // w < n_windows and windows has 2·n_windows + 2 entries (is_vote).
    at.toff = windows[2u * w + 1u];
    at.size = windows[2u * w + 3u] - at.toff;
    if at.size == 0u {
        return at;
    }
    at.me = votes[idx];
    at.cell = vote_cell(at.me);
    at.key = cell_key(at.cell);
    at.ok = true;
    return at;
}

// Whether `idx` is a vote of this dispatch (flags has at least n_votes + 1
// entries; the pool may hold more).
fn is_vote(idx: u32) -> bool {
    let n_votes = min(cp.n_votes, arrayLength(&flags) - 1u);
    return idx < d.n && cp.n_windows > 0u && 2u * cp.n_windows + 1u < arrayLength(&windows)
        && idx < n_votes && idx < arrayLength(&votes) && idx < arrayLength(&vote_window);
}

// The window of vote `idx`, found by phase 0.
fn window_of(idx: u32) -> u32 {
    return min(vote_window[idx], cp.n_windows - 1u);
}

// phase 0, per vote: its window, and its count in its cell's slot.
@compute @workgroup_size(256)
fn count_votes(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let idx = flat_index(wid, nwg, lid);
    if !is_vote(idx) {
        return;
    }
    let w = find_window(idx);
    vote_window[idx] = w;
    let at = vote_at(idx, w);
    if !at.ok {
        return;
    }
    let mask = at.size - 1u;
    var slot = at.key & mask;
    // A table at most half full has a free slot within `size` probes;
    // `done` stays false only when the loop was cut short.
    var done = false;
    for (var tries = 0u; tries < 4u * at.size + 64u; tries++) {
        if at.toff + slot >= arrayLength(&table) {
            break;
        }
        let r = atomicCompareExchangeWeak(&table[at.toff + slot].key, EMPTY, at.key);
        if r.exchanged || r.old_value == at.key {
            done = true;
            break;
        }
        if r.old_value != EMPTY {
            slot = (slot + 1u) & mask;
        }
        // else: a spurious failure of the weak exchange; try the same slot.
    }
    if done {
        atomicAdd(&table[at.toff + slot].count, 1u);
    } else {
        fail();
    }
}

// phase 1, per slot: the cell's size, and its count reset.
@compute @workgroup_size(256)
fn cell_sizes(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let idx = flat_index(wid, nwg, lid);
    if idx >= d.n || idx + 1u >= arrayLength(&cell_start) || idx >= arrayLength(&table) {
        return;
    }
    cell_start[idx] = atomicLoad(&table[idx].count);
    atomicStore(&table[idx].count, 0u);
}

// phase 2, per vote: its index in its cell's range of by_cell.
@compute @workgroup_size(256)
fn sort_by_cell(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let idx = flat_index(wid, nwg, lid);
    if !is_vote(idx) {
        return;
    }
    let at = vote_at(idx, window_of(idx));
    if !at.ok {
        return;
    }
    let own = lookup(at.toff, at.size, at.key);
    if own >= UNSURE {
        fail();
        return;
    }
    let p = cell_start[own] + atomicAdd(&table[own].count, 1u);
    if p < arrayLength(&by_cell) {
        by_cell[p] = idx;
    }
}

// The neighbour cells' total size around a vote, and whether a lookup gave
// up; each cell's slot into `slots` (NONE when absent). The array is the
// caller's (a pointer, not a returned value: returning an array of 81 made
// llvmpipe's Vulkan driver copy it and run the phases at half speed).
struct Around {
    total: u32,
    unsure: bool,
}

fn around(at: At, slots: ptr<function, array<u32, 81>>) -> Around {
    var a: Around;
    a.total = 0u;
    a.unsure = false;
    for (var t = 0u; t < 81u; t++) {
        (*slots)[t] = NONE;
        if !offset_used(t) {
            continue;
        }
        let slot = lookup(at.toff, at.size, cell_key(neighbour(at.cell, t)));
        if slot == UNSURE {
            a.unsure = true;
        } else if slot != NONE && slot + 1u < arrayLength(&cell_start) {
            (*slots)[t] = slot;
            a.total += cell_start[slot + 1u] - cell_start[slot];
        }
    }
    return a;
}

// phase 3, per vote: CORE | KEEP when it may be core.
@compute @workgroup_size(256)
fn mark_core(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let idx = flat_index(wid, nwg, lid);
    if !is_vote(idx) {
        return;
    }
    let at = vote_at(idx, window_of(idx));
    if !at.ok {
        return;
    }
    var slots: array<u32, 81>;
    let a = around(at, &slots);
    // Not enough votes around to be core: decided without a scan.
    if !a.unsure && a.total < cp.min_pts {
        return;
    }
    var found = 0u;
    var visited = 0u;
    // Undecided (conservatively CORE) beyond the budget. The scan stops
    // early only on success, so the outcome does not depend on the order
    // of the votes inside a cell.
    if !a.unsure && a.total <= cp.budget {
        for (var t = 0u; t < 81u && found < cp.min_pts; t++) {
            let slot = slots[t];
            if slot == NONE {
                continue;
            }
            let b = min(cell_start[slot + 1u], arrayLength(&by_cell));
            for (var p = cell_start[slot]; p < b && found < cp.min_pts; p++) {
                visited++;
                if near(at.me, votes[min(by_cell[p], arrayLength(&votes) - 1u)]) {
                    found++;
                }
            }
        }
    }
    // A scan cut short by the implementation is undecided, not a miss.
    if found >= cp.min_pts || a.unsure || a.total > cp.budget || visited != a.total {
        atomicOr(&flags[idx], CORE | KEEP);
    }
}

// phase 4, per CORE vote: KEEP its neighbours, or KEEP_ALL their cells.
@compute @workgroup_size(256)
fn mark_kept(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let idx = flat_index(wid, nwg, lid);
    // Only CORE votes push (most votes stop here).
    if !is_vote(idx) || (atomicLoad(&flags[idx]) & CORE) == 0u {
        return;
    }
    let at = vote_at(idx, window_of(idx));
    if !at.ok {
        return;
    }
    var slots: array<u32, 81>;
    let a = around(at, &slots);
    if a.unsure {
        // A neighbour cell could not be found: its votes cannot be marked.
        fail();
        return;
    }
    var visited = 0u;
    if a.total <= cp.budget {
        for (var t = 0u; t < 81u; t++) {
            let slot = slots[t];
            if slot == NONE {
                continue;
            }
            let b = min(cell_start[slot + 1u], arrayLength(&by_cell));
            for (var p = cell_start[slot]; p < b; p++) {
                visited++;
                let u = min(by_cell[p], arrayLength(&votes) - 1u);
                if near(at.me, votes[u]) {
                    atomicOr(&flags[u], KEEP);
                }
            }
        }
    }
    if a.total > cp.budget || visited != a.total {
        for (var t = 0u; t < 81u; t++) {
            if slots[t] != NONE {
                atomicOr(&table[slots[t]].count, KEEP_ALL);
            }
        }
    }
}

// phase 5, per vote: flags[v] = 1 when KEEP or in a KEEP_ALL cell, else 0.
@compute @workgroup_size(256)
fn keep_flags(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let idx = flat_index(wid, nwg, lid);
    if !is_vote(idx) {
        return;
    }
    let at = vote_at(idx, window_of(idx));
    if !at.ok {
        return;
    }
    let own = lookup(at.toff, at.size, at.key);
    let all = own < UNSURE && (atomicLoad(&table[own].count) & KEEP_ALL) != 0u;
    let f = atomicLoad(&flags[idx]);
    atomicStore(&flags[idx], select(0u, 1u, (f & KEEP) != 0u || all));
}
