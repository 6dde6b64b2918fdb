//! Map building (`maght map build`): the reduced-rank GP of [`super::gp`]
//! fitted to a mapping recording and sampled on the paper's BCO lattice.
//!
//! # Tiles
//! One reduced-rank GP covers one box; a building is larger than any box a
//! few hundred basis functions can resolve, so the mapped volume is tiled.
//! Space is cut into a fixed grid of *cores* (default 5 × 5 × 2 m, the
//! paper's domain size), aligned to the origin of `w` so that two runs over
//! the same building cut it the same way. Tile `(i, j, k)` has the core
//! `[i, i+1]·s_x × [j, j+1]·s_y × [k, k+1]·s_z` and:
//!
//! - a *data box*, the core grown by `overlap` (default 1, 1, 0.5 m) on each
//!   side: the tile is fitted to every sample in it;
//! - a *blend box*, the core grown by `overlap / 2`: where its prediction is
//!   used, with a weight falling smoothly from 1 to 0 over the last
//!   `overlap` across the core's faces. So wherever a tile's prediction
//!   counts, the tile has seen data at least `overlap / 2` further out;
//! - a *GP domain*, the data box grown by `margin` (default 1.5 l): the
//!   Dirichlet box of its basis. The basis forces the potential to zero on
//!   its faces; by the method of images that distorts the prior covariance
//!   at distance d from a face by about `exp(−2d²/l²)`: 1 % at the data
//!   box's edge (d = 1.5 l), 10⁻³ at the blend box's edge (d = 1.9 l with
//!   the default overlap). A wider margin costs resolution instead: the m
//!   basis functions spread over a larger box reach lower frequencies. With
//!   the paper's m = 512 on a 5 × 5 × 2 m core, 1.5 l balances the two
//!   (measured against the exact GP in `docs/map_build_results.md`).
//!
//! Only tiles whose data box holds samples are solved; each is independent,
//! so they run in parallel (rayon).
//!
//! # Blending
//! The weight of a tile is a product over the axes of
//! `ramp((x − a + h) / 2h) · ramp((b + h − x) / 2h)` with `[a, b]` the core,
//! `h = overlap / 2` and `ramp` the C² smootherstep `6t⁵ − 15t⁴ + 10t³`.
//! Because `ramp(t) + ramp(1 − t) = 1`, the weights of neighbouring tiles sum
//! to one on their shared faces, and on a full grid the products form a
//! partition of unity. The map is `Σ w_t f_t / Σ w_t`: a C² blend of C^∞
//! predictions, so there is no seam; the normalisation covers the edges of
//! the mapped region, where some neighbours were not solved. The std column
//! is blended the same way (a weighted mean of the tiles' stds).
//!
//! # Streaming
//! A tile's normal equations are accumulated sample by sample
//! ([`NormalEquations`]), so a tile needs `O(m²)` memory whatever its number
//! of samples; a tile's factor is dropped as soon as its lattice nodes are
//! predicted, so at most one tile per worker thread is in memory.
//!
//! # Determinism
//! Tiles are processed in key order and their predictions summed in key
//! order; each tile's arithmetic runs on one thread. The output does not
//! depend on the number of threads.

use super::gp::{Basis, Domain, Hyper, NormalEquations, Posterior};
use super::{MagneticMap, bco_index, bco_lattice};
use crate::error::{Error, Result};
use crate::recording::PlacedSample;
use crate::validate::{non_negative, positive};
use nalgebra::Vector3;
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Index `(i, j, k)` of a tile in the grid of cores.
pub type TileKey = [i64; 3];

/// Parameters of `maght map build`. Defaults are the paper's (GP) and this
/// crate's (tiling, `max_std`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildParams {
    /// GP hyperparameters.
    pub hyper: Hyper,
    /// Basis functions per tile. Paper: 512.
    pub basis: usize,
    /// Size of a tile's core (m). Paper's domain: 5 × 5 × 2.
    pub core: Vector3<f64>,
    /// How far beyond its core a tile takes data (m); the blending region is
    /// `overlap` wide, centred on the core faces. Default 1, 1, 0.5.
    pub overlap: Vector3<f64>,
    /// Margin between a tile's data box and its Dirichlet box (m);
    /// `None`: 1.5 times the SE length scale.
    pub margin: Option<f64>,
    /// BCO lattice step λ (m). Paper: 0.5.
    pub lambda: f64,
    /// Nodes whose posterior std ([`super::gp::Prediction::std`]) is not
    /// below this are dropped (µT). Default [`DEFAULT_MAX_STD`].
    pub max_std: f64,
}

