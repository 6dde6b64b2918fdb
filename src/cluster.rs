//! Pose clustering: DBSCAN on the votes mapped into R⁵ (paper, section III-C).
//!
//! Votes `(x, y, z, ψ)` live on a space with a periodic, differently scaled
//! yaw; mapping them by `f(x, y, z, ψ) = (x, y, z, r cos ψ, r sin ψ)` gives
//! points of R⁵ where the Euclidean distance approximates the pose distance
//! for neighbourhoods `ε ≪ r` and where periodicity needs no special case.
//!
//! The DBSCAN here has exactly the semantics of the classic sequential
//! algorithm (Ester et al. 1996) run over the votes in index order, which
//! makes the labels a pure function of the vote list:
//! - two points are **neighbours** when [`dist2`] (f32, fixed operation
//!   order) is at most `ε²`;
//! - a point is **core** when at least `min_pts` points (itself included)
//!   are its neighbours;
//! - clusters are the connected components of core points under the
//!   neighbour relation, numbered in increasing order of their smallest
//!   core point index;
//! - a non-core neighbour of a core point is a **border** point and belongs
//!   to the lowest-numbered cluster among its core neighbours (the cluster
//!   whose expansion reaches it first in the sequential algorithm);
//! - every other point is noise.
//!
//! [`dbscan_brute_force`] is an O(n²) implementation of the sequential
//! algorithm itself, kept as the oracle for tests.
//!
//! # How [`dbscan_points`] computes it
//!
//! **The search grid.** Points are sorted (one counting sort) into a
//! uniform grid over (x, y) stored as CSR, row-major, with cells of
//! `ε/4 × ε` (wider when the cell array would exceed about four entries per
//! point). The cells within `reach = (4, 1)` of a point's cell hold all its
//! neighbours, and the cells of one row form one contiguous run of
//! positions, so a point is compared with two runs: the rest of its own row
//! (positions after it, up to `ix + 4`) and the row above (`ix − 4 ..=
//! ix + 4`); the rows below are left to the points there, so each pair is
//! seen once. The narrow cells make the runs hug the neighbourhood (2.25 ε
//! wide for a 2 ε one) without any search along the row. The candidates of
//! a run are tested four at a time with SSE ([`dist2`]'s own operations,
//! lane by lane), and each neighbour pair adds one to both counts and is
//! recorded.
//!
//! **The dense-cell shortcut (grid DBSCAN).** A box whose diagonal is at
//! most ε holds a clique: any two of its points are neighbours. Inside each
//! search cell with at least `min_pts` points, the points are grouped by a
//! fine cell of side ε/√5 (less 2⁻¹⁰) in (y, z, r cos ψ, r sin ψ) — with the
//! ε/4 width of the search cell that is a box of diagonal below 0.93 ε —
//! and a group of at least `min_pts` points that passes the clique test
//! below becomes a **dense cell**: all its points are core and one
//! component, decided without looking at one pair among them. Dense cells
//! leave the search grid, so that no run ever steps through their points;
//! they meet the rest through their bounding boxes:
//! - a point still short of `min_pts` neighbours adds the dense cell's
//!   size when the box's upper bound of dist2 is within ε², nothing when its
//!   lower bound is not, and otherwise counts members one by one until its
//!   count reaches `min_pts` (a count is only needed up to there);
//! - a dense cell and a core point, or two dense cells (swept in order of
//!   the boxes' low x, with a gap test on the boxes), are joined by the
//!   first neighbour pair found, and not searched at all when already in
//!   one component;
//! - a non-core point near a dense cell takes its label if lower.
//!
//! On the vote sets of a window (thousands of votes, about one neighbour
//! each, no dense cells) the time is the sort and the pair search; the
//! shortcut bounds the cost of the many-votes-in-one-place case, where the
//! pairs grow with the square of the votes.
//!
//! **The labels.** Union-find over the recorded pairs of core points and
//! the dense cells gives the components; numbering the components in the
//! order of their smallest original core index gives the cluster ids; each
//! recorded (core, non-core) pair and each dense cell lowers the label of
//! its non-core point to the lowest cluster id among its core neighbours.
//!
//! # Why the labels are exactly those of the sequential algorithm
//!
//! The argument uses two facts about IEEE arithmetic with rounding to
//! nearest: rounding is **monotone** (`a ≤ b ⇒ fl(a) ≤ fl(b)`) and
//! **symmetric** (`fl(−a) = −fl(a)`). So [`dist2`] — a sum of squares of
//! rounded differences, added in a fixed order — is a non-decreasing
//! function of each `|aₖ − bₖ|`, and it is at least its first term
//! `fl(fl(a₀ − b₀)²)`.
//!
//! 1. **Every neighbour is searched.** When `eps2(ε)` is a normal f32 and
//!    all points are finite, two neighbours differ by at most
//!    `ε·(1 + 2⁻²²)` in x and in y (the first term of dist2 is at most
//!    `eps2 ≤ ε²(1 + 2⁻²⁴)(1 + 2⁻⁵³)`, and each rounding loses at most 2⁻²⁴
//!    relative). A cell side is `h = (ε/m)(1 + 10⁻⁵)` with `m = 4` or 1
//!    along x and `m = 1` along y (or a power-of-two multiple of ε, with
//!    `m = 1`), and a cell coordinate is `⌊fl(fl(x − lo)·fl(1/h))⌋`, within
//!    `3·2⁻⁵³` relative of `(x − lo)/h`. Two neighbours' unrounded
//!    coordinates therefore differ by at most
//!    `m(1 + 2⁻²²)/(1 + 10⁻⁵) + 6·2⁻⁵³·T < m` for any cell count `T < 2³²`,
//!    so their cells differ by at most `m` = the reach (the clamp to the
//!    last cell only brings cells closer). Otherwise (a NaN or infinite
//!    coordinate, ε² zero, subnormal or infinite) there is one cell and
//!    every pair is tested: dist2 alone decides, as in the oracle, and a
//!    point that is not its own neighbour (a NaN) counts 0.
//! 2. **Dense cells are cliques.** A group is kept only if
//!    `dist2(lo, hi) ≤ eps2` for the corners of its bounding box. Any two
//!    members differ by at most `hiₖ − loₖ` in every coordinate, so by
//!    monotonicity their dist2 is at most `dist2(lo, hi)`. The test is
//!    exact whatever the rounding of the fine cells' coordinates; their side
//!    only makes it pass (the box's diagonal is below 0.93 ε).
//! 3. **The box bounds are bounds.** For a member p of a box and any q,
//!    `|qₖ − clamp(qₖ)| ≤ |qₖ − pₖ| ≤ max(|qₖ − loₖ|, |qₖ − hiₖ|)` in each
//!    coordinate, and the same holds after rounding (monotone, symmetric),
//!    so `dist2(q, clamp(q)) ≤ dist2(q, p) ≤ sum_sq(max(…))` with the sum
//!    taken in dist2's order; likewise the gap between two boxes, and the
//!    first term alone, bound dist2 from below.
//! 4. **Core points.** A point's count starts at 1 (itself: dist2 = 0), or
//!    0 if dist2 to itself is NaN, gains one per recorded pair — every
//!    neighbour pair among grid points, once, by 1 — and gains from each
//!    dense cell either its exact number of neighbours there or enough to
//!    reach `min_pts`; it never counts a non-neighbour. So it reaches
//!    `min_pts` exactly when the point has `min_pts` neighbours. Dense-cell
//!    points have at least `min_pts` (their cell, by 2).
//! 5. **Components.** Two core points are in one cluster iff a chain of
//!    neighbouring core points joins them. Every neighbour pair of core grid
//!    points is recorded and unioned; a dense cell's points are pairwise
//!    neighbours (2), so one node stands for all of them, and it is unioned
//!    with a core point or another dense cell when some pair between them
//!    is a neighbour pair (searched until one is found, skipped when they
//!    are already connected, which changes nothing). So the union-find
//!    components are the clusters.
//! 6. **Numbering and borders.** Clusters are numbered while visiting the
//!    original indices in order, so by smallest core index. A border point
//!    is never in a dense cell (those are core); it takes the minimum label
//!    over its recorded core neighbours in the grid and over the dense
//!    cells holding one of its neighbours — the lowest-numbered cluster
//!    among its core neighbours, which is the one whose expansion reaches
//!    it first in the sequential algorithm.
//!
//! `tests/properties.rs` checks all of this label for label against
//! [`dbscan_brute_force`] on random vote sets built to hit each case:
//! dense clusters far above `min_pts`, duplicates, points at exactly ε,
//! cell boundaries, `min_pts` 1 and 2, the yaw cut, NaN and degenerate ε.

