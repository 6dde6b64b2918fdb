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

use crate::layout::Vote;
use crate::vote::embed;

/// Label of a point that belongs to no cluster.
pub const NOISE: u32 = u32::MAX;

/// The outcome of DBSCAN on a point set.
#[derive(Debug, Clone, PartialEq, Eq)]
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
    let d = [
        a[0] - b[0],
        a[1] - b[1],
        a[2] - b[2],
        a[3] - b[3],
        a[4] - b[4],
    ];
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
    dbscan_points(
        &embed_all(votes, params.yaw_scale),
        params.eps,
        params.min_pts,
    )
}

/// DBSCAN on points of R⁵.
///
/// Neighbour pairs are enumerated once each through [`CellIndex`], a fine
/// uniform grid over (x, y) whose rows are contiguous runs of memory; the
/// counts, the components of core points and the border links all come from
/// that one list of pairs.
pub fn dbscan_points(points: &[[f32; 5]], eps: f64, min_pts: usize) -> Clustering {
    let n = points.len();
    let index = CellIndex::build(points, eps);
    let pairs = index.pairs();

    // 1. Core points: the point itself plus its neighbours.
    let mut count = vec![1u32; n];
    for &(a, b) in &pairs {
        count[a as usize] += 1;
        count[b as usize] += 1;
    }
    let core: Vec<bool> = count.iter().map(|&c| c as usize >= min_pts).collect();

    // 2. Components of core points (union-find).
    let mut parent: Vec<u32> = (0..n as u32).collect();
    for &(a, b) in &pairs {
        if core[a as usize] && core[b as usize] {
            union(&mut parent, a, b);
        }
    }

    // 3. Number clusters by their smallest core index.
    let mut labels = vec![NOISE; n];
    let mut root_label = vec![NOISE; n];
    let mut n_clusters = 0u32;
    for i in 0..n {
        if core[i] {
            let root = find(&mut parent, i as u32) as usize;
            if root_label[root] == NOISE {
                root_label[root] = n_clusters;
                n_clusters += 1;
            }
            labels[i] = root_label[root];
        }
    }
    // 4. Border points join their lowest-numbered neighbouring cluster.
    for &(a, b) in &pairs {
        let (a, b) = (a as usize, b as usize);
        if core[a] && !core[b] {
            labels[b] = labels[b].min(labels[a]);
        } else if core[b] && !core[a] {
            labels[a] = labels[a].min(labels[b]);
        }
    }
    Clustering {
        labels,
        core,
        n_clusters: n_clusters as usize,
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

/// A uniform grid over (x, y) stored as CSR, coordinates in cell order,
/// one array per dimension (structure of arrays).
///
/// Cells have side `h = ε/2` when the points are dense enough for the cell
/// array to stay within about 2 entries per point, else ε or a power-of-two
/// multiple of it: building the cell array costs time in proportion to its
/// size, so it must not dwarf the points. A neighbour q of p has `|Δx|, |Δy| ≤ ε`, so it lies
/// within `m = ⌈ε/h⌉` cells of p's cell in each direction; cells are
/// row-major, so each row to search is one contiguous run of memory. The
/// cell side carries a relative slack of 10⁻⁵ so that rounding can never
/// hide a neighbour; [`dist2`] then decides.
struct CellIndex {
    eps2: f32,
    /// Cells searched on each side.
    reach: usize,
    nx: usize,
    ny: usize,
    /// `start[c]..start[c + 1]` are the points of cell `c = iy·nx + ix`.
    start: Vec<u32>,
    /// Cell of each point, in sorted order.
    cell: Vec<u32>,
    /// Original index of each point, in sorted order.
    order: Vec<u32>,
    /// Coordinates in sorted order, one array per dimension.
    cols: [Vec<f32>; 5],
}

impl CellIndex {
    fn build(points: &[[f32; 5]], eps: f64) -> CellIndex {
        let n = points.len();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in points {
            for d in 0..2 {
                lo[d] = lo[d].min(p[d] as f64);
                hi[d] = hi[d].max(p[d] as f64);
            }
        }
        if n == 0 {
            lo = [0.0; 2];
            hi = [0.0; 2];
        }
        // ε/2 while the cell array stays within a few entries per point,
        // else the smallest power-of-two multiple of ε that does.
        let cells_for = |h: f64| ((hi[0] - lo[0]) / h + 1.0) * ((hi[1] - lo[1]) / h + 1.0);
        let budget = 2.0 * n as f64 + 1024.0;
        let mut h = 0.5 * eps;
        if cells_for(h) > budget {
            h = eps;
            while cells_for(h) > budget {
                h *= 2.0;
            }
        }
        let h = h * (1.0 + 1e-5);
        let reach = (eps / h).ceil() as usize;
        let inv = 1.0 / h;
        let nx = ((hi[0] - lo[0]) * inv).floor() as usize + 1;
        let ny = ((hi[1] - lo[1]) * inv).floor() as usize + 1;
        let cell_of = |p: &[f32; 5]| {
            let ix = (((p[0] as f64 - lo[0]) * inv) as usize).min(nx - 1);
            let iy = (((p[1] as f64 - lo[1]) * inv) as usize).min(ny - 1);
            (iy * nx + ix) as u32
        };
        let keys: Vec<u32> = points.iter().map(cell_of).collect();
        let cells = nx * ny;
        let mut start = vec![0u32; cells + 1];
        for &k in &keys {
            start[k as usize + 1] += 1;
        }
        for c in 0..cells {
            start[c + 1] += start[c];
        }
        // Counting sort: stable, so points keep index order within a cell.
        // `start[c]` serves as the fill cursor of cell c and ends up at the
        // start of cell c + 1; shifting it back restores the starts.
        let mut order = vec![0u32; n];
        for (i, &k) in keys.iter().enumerate() {
            let slot = &mut start[k as usize];
            order[*slot as usize] = i as u32;
            *slot += 1;
        }
        start.copy_within(0..cells, 1);
        start[0] = 0;
        let mut cols: [Vec<f32>; 5] = std::array::from_fn(|_| Vec::with_capacity(n));
        let mut cell = Vec::with_capacity(n);
        for &i in &order {
            let p = &points[i as usize];
            for d in 0..5 {
                cols[d].push(p[d]);
            }
            cell.push(keys[i as usize]);
        }
        CellIndex {
            eps2: eps2(eps),
            reach,
            nx,
            ny,
            start,
            cell,
            order,
            cols,
        }
    }

    /// Every neighbour pair once, as original indices `(a, b)`.
    ///
    /// For the point at sorted position k the search covers its own row from
    /// position k + 1 on and the `reach` rows above it in full: with the
    /// rows below left to the points there, each pair is seen exactly once.
    fn pairs(&self) -> Vec<(u32, u32)> {
        let [xs, ys, zs, cs, ss] = &self.cols;
        let mut pairs = Vec::with_capacity(2 * self.order.len());
        for k in 0..self.order.len() {
            let c = self.cell[k] as usize;
            let (ix, iy) = (c % self.nx, c / self.nx);
            let x0 = ix.saturating_sub(self.reach);
            let x1 = (ix + self.reach).min(self.nx - 1);
            let p = [xs[k], ys[k], zs[k], cs[k], ss[k]];
            let pi = self.order[k];
            for y in iy..=(iy + self.reach).min(self.ny - 1) {
                let row = y * self.nx;
                let mut a = self.start[row + x0] as usize;
                let e = self.start[row + x1 + 1] as usize;
                if y == iy {
                    a = a.max(k + 1);
                }
                if a >= e {
                    continue;
                }
                // Equal-length slices let the compiler drop bounds checks.
                let x = &xs[a..e];
                let len = x.len();
                let (y, z, c, s) = (
                    &ys[a..e][..len],
                    &zs[a..e][..len],
                    &cs[a..e][..len],
                    &ss[a..e][..len],
                );
                let ids = &self.order[a..e][..len];
                for m in 0..len {
                    let q = [x[m], y[m], z[m], c[m], s[m]];
                    if dist2(&p, &q) <= self.eps2 {
                        let qi = ids[m];
                        pairs.push((pi.min(qi), pi.max(qi)));
                    }
                }
            }
        }
        pairs
    }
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