impl Default for BuildParams {
    fn default() -> Self {
        Self {
            hyper: Hyper::default(),
            basis: 512,
            core: Vector3::new(5.0, 5.0, 2.0),
            overlap: Vector3::new(1.0, 1.0, 0.5),
            margin: None,
            lambda: 0.5,
            max_std: DEFAULT_MAX_STD,
        }
    }
}

/// Largest [`BuildParams::basis`]: the normal equations of one tile hold a
/// few matrices of `basis²` doubles (0.5 GB each at this bound) per thread.
pub const MAX_BASIS: usize = 8192;

/// Largest number of lattice nodes one tile may predict (about 800 MB of
/// intermediate results): guards against a `lambda` far too fine for the tiles.
const MAX_NODES_PER_TILE: f64 = 1e7;

/// Default of [`BuildParams::max_std`] (µT). Far from data the posterior
/// std is the prior's, 11–13 µT with the paper's hyperparameters
/// (`σ_SE / l` per component plus the constant field); 2 µT keeps the nodes
/// where the walk removed over 97 % of that variance. On the fixture survey
/// of `docs/map_build_results.md` the nodes it keeps lie within 0.8 m of the
/// walk and have an RMS field error of 1.2 µT, well inside the localizer's
/// largest matching radius δmax = 3 µT; at 3 µT the kept-node error grows
/// to 1.7 µT, at 4 µT to 2.6 µT.
pub const DEFAULT_MAX_STD: f64 = 2.0;

impl BuildParams {
    /// The Dirichlet margin in use (m).
    pub fn margin(&self) -> f64 {
        self.margin.unwrap_or(1.5 * self.hyper.length_scale())
    }

    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<()> {
        self.hyper.validate()?;
        if self.basis == 0 || self.basis > MAX_BASIS {
            return Err(Error::param(
                "basis",
                format!("must be between 1 and {MAX_BASIS}, got {}", self.basis),
            ));
        }
        for d in 0..3 {
            let (c, o) = (self.core[d], self.overlap[d]);
            if !(c.is_finite() && c > 0.0) {
                return Err(Error::param(
                    "core",
                    format!("sizes must be positive, got {:?}", self.core.as_slice()),
                ));
            }
            // Beyond the core size a tile's own ramps would overlap and the
            // weights would no longer be a partition of unity.
            if !(o.is_finite() && o >= 0.0 && o <= c) {
                return Err(Error::param(
                    "overlap",
                    format!(
                        "must be between 0 and the domain size on each axis, got {:?} for domain {:?}",
                        self.overlap.as_slice(),
                        self.core.as_slice()
                    ),
                ));
            }
        }
        non_negative("margin", self.margin())?;
        positive("lambda", self.lambda)?;
        // Each tile predicts the nodes of its blend box; refuse a step that
        // would ask for an absurd number of them rather than run out of memory.
        let blend = self.core + self.overlap;
        let per_tile = blend.product() / self.lambda.powi(3);
        if per_tile > MAX_NODES_PER_TILE {
            return Err(Error::param(
                "lambda",
                format!(
                    "{} is too fine for the domain {:?}: about {per_tile:.0} lattice nodes per tile \
                     (at most {MAX_NODES_PER_TILE:.0})",
                    self.lambda,
                    self.core.as_slice()
                ),
            ));
        }
        if self.max_std.is_nan() || self.max_std <= 0.0 {
            return Err(Error::param(
                "max_std",
                format!("must be positive, got {}", self.max_std),
            ));
        }
        Ok(())
    }
}

/// The grid of tiles (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tiling {
    /// Core size (m).
    pub core: Vector3<f64>,
    /// Data reach beyond the core (m).
    pub overlap: Vector3<f64>,
    /// Dirichlet margin beyond the data box (m).
    pub margin: f64,
}