use crate::layout::Vote;
use crate::prefetch::{AHEAD, prefetch};
use crate::vote::embed;

/// Label of a point that belongs to no cluster.
pub const NOISE: u32 = u32::MAX;

/// The outcome of DBSCAN on a point set.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Clustering {
    /// Cluster id of each point (`0..n_clusters`), or [`NOISE`].
    pub labels: Vec<u32>,
    /// Whether each point is a core point.
    pub core: Vec<bool>,
    /// Number of clusters.
    pub n_clusters: usize,
}

impl Clustering {
    /// Number of members (core and border) of each cluster.
    pub fn sizes(&self) -> Vec<usize> {
        let mut sizes = vec![0; self.n_clusters];
        for &l in &self.labels {
            if l != NOISE {
                sizes[l as usize] += 1;
            }
        }
        sizes
    }
}

/// DBSCAN parameters in R⁵.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DbscanParams {
    /// Neighbourhood radius ε (inclusive).
    pub eps: f64,
    /// Minimum neighbourhood size of a core point, itself included.
    pub min_pts: usize,
    /// r, metres per radian of yaw, used by the embedding.
    pub yaw_scale: f64,
}

/// The squared distance that defines neighbours, in f32 with a fixed
/// operation order so that every implementation agrees to the bit.
#[inline]
pub fn dist2(a: &[f32; 5], b: &[f32; 5]) -> f32 {
    sum_sq(&[
        a[0] - b[0],
        a[1] - b[1],
        a[2] - b[2],
        a[3] - b[3],
        a[4] - b[4],
    ])
}

/// The sum of squares of [`dist2`], in its order.
#[inline]
fn sum_sq(d: &[f32; 5]) -> f32 {
    ((d[0] * d[0] + d[1] * d[1]) + d[2] * d[2]) + (d[3] * d[3] + d[4] * d[4])
}

/// `ε²` as the neighbour test uses it.
#[inline]
pub fn eps2(eps: f64) -> f32 {
    (eps * eps) as f32
}

/// Embeds votes into R⁵ (see [`embed`]).
pub fn embed_all(votes: &[Vote], yaw_scale: f64) -> Vec<[f32; 5]> {
    votes.iter().map(|v| embed(v, yaw_scale as f32)).collect()
}

