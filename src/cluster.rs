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
//! - a point is **core** when at least `min_pts` points (itself included)
//!   lie within distance `ε` (inclusive);
//! - clusters are the connected components of core points under the
//!   ε-neighbour relation, numbered in increasing order of their smallest
//!   core point index;
//! - a non-core point within ε of a core point is a **border** point and
//!   belongs to the lowest-numbered cluster among its core neighbours (the
//!   cluster whose expansion reaches it first in the sequential algorithm);
//! - every other point is noise.
//!
//! [`dbscan_brute_force`] is an O(n²) implementation of the sequential
//! algorithm itself, kept as the oracle for tests.

use crate::layout::Vote;
use crate::vote::embed;
use rustc_hash::FxHashMap;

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

#[inline]
fn dist2(a: &[f64; 5], b: &[f64; 5]) -> f64 {
    let mut d = 0.0;
    for k in 0..5 {
        let e = a[k] - b[k];
        d += e * e;
    }
    d
}

/// Embeds votes into R⁵ (see [`embed`]).
pub fn embed_all(votes: &[Vote], yaw_scale: f64) -> Vec<[f64; 5]> {
    votes.iter().map(|v| embed(v, yaw_scale)).collect()
}

/// DBSCAN on votes (see the module documentation for the exact semantics).
pub fn dbscan(votes: &[Vote], params: &DbscanParams) -> Clustering {
    dbscan_points(&embed_all(votes, params.yaw_scale), params.eps, params.min_pts)
}

