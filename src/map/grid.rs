//! A uniform grid over the map nodes for nearest-node queries near the
//! lattice, the hot path of every map lookup of the particle filter (one per
//! particle and step) and of the refinement.
//!
//! With cells of side `cell`, every node closer than `cell` to a point lies in
//! the 3 × 3 × 3 block of cells around the point's cell. Inside a lattice map
//! of step λ = `cell` the nearest node is always that close, so one block scan
//! (about 27 nodes) answers the query exactly; a point whose block holds no
//! node that close (outside or at the edge of the map) gets `None`, and the
//! caller falls back to its k-d tree.

use nalgebra::Vector3;

/// Grids larger than this many cells per node are not built (a sparse map
/// over a huge box): the k-d tree alone serves them.
const MAX_CELLS_PER_NODE: usize = 64;

/// Node indices bucketed by cell, in compressed rows, with the node
/// positions copied in the same order so that a scan reads memory in
/// sequence. Cells are numbered x-major, then y, then z: the three cells of
/// a block column (same x and y) are contiguous, so a block is 9 runs.
pub(crate) struct NodeGrid {
    origin: Vector3<f64>,
    /// The nodes' bounding box, upper corner.
    upper: Vector3<f64>,
    cell: f64,
    dims: [usize; 3],
    /// `starts[c]..starts[c + 1]` indexes `nodes` and `points` for cell `c`.
    starts: Vec<u32>,
    nodes: Vec<u32>,
    points: Vec<[f64; 3]>,
}

impl NodeGrid {
    /// Buckets `positions` into cells of side `cell`; `None` for an empty
    /// map, a non-positive cell, or a grid too sparse to pay off.
    pub(crate) fn new(positions: &[Vector3<f64>], cell: f64) -> Option<NodeGrid> {
        let first = *positions.first()?;
        if !(cell.is_finite() && cell > 0.0) || positions.len() >= u32::MAX as usize {
            return None;
        }
        let (lo, hi) = positions
            .iter()
            .fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
        let mut dims = [0usize; 3];
        let mut total = 1usize;
        for a in 0..3 {
            let n = ((hi[a] - lo[a]) / cell).floor();
            if !n.is_finite() || n > 1e7 {
                return None;
            }
            dims[a] = n as usize + 1;
            total = total.checked_mul(dims[a])?;
        }
        if total > MAX_CELLS_PER_NODE.saturating_mul(positions.len()) {
            return None;
        }
        let mut grid = NodeGrid {
            origin: lo,
            upper: hi,
            cell,
            dims,
            starts: vec![0; total + 1],
            nodes: vec![0; positions.len()],
            points: vec![[0.0; 3]; positions.len()],
        };
        let cells: Vec<usize> = positions
            .iter()
            .map(|p| {
                let c = grid.coords(p);
                // Nodes are inside the box; clamping only absorbs rounding.
                let c = [0, 1, 2].map(|a| c[a].clamp(0, dims[a] as i64 - 1) as usize);
                (c[0] * dims[1] + c[1]) * dims[2] + c[2]
            })
            .collect();
        for &c in &cells {
            grid.starts[c + 1] += 1;
        }
        for c in 0..total {
            grid.starts[c + 1] += grid.starts[c];
        }
        let mut fill = grid.starts.clone();
        // Nodes in index order within each cell, so that ties between
        // equidistant nodes can go to the lowest index.
        for (i, &c) in cells.iter().enumerate() {
            let slot = fill[c] as usize;
            grid.nodes[slot] = i as u32;
            let p = positions[i];
            grid.points[slot] = [p.x, p.y, p.z];
            fill[c] += 1;
        }
        Some(grid)
    }

    /// The integer cell coordinates of `p` (possibly outside the grid).
    fn coords(&self, p: &Vector3<f64>) -> [i64; 3] {
        let d = (p - self.origin) / self.cell;
        // `as` saturates NaN to 0 and huge values to the i64 range; both end
        // up outside the grid or as a harmless scan.
        [d.x.floor() as i64, d.y.floor() as i64, d.z.floor() as i64]
    }

    /// Whether `p` is farther than `distance` from the nodes' bounding box,
    /// hence from every node.
    pub(crate) fn beyond(&self, p: &Vector3<f64>, distance: f64) -> bool {
        let below = (self.origin - p).sup(&Vector3::zeros());
        let above = (p - self.upper).sup(&Vector3::zeros());
        (below + above).norm_squared() > distance * distance
    }