/// DBSCAN on votes (see the module documentation for the exact semantics).
pub fn dbscan(votes: &[Vote], params: &DbscanParams) -> Clustering {
    let mut d = Dbscan::default();
    d.votes(votes, params);
    d.out
}

/// DBSCAN on points of R⁵ (see the module documentation for the method
/// and why its labels are those of the sequential algorithm).
pub fn dbscan_points(points: &[[f32; 5]], eps: f64, min_pts: usize) -> Clustering {
    let mut d = Dbscan::default();
    d.points(points, eps, min_pts);
    d.out
}

/// DBSCAN with its working memory kept from call to call: a thread that
/// clusters window after window through one `Dbscan` allocates nothing once
/// the buffers have grown to its largest window. [`dbscan`] and
/// [`dbscan_points`] are the same computation with fresh buffers.
#[derive(Debug, Default)]
pub struct Dbscan {
    grid: Grid,
    count: Vec<u32>,
    pairs: Vec<(u32, u32)>,
    core: Vec<bool>,
    parent: Vec<u32>,
    node_label: Vec<u32>,
    lab: Vec<u32>,
    out: Clustering,
}

impl Dbscan {
    /// DBSCAN on votes, embedded into R⁵ with the parameters' yaw scale.
    pub fn votes(&mut self, votes: &[Vote], params: &DbscanParams) -> &Clustering {
        let source = Embedding {
            votes,
            yaw_scale: params.yaw_scale as f32,
        };
        self.run(source, params.eps, params.min_pts)
    }

    /// DBSCAN on points of R⁵.
    pub fn points(&mut self, points: &[[f32; 5]], eps: f64, min_pts: usize) -> &Clustering {
        self.run(points, eps, min_pts)
    }

    fn run(&mut self, points: impl Points, eps: f64, min_pts: usize) -> &Clustering {
        let mp = u32::try_from(min_pts).unwrap_or(u32::MAX);
        self.grid.fill(points, eps, mp);
        let grid = &self.grid;
        let ns = grid.len();
        let nd = grid.dense.len();

        // 1. Core points. The points of dense cells are core; the others
        //    count their neighbours, exactly until the count reaches
        //    `min_pts`.
        let count = &mut self.count;
        count.clear();
        if grid.regular {
            count.resize(ns, 1);
        } else {
            count.extend((0..ns).map(|k| {
                let p = grid.point(k);
                (dist2(&p, &p) <= grid.eps2) as u32
            }));
        }
        let pairs = &mut self.pairs;
        grid.pairs(count, pairs);
        grid.count_dense(mp, count);
        let core = &mut self.core;
        core.clear();
        core.extend(count.iter().map(|&c| c >= mp));

        // 2. Components of core points and dense cells (union-find; node
        //    ns + u is dense cell u).
        let parent = &mut self.parent;
        parent.clear();
        parent.extend(0..(ns + nd) as u32);
        for &(a, b) in pairs.iter() {
            if core[a as usize] && core[b as usize] {
                union(parent, a, b);
            }
        }
        grid.join_dense(core, parent);

        // 3. Number clusters by their smallest core index.
        let (node_label, lab) = (&mut self.node_label, &mut self.lab);
        node_label.clear();
        node_label.resize(ns + nd, NOISE);
        lab.clear();
        lab.resize(ns + nd, NOISE);
        let mut n_clusters = 0u32;
        for &v in &grid.node_of {
            let v = v as usize;
            if v < ns && !core[v] || lab[v] != NOISE {
                continue;
            }
            let root = find(parent, v as u32) as usize;
            if node_label[root] == NOISE {
                node_label[root] = n_clusters;
                n_clusters += 1;
            }
            lab[v] = node_label[root];
        }

        // 4. Border points join the lowest-numbered cluster among their
        //    core neighbours.
        for &(a, b) in pairs.iter() {
            let (a, b) = (a as usize, b as usize);
            if core[a] && !core[b] {
                lab[b] = lab[b].min(lab[a]);
            } else if core[b] && !core[a] {
                lab[a] = lab[a].min(lab[b]);
            }
        }
        grid.dense_borders(core, lab);

        let out = &mut self.out;
        let n = grid.node_of.len();
        out.labels.clear();
        out.labels.resize(n, NOISE);
        out.core.clear();
        out.core.resize(n, true);
        for ((&v, l), c) in grid.node_of.iter().zip(&mut out.labels).zip(&mut out.core) {
            let v = v as usize;
            *l = lab[v];
            if v < ns {
                *c = core[v];
            }
        }
        out.n_clusters = n_clusters as usize;
        &self.out
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        // Keep the smaller index as root; any rule works, this one is cheap.
        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
        parent[hi as usize] = lo;
    }
}

/// The points DBSCAN clusters, read by index: points of R⁵, or votes
/// embedded as they are read ([`embed`]; at 10⁶ map nodes a window's
/// embedded votes would be another 9 MB to write and read back).
trait Points: Copy {
    /// Number of points.
    fn len(self) -> usize;
    /// Point `i`.
    fn at(self, i: usize) -> [f32; 5];
    /// Asks for point `i` to be brought into the cache.
    fn prefetch(self, i: usize);
}

impl Points for &[[f32; 5]] {
    #[inline]
    fn len(self) -> usize {
        <[[f32; 5]]>::len(self)
    }

    #[inline]
    fn at(self, i: usize) -> [f32; 5] {
        self[i]
    }

    #[inline]
    fn prefetch(self, i: usize) {
        prefetch(&self[i]);
    }
}

