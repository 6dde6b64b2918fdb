//! A lattice map by kernel regression (`maght map build --method kernel`):
//! the Nadaraya–Watson estimate of the survey's field samples (positions and
//! fields in `w`) at the nodes of the paper's BCO lattice that the survey
//! covers.
//!
//! # Estimate
//! At a node `x` the field is the weighted mean of the samples within
//! `cutoff · h` of it,
//!
//! ```text
//! m̂(x) = Σ wᵢ mᵢ / Σ wᵢ,   wᵢ = exp(−|x − pᵢ|² / 2h²)
//! ```
//!
//! with the bandwidth `h` (default λ: the lattice cannot show detail finer
//! than its step, and a handheld walk at 10 Hz and about 1 m/s puts several
//! samples within λ = 0.2 m of every node on its path). Truncating the
//! Gaussian at `cutoff = 3` bandwidths drops weights below 1.1 %.
//!
//! The estimate is a local average, so it needs no hyperparameters beyond
//! `h` and never extrapolates: it is the simple baseline the GP map of
//! [`super::build`] is measured against. Its bias is the field's variation
//! within about `h` of the node (a smoothing of the field by a Gaussian of
//! width `h` along the walk) and, at the edge of the walk, the field's
//! gradient times the node's distance from it.
//!
//! # Which nodes
//! A node is kept when some sample lies within `max_distance` of it
//! horizontally (default 1.5 h) *and* within `height_band` of it vertically
//! (default λ/2): a cylinder around every sample. The horizontal reach keeps
//! the estimate an interpolation between passes rather than an
//! extrapolation; the vertical band matters for walks at one height, which
//! say nothing about the field a metre above them. With λ/2 every lattice
//! column over the walk keeps at least one node: the BCO lattice shifts
//! every other column by λ/2 ([`super::bco_lattice`]), so a planar survey at
//! a node height gets the nodes at that height in the even columns and the
//! two at ±λ/2 in the odd ones.
//!
//! Nodes are those of [`super::build::lattice_nodes`], anchored at the origin
//! of `w` as in the GP build, so maps of one building share node positions.
//!
//! # The `std` column
//! The weighted RMS spread, per component, of the samples around the
//! estimate: `sqrt(Σ wᵢ |mᵢ − m̂|² / 3 Σ wᵢ)`. It holds the sensor noise and
//! the field's variation within the kernel, so it is a scale of the node's
//! error (an upper one for pure noise, where the error of the mean is smaller
//! by about √n), not a posterior standard deviation like the GP's.
//!
//! # Determinism
//! Each node sums its neighbours in sample order on one thread; nodes come
//! out in lattice order (x-major, then y, then z), whatever the number of
//! threads.

use super::MagneticMap;
use crate::error::{Error, Result};
use crate::recording::PlacedSample;
use crate::validate::{non_negative, positive};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Vector3;
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Default kernel support in bandwidths ([`KernelParams::cutoff`]).
pub const DEFAULT_CUTOFF: f64 = 3.0;

/// Largest number of candidate nodes one build may consider: guards against
/// a `lambda` far too fine for the survey's extent.
const MAX_CANDIDATES: usize = 200_000_000;

/// Most lattice columns [`Support::candidates`] looks at, summed over the
/// samples (about a minute's work): a reach far beyond the lattice step
/// for a large survey is an error giving the number, not an hour's loop.
const MAX_COLUMN_VISITS: f64 = 2e9;

/// Parameters of the kernel-regression map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KernelParams {
    /// BCO lattice step λ (m).
    pub lambda: f64,
    /// Gaussian kernel bandwidth h (m); `None`: λ.
    pub bandwidth: Option<f64>,
    /// Largest horizontal distance from a node to its nearest covering
    /// sample (m); `None`: 1.5 h.
    pub max_distance: Option<f64>,
    /// Largest vertical distance from a node to that sample (m); `None`: λ/2.
    pub height_band: Option<f64>,
    /// Kernel support, in bandwidths. Default [`DEFAULT_CUTOFF`].
    pub cutoff: f64,
}

impl KernelParams {
    /// The defaults for lattice step `lambda`.
    pub fn new(lambda: f64) -> Self {
        Self {
            lambda,
            bandwidth: None,
            max_distance: None,
            height_band: None,
            cutoff: DEFAULT_CUTOFF,
        }
    }

    /// The bandwidth in use (m).
    pub fn bandwidth(&self) -> f64 {
        self.bandwidth.unwrap_or(self.lambda)
    }

