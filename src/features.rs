//! Yaw-invariant magnetic features and feature matching (paper, section
//! III-B-1 and IV-B "Parameters").
//!
//! Both frames are gravity frames, so the horizontal norm `|m_xy|` and the
//! vertical component `m_z` of a field vector do not depend on the unknown
//! yaw: they can be compared between the input and the map directly. Map
//! features are sorted into columns for range search ([`FeatureIndex`]).

use crate::layout::{MapNode, Sample};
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
/// This expression is the definition of a match: the feature index, the
/// GPU range-match shader (`shaders/range_match.wgsl`) and its CPU mirror all
/// end with it, so all of them produce the same match set.
#[inline]
pub fn is_match(sample: &Sample, node: &MapNode) -> bool {
    within(sample, node.fxy, node.fz)
}

/// [`is_match`] on a node's two features.
#[inline]
fn within(sample: &Sample, fxy: f32, fz: f32) -> bool {
    let dx = sample.fxy - fxy;
    let dy = sample.fz - fz;
    dx * dx + dy * dy <= sample.delta * sample.delta
}

/// The map's features sorted for range search: columns of `|m_xy|`, each
/// sorted by `m_z`.
///
/// A k-d tree finds a sample's matches in its own order, leaf by leaf, and
/// each candidate must then be read back from the node list to be tested:
/// at 10⁶ nodes (about 19 000 matches per sample) those reads miss the
/// cache and cost more than the search. Here each candidate's features and
/// index lie side by side, and a sample reads contiguous runs: in every
/// column whose `|m_xy|` range meets `[f_xy − r, f_xy + r]`, the entries
/// whose `m_z` is within the chord of the radius-`r` disc over that column.
///
/// **Exactness.** The bounds only choose which entries [`is_match`] tests,
/// and they come from the entries' own values: each column keeps the least
/// and the largest `|m_xy|` of its entries, so `dmin`, the distance from
/// the sample's `f_xy` to that range, is at most every entry's `|X|`, the
/// exact difference in `|m_xy|`. A node that passes `is_match` (a few f32
/// roundings of relative error at most `u = 2⁻²⁴`, squares that underflow
/// by less than 10⁻⁴⁴) has exact differences with
/// `X² + Y² < δ²(1 + 5·10⁻⁷) + 10⁻⁴⁴`, while the search radius is
/// `r = δ(1 + 10⁻⁵) + 10⁻⁶`; so `Y²` stays below `r² − dmin²` by at least
/// `1.9·10⁻⁵ δ² + 10⁻¹²`, more than the f64 evaluation of the chord
/// half-height `h = √(r² − dmin²)` (relative error near 10⁻¹⁶) can lose.
/// And the rounding of `f_z ± h` or `f_xy ± r` never shuts out an entry
/// within the exact bounds: entries are f32 values, exact in f64, and
/// rounding is monotone. So every match is tested and the result is the
/// brute force's.
///
/// Nodes with a non-finite feature are kept aside and tested against every
/// sample, and a sample whose arithmetic is not finite (an infinite
/// feature, or `δ²` overflowing f32) is tested against every node.
pub struct FeatureIndex {
    /// Entries sorted by column, then `m_z`.
    entries: Vec<Entry>,
    /// Column k holds `entries[start[k]..start[k + 1]]`.
    start: Vec<u32>,
    /// Least and largest `|m_xy|` of each column's entries; both are
    /// non-decreasing from column to column.
    span: Vec<[f32; 2]>,
    /// Nodes with a non-finite feature.
    odd: Vec<u32>,
    len: usize,
}

/// A node's features and index, as the search reads them.
#[derive(Debug, Clone, Copy)]
struct Entry {
    fz: f32,
    fxy: f32,
    node: u32,
}