/// Votes seen as their images in R⁵.
#[derive(Clone, Copy)]
struct Embedding<'a> {
    votes: &'a [Vote],
    yaw_scale: f32,
}

impl Points for Embedding<'_> {
    #[inline]
    fn len(self) -> usize {
        self.votes.len()
    }

    #[inline]
    fn at(self, i: usize) -> [f32; 5] {
        embed(&self.votes[i], self.yaw_scale)
    }

    #[inline]
    fn prefetch(self, i: usize) {
        prefetch(&self.votes[i]);
    }
}

/// Points tested at once by [`near_lanes`].
const LANES: usize = 4;

/// Bit l set when `dist2(p, q_l) <= e2` for the [`LANES`] points `q_l`
/// given by coordinate: exactly [`dist2`]'s f32 operations in its order,
/// one vector instruction each (IEEE single precision with the default
/// rounding, like the scalar code; no fused multiply-add).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn near_lanes(p: &[f32; 5], q: [&[f32; LANES]; 5], e2: f32) -> u32 {
    use std::arch::x86_64::{
        __m128, _mm_add_ps, _mm_cmple_ps, _mm_movemask_ps, _mm_mul_ps, _mm_set1_ps, _mm_sub_ps,
    };
    #[allow(unused_unsafe)]
    // SAFETY: SSE and SSE2 are part of the x86_64 baseline, so these
    // intrinsics exist on every x86_64 target; none takes a pointer.
    unsafe {
        let sq = |d: usize| {
            let v = _mm_sub_ps(_mm_set1_ps(p[d]), bytemuck::cast::<_, __m128>(*q[d]));
            _mm_mul_ps(v, v)
        };
        let d2 = _mm_add_ps(
            _mm_add_ps(_mm_add_ps(sq(0), sq(1)), sq(2)),
            _mm_add_ps(sq(3), sq(4)),
        );
        _mm_movemask_ps(_mm_cmple_ps(d2, _mm_set1_ps(e2))) as u32
    }
}

/// [`near_lanes`] in portable code for other targets.
#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn near_lanes(p: &[f32; 5], q: [&[f32; LANES]; 5], e2: f32) -> u32 {
    let mut mask = 0;
    for l in 0..LANES {
        let d = std::array::from_fn(|k| p[k] - q[k][l]);
        mask |= ((sum_sq(&d) <= e2) as u32) << l;
    }
    mask
}

/// A cell of the fine grid (see the module documentation) holding at least
/// `min_pts` points and checked to be a clique: its points are all core and
/// one component, and they are kept out of the search grid.
#[derive(Debug)]
struct DenseCell {
    /// Its points are `dense_pts[start..end]`.
    start: u32,
    end: u32,
    /// The search cell they lie in.
    cell: u32,
    /// Corners of the bounding box of its points.
    lo: [f32; 5],
    hi: [f32; 5],
}

/// The points outside dense cells in a uniform grid over (x, y) stored as
/// CSR, cells narrow along x so that the cells searched around a point
/// hug its ε-neighbourhood, and the dense cells apart. See the module
/// documentation.
#[derive(Debug, Default)]
struct Grid {
    eps2: f32,
    /// Whether ε² is a normal f32 and every point finite. Otherwise the
    /// grid is one cell, searched whole: dist2 alone decides.
    regular: bool,
    /// Cells searched on each side along x and along y.
    reach: [usize; 2],
    nx: usize,
    ny: usize,
    /// `start[c]..start[c + 1]` are the positions of cell `c = iy·nx + ix`.
    start: Vec<u32>,
    /// Original index of each position.
    order: Vec<u32>,
    /// Coordinates in position order, one array per dimension, each
    /// followed by [`LANES`] zeros so that a chunk may start anywhere.
    cols: [Vec<f32>; 5],
    dense: Vec<DenseCell>,
    /// Points of the dense cells, cell after cell.
    dense_pts: Vec<[f32; 5]>,
    /// Union-find node of each original index: its position, or
    /// `len() + u` for a point of dense cell u.
    node_of: Vec<u32>,
    /// Cell (`iy·nx + ix`) of each position.
    cell_at: Vec<u32>,
    /// Working memory of [`Grid::fill`]: each point's cell, the original
    /// indices of the dense cells' points, and [`find_dense`]'s buffers.
    cell_of: Vec<u32>,
    dense_idx: Vec<u32>,
    keys: Vec<(u64, u32)>,
    ids: Vec<u32>,
}

impl Grid {
    /// A grid of `points` in fresh buffers.
    #[cfg(test)]
    fn build(points: &[[f32; 5]], eps: f64, min_pts: u32) -> Grid {
        let mut grid = Grid::default();
        grid.fill(points, eps, min_pts);
        grid
    }