    /// The horizontal reach in use (m).
    pub fn max_distance(&self) -> f64 {
        self.max_distance.unwrap_or(1.5 * self.bandwidth())
    }

    /// The vertical band in use (m).
    pub fn height_band(&self) -> f64 {
        self.height_band.unwrap_or(0.5 * self.lambda)
    }

    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<()> {
        positive("lambda", self.lambda)?;
        positive("bandwidth", self.bandwidth())?;
        positive("max_distance", self.max_distance())?;
        non_negative("height_band", self.height_band())?;
        positive("cutoff", self.cutoff)?;
        Ok(())
    }
}

/// One kernel estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The weighted mean field (µT).
    pub field: Vector3<f64>,
    /// The weighted RMS spread per component around it (µT); see the module
    /// documentation.
    pub std: f64,
    /// The sum of the weights.
    pub weight: f64,
    /// The effective number of samples, `(Σ w)² / Σ w²`.
    pub effective_samples: f64,
}

/// The Nadaraya–Watson regression of a set of samples, to evaluate anywhere.
pub struct KernelRegression<'a> {
    samples: &'a [PlacedSample],
    tree: ImmutableKdTree<f64, 3>,
    bandwidth: f64,
    cutoff: f64,
}

impl<'a> KernelRegression<'a> {
    /// The regression of `samples` (positions and fields in one frame) with
    /// a Gaussian kernel of width `bandwidth` truncated at `cutoff`
    /// bandwidths.
    pub fn new(samples: &'a [PlacedSample], bandwidth: f64, cutoff: f64) -> Result<Self> {
        if samples.is_empty() {
            return Err(Error::Internal("kernel regression of no samples".into()));
        }
        positive("bandwidth", bandwidth)?;
        positive("cutoff", cutoff)?;
        let points: Vec<[f64; 3]> = samples.iter().map(|s| s.position.into()).collect();
        let tree = ImmutableKdTree::<f64, 3>::new_from_slice(&points)
            .map_err(|e| Error::Internal(format!("kernel regression: {e:?}")))?;
        Ok(Self {
            samples,
            tree,
            bandwidth,
            cutoff,
        })
    }

    /// Indices of the samples within `radius` of `x`, in sample order.
    fn near(&self, x: &Vector3<f64>, radius: f64) -> Vec<usize> {
        let q: [f64; 3] = (*x).into();
        let mut idx: Vec<usize> = self
            .tree
            .query(&q)
            .within::<SquaredEuclidean<f64>>(radius * radius)
            .unsorted()
            .execute()
            .iter()
            .map(|n| n.item as usize)
            .collect();
        idx.sort_unstable();
        idx
    }

    /// The estimate at `x` from the samples in `indices`; `None` when none
    /// lies within the kernel's support.
    fn estimate_from(&self, x: &Vector3<f64>, indices: &[usize]) -> Option<Estimate> {
        let h2 = self.bandwidth * self.bandwidth;
        let support2 = h2 * self.cutoff * self.cutoff;
        let (mut sw, mut sw2, mut sm) = (0.0, 0.0, Vector3::zeros());
        let mut near = Vec::new();
        for &i in indices {
            let s = &self.samples[i];
            let d2 = (s.position - x).norm_squared();
            if d2 <= support2 {
                let w = (-0.5 * d2 / h2).exp();
                sw += w;
                sw2 += w * w;
                sm += s.field * w;
                near.push((w, i));
            }
        }
        if sw <= 0.0 {
            return None;
        }
        let field = sm / sw;
        let spread: f64 = near
            .iter()
            .map(|&(w, i)| w * (self.samples[i].field - field).norm_squared())
            .sum();
        Some(Estimate {
            field,
            std: (spread / (3.0 * sw)).sqrt(),
            weight: sw,
            effective_samples: sw * sw / sw2,
        })
    }

    /// The estimate at `x`; `None` when no sample lies within the kernel's
    /// support.
    pub fn estimate(&self, x: &Vector3<f64>) -> Option<Estimate> {
        let idx = self.near(x, self.bandwidth * self.cutoff);
        self.estimate_from(x, &idx)
    }
}

/// Where a survey constrains the field: the points within `reach` of a
/// sample horizontally and within `band` of it vertically (a cylinder
/// around every sample; see the module documentation, "Which nodes"). Both
/// lattice maps keep only such nodes: the kernel map here and the GP map of
/// [`super::build`], whose prediction a metre above a one-height survey is
/// the prior's guess, not the survey's.
pub struct Support {
    points: Vec<Vector3<f64>>,
    tree: Option<ImmutableKdTree<f64, 3>>,
    lambda: f64,
    reach: f64,
    band: f64,
}