impl FeatureIndex {
    /// Builds the index over the nodes' features.
    pub fn build(nodes: &[MapNode]) -> Self {
        let finite = |n: &MapNode| n.fxy.is_finite() && n.fz.is_finite();
        let odd: Vec<u32> = (0..nodes.len() as u32)
            .filter(|&j| !finite(&nodes[j as usize]))
            .collect();
        let entries = || {
            nodes
                .iter()
                .zip(0u32..)
                .filter(|(n, _)| finite(n))
                .map(|(n, node)| Entry {
                    fz: n.fz,
                    fxy: n.fxy,
                    node,
                })
        };
        // About √n columns of equal |m_xy| width, so that a column holds
        // about √n entries and a sample reads few runs, each long.
        let (lo, hi) = entries().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), e| {
            (lo.min(e.fxy as f64), hi.max(e.fxy as f64))
        });
        let columns = ((nodes.len() - odd.len()) as f64).sqrt().ceil().max(1.0) as u32;
        let width = (hi - lo) / columns as f64;
        // Monotone in |m_xy| (rounding is monotone), so the columns' ranges
        // do not overlap and come in order.
        let column = |e: &Entry| {
            if width > 0.0 {
                (((e.fxy as f64 - lo) / width) as u32).min(columns - 1)
            } else {
                0
            }
        };
        let mut keyed: Vec<(u32, Entry)> = entries().map(|e| (column(&e), e)).collect();
        keyed.sort_unstable_by(|(ka, a), (kb, b)| {
            ka.cmp(kb)
                .then(a.fz.total_cmp(&b.fz))
                .then(a.node.cmp(&b.node))
        });
        let (mut start, mut span) = (vec![0u32], Vec::new());
        let mut a = 0;
        while a < keyed.len() {
            let k = keyed[a].0;
            let b = a + keyed[a..].partition_point(|&(c, _)| c == k);
            span.push(
                keyed[a..b]
                    .iter()
                    .fold([f32::INFINITY, f32::NEG_INFINITY], |s, (_, e)| {
                        [s[0].min(e.fxy), s[1].max(e.fxy)]
                    }),
            );
            start.push(b as u32);
            a = b;
        }
        let entries = keyed.into_iter().map(|(_, e)| e).collect();
        Self {
            entries,
            start,
            span,
            odd,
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
        // Wider than δ, so that no rounding can leave a match out (see the
        // type's documentation); is_match then decides exactly.
        let r = sample.delta as f64 * (1.0 + 1e-5) + 1e-6;
        let (fxy, fz) = (sample.fxy as f64, sample.fz as f64);
        let bounded = fxy.is_finite() && fz.is_finite() && r.is_finite();
        if !bounded || (sample.delta * sample.delta).is_infinite() {
            // Infinite arithmetic (δ² overflowing, an infinite feature)
            // matches nodes at any distance: test them all.
            out.extend(matches_brute_force(sample, nodes));
            return;
        }
        set.fit(self.len);
        let first = self.span.partition_point(|s| (s[1] as f64) < fxy - r);
        for (k, s) in self.span.iter().enumerate().skip(first) {
            if s[0] as f64 > fxy + r {
                break;
            }
            let dmin = (s[0] as f64 - fxy).max(fxy - s[1] as f64).max(0.0);
            let h = (r * r - dmin * dmin).max(0.0).sqrt();
            let column = &self.entries[self.start[k] as usize..self.start[k + 1] as usize];
            let from = column.partition_point(|e| (e.fz as f64) < fz - h);
            for e in &column[from..] {
                if e.fz as f64 > fz + h {
                    break;
                }
                if within(sample, e.fxy, e.fz) {
                    set.insert(e.node);
                }
            }
        }
        for &j in &self.odd {
            if is_match(sample, &nodes[j as usize]) {
                set.insert(j);
            }
        }
        set.drain_into(out);
    }
}

/// A set of node indices reused from sample to sample. The index finds a
/// sample's matches column by column; collecting them here and reading them
/// back word by word gives them in increasing index order without a sort
/// (which cost as much as a k-d tree search).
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