    /// Sorts `points` into the grid, reusing its buffers.
    // Not inlined, so that profiles show the build and the pair search
    // apart.
    #[inline(never)]
    fn fill(&mut self, points: impl Points, eps: f64, min_pts: u32) {
        let n = points.len();
        let e2 = eps2(eps);
        // The cell argument needs a normal ε² and finite points.
        let mut finite = true;
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for i in 0..n {
            let p = points.at(i);
            finite &= p.iter().fold(true, |ok, v| ok & v.is_finite());
            for d in 0..2 {
                if p[d] < lo[d] {
                    lo[d] = p[d];
                }
                if p[d] > hi[d] {
                    hi[d] = p[d];
                }
            }
        }
        let regular = e2.is_normal() && finite && n > 0;
        let (lo, hi) = if regular {
            ([lo[0] as f64, lo[1] as f64], [hi[0] as f64, hi[1] as f64])
        } else {
            ([0.0; 2], [0.0; 2])
        };
        // Cells of ε/4 × ε while the cell array stays within a few entries
        // per point (building it costs time in proportion to its size),
        // else wider along x up to ε, then both sides doubled.
        let cells_for =
            |h: [f64; 2]| ((hi[0] - lo[0]) / h[0] + 1.0) * ((hi[1] - lo[1]) / h[1] + 1.0);
        // (Also below 2³¹ cells, so that a cell number fits a u32.)
        let budget = (4.0 * n as f64 + 4096.0).min(2f64.powi(31));
        let mut h = [0.25 * eps, eps];
        while regular && cells_for(h) > budget {
            if h[0] < h[1] {
                h[0] *= 2.0;
            } else {
                h = [2.0 * h[0], 2.0 * h[1]];
            }
        }
        let h = h.map(|h| h * (1.0 + 1e-5));
        let (reach, inv, nx, ny) = if regular {
            let inv = h.map(|h| 1.0 / h);
            let nx = ((hi[0] - lo[0]) * inv[0]).floor() as usize + 1;
            let ny = ((hi[1] - lo[1]) * inv[1]).floor() as usize + 1;
            (h.map(|h| (eps / h).ceil() as usize), inv, nx, ny)
        } else {
            ([0, 0], [0.0; 2], 1, 1)
        };
        (self.eps2, self.regular, self.reach, self.nx, self.ny) = (e2, regular, reach, nx, ny);
        // Non-negative (lo is the minimum) and below the count but for
        // rounding, hence the clamp.
        let cell_of = &mut self.cell_of;
        cell_of.clear();
        cell_of.extend((0..n).map(|i| {
            let p = points.at(i);
            let ix = (((p[0] as f64 - lo[0]) * inv[0]) as i64).min(nx as i64 - 1);
            let iy = (((p[1] as f64 - lo[1]) * inv[1]) as i64).min(ny as i64 - 1);
            (iy as usize * nx + ix as usize) as u32
        }));
        let cells = nx * ny;
        let start = &mut self.start;
        start.clear();
        start.resize(cells + 1, 0);
        // The votes of a window's samples each sweep the whole map, so the
        // cells of consecutive votes are scattered: ask for them ahead.
        for (i, &c) in cell_of.iter().enumerate() {
            if let Some(&ahead) = cell_of.get(i + AHEAD) {
                prefetch(&start[ahead as usize]);
            }
            start[c as usize + 1] += 1;
        }
        for c in 0..cells {
            start[c + 1] += start[c];
        }
        // Counting sort: stable, so points keep index order within a cell.
        // `start[c]` serves as the fill cursor of cell c and ends up at the
        // start of cell c + 1; shifting it back restores the starts. Each
        // position's cell is written beside its index, so that nothing
        // below reads the cells back in the points' (scattered) order.
        let (order, cell_at) = (&mut self.order, &mut self.cell_at);
        order.clear();
        order.resize(n, 0);
        cell_at.clear();
        cell_at.resize(n, 0);
        for (i, &c) in cell_of.iter().enumerate() {
            if let Some(&ahead) = cell_of.get(i + AHEAD) {
                prefetch(&start[ahead as usize]);
            }
            let slot = &mut start[c as usize];
            order[*slot as usize] = i as u32;
            cell_at[*slot as usize] = c;
            *slot += 1;
        }
        start.copy_within(0..cells, 1);
        start[0] = 0;

        // Dense cells: only where a search cell holds at least `min_pts`
        // points, grouped by the fine cell of (y, z, c, s) inside it.
        let (dense, dense_pts, dense_idx) =
            (&mut self.dense, &mut self.dense_pts, &mut self.dense_idx);
        dense.clear();
        dense_pts.clear();
        dense_idx.clear();
        if regular && min_pts >= 2 {
            let inv_side = 1.0 / (eps / 5f64.sqrt() * (1.0 - 1.0 / 1024.0));
            let mut a = 0;
            while a < n {
                let c = cell_at[a] as usize;
                let b = start[c + 1] as usize;
                if (b - a) as u64 >= min_pts as u64 {
                    find_dense(
                        points,
                        &order[a..b],
                        inv_side,
                        min_pts,
                        e2,
                        (&mut self.keys, &mut self.ids),
                        |members, lo, hi| {
                            let first = dense_pts.len() as u32;
                            for &i in members {
                                dense_pts.push(points.at(i as usize));
                                dense_idx.push(i);
                            }
                            dense.push(DenseCell {
                                start: first,
                                end: dense_pts.len() as u32,
                                cell: c as u32,
                                lo,
                                hi,
                            });
                        },
                    );
                }
                a = b;
            }
        }
        let node_of = &mut self.node_of;
        node_of.clear();
        node_of.resize(n, 0);
        if !dense.is_empty() {
            // Take the points of dense cells out of the grid.
            for &i in dense_idx.iter() {
                node_of[i as usize] = 1;
            }
            let mut removed = 0;
            for c in 0..cells {
                let (a, b) = (start[c] as usize, start[c + 1] as usize);
                start[c] -= removed;
                removed += order[a..b]
                    .iter()
                    .filter(|&&i| node_of[i as usize] == 1)
                    .count() as u32;
            }
            start[cells] -= removed;
            let mut kept = 0;
            for k in 0..n {
                if node_of[order[k] as usize] == 0 {
                    (order[kept], cell_at[kept]) = (order[k], cell_at[k]);
                    kept += 1;
                }
            }
            order.truncate(kept);
            cell_at.truncate(kept);
        }
        let ns = order.len();
        for (k, &i) in order.iter().enumerate() {
            node_of[i as usize] = k as u32;
        }
        for (u, d) in dense.iter().enumerate() {
            for &i in &dense_idx[d.start as usize..d.end as usize] {
                node_of[i as usize] = (ns + u) as u32;
            }
        }
        gather_cols(points, order, &mut self.cols);
    }

