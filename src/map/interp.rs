//! The field between lattice nodes: a local physical model at every node.
//!
//! Away from its sources a static magnetic field is the gradient of a
//! harmonic potential, `B = −∇φ` with `Δφ = 0`. Around each node the
//! potential is expanded in the 15 harmonic polynomials of degree 1 to 3, so
//! the field is a curl- and divergence-free quadratic in the offset from the
//! node (3 constant, 5 linear and 7 quadratic terms), fitted by weighted
//! least squares to the node and its neighbours. The physics halves the
//! number of unknowns of an unconstrained quadratic, so the fit stays local
//! (about two lattice steps) and well conditioned.
//!
//! Each node's model is fitted once, when a query first needs it (or all
//! at once, [`FieldInterpolator::fit_all`]); evaluating the field and its
//! Jacobian at a point takes the model of the nearest node. This serves the
//! pose refinement and the particle filter, which both query the map at
//! arbitrary points many times.

use crate::map::MagneticMap;
use crate::map::grid::NodeGrid;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use rayon::prelude::*;
use std::sync::OnceLock;

/// Number of harmonic basis fields.
const K: usize = 15;

/// The field and its spatial Jacobian at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldSample {
    /// Field (µT).
    pub field: Vector3<f64>,
    /// `∂B_i/∂x_j` (µT/m).
    pub jacobian: Matrix3<f64>,
}

/// Local harmonic field models at every node of a map.
pub struct FieldInterpolator {
    tree: ImmutableKdTree<f64, 3>,
    /// Answers most nearest-node queries several times faster than the
    /// tree; the tree serves the rest (edges, outside, sparse maps).
    grid: Option<NodeGrid>,
    positions: Vec<Vector3<f64>>,
    fields: Vec<Vector3<f64>>,
    /// Each node's model coefficients, once fitted.
    models: Vec<OnceLock<[f64; K]>>,
    /// The lattice step the fits are scaled by (m).
    lambda: f64,
    /// Queries farther than this from every node get no field (m).
    max_distance: f64,
}

/// The 15 basis fields `∇h_k(d)` (columns) and, for the Jacobian, their
/// derivatives, at offset `d`. `h_k` are the harmonic polynomials
/// x, y, z; xy, xz, yz, x²−y², x²−z²; and the seven cubic solid harmonics
/// z(2z²−3x²−3y²), x(4z²−x²−y²), y(4z²−x²−y²), z(x²−y²), xyz, x(x²−3y²),
/// y(3x²−y²).
fn basis(d: &Vector3<f64>) -> SMatrix<f64, 3, K> {
    let (x, y, z) = (d.x, d.y, d.z);
    let cols: [[f64; 3]; K] = [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [y, x, 0.0],
        [z, 0.0, x],
        [0.0, z, y],
        [2.0 * x, -2.0 * y, 0.0],
        [2.0 * x, 0.0, -2.0 * z],
        [
            -6.0 * x * z,
            -6.0 * y * z,
            6.0 * z * z - 3.0 * x * x - 3.0 * y * y,
        ],
        [4.0 * z * z - 3.0 * x * x - y * y, -2.0 * x * y, 8.0 * x * z],
        [-2.0 * x * y, 4.0 * z * z - x * x - 3.0 * y * y, 8.0 * y * z],
        [2.0 * x * z, -2.0 * y * z, x * x - y * y],
        [y * z, x * z, x * y],
        [3.0 * x * x - 3.0 * y * y, -6.0 * x * y, 0.0],
        [6.0 * x * y, 3.0 * x * x - 3.0 * y * y, 0.0],
    ];
    SMatrix::from_fn(|r, c| cols[c][r])
}