/// The C² smootherstep `6t⁵ − 15t⁴ + 10t³` on [0, 1], clamped outside;
/// `ramp(t) + ramp(1 − t) = 1`.
fn ramp(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (t * (6.0 * t - 15.0) + 10.0)
}

impl Tiling {
    /// The tiling of `params`.
    pub fn new(params: &BuildParams) -> Self {
        Self {
            core: params.core,
            overlap: params.overlap,
            margin: params.margin(),
        }
    }

    /// The core `[min, max]` of a tile.
    pub fn core_box(&self, key: TileKey) -> (Vector3<f64>, Vector3<f64>) {
        let min = Vector3::from_fn(|d, _| key[d] as f64 * self.core[d]);
        (min, min + self.core)
    }

    /// The core grown by `pad` on each side.
    fn grown(&self, key: TileKey, pad: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let (lo, hi) = self.core_box(key);
        (lo - pad, hi + pad)
    }

    /// The data box: samples inside it are fitted by the tile.
    pub fn data_box(&self, key: TileKey) -> (Vector3<f64>, Vector3<f64>) {
        self.grown(key, self.overlap)
    }

    /// The blend box: where the tile's weight is positive (open box).
    pub fn blend_box(&self, key: TileKey) -> (Vector3<f64>, Vector3<f64>) {
        self.grown(key, self.overlap / 2.0)
    }

    /// The GP domain (Dirichlet box) of a tile.
    pub fn domain(&self, key: TileKey) -> Domain {
        let (lo, hi) = self.grown(key, self.overlap.add_scalar(self.margin));
        Domain::from_corners(lo, hi)
    }

    /// The tile's blending weight at `x`, before normalisation: 1 deep in the
    /// core, 0 outside the blend box.
    pub fn weight(&self, key: TileKey, x: &Vector3<f64>) -> f64 {
        let (lo, hi) = self.core_box(key);
        (0..3)
            .map(|d| {
                let h = self.overlap[d] / 2.0;
                if h == 0.0 {
                    // No overlap: hard tiles, shared faces split evenly.
                    match x[d] {
                        v if v > lo[d] && v < hi[d] => 1.0,
                        v if v == lo[d] || v == hi[d] => 0.5,
                        _ => 0.0,
                    }
                } else {
                    ramp((x[d] - lo[d] + h) / (2.0 * h)) * ramp((hi[d] + h - x[d]) / (2.0 * h))
                }
            })
            .product()
    }

    /// The tiles whose data box contains `p`, in key order.
    pub fn tiles_containing(&self, p: &Vector3<f64>) -> Vec<TileKey> {
        // p is in tile i's data box iff i·s − o ≤ p ≤ (i+1)·s + o.
        let range = |d: usize| {
            let (s, o) = (self.core[d], self.overlap[d]);
            let lo = ((p[d] - o) / s - 1.0).ceil() as i64;
            let hi = ((p[d] + o) / s).floor() as i64;
            lo..=hi
        };
        let mut keys = Vec::new();
        for i in range(0) {
            for j in range(1) {
                for k in range(2) {
                    keys.push([i, j, k]);
                }
            }
        }
        keys
    }

    /// The tiles holding data and, for each, the indices of its samples in
    /// sample order.
    pub fn assign(&self, samples: &[PlacedSample]) -> Result<BTreeMap<TileKey, Vec<u32>>> {
        if samples.len() > u32::MAX as usize {
            return Err(Error::param(
                "samples",
                format!("are too many ({}) for one map build", samples.len()),
            ));
        }
        let mut tiles: BTreeMap<TileKey, Vec<u32>> = BTreeMap::new();
        for (i, s) in samples.iter().enumerate() {
            for key in self.tiles_containing(&s.position) {
                tiles.entry(key).or_default().push(i as u32);
            }
        }
        Ok(tiles)
    }
}