    /// Number of points in the grid.
    #[inline]
    fn len(&self) -> usize {
        self.order.len()
    }

    /// The point at position k.
    #[inline]
    fn point(&self, k: usize) -> [f32; 5] {
        std::array::from_fn(|d| self.cols[d][k])
    }

    /// The run of positions of row y in cells `ix - reach ..= ix + reach`.
    #[inline]
    fn row_run(&self, y: usize, ix: usize) -> (usize, usize) {
        let row = y * self.nx;
        let x0 = ix.saturating_sub(self.reach[0]);
        let x1 = (ix + self.reach[0]).min(self.nx - 1);
        (
            self.start[row + x0] as usize,
            self.start[row + x1 + 1] as usize,
        )
    }

    /// Writes into `pairs` every neighbour pair of the grid once, as positions, with each
    /// pair added to both counts.
    ///
    /// For the point at position k the search covers its own row from
    /// position k + 1 on and the `reach` rows above it: with the rows below
    /// left to the points there, each pair is seen exactly once. Candidates
    /// are tested [`LANES`] at a time with [`near_lanes`] (positions past a
    /// run's end are masked off; the padding after the last point makes
    /// every chunk whole).
    #[inline(never)]
    fn pairs<'a>(&'a self, count: &mut [u32], pairs: &mut Vec<(u32, u32)>) {
        let ns = self.len();
        let len = ns + LANES;
        let [x, y, z, c, s] = &self.cols;
        let (x, y, z, c, s) = (&x[..len], &y[..len], &z[..len], &c[..len], &s[..len]);
        let e2 = self.eps2;
        // Filled as a local vector (its length stays in a register across
        // the loop, which it does not behind the reference) and handed back.
        let mut found = std::mem::take(pairs);
        found.clear();
        // About one pair per point: room for that up front.
        found.reserve(ns);
        let mut runs = [(0, 0); 8];
        for iy in 0..self.ny {
            let (row_a, row_b) = (
                self.start[iy * self.nx] as usize,
                self.start[(iy + 1) * self.nx] as usize,
            );
            let mut cur = usize::MAX;
            let mut nr = 0;
            for k in row_a..row_b {
                let ix = self.cell_at[k] as usize - iy * self.nx;
                if ix != cur {
                    // The rows of a new cell: its own from the next
                    // position on, then those above.
                    cur = ix;
                    nr = 1;
                    runs[0].1 = self.row_run(iy, ix).1;
                    for y in iy + 1..=(iy + self.reach[1]).min(self.ny - 1) {
                        runs[nr] = self.row_run(y, ix);
                        nr += 1;
                    }
                }
                runs[0].0 = k + 1;
                let p = [x[k], y[k], z[k], c[k], s[k]];
                let mut ck = 0;
                for &(mut m, e) in &runs[..nr] {
                    while m < e {
                        let lanes = |col: &'a [f32]| -> &'a [f32; LANES] {
                            col[m..m + LANES].try_into().unwrap()
                        };
                        let mut mask =
                            near_lanes(&p, [lanes(x), lanes(y), lanes(z), lanes(c), lanes(s)], e2);
                        // Lanes past the run's end are masked off.
                        mask &= (1 << (e - m).min(LANES)) - 1;
                        while mask != 0 {
                            let hit = m + mask.trailing_zeros() as usize;
                            count[hit] += 1;
                            ck += 1;
                            found.push((k as u32, hit as u32));
                            mask &= mask - 1;
                        }
                        m += LANES;
                    }
                }
                count[k] += ck;
            }
        }
        *pairs = found;
    }

    /// How many points of dense cell `d` are neighbours of `q`, counted up
    /// to `need` at least: all when the box's upper bound is within ε,
    /// none when its lower bound is not.
    fn dense_hits(&self, d: &DenseCell, q: &[f32; 5], need: u32) -> u32 {
        let (near, far) = box_bounds(d, q);
        if far <= self.eps2 {
            return d.end - d.start;
        }
        if near > self.eps2 {
            return 0;
        }
        let mut hits = 0;
        for p in &self.dense_pts[d.start as usize..d.end as usize] {
            if dist2(p, q) <= self.eps2 {
                hits += 1;
                if hits >= need {
                    break;
                }
            }
        }
        hits
    }

    /// Adds to `count` the neighbours in dense cells, for the points whose
    /// count has not reached `min_pts` yet (a count is exact until then).
    fn count_dense(&self, min_pts: u32, count: &mut [u32]) {
        for d in &self.dense {
            // Every point of the dense cell lies in its search cell, so the
            // rows around that cell hold all their neighbours.
            let (ix, iy) = (d.cell as usize % self.nx, d.cell as usize / self.nx);
            for y in iy.saturating_sub(self.reach[1])..=(iy + self.reach[1]).min(self.ny - 1) {
                let (a, b) = self.row_run(y, ix);
                for (m, c) in count.iter_mut().enumerate().take(b).skip(a) {
                    if *c < min_pts {
                        *c += self.dense_hits(d, &self.point(m), min_pts - *c);
                    }
                }
            }
        }
    }

    /// Unions each dense cell with the core points and dense cells it
    /// touches: one neighbour pair is enough, and nodes already in one
    /// component are not tested.
    fn join_dense(&self, core: &[bool], parent: &mut [u32]) {
        let ns = self.len();
        for (u, d) in self.dense.iter().enumerate() {
            let v = (ns + u) as u32;
            let (ix, iy) = (d.cell as usize % self.nx, d.cell as usize / self.nx);
            for y in iy.saturating_sub(self.reach[1])..=(iy + self.reach[1]).min(self.ny - 1) {
                let (a, b) = self.row_run(y, ix);
                for (m, &is_core) in core.iter().enumerate().take(b).skip(a) {
                    if is_core
                        && find(parent, v) != find(parent, m as u32)
                        && self.dense_hits(d, &self.point(m), 1) > 0
                    {
                        union(parent, v, m as u32);
                    }
                }
            }
        }
        // Dense cells with dense cells: sorted by the low x of their boxes,
        // each meets the ones after it while those can still be near (the
        // first term of dist2 alone already exceeds ε² past that).
        let mut by_x: Vec<usize> = (0..self.dense.len()).collect();
        by_x.sort_unstable_by(|&a, &b| self.dense[a].lo[0].total_cmp(&self.dense[b].lo[0]));
        for (k, &u) in by_x.iter().enumerate() {
            let du = &self.dense[u];
            for &w in &by_x[k + 1..] {
                let dw = &self.dense[w];
                let gap_x = dw.lo[0] - du.hi[0];
                if gap_x > 0.0 && gap_x * gap_x > self.eps2 {
                    break;
                }
                let (vu, vw) = ((ns + u) as u32, (ns + w) as u32);
                if find(parent, vu) == find(parent, vw) {
                    continue;
                }
                // The boxes' gap is a lower bound of every pair's dist2.
                let gap: [f32; 5] = std::array::from_fn(|k| {
                    (dw.lo[k] - du.hi[k]).max(du.lo[k] - dw.hi[k]).max(0.0)
                });
                if sum_sq(&gap) > self.eps2 {
                    continue;
                }
                let pts = &self.dense_pts[dw.start as usize..dw.end as usize];
                if pts.iter().any(|q| self.dense_hits(du, q, 1) > 0) {
                    union(parent, vu, vw);
                }
            }
        }
    }

    /// Gives each non-core point near a dense cell the cell's label if it
    /// is lower than the one it has.
    fn dense_borders(&self, core: &[bool], lab: &mut [u32]) {
        let ns = self.len();
        for (u, d) in self.dense.iter().enumerate() {
            let l = lab[ns + u];
            let (ix, iy) = (d.cell as usize % self.nx, d.cell as usize / self.nx);
            for y in iy.saturating_sub(self.reach[1])..=(iy + self.reach[1]).min(self.ny - 1) {
                let (a, b) = self.row_run(y, ix);
                for m in a..b {
                    if !core[m] && lab[m] > l && self.dense_hits(d, &self.point(m), 1) > 0 {
                        lab[m] = l;
                    }
                }
            }
        }
    }
}