/// `∂/∂d_j` of the basis fields: one 3×K matrix per direction j.
fn basis_derivatives(d: &Vector3<f64>) -> [SMatrix<f64, 3, K>; 3] {
    let (x, y, z) = (d.x, d.y, d.z);
    // d/dx, d/dy, d/dz of each column of `basis`, written out.
    let dx: [[f64; 3]; K] = [
        [0.0; 3],
        [0.0; 3],
        [0.0; 3],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0; 3],
        [2.0, 0.0, 0.0],
        [2.0, 0.0, 0.0],
        [-6.0 * z, 0.0, -6.0 * x],
        [-6.0 * x, -2.0 * y, 8.0 * z],
        [-2.0 * y, -2.0 * x, 0.0],
        [2.0 * z, 0.0, 2.0 * x],
        [0.0, z, y],
        [6.0 * x, -6.0 * y, 0.0],
        [6.0 * y, 6.0 * x, 0.0],
    ];
    let dy: [[f64; 3]; K] = [
        [0.0; 3],
        [0.0; 3],
        [0.0; 3],
        [1.0, 0.0, 0.0],
        [0.0; 3],
        [0.0, 0.0, 1.0],
        [0.0, -2.0, 0.0],
        [0.0; 3],
        [0.0, -6.0 * z, -6.0 * y],
        [-2.0 * y, -2.0 * x, 0.0],
        [-2.0 * x, -6.0 * y, 8.0 * z],
        [0.0, -2.0 * z, -2.0 * y],
        [z, 0.0, x],
        [-6.0 * y, -6.0 * x, 0.0],
        [6.0 * x, -6.0 * y, 0.0],
    ];
    let dz: [[f64; 3]; K] = [
        [0.0; 3],
        [0.0; 3],
        [0.0; 3],
        [0.0; 3],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0; 3],
        [0.0, 0.0, -2.0],
        [-6.0 * x, -6.0 * y, 12.0 * z],
        [8.0 * z, 0.0, 8.0 * x],
        [0.0, 8.0 * z, 8.0 * y],
        [2.0 * x, -2.0 * y, 0.0],
        [y, x, 0.0],
        [0.0; 3],
        [0.0; 3],
    ];
    [dx, dy, dz].map(|cols| SMatrix::from_fn(|r, c| cols[c][r]))
}

impl FieldInterpolator {
    /// Prepares the local models. `lambda` is the lattice step: neighbours
    /// within `2.5 λ` enter each fit with Gaussian weights of width `λ`, and
    /// queries farther than `1.5 λ` from every node are outside the map.
    ///
    /// A node's model is fitted the first time a query needs it and kept:
    /// a localization touches only the nodes along its windows' paths, so
    /// fitting all of them up front was most of a short run's start-up. The
    /// fit is a pure function of the map, so when it happens changes no
    /// value.
    pub fn new(map: &MagneticMap, lambda: f64) -> FieldInterpolator {
        let pts: Vec<[f64; 3]> = map.positions.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree =
            ImmutableKdTree::<f64, 3>::new_from_slice(&pts).expect("map size checked on read");
        FieldInterpolator {
            tree,
            grid: NodeGrid::new(&map.positions, lambda),
            positions: map.positions.clone(),
            fields: map.fields.clone(),
            models: (0..map.len()).map(|_| OnceLock::new()).collect(),
            lambda,
            max_distance: 1.5 * lambda,
        }
    }

    /// Fits every node's model now, on all cores, instead of on first use:
    /// for work that touches the whole map (the particle filter, a
    /// smoothed map) and for timings of the steady state.
    pub fn fit_all(&self) {
        (0..self.models.len()).into_par_iter().for_each(|i| {
            self.model(i);
        });
    }

    /// The model of node `i`, fitted on first use.
    fn model(&self, i: usize) -> &[f64; K] {
        self.models[i].get_or_init(|| self.fit(i))
    }

    /// Fits the model of node `i` to it and its neighbours.
    fn fit(&self, i: usize) -> [f64; K] {
        let radius = 2.5 * self.lambda;
        // Scale offsets by λ inside the fit so the normal equations are well
        // conditioned whatever the units.
        let scale = self.lambda;
        let p0 = self.positions[i];
        let near = self
            .tree
            .query(&[p0.x, p0.y, p0.z])
            .within::<SquaredEuclidean<f64>>(radius * radius)
            .unsorted()
            .execute();
        let mut ata = SMatrix::<f64, K, K>::zeros();
        let mut atb = SVector::<f64, K>::zeros();
        for item in &near {
            let j = item.item as usize;
            let d = (self.positions[j] - p0) / scale;
            let w = (-0.5 * d.norm_squared()).exp();
            let a = basis(&d);
            ata += w * a.transpose() * a;
            atb += w * a.transpose() * self.fields[j];
        }
        // A light ridge keeps the fit defined at the edge of the map, where
        // neighbours lie on one side only; it pulls unobserved curvature
        // terms towards zero rather than towards noise.
        for k in 3..K {
            ata[(k, k)] += 1e-3;
        }
        let c = ata.cholesky().map(|ch| ch.solve(&atb)).unwrap_or_else(|| {
            let mut c = SVector::<f64, K>::zeros();
            c.fixed_rows_mut::<3>(0).copy_from(&self.fields[i]);
            c
        });
        let mut out = [0.0; K];
        for k in 0..K {
            // Undo the scaling: term k has degree deg(k) − 1 in d.
            let degree = if k < 3 {
                0
            } else if k < 8 {
                1
            } else {
                2
            };
            out[k] = c[k] / scale.powi(degree);
        }
        out
    }