/// Nodes of the BCO lattice of step `lambda` anchored at the origin of `w`
/// (node `(i, j, k)` at `(iλ, jλ, (k + ½[i + j odd])λ)`) inside the closed
/// box `[min, max]`, in x-major order, with their indices. Anchoring at the
/// origin rather than at the data makes maps of the same building from
/// different runs share node positions exactly.
pub fn lattice_nodes(
    min: Vector3<f64>,
    max: Vector3<f64>,
    lambda: f64,
) -> Vec<([i64; 3], Vector3<f64>)> {
    let mut i0 = (min.x / lambda).ceil() as i64;
    let j0 = (min.y / lambda).ceil() as i64;
    let k0 = (min.z / lambda).floor() as i64;
    // bco_lattice shifts columns by the parity of their index counted from
    // its corner; start on an even global column so the parities agree.
    if (i0 + j0).rem_euclid(2) == 1 {
        i0 -= 1;
    }
    let corner = Vector3::new(i0 as f64, j0 as f64, k0 as f64) * lambda;
    let eps = 1e-9 * lambda;
    bco_lattice(corner, max, lambda)
        .into_iter()
        .map(|p| {
            // Snap to exact multiples of λ so that positions are identical
            // whatever box they were generated from.
            let (i, j, k) = bco_index(p, Vector3::zeros(), lambda);
            let shift = if (i + j).rem_euclid(2) == 1 { 0.5 } else { 0.0 };
            let q = Vector3::new(i as f64, j as f64, k as f64 + shift) * lambda;
            ([i, j, k], q)
        })
        .filter(|(_, q)| (0..3).all(|d| q[d] >= min[d] - eps && q[d] <= max[d] + eps))
        .collect()
}

/// Progress reports from a long build: [`Progress::start`] once with the
/// total amount of work, then [`Progress::advance`] as it is done (from
/// several threads). The units are samples accumulated plus nodes predicted.
pub trait Progress: Sync {
    /// The total amount of work.
    fn start(&self, _total: u64) {}
    /// `n` more units are done.
    fn advance(&self, _n: u64) {}
}

impl Progress for () {}

/// Accumulates and solves one tile.
fn solve_tile(
    tiling: &Tiling,
    params: &BuildParams,
    key: TileKey,
    samples: &[PlacedSample],
    indices: &[u32],
    progress: &dyn Progress,
) -> Result<Posterior> {
    let basis = Basis::new(tiling.domain(key), params.basis)?;
    let mut normal = NormalEquations::new(basis);
    for chunk in indices.chunks(4096) {
        for &i in chunk {
            let s = &samples[i as usize];
            normal.push(&s.position, &s.field);
        }
        progress.advance(chunk.len() as u64);
    }
    normal.finish().posterior(&params.hyper)
}

/// The lattice nodes a tile predicts: those of its blend box with a positive weight.
fn tile_nodes(tiling: &Tiling, key: TileKey, lambda: f64) -> Vec<([i64; 3], Vector3<f64>)> {
    let (lo, hi) = tiling.blend_box(key);
    let mut nodes = lattice_nodes(lo, hi, lambda);
    nodes.retain(|(_, p)| tiling.weight(key, p) > 0.0);
    nodes
}

/// The result of [`build_map`].
#[derive(Debug, Clone)]
pub struct BuiltMap {
    /// The map, with the `std` column, nodes in lattice order.
    pub map: MagneticMap,
    /// Number of tiles solved.
    pub tiles: usize,
    /// Lattice nodes predicted before the `max_std` filter.
    pub predicted: usize,
}

/// One tile's contribution to one node: `(Σ w·mean, Σ w·std, Σ w)`.
type Contribution = (Vector3<f64>, f64, f64);

/// One tile's contributions: node index, node position, contribution.
type TileContributions = Vec<([i64; 3], Vector3<f64>, Contribution)>;