/// Calls `found(members, lo, hi)` for each group of `min_pts` or more of
/// the points `members` (one search cell) that share their cell of side
/// ε/√5 (less a margin) in (y, z, c, s) and pass the clique test; `lo`,
/// `hi` are the corners of their bounding box.
fn find_dense(
    points: impl Points,
    members: &[u32],
    inv_side: f64,
    min_pts: u32,
    e2: f32,
    (scratch, ids): (&mut Vec<(u64, u32)>, &mut Vec<u32>),
    mut found: impl FnMut(&[u32], [f32; 5], [f32; 5]),
) {
    scratch.clear();
    scratch.extend(members.iter().map(|&i| {
        let p = points.at(i as usize);
        let key = (1..5).fold(0u64, |key, d| {
            let f = (p[d] as f64 * inv_side).floor() as i64;
            key | ((f as u64 & 0xffff) << (16 * (d - 1)))
        });
        (key, i)
    }));
    scratch.sort_unstable();
    let mut r = 0;
    while r < scratch.len() {
        let mut e = r + 1;
        while e < scratch.len() && scratch[e].0 == scratch[r].0 {
            e += 1;
        }
        if (e - r) as u64 >= min_pts as u64 {
            ids.clear();
            ids.extend(scratch[r..e].iter().map(|&(_, i)| i));
            let (mut lo, mut hi) = (points.at(ids[0] as usize), points.at(ids[0] as usize));
            for &i in ids.iter() {
                let p = points.at(i as usize);
                for d in 0..5 {
                    lo[d] = lo[d].min(p[d]);
                    hi[d] = hi[d].max(p[d]);
                }
            }
            // The clique test: see the module documentation.
            if dist2(&lo, &hi) <= e2 {
                found(ids, lo, hi);
            }
        }
        r = e;
    }
}

/// Writes into `cols` the coordinates of `points` in `order`, one array
/// per dimension, with [`LANES`] zeros of padding.
fn gather_cols(points: impl Points, order: &[u32], cols: &mut [Vec<f32>; 5]) {
    for col in cols.iter_mut() {
        col.clear();
        col.resize(order.len() + LANES, 0.0);
    }
    let [x, y, z, c, s] = cols;
    let rows = x
        .iter_mut()
        .zip(y.iter_mut())
        .zip(z.iter_mut())
        .zip(c.iter_mut())
        .zip(s.iter_mut());
    for (k, (&i, ((((x, y), z), c), s))) in order.iter().zip(rows).enumerate() {
        if let Some(&ahead) = order.get(k + AHEAD) {
            points.prefetch(ahead as usize);
        }
        let p = points.at(i as usize);
        (*x, *y, *z, *c, *s) = (p[0], p[1], p[2], p[3], p[4]);
    }
}