impl Support {
    /// The support of `samples` (positions in `w`) for the lattice of step
    /// `lambda` (m).
    pub fn new(samples: &[PlacedSample], lambda: f64, reach: f64, band: f64) -> Result<Self> {
        positive("lambda", lambda)?;
        positive("max_distance", reach)?;
        non_negative("height_band", band)?;
        let points: Vec<Vector3<f64>> = samples.iter().map(|s| s.position).collect();
        let tree = if points.is_empty() {
            None
        } else {
            let raw: Vec<[f64; 3]> = points.iter().map(|&p| p.into()).collect();
            Some(
                ImmutableKdTree::<f64, 3>::new_from_slice(&raw)
                    .map_err(|e| Error::Internal(format!("survey support: {e:?}")))?,
            )
        };
        Ok(Self {
            points,
            tree,
            lambda,
            reach,
            band,
        })
    }

    /// The horizontal reach (m).
    pub fn reach(&self) -> f64 {
        self.reach
    }

    /// The vertical band (m).
    pub fn band(&self) -> f64 {
        self.band
    }

    /// Whether some sample lies within the reach and band of `x`.
    pub fn covers(&self, x: &Vector3<f64>) -> bool {
        let Some(tree) = &self.tree else {
            return false;
        };
        let eps = 1e-9 * self.lambda;
        let radius = (self.reach * self.reach + self.band * self.band).sqrt() + eps;
        let q: [f64; 3] = (*x).into();
        tree.query(&q)
            .within::<SquaredEuclidean<f64>>(radius * radius)
            .unsorted()
            .execute()
            .iter()
            .any(|n| {
                let d = self.points[n.item as usize] - x;
                d.xy().norm_squared() <= self.reach * self.reach + eps
                    && d.z.abs() <= self.band + eps
            })
    }

    /// The nodes of the origin-anchored BCO lattice
    /// ([`super::build::lattice_nodes`]) that may be covered: every node of
    /// a column within the reach of a sample, between that column's lowest
    /// and highest sample ± the band, in lattice order (x-major, then y,
    /// then z). A superset of the covered nodes; filter with
    /// [`Support::covers`]. An error when there would be more than
    /// 2·10⁸ (a step far too fine for the survey's extent).
    pub fn candidates(&self) -> Result<Vec<Vector3<f64>>> {
        let (lambda, reach, band) = (self.lambda, self.reach, self.band);
        let eps = 1e-9 * lambda;
        // Bounded before the loops (in f64, which no reach overflows): the
        // columns looked at around every sample, and the nodes per column.
        let per_sample = (2.0 * reach / lambda + 1.0).powi(2);
        if per_sample * self.points.len() as f64 > MAX_COLUMN_VISITS {
            return Err(Error::param(
                "max_distance",
                format!(
                    "{reach} m is too large for the lattice step {lambda} m: about \
                     {per_sample:.0} lattice columns around each of the {} samples \
                     (at most {MAX_COLUMN_VISITS:.0} in all)",
                    self.points.len()
                ),
            ));
        }
        let (zlo, zhi) = self
            .points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p.z), hi.max(p.z))
            });
        let per_column = (zhi - zlo + 2.0 * band) / lambda + 2.0;
        if per_column > MAX_CANDIDATES as f64 {
            return Err(Error::param(
                "height_band",
                format!(
                    "{band} m is too large for the lattice step {lambda} m: about \
                     {per_column:.0} nodes per lattice column (at most {MAX_CANDIDATES})"
                ),
            ));
        }
        let mut columns: BTreeMap<(i64, i64), (f64, f64)> = BTreeMap::new();
        for p in &self.points {
            let i0 = ((p.x - reach) / lambda).ceil() as i64;
            let i1 = ((p.x + reach) / lambda).floor() as i64;
            let j0 = ((p.y - reach) / lambda).ceil() as i64;
            let j1 = ((p.y + reach) / lambda).floor() as i64;
            for i in i0..=i1 {
                for j in j0..=j1 {
                    let (dx, dy) = (i as f64 * lambda - p.x, j as f64 * lambda - p.y);
                    if dx * dx + dy * dy <= reach * reach + eps {
                        let e = columns.entry((i, j)).or_insert((p.z, p.z));
                        e.0 = e.0.min(p.z);
                        e.1 = e.1.max(p.z);
                    }
                }
                if columns.len() > MAX_CANDIDATES {
                    return Err(too_many(lambda));
                }
            }
        }
        let mut candidates = Vec::new();
        for (&(i, j), &(zlo, zhi)) in &columns {
            let shift = if (i + j).rem_euclid(2) == 1 { 0.5 } else { 0.0 };
            let k0 = ((zlo - band - eps) / lambda - shift).ceil() as i64;
            let k1 = ((zhi + band + eps) / lambda - shift).floor() as i64;
            // Checked before the nodes are made, not after.
            if candidates.len() as f64 + (k1 as f64 - k0 as f64 + 1.0) > MAX_CANDIDATES as f64 {
                return Err(too_many(lambda));
            }
            for k in k0..=k1 {
                candidates.push(Vector3::new(i as f64, j as f64, k as f64 + shift) * lambda);
            }
            if candidates.len() > MAX_CANDIDATES {
                return Err(too_many(lambda));
            }
        }
        Ok(candidates)
    }
}

