//! A global arrangement of many maps from their pairwise alignments.
//!
//! The pairwise alignments that found an overlap are the edges of a graph
//! over the maps, weighted by their confidence. The arrangement is the
//! **maximum-confidence spanning forest** of that graph (Kruskal: edges by
//! decreasing confidence, ties by map indices, so the result is a pure
//! function of the edges): every map's pose in the reference map's frame is
//! the composition of the alignments along its path in the tree. The tree
//! uses each map's strongest chain of evidence and no edge twice, so one
//! weak or wrong alignment cannot pull the others; the overlapping pairs
//! left out of the tree close loops, and their disagreement with the tree
//! is reported ([`LoopCheck`]) as the arrangement's consistency check,
//! rather than averaged in as a pose graph would. Maps with no path to the
//! reference are disconnected: no pose.

use crate::error::{Error, Result};
use crate::transform::{GravityTransform, angle_diff};
use nalgebra::Vector3;

/// One pairwise alignment that found an overlap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// Index of map A.
    pub a: usize,
    /// Index of map B.
    pub b: usize,
    /// The alignment, `p_A = a_from_b · p_B`.
    pub a_from_b: GravityTransform,
    /// Its confidence (the weight in the spanning tree).
    pub confidence: f64,
    /// Where to measure loop errors, in B's frame (B's centroid).
    pub pivot_b: Vector3<f64>,
}

/// How well an overlapping pair outside the tree agrees with the tree.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LoopCheck {
    /// Index of map A.
    pub a: usize,
    /// Index of map B.
    pub b: usize,
    /// Distance between the measured and the tree's `a_from_b` applied to
    /// B's centroid (m).
    pub translation_error: f64,
    /// Yaw difference between the two (rad).
    pub yaw_error: f64,
}

/// The global arrangement.
#[derive(Debug, Clone, PartialEq)]
pub struct Arrangement {
    /// The map whose frame the poses are in.
    pub reference: usize,
    /// `reference_from_map` for every map; `None` when disconnected.
    pub poses: Vec<Option<GravityTransform>>,
    /// Indices (into the edges given) of the tree edges, in the order
    /// Kruskal took them.
    pub tree: Vec<usize>,
    /// The connected component of each map, named by its smallest map index.
    pub component: Vec<usize>,
    /// Overlapping pairs outside the tree within the reference's component.
    pub loops: Vec<LoopCheck>,
}

impl Arrangement {
    /// Maps with no path to the reference.
    pub fn disconnected(&self) -> Vec<usize> {
        (0..self.poses.len())
            .filter(|&i| self.poses[i].is_none())
            .collect()
    }
}

fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

/// The arrangement of `n` maps from `edges` in the frame of map `reference`.
pub fn arrange(n: usize, edges: &[Edge], reference: usize) -> Result<Arrangement> {
    if reference >= n {
        return Err(Error::param(
            "reference",
            format!("map {reference} does not exist ({n} maps)"),
        ));
    }
    if let Some(e) = edges.iter().find(|e| e.a >= n || e.b >= n || e.a == e.b) {
        return Err(Error::Internal(format!(
            "edge {}–{} does not join two of the {n} maps",
            e.a, e.b
        )));
    }
    let mut order: Vec<usize> = (0..edges.len()).collect();
    order.sort_by(|&i, &j| {
        let (ei, ej) = (&edges[i], &edges[j]);
        ej.confidence
            .total_cmp(&ei.confidence)
            .then((ei.a, ei.b).cmp(&(ej.a, ej.b)))
            .then(i.cmp(&j))
    });
    let mut parent: Vec<usize> = (0..n).collect();
    let mut tree = Vec::new();
    for &e in &order {
        let (ra, rb) = (find(&mut parent, edges[e].a), find(&mut parent, edges[e].b));
        if ra != rb {
            parent[ra.max(rb)] = ra.min(rb);
            tree.push(e);
        }
    }
    let component: Vec<usize> = (0..n).map(|i| find(&mut parent, i)).collect();

    // Walk the tree from the reference, neighbours in edge order.
    let mut poses: Vec<Option<GravityTransform>> = vec![None; n];
    poses[reference] = Some(GravityTransform::identity());
    let mut queue = std::collections::VecDeque::from([reference]);
    while let Some(m) = queue.pop_front() {
        let Some(pose_m) = poses[m] else { continue };
        for &e in &tree {
            let edge = &edges[e];
            let (other, m_from_other) = if edge.a == m {
                (edge.b, edge.a_from_b)
            } else if edge.b == m {
                (edge.a, edge.a_from_b.inverse())
            } else {
                continue;
            };
            if poses[other].is_none() {
                poses[other] = Some(pose_m.compose(&m_from_other));
                queue.push_back(other);
            }
        }
    }
    let loops = (0..edges.len())
        .filter(|e| !tree.contains(e))
        .filter_map(|e| {
            let edge = &edges[e];
            let (pa, pb) = (poses[edge.a]?, poses[edge.b]?);
            let predicted = pa.inverse().compose(&pb);
            Some(LoopCheck {
                a: edge.a,
                b: edge.b,
                translation_error: (predicted.apply(edge.pivot_b)
                    - edge.a_from_b.apply(edge.pivot_b))
                .norm(),
                yaw_error: angle_diff(predicted.yaw, edge.a_from_b.yaw).abs(),
            })
        })
        .collect();
    Ok(Arrangement {
        reference,
        poses,
        tree,
        component,
        loops,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn edge(a: usize, b: usize, t: GravityTransform, confidence: f64) -> Edge {
        Edge {
            a,
            b,
            a_from_b: t,
            confidence,
            pivot_b: Vector3::zeros(),
        }
    }

    #[test]
    fn tree_takes_the_strongest_edges_and_composes_along_it() {
        let w_from = [
            GravityTransform::new(0.0, 0.0, 0.0, 0.0),
            GravityTransform::new(10.0, -3.0, 0.5, 1.0),
            GravityTransform::new(-4.0, 7.0, -0.2, -2.5),
            GravityTransform::new(1.0, 1.0, 0.0, 3.0),
        ];
        let rel = |a: usize, b: usize| w_from[a].inverse().compose(&w_from[b]);
        // A wrong 0–2 edge with low confidence must lose to the chain.
        let mut wrong = rel(0, 2);
        wrong.x += 5.0;
        let edges = [
            edge(0, 1, rel(0, 1), 0.9),
            edge(1, 2, rel(1, 2), 0.8),
            edge(0, 2, wrong, 0.3),
        ];
        let arr = arrange(4, &edges, 0).unwrap();
        assert_eq!(arr.tree, vec![0, 1]);
        assert_eq!(arr.disconnected(), vec![3]);
        assert_eq!(arr.component, vec![0, 0, 0, 3]);
        for m in 0..3 {
            let p = arr.poses[m].unwrap();
            let truth = rel(0, m);
            assert!((p.translation() - truth.translation()).norm() < 1e-9);
            assert!(angle_diff(p.yaw, truth.yaw).abs() < 1e-12);
        }
        assert_eq!(arr.loops.len(), 1);
        assert!((arr.loops[0].translation_error - 5.0).abs() < 1e-9);
        // Another reference: poses in its frame.
        let arr = arrange(4, &edges, 2).unwrap();
        let p = arr.poses[0].unwrap();
        assert!((p.translation() - rel(2, 0).translation()).norm() < 1e-9);
        assert!(arrange(4, &edges, 4).is_err());
    }
}