/// Lower and upper bounds of [`dist2`] from `q` to the points of dense
/// cell `d`: dist2 to `q` clamped into the box, and the same sum of squares
/// over the larger of `|q − lo|` and `|q − hi|` in each coordinate.
#[inline]
fn box_bounds(d: &DenseCell, q: &[f32; 5]) -> (f32, f32) {
    let mut near = [0.0; 5];
    let mut far = [0.0; 5];
    for k in 0..5 {
        near[k] = q[k].max(d.lo[k]).min(d.hi[k]);
        far[k] = (q[k] - d.lo[k]).abs().max((q[k] - d.hi[k]).abs());
    }
    (dist2(q, &near), sum_sq(&far))
}

/// The classic sequential DBSCAN with O(n²) neighbour search: the oracle.
pub fn dbscan_brute_force(points: &[[f32; 5]], eps: f64, min_pts: usize) -> Clustering {
    let n = points.len();
    let e2 = eps2(eps);
    let neighbours: Vec<Vec<usize>> = (0..n)
        .map(|i| {
            (0..n)
                .filter(|&j| dist2(&points[i], &points[j]) <= e2)
                .collect()
        })
        .collect();
    let core: Vec<bool> = neighbours.iter().map(|nb| nb.len() >= min_pts).collect();
    let mut labels = vec![NOISE; n];
    let mut visited = vec![false; n];
    let mut n_clusters = 0u32;
    for i in 0..n {
        if visited[i] || !core[i] {
            continue;
        }
        // Expand a new cluster from the first unvisited core point.
        let id = n_clusters;
        n_clusters += 1;
        let mut queue = std::collections::VecDeque::from([i]);
        visited[i] = true;
        labels[i] = id;
        while let Some(p) = queue.pop_front() {
            if !core[p] {
                continue;
            }
            for &q in &neighbours[p] {
                if labels[q] == NOISE {
                    labels[q] = id;
                }
                if !visited[q] && core[q] {
                    visited[q] = true;
                    queue.push_back(q);
                }
            }
        }
    }
    Clustering {
        labels,
        core,
        n_clusters: n_clusters as usize,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vote at a place and yaw, embedded with r = 5.
    fn vote(x: f32, y: f32, yaw: f32) -> [f32; 5] {
        [x, y, 0.0, 5.0 * yaw.cos(), 5.0 * yaw.sin()]
    }

    /// A tight cluster becomes a dense cell: its points leave the search
    /// grid, no pair among them is enumerated, and the labels stay the
    /// oracle's.
    #[test]
    fn tight_cluster_is_a_dense_cell() {
        let mut pts: Vec<[f32; 5]> = (0..200)
            .map(|i| vote(3.0 + 0.001 * (i % 10) as f32, 1.0, 0.5))
            .collect();
        pts.extend((0..30).map(|i| vote(3.3 + 0.02 * i as f32, 1.1, 0.52)));
        let grid = Grid::build(&pts, 0.5, 8);
        assert!(!grid.dense.is_empty());
        let in_dense: usize = grid.dense.iter().map(|d| (d.end - d.start) as usize).sum();
        assert!(in_dense >= 150, "{in_dense} points in dense cells");
        assert_eq!(grid.len() + in_dense, pts.len());
        let mut count = vec![1; grid.len()];
        let mut pairs = Vec::new();
        grid.pairs(&mut count, &mut pairs);
        assert!(pairs.len() < 30 * 30);
        assert_eq!(
            dbscan_points(&pts, 0.5, 8),
            dbscan_brute_force(&pts, 0.5, 8)
        );
    }

    /// Spread points make no dense cell, and a set the cell argument does
    /// not cover is one cell.
    #[test]
    fn sparse_and_degenerate_sets_have_no_dense_cell() {
        let pts: Vec<[f32; 5]> = (0..100).map(|i| vote(0.3 * i as f32, 0.0, 0.0)).collect();
        assert!(Grid::build(&pts, 0.5, 8).dense.is_empty());
        let mut bad = pts.clone();
        bad.push([f32::NAN; 5]);
        let grid = Grid::build(&bad, 0.5, 8);
        assert!(!grid.regular && grid.dense.is_empty() && grid.start.len() == 2);
    }

    /// The box bounds bracket dist2 to every member.
    #[test]
    fn box_bounds_bracket_dist2() {
        let members = [
            vote(0.0, 0.0, 0.0),
            vote(0.1, 0.05, 0.02),
            vote(0.03, 0.12, -0.01),
        ];
        let (mut lo, mut hi) = (members[0], members[0]);
        for p in &members {
            for d in 0..5 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let cell = DenseCell {
            start: 0,
            end: 3,
            cell: 0,
            lo,
            hi,
        };
        for q in [
            vote(0.5, 0.1, 0.1),
            vote(0.05, 0.05, 0.0),
            vote(-0.3, 0.4, -0.2),
        ] {
            let (near, far) = box_bounds(&cell, &q);
            for p in &members {
                assert!(near <= dist2(p, &q) && dist2(p, &q) <= far);
            }
        }
    }
}