    /// The index of the node nearest to `p` (the lowest index among equally
    /// near ones) when a node lies closer than one cell side, where the
    /// answer is exact; `None` otherwise.
    pub(crate) fn nearest(&self, p: &Vector3<f64>) -> Option<usize> {
        let d = (p - self.origin) / self.cell;
        let c = [d.x.floor(), d.y.floor(), d.z.floor()];
        // First the 2 × 2 × 2 block on p's side of each axis: it holds every
        // node within `reach` of p (p's distance to the block's nearest face),
        // at least half a cell, and usually the nearest node.
        let mut near = [(0i64, 0i64); 3];
        let mut reach = f64::INFINITY;
        for a in 0..3 {
            let f = d[a] - c[a];
            let ci = c[a] as i64;
            near[a] = if f < 0.5 { (ci - 1, ci) } else { (ci, ci + 1) };
            reach = reach.min(f.max(1.0 - f));
        }
        if let Some(best) = self.scan_block(p, near) {
            if best.0 < (reach * self.cell).powi(2) {
                return Some(best.1);
            }
        }
        let ci = c.map(|v| v as i64);
        let best = self.scan_block(p, [0, 1, 2].map(|a| (ci[a] - 1, ci[a] + 1)))?;
        // Strictly inside one cell side, with a margin for rounding: only
        // then can no node outside the 3 × 3 × 3 block be closer.
        let reach = self.cell * (1.0 - 1e-9);
        (best.0 < reach * reach).then_some(best.1)
    }

    /// The nearest node to `p`'s cell block `[lo, hi]` per axis (cell
    /// coordinates, clipped to the grid): `(squared distance, index)`, or
    /// `None` when the block holds no node.
    fn scan_block(&self, p: &Vector3<f64>, block: [(i64, i64); 3]) -> Option<(f64, usize)> {
        let mut r = [(0usize, 0usize); 3];
        for a in 0..3 {
            let lo = block[a].0.max(0);
            let hi = block[a].1.min(self.dims[a] as i64 - 1);
            if lo > hi {
                return None;
            }
            r[a] = (lo as usize, hi as usize);
        }
        let mut best = (f64::INFINITY, usize::MAX);
        for x in r[0].0..=r[0].1 {
            for y in r[1].0..=r[1].1 {
                let column = (x * self.dims[1] + y) * self.dims[2];
                let a = self.starts[column + r[2].0] as usize;
                let b = self.starts[column + r[2].1 + 1] as usize;
                for (q, &i) in self.points[a..b].iter().zip(&self.nodes[a..b]) {
                    let (dx, dy, dz) = (q[0] - p.x, q[1] - p.y, q[2] - p.z);
                    let d2 = dx * dx + dy * dy + dz * dz;
                    let i = i as usize;
                    if d2 < best.0 || (d2 == best.0 && i < best.1) {
                        best = (d2, i);
                    }
                }
            }
        }
        (best.1 != usize::MAX).then_some(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::bco_lattice;
    use kiddo::{ImmutableKdTree, SquaredEuclidean};

    #[test]
    fn grid_nearest_matches_brute_force() {
        let lambda = 0.5;
        let nodes = bco_lattice(Vector3::zeros(), Vector3::new(6.0, 4.0, 1.0), lambda);
        let grid = NodeGrid::new(&nodes, lambda).unwrap();
        let pts: Vec<[f64; 3]> = nodes.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = ImmutableKdTree::<f64, 3>::new_from_slice(&pts).unwrap();
        let (mut hits, mut misses) = (0, 0);
        for i in 0..5000 {
            let f = i as f64;
            let p = Vector3::new(
                -1.0 + (f * 0.618_034) % 8.0,
                -1.0 + (f * 0.414_214) % 6.0,
                -0.7 + (f * 0.732_051) % 2.4,
            );
            let truth = tree
                .query(&[p.x, p.y, p.z])
                .nearest_one::<SquaredEuclidean<f64>>()
                .execute();
            if grid.beyond(&p, 0.75) {
                assert!(truth.distance > 0.75f64.powi(2), "{p:?}");
            }
            match grid.nearest(&p) {
                Some(j) => {
                    hits += 1;
                    // The same distance (ties may pick another node).
                    let d2 = (nodes[j] - p).norm_squared();
                    assert!((d2 - truth.distance).abs() < 1e-12, "{p:?}");
                }
                // Declined only when no node is within one cell side.
                None => {
                    misses += 1;
                    assert!(truth.distance >= (lambda * (1.0 - 1e-9)).powi(2), "{p:?}");
                }
            }
        }
        assert!(hits > 2000 && misses > 100, "{hits} hits, {misses} misses");
        // Every point inside the lattice's box is answered by the grid.
        let inside = Vector3::new(3.1, 2.2, 0.6);
        assert!(grid.nearest(&inside).is_some());
        // Far outside the box: beyond, and the grid declines.
        let far = Vector3::new(9.0, 2.0, 0.5);
        assert!(grid.beyond(&far, 2.0) && !grid.beyond(&far, 3.5) && !grid.beyond(&inside, 0.1));
        assert!(grid.nearest(&far).is_none());
        assert!(NodeGrid::new(&[], lambda).is_none());
        assert!(NodeGrid::new(&nodes, 0.0).is_none());
    }
}