/// DBSCAN on points of R⁵, with neighbour queries through a uniform grid of
/// ε-sized cells over the first two coordinates (x, y): the ε-ball of a point
/// lies in the 3×3 cells around its own, and the full 5-D distance decides.
pub fn dbscan_points(points: &[[f64; 5]], eps: f64, min_pts: usize) -> Clustering {
    let n = points.len();
    let eps2 = eps * eps;
    let grid = Grid::build(points, eps);

    // 1. Core points. Counting can stop at min_pts.
    let mut core = vec![false; n];
    for (i, p) in points.iter().enumerate() {
        let mut count = 0;
        grid.for_each_candidate(p, |j| {
            if count < min_pts && dist2(p, &points[j]) <= eps2 {
                count += 1;
            }
            count < min_pts
        });
        core[i] = count >= min_pts;
    }

    // 2. Connected components of core points (union-find) and the core
    //    neighbours of border candidates.
    let mut parent: Vec<u32> = (0..n as u32).collect();
    let mut border_links: Vec<(u32, u32)> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        if !core[i] {
            continue;
        }
        grid.for_each_candidate(p, |j| {
            if j != i && dist2(p, &points[j]) <= eps2 {
                if core[j] {
                    if j > i {
                        union(&mut parent, i as u32, j as u32);
                    }
                } else {
                    border_links.push((j as u32, i as u32));
                }
            }
            true
        });
    }

    // 3. Number clusters by their smallest core index.
    let mut labels = vec![NOISE; n];
    let mut root_label: FxHashMap<u32, u32> = FxHashMap::default();
    let mut n_clusters = 0u32;
    for i in 0..n {
        if core[i] {
            let root = find(&mut parent, i as u32);
            let label = *root_label.entry(root).or_insert_with(|| {
                n_clusters += 1;
                n_clusters - 1
            });
            labels[i] = label;
        }
    }
    // 4. Border points join their lowest-numbered neighbouring cluster.
    for (border, core_point) in border_links {
        let l = labels[core_point as usize];
        let b = &mut labels[border as usize];
        *b = (*b).min(l);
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

/// Points bucketed into ε-sized cells over (x, y), stored as CSR: a dense
/// cell array when the points' bounding box is small, a hash map otherwise.
struct Grid {
    inv_cell: f64,
    origin: [f64; 2],
    cells: Cells,
    /// Point indices sorted by cell.
    sorted: Vec<u32>,
}

enum Cells {
    /// `start[c]..start[c + 1]` in `sorted` for cell `c = ix * ny + iy`.
    Dense { nx: i64, ny: i64, start: Vec<u32> },
    /// Cell key to its range in `sorted`.
    Sparse(FxHashMap<(i64, i64), (u32, u32)>),
}

impl Grid {
    fn build(points: &[[f64; 5]], eps: f64) -> Grid {
        // A cell slightly larger than ε keeps every ε-neighbour inside the
        // 3×3 block despite rounding in the cell computation.
        let inv_cell = 1.0 / (eps * (1.0 + 1e-9));
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in points {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if points.is_empty() {
            lo = [0.0; 2];
            hi = [0.0; 2];
        }
        let cell_of = |p: &[f64; 5]| {
            (
                ((p[0] - lo[0]) * inv_cell).floor() as i64,
                ((p[1] - lo[1]) * inv_cell).floor() as i64,
            )
        };
        let nx = ((hi[0] - lo[0]) * inv_cell).floor() as i64 + 1;
        let ny = ((hi[1] - lo[1]) * inv_cell).floor() as i64 + 1;
        let n = points.len();
        let dense_limit = 8 * n as i64 + 4096;
        if nx.saturating_mul(ny) <= dense_limit {
            let cells = (nx * ny) as usize;
            let mut start = vec![0u32; cells + 1];
            let keys: Vec<usize> = points
                .iter()
                .map(|p| {
                    let (ix, iy) = cell_of(p);
                    (ix * ny + iy) as usize
                })
                .collect();
            for &k in &keys {
                start[k + 1] += 1;
            }
            for c in 0..cells {
                start[c + 1] += start[c];
            }
            let mut fill = start.clone();
            let mut sorted = vec![0u32; n];
            for (i, &k) in keys.iter().enumerate() {
                sorted[fill[k] as usize] = i as u32;
                fill[k] += 1;
            }
            Grid {
                inv_cell,
                origin: lo,
                cells: Cells::Dense { nx, ny, start },
                sorted,
            }
        } else {
            let mut keyed: Vec<((i64, i64), u32)> = points
                .iter()
                .enumerate()
                .map(|(i, p)| (cell_of(p), i as u32))
                .collect();
            keyed.sort_unstable();
            let mut map = FxHashMap::default();
            let mut a = 0;
            while a < keyed.len() {
                let mut b = a;
                while b < keyed.len() && keyed[b].0 == keyed[a].0 {
                    b += 1;
                }
                map.insert(keyed[a].0, (a as u32, b as u32));
                a = b;
            }
            Grid {
                inv_cell,
                origin: lo,
                cells: Cells::Sparse(map),
                sorted: keyed.into_iter().map(|(_, i)| i).collect(),
            }
        }
    }

    /// Calls `visit(j)` for every point in the 3×3 cells around `p`; stops
    /// early when `visit` returns false.
    #[inline]
    fn for_each_candidate(&self, p: &[f64; 5], mut visit: impl FnMut(usize) -> bool) {
        let ix = ((p[0] - self.origin[0]) * self.inv_cell).floor() as i64;
        let iy = ((p[1] - self.origin[1]) * self.inv_cell).floor() as i64;
        for x in ix - 1..=ix + 1 {
            for y in iy - 1..=iy + 1 {
                let range = match &self.cells {
                    Cells::Dense { nx, ny, start } => {
                        if x < 0 || y < 0 || x >= *nx || y >= *ny {
                            continue;
                        }
                        let c = (x * ny + y) as usize;
                        start[c]..start[c + 1]
                    }
                    Cells::Sparse(map) => match map.get(&(x, y)) {
                        Some(&(a, b)) => a..b,
                        None => continue,
                    },
                };
                for &j in &self.sorted[range.start as usize..range.end as usize] {
                    if !visit(j as usize) {
                        return;
                    }
                }
            }
        }
    }
}

/// The classic sequential DBSCAN with O(n²) neighbour search: the oracle.
pub fn dbscan_brute_force(points: &[[f64; 5]], eps: f64, min_pts: usize) -> Clustering {
    let n = points.len();
    let eps2 = eps * eps;
    let neighbours: Vec<Vec<usize>> = (0..n)
        .map(|i| (0..n).filter(|&j| dist2(&points[i], &points[j]) <= eps2).collect())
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