/// Builds the map of `samples` (positions and fields in `w`): solves every
/// tile holding data, predicts the lattice nodes of its blend box, blends,
/// and keeps the nodes whose posterior std is below `params.max_std`.
pub fn build_map(
    samples: &[PlacedSample],
    params: &BuildParams,
    progress: &dyn Progress,
) -> Result<BuiltMap> {
    params.validate()?;
    let tiling = Tiling::new(params);
    let tiles: Vec<(TileKey, Vec<u32>)> = tiling.assign(samples)?.into_iter().collect();
    let total: usize = tiles
        .iter()
        .map(|(key, idx)| idx.len() + tile_nodes(&tiling, *key, params.lambda).len())
        .sum();
    progress.start(total as u64);
    let per_tile: Vec<TileContributions> = tiles
        .par_iter()
        .map(|(key, idx)| {
            let posterior = solve_tile(&tiling, params, *key, samples, idx, progress)?;
            let nodes = tile_nodes(&tiling, *key, params.lambda);
            let points: Vec<Vector3<f64>> = nodes.iter().map(|(_, p)| *p).collect();
            let predictions = posterior.predict_many(&points);
            drop(posterior);
            progress.advance(nodes.len() as u64);
            Ok(nodes
                .into_iter()
                .zip(predictions)
                .map(|((index, p), (mean, std))| {
                    let w = tiling.weight(*key, &p);
                    (index, p, (mean * w, std * w, w))
                })
                .collect())
        })
        .collect::<Result<_>>()?;
    // Sum in tile order (the order of `per_tile`), whatever the threads did.
    let mut nodes: BTreeMap<[i64; 3], (Vector3<f64>, Contribution)> = BTreeMap::new();
    for tile in per_tile {
        for (index, p, (m, s, w)) in tile {
            let e = nodes
                .entry(index)
                .or_insert((p, (Vector3::zeros(), 0.0, 0.0)));
            e.1.0 += m;
            e.1.1 += s;
            e.1.2 += w;
        }
    }
    let predicted = nodes.len();
    let h = &params.hyper;
    let mut map = MagneticMap {
        meta: super::MapMeta::lattice(params.lambda)
            .with("builder", "gp")
            .with_number("sigma2_lin", h.sigma2_lin)
            .with_number("sigma2_se", h.sigma2_se)
            .with_number("l2", h.l2)
            .with_number("sigma2_noise", h.sigma2_noise)
            .with("basis", params.basis)
            .with_number("max_std", params.max_std),
        ..MagneticMap::default()
    };
    let mut std = Vec::new();
    for (_, (p, (m, s, w))) in nodes {
        let s = s / w;
        if s < params.max_std {
            map.positions.push(p);
            map.fields.push(m / w);
            std.push(s);
        }
    }
    map.std = Some(std);
    Ok(BuiltMap {
        map,
        tiles: tiles.len(),
        predicted,
    })
}

/// All solved tiles of a build kept in memory, to predict anywhere (for
/// tests and analysis; [`build_map`] streams them instead).
#[derive(Debug, Clone)]
pub struct TiledGp {
    tiling: Tiling,
    tiles: Vec<(TileKey, Posterior)>,
}

impl TiledGp {
    /// Solves every tile holding data.
    pub fn fit(samples: &[PlacedSample], params: &BuildParams) -> Result<TiledGp> {
        params.validate()?;
        let tiling = Tiling::new(params);
        let tiles: Vec<(TileKey, Vec<u32>)> = tiling.assign(samples)?.into_iter().collect();
        let tiles = tiles
            .par_iter()
            .map(|(key, idx)| Ok((*key, solve_tile(&tiling, params, *key, samples, idx, &())?)))
            .collect::<Result<_>>()?;
        Ok(TiledGp { tiling, tiles })
    }

    /// The tiling.
    pub fn tiling(&self) -> &Tiling {
        &self.tiling
    }

    /// The solved tiles, in key order.
    pub fn tiles(&self) -> &[(TileKey, Posterior)] {
        &self.tiles
    }

    /// The blended mean field and std at `x`, `None` where no solved tile
    /// has a positive weight.
    pub fn predict(&self, x: &Vector3<f64>) -> Option<(Vector3<f64>, f64)> {
        let (mut m, mut s, mut w) = (Vector3::zeros(), 0.0, 0.0);
        for (key, posterior) in &self.tiles {
            let wt = self.tiling.weight(*key, x);
            if wt > 0.0 {
                let p = posterior.predict(x);
                m += p.mean * wt;
                s += p.std() * wt;
                w += wt;
            }
        }
        (w > 0.0).then(|| (m / w, s / w))
    }
}