/// The result of [`build_kernel_map`].
#[derive(Debug, Clone)]
pub struct KernelMap {
    /// The map, with the `std` column, nodes in lattice order.
    pub map: MagneticMap,
    /// Lattice nodes examined (those in the bounding columns of the samples).
    pub candidates: usize,
}

/// Builds the kernel-regression map of `samples` (positions and fields in
/// `w`) on the BCO lattice of `params.lambda`: see the module documentation.
pub fn build_kernel_map(samples: &[PlacedSample], params: &KernelParams) -> Result<KernelMap> {
    params.validate()?;
    let lambda = params.lambda;
    let h = params.bandwidth();
    let reach = params.max_distance();
    let band = params.height_band();
    let eps = 1e-9 * lambda;
    let regression = KernelRegression::new(samples, h, params.cutoff)?;
    let support = Support::new(samples, lambda, reach, band)?;
    let candidates = support.candidates()?;
    let kept: Vec<Option<(Vector3<f64>, Estimate)>> = candidates
        .par_iter()
        .map(|x| {
            if !support.covers(x) {
                return None;
            }
            regression
                .estimate_from(x, &regression.near(x, params.cutoff * h + eps))
                .map(|e| (*x, e))
        })
        .collect();
    let mut map = MagneticMap {
        meta: super::MapMeta::lattice(params.lambda)
            .with("builder", "kernel")
            .with_number("bandwidth", params.bandwidth())
            .with_number("max_distance", params.max_distance())
            .with_number("height_band", params.height_band()),
        ..MagneticMap::default()
    };
    let mut std = Vec::new();
    for (p, e) in kept.into_iter().flatten() {
        map.positions.push(p);
        map.fields.push(e.field);
        std.push(e.std);
    }
    map.std = Some(std);
    Ok(KernelMap {
        map,
        candidates: candidates.len(),
    })
}

fn too_many(lambda: f64) -> Error {
    Error::param(
        "lambda",
        format!(
            "{lambda} is too fine for the survey's extent: over {MAX_CANDIDATES} candidate nodes"
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(x: f64, y: f64, z: f64, field: Vector3<f64>) -> PlacedSample {
        PlacedSample {
            t: 0.0,
            position: Vector3::new(x, y, z),
            field,
            path: 0.0,
        }
    }

    #[test]
    fn a_constant_field_is_reproduced_with_zero_spread() {
        let f = Vector3::new(10.0, -5.0, -45.0);
        let samples: Vec<_> = (0..50)
            .map(|k| sample(0.1 * k as f64, 0.0, 0.0, f))
            .collect();
        let built = build_kernel_map(&samples, &KernelParams::new(0.2)).unwrap();
        assert!(!built.map.is_empty());
        for (m, s) in built.map.fields.iter().zip(built.map.std.as_ref().unwrap()) {
            assert!((m - f).norm() < 1e-9);
            assert!(*s < 1e-9);
        }
    }

    #[test]
    fn nodes_sit_on_the_origin_anchored_lattice() {
        let f = Vector3::new(1.0, 2.0, 3.0);
        let samples: Vec<_> = (0..30)
            .map(|k| sample(0.37 + 0.1 * k as f64, 1.13, 0.0, f))
            .collect();
        let lambda = 0.2;
        let built = build_kernel_map(&samples, &KernelParams::new(lambda)).unwrap();
        for p in &built.map.positions {
            let (i, j, k) = super::super::bco_index(*p, Vector3::zeros(), lambda);
            let shift = if (i + j).rem_euclid(2) == 1 { 0.5 } else { 0.0 };
            let q = Vector3::new(i as f64, j as f64, k as f64 + shift) * lambda;
            assert!((p - q).norm() < 1e-12, "{p:?} is not a lattice node");
        }
    }
}
