//! Yaw-invariant magnetic features and feature matching (paper, section
//! III-B-1 and IV-B "Parameters").
//!
//! Both frames are gravity frames, so the horizontal norm `|m_xy|` and the
//! vertical component `m_z` of a field vector do not depend on the unknown
//! yaw: they can be compared between the input and the map directly. Map
//! features are indexed in a k-d tree (kiddo) for range search.

use crate::layout::{MapNode, Sample};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Vector3;

/// The yaw-invariant feature `(|m_xy|, m_z)` of a field vector.
pub fn feature(field: &Vector3<f64>) -> [f64; 2] {
    [field.x.hypot(field.y), field.z]
}

/// The heading of the horizontal field as `(cos θ, sin θ)`; `None` when the
/// field is vertical (no heading), which makes the sample unusable for votes.
pub fn heading(field: &Vector3<f64>) -> Option<[f64; 2]> {
    let n = field.x.hypot(field.y);
    (n > 1e-9).then(|| [field.x / n, field.y / n])
}

/// The adaptive matching radius of each measurement of an input trajectory:
/// `δ_i = min(α|m_i − m_{i−1}|, α|m_{i+1} − m_i|, δmax)` (paper, IV-B).
///
/// `m` are the field vectors of the window's measurements in path order.
/// The first and the last measurement have only one neighbour, so only that
/// one difference enters their minimum; a window of a single measurement has
/// no neighbour at all and gets `δmax`. In a uniform field δ tends to zero,
/// which avoids meaningless matches.
pub fn adaptive_radius(m: &[Vector3<f64>], alpha: f64, delta_max: f64) -> Vec<f64> {
    (0..m.len())
        .map(|i| {
            let prev = (i > 0).then(|| alpha * (m[i] - m[i - 1]).norm());
            let next = (i + 1 < m.len()).then(|| alpha * (m[i + 1] - m[i]).norm());
            [prev, next].into_iter().flatten().fold(delta_max, f64::min)
        })
        .collect()
}

/// The exact match predicate `|f_i − f_j| ≤ δ_i`, in f32.
///
/// This expression is the definition of a match: the k-d tree search, the
/// GPU range-match shader (`shaders/range_match.wgsl`) and its CPU mirror all
/// end with it, so all of them produce the same match set.
#[inline]
pub fn is_match(sample: &Sample, node: &MapNode) -> bool {
    let dx = sample.fxy - node.fxy;
    let dy = sample.fz - node.fz;
    dx * dx + dy * dy <= sample.delta * sample.delta
}

/// A k-d tree over the map's features, for range search.
pub struct FeatureIndex {
    tree: ImmutableKdTree<f32, 2>,
    len: usize,
}

impl FeatureIndex {
    /// Builds the index over the nodes' features.
    pub fn build(nodes: &[MapNode]) -> Self {
        let points: Vec<[f32; 2]> = nodes.iter().map(|n| [n.fxy, n.fz]).collect();
        let tree = ImmutableKdTree::new_from_slice(&points)
            .expect("a map has fewer than 2^32 nodes (checked when the map is read)");
        Self {
            tree,
            len: nodes.len(),
        }
    }

    /// Number of indexed features.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the index is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Appends to `out` the indices of all nodes matching `sample`
    /// ([`is_match`]), in increasing index order (the canonical vote order).
    /// `set` is a per-thread buffer, left empty again.
    pub fn matches(
        &self,
        sample: &Sample,
        nodes: &[MapNode],
        set: &mut NodeSet,
        out: &mut Vec<u32>,
    ) {
        // A negative or NaN radius matches nothing.
        if self.len == 0 || sample.delta.is_nan() || sample.delta < 0.0 {
            return;
        }
        // Search slightly wider than δ so that the tree's own rounding can
        // never drop a node; is_match then decides exactly.
        let r = sample.delta * (1.0 + 1e-5) + 1e-6;
        set.fit(self.len);
        self.tree
            .query(&[sample.fxy, sample.fz])
            .within::<SquaredEuclidean<f32>>(r * r)
            .unsorted()
            .visit(|item| {
                if is_match(sample, &nodes[item.item as usize]) {
                    set.insert(item.item);
                }
            });
        set.drain_into(out);
    }
}

/// A set of node indices reused from sample to sample. The tree finds a
/// sample's matches in its own order; collecting them here and reading them
/// back word by word gives them in increasing index order without a sort
/// (which cost as much as the tree search itself).
#[derive(Debug, Default)]
pub struct NodeSet {
    words: Vec<u64>,
    /// Words `lo..hi` may hold members; all others are zero.
    lo: usize,
    hi: usize,
}

impl NodeSet {
    /// Makes room for indices below `len`, and empties a set that a panic
    /// left part-filled.
    fn fit(&mut self, len: usize) {
        if self.lo < self.hi {
            self.words[self.lo..self.hi].fill(0);
            (self.lo, self.hi) = (0, 0);
        }
        let words = len.div_ceil(64);
        if self.words.len() < words {
            self.words.resize(words, 0);
        }
    }

    /// Adds `j` (below the `len` given to [`NodeSet::fit`]).
    #[inline]
    fn insert(&mut self, j: u32) {
        let w = (j >> 6) as usize;
        if self.lo >= self.hi {
            (self.lo, self.hi) = (w, w + 1);
        } else {
            self.lo = self.lo.min(w);
            self.hi = self.hi.max(w + 1);
        }
        self.words[w] |= 1 << (j & 63);
    }

    /// Appends the members to `out` in increasing order and empties the set.
    fn drain_into(&mut self, out: &mut Vec<u32>) {
        for w in self.lo..self.hi {
            let mut bits = std::mem::take(&mut self.words[w]);
            while bits != 0 {
                out.push((w as u32) << 6 | bits.trailing_zeros());
                bits &= bits - 1;
            }
        }
        (self.lo, self.hi) = (0, 0);
    }
}

/// Brute-force range search over all nodes: the oracle for [`FeatureIndex`].
pub fn matches_brute_force(sample: &Sample, nodes: &[MapNode]) -> Vec<u32> {
    (0..nodes.len() as u32)
        .filter(|&j| is_match(sample, &nodes[j as usize]))
        .collect()
}