    /// The field and its Jacobian at `p`, from the model of the nearest
    /// node; `None` outside the map.
    pub fn sample(&self, p: &Vector3<f64>) -> Option<FieldSample> {
        let (d, c) = self.local(p)?;
        let field = basis(&d) * c;
        let [dx, dy, dz] = basis_derivatives(&d);
        let jacobian = Matrix3::from_columns(&[dx * c, dy * c, dz * c]);
        Some(FieldSample { field, jacobian })
    }

    /// The field at `p`, or `None` outside the map. The same value as
    /// [`FieldInterpolator::sample`]'s field, without the Jacobian: the
    /// particle filter calls this once per particle and step, so it skips
    /// the derivative terms it does not use.
    pub fn field(&self, p: &Vector3<f64>) -> Option<Vector3<f64>> {
        let (d, c) = self.local(p)?;
        Some(basis(&d) * c)
    }

    /// The offset from the nearest node and that node's coefficients, or
    /// `None` when the nearest node is too far.
    fn local(&self, p: &Vector3<f64>) -> Option<(Vector3<f64>, SVector<f64, K>)> {
        // A grid hit lies within λ, inside `max_distance` (1.5 λ).
        let i = match self.grid.as_ref().map(|g| (g.nearest(p), g)) {
            Some((Some(i), _)) => i,
            // Far from the map's box: no node can be near (the particle
            // filter's stray particles), no tree query needed.
            Some((None, g)) if g.beyond(p, self.max_distance) => return None,
            _ => {
                let nearest = self
                    .tree
                    .query(&[p.x, p.y, p.z])
                    .nearest_one::<SquaredEuclidean<f64>>()
                    .execute();
                if nearest.distance > self.max_distance * self.max_distance {
                    return None;
                }
                nearest.item as usize
            }
        };
        let d = p - self.positions[i];
        Some((d, SVector::<f64, K>::from_column_slice(self.model(i))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::room::{dipole_field, lattice_map};

    #[test]
    fn basis_fields_are_curl_and_divergence_free() {
        let d = Vector3::new(0.3, -0.7, 0.45);
        let [dx, dy, dz] = basis_derivatives(&d);
        for k in 0..K {
            let div = dx[(0, k)] + dy[(1, k)] + dz[(2, k)];
            let curl = Vector3::new(
                dy[(2, k)] - dz[(1, k)],
                dz[(0, k)] - dx[(2, k)],
                dx[(1, k)] - dy[(0, k)],
            );
            assert!(div.abs() < 1e-12, "basis {k}: div {div}");
            assert!(curl.norm() < 1e-12, "basis {k}: curl {curl}");
        }
        // The derivatives match finite differences of the basis.
        let h = 1e-6;
        for (j, dj) in [dx, dy, dz].iter().enumerate() {
            let mut e = Vector3::zeros();
            e[j] = h;
            let fd = (basis(&(d + e)) - basis(&(d - e))) / (2.0 * h);
            assert!((fd - dj).abs().max() < 1e-6);
        }
    }

    #[test]
    fn interpolates_a_dipole_field_between_nodes() {
        let field = dipole_field(3, 10.0, 10);
        let map = lattice_map(&field, 10.0, (0.5, 2.0), 0.5);
        let interp = FieldInterpolator::new(&map, 0.5);
        let mut worst: f64 = 0.0;
        let mut sq = 0.0;
        let mut n = 0;
        for i in 0..200 {
            let f = i as f64;
            let p = Vector3::new(
                2.0 + (f * 0.618) % 6.0,
                2.0 + (f * 0.371) % 6.0,
                0.9 + (f * 0.137) % 0.7,
            );
            let s = interp.sample(&p).unwrap();
            let e = (s.field - field.field_at(&p)).norm();
            worst = worst.max(e);
            sq += e * e;
            n += 1;
        }
        let rmse = (sq / n as f64).sqrt();
        let spread = map
            .fields
            .iter()
            .map(|b| (b - map.fields[0]).norm())
            .fold(0.0, f64::max);
        assert!(
            rmse < 0.02 * spread,
            "rmse {rmse} µT for a field spread of {spread} µT"
        );
        assert!(interp.field(&Vector3::new(30.0, 0.0, 1.0)).is_none());
    }
}
