//! The magnetic map: field vectors at the nodes of a lattice in the map frame
//! `w` (paper, section IV-B "Map preprocessing").
//!
//! The paper samples its continuous map on a body-centred orthorhombic (BCO)
//! lattice rather than a cubic grid: with walkers at a constant height, a
//! cubic grid's z layers would reappear as z layers in the vote space and
//! split one cluster into several. Shifting every other column up by λ/2
//! halves the vertical step at the same node count, giving the BCO lattice of
//! parameters (λ√2, λ√2, λ).

pub mod build;
pub mod fit;
pub mod gp;
mod grid;
pub mod interp;
pub mod kernel;
pub mod lattice;

use nalgebra::Vector3;

/// A magnetic map: nodes in `w` and the field at each node (µT).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MagneticMap {
    /// Node positions in `w` (m).
    pub positions: Vec<Vector3<f64>>,
    /// Field vectors in `w` at each node (µT).
    pub fields: Vec<Vector3<f64>>,
    /// Optional posterior standard deviation of the field at each node (µT),
    /// written by `maght map build`.
    pub std: Option<Vec<f64>>,
    /// What the map's metadata line says of how it was made (maps maght
    /// writes carry one; maps from other tools do not).
    pub meta: MapMeta,
}

/// A map's metadata: the lattice step and how the map was built, as the
/// `# maght-map key=value ...` line before the CSV header holds it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MapMeta {
    /// The lattice step λ of the nodes (m), when the map says it.
    pub lambda: Option<f64>,
    /// Anything else the map's maker recorded (builder, hyperparameters), in
    /// order.
    pub notes: Vec<(String, String)>,
}

impl MapMeta {
    /// Metadata saying the lattice step only.
    pub fn lattice(lambda: f64) -> Self {
        Self {
            lambda: Some(lambda),
            notes: Vec::new(),
        }
    }

    /// Adds a note (`key=value`; neither may contain spaces, the key no `=`).
    pub fn with(mut self, key: &str, value: impl ToString) -> Self {
        self.notes.push((key.to_string(), value.to_string()));
        self
    }

    /// Adds a numeric note, printed with at most nine decimals
    /// (`0.30000000000000004` reads `0.3`).
    pub fn with_number(self, key: &str, value: f64) -> Self {
        let text = format!("{value:.9}");
        let text = text.trim_end_matches('0').trim_end_matches('.');
        self.with(key, text)
    }
}

impl MagneticMap {
    /// A map from nodes and fields (of equal length).
    pub fn new(positions: Vec<Vector3<f64>>, fields: Vec<Vector3<f64>>) -> Self {
        assert_eq!(positions.len(), fields.len(), "one field per node");
        Self {
            positions,
            fields,
            std: None,
            meta: MapMeta::default(),
        }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the map has no nodes.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Axis-aligned bounding box `(min, max)` of the nodes, `None` when empty.
    pub fn bounds(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let first = *self.positions.first()?;
        Some(
            self.positions
                .iter()
                .fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p))),
        )
    }

    /// A map with the nodes for which `keep(index)` holds.
    pub fn filter(&self, mut keep: impl FnMut(usize) -> bool) -> MagneticMap {
        let idx: Vec<usize> = (0..self.len()).filter(|&i| keep(i)).collect();
        MagneticMap {
            positions: idx.iter().map(|&i| self.positions[i]).collect(),
            fields: idx.iter().map(|&i| self.fields[i]).collect(),
            std: self
                .std
                .as_ref()
                .map(|s| idx.iter().map(|&i| s[i]).collect()),
            meta: self.meta.clone(),
        }
    }
}

/// Nodes of the paper's BCO lattice with step `lambda` covering the box
/// `[min, max]`, in a deterministic order (x-major, then y, then z).
///
/// Column `(i, j)` sits at `(x0 + iλ, y0 + jλ)`; columns with odd `i + j` are
/// shifted up by λ/2. The even columns form a square lattice of side λ√2
/// rotated by 45°, the odd ones sit at its cell centres: a body-centred
/// orthorhombic lattice of parameters (λ√2, λ√2, λ).
pub fn bco_lattice(min: Vector3<f64>, max: Vector3<f64>, lambda: f64) -> Vec<Vector3<f64>> {
    assert!(lambda > 0.0, "lattice step must be positive");
    let count = |lo: f64, hi: f64| ((hi - lo) / lambda + 1e-9).floor().max(-1.0) as i64 + 1;
    let (nx, ny) = (count(min.x, max.x), count(min.y, max.y));
    let mut nodes = Vec::new();
    for i in 0..nx.max(0) {
        for j in 0..ny.max(0) {
            let shift = if (i + j) % 2 == 1 { 0.5 * lambda } else { 0.0 };
            let nz = count(min.z + shift, max.z);
            for k in 0..nz.max(0) {
                nodes.push(Vector3::new(
                    min.x + i as f64 * lambda,
                    min.y + j as f64 * lambda,
                    min.z + shift + k as f64 * lambda,
                ));
            }
        }
    }
    nodes
}

/// The BCO lattice node index `(i, j, k)` a point rounds to, for a lattice
/// with origin `origin` and step `lambda` (see [`bco_lattice`]). Used to
/// check lattice geometry and to snap points to nodes.
pub fn bco_index(p: Vector3<f64>, origin: Vector3<f64>, lambda: f64) -> (i64, i64, i64) {
    let d = (p - origin) / lambda;
    let (i, j) = (d.x.round() as i64, d.y.round() as i64);
    let shift = if (i + j).rem_euclid(2) == 1 { 0.5 } else { 0.0 };
    (i, j, (d.z - shift).round() as i64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bco_lattice_geometry() {
        let lambda = 0.5;
        let nodes = bco_lattice(Vector3::zeros(), Vector3::new(2.0, 2.0, 2.0), lambda);
        // 5 x 5 columns; even columns hold 5 nodes (z = 0..2), odd ones 4.
        assert_eq!(nodes.len(), 13 * 5 + 12 * 4);
        // Nearest neighbour distances: λ vertically, √(λ² + (λ/2)²) between
        // adjacent columns of opposite parity; same-parity columns λ√2 apart.
        let mut min_d = f64::INFINITY;
        for (a, p) in nodes.iter().enumerate() {
            for q in &nodes[a + 1..] {
                min_d = min_d.min((p - q).norm());
            }
        }
        assert!((min_d - lambda).abs() < 1e-12);
        for p in &nodes {
            let (i, j, k) = bco_index(*p, Vector3::zeros(), lambda);
            let shift = if (i + j) % 2 == 1 { 0.25 } else { 0.0 };
            assert!((p.z - (k as f64 * lambda + shift)).abs() < 1e-12);
        }
    }
}
