//! Map building (`maght map build`): the reduced-rank GP of [`super::gp`]
//! fitted to a mapping recording and sampled on the paper's BCO lattice.
//!
//! # Tiles
//! One reduced-rank GP covers one box; a building is larger than any box a
//! few hundred basis functions can resolve, so the mapped volume is tiled.
//! Space is cut into a fixed grid of *cores* (default 2 l on each axis,
//! [`CORE_TIMES_L`]: the paper's 5 × 5 × 2 m domain at its l = 1.3 m held
//! too few correlation lengths per basis for a fitted, shorter l), aligned
//! to the origin of `w` so that two runs over the same building cut it the
//! same way. Tile `(i, j, k)` has the core
//! `[i, i+1]·s_x × [j, j+1]·s_y × [k, k+1]·s_z` and:
//!
//! - a *data box*, the core grown by `overlap` (default 0.8 l) on each
//!   side: the tile is fitted to every sample in it;
//! - a *blend box*, the core grown by `overlap / 2`: where its prediction is
//!   used, with a weight falling smoothly from 1 to 0 over the last
//!   `overlap` across the core's faces. So wherever a tile's prediction
//!   counts, the tile has seen data at least `overlap / 2` further out;
//! - a *GP domain* ([`tile_domain`]): the box of the tile's samples grown
//!   by the survey's support (within the blend box) and of the nodes it
//!   predicts, grown by `margin` (default 1.5 l): the Dirichlet box of its
//!   basis, whose size follows l ([`BuildParams::basis_for`]). A survey at
//!   one height gets a thin box. (Before issue R2 the box was the whole data
//!   box grown by the margin; the discussion below is of that margin.) The basis forces the potential to zero on
//!   its faces; by the method of images that distorts the prior covariance
//!   at distance d from a face by about `exp(−2d²/l²)`: 1 % at the data
//!   box's edge (d = 1.5 l), 10⁻³ at the blend box's edge (d = 1.9 l with
//!   the default overlap). A wider margin costs resolution instead: the m
//!   basis functions spread over a larger box reach lower frequencies. With
//!   the paper's m = 512 on a 5 × 5 × 2 m core, 1.5 l balances the two
//!   (measured against the exact GP in `docs/map_build_results.md`).
//!
//! Only tiles whose data box holds samples are solved; each is independent,
//! so they run in parallel (rayon). Only the lattice nodes the survey covers
//! ([`super::kernel::Support`]: within `max_distance` horizontally and
//! `height_band` vertically of a sample) are predicted and written.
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
use super::kernel::Support;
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
/// crate's (tiling, basis size, support, `max_std`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildParams {
    /// GP hyperparameters.
    pub hyper: Hyper,
    /// Basis functions per tile; `None`: enough for the length scale
    /// ([`BuildParams::basis_for`]). Paper: 512.
    pub basis: Option<usize>,
    /// Size of a tile's core (m); `None`: [`CORE_TIMES_L`] length scales on
    /// each axis ([`BuildParams::core`]). Paper's domain: 5 × 5 × 2.
    pub core: Option<Vector3<f64>>,
    /// How far beyond its core a tile takes data (m); the blending region is
    /// `overlap` wide, centred on the core faces. `None`: [`OVERLAP_TIMES_L`]
    /// length scales ([`BuildParams::overlap`]).
    pub overlap: Option<Vector3<f64>>,
    /// Margin between a tile's data (and the nodes it predicts) and its
    /// Dirichlet box (m); `None`: 1.5 times the SE length scale.
    pub margin: Option<f64>,
    /// BCO lattice step λ (m). Paper: 0.5.
    pub lambda: f64,
    /// Largest horizontal distance from a node to a survey sample (m);
    /// `None`: the larger of 1.5 λ and [`REACH_TIMES_L`] l
    /// ([`BuildParams::max_distance`]).
    pub max_distance: Option<f64>,
    /// Largest vertical distance from a node to that sample (m); `None`: λ/2
    /// ([`BuildParams::height_band`]).
    pub height_band: Option<f64>,
    /// Nodes whose posterior std ([`super::gp::Prediction::std`]) is not
    /// below this are dropped (µT); `None`: [`DEFAULT_STD_FRACTION`] of the
    /// prior std of the field's variation ([`BuildParams::max_std`]).
    pub max_std: Option<f64>,
}

impl Default for BuildParams {
    fn default() -> Self {
        Self {
            hyper: Hyper::default(),
            basis: None,
            core: None,
            overlap: None,
            margin: None,
            lambda: 0.5,
            max_distance: None,
            height_band: None,
            max_std: None,
        }
    }
}

/// Largest [`BuildParams::basis`]: the normal equations of one tile hold a
/// few matrices of `basis²` doubles (0.5 GB each at this bound) per thread.
pub const MAX_BASIS: usize = 8192;

/// Largest basis [`BuildParams::basis_for`] chooses by itself: a tile then
/// costs about 0.5 s to factor on one core; a shorter length scale on a
/// large tile is held at this many functions (and the build says so).
pub const MAX_AUTO_BASIS: usize = 2000;

/// Fewest basis functions [`BuildParams::basis_for`] chooses. The count
/// of frequencies below `3.5 / l` on a tile sized from l is about 200; the
/// maps are better with more (the simulated atrium at the paper's l: 64–132
/// functions per tile recall 0.26, 256 recall 0.46; EXPERIMENTS.md 5.3).
/// 300 on 2 l tiles recalls within 0.01 of 500 and builds 1.5–4× faster
/// (a tile's Cholesky grows as the cube of the basis; BENCHMARKS.md 5.1).
pub const MIN_AUTO_BASIS: usize = 300;

/// Default tile core in length scales: a tile then holds the same number
/// of correlation lengths whatever l, so a fixed basis resolves it. The
/// fitted l of the simulated lab (0.25 m) on the paper's 5 × 5 × 2 m tiles
/// asked for far more functions than a tile can hold (recall 0.13); on
/// 2 l tiles with 500 functions, 1.00, and with 300 (EXPERIMENTS.md 5.3).
pub const CORE_TIMES_L: f64 = 2.0;

/// Default overlap in length scales (see [`CORE_TIMES_L`]).
pub const OVERLAP_TIMES_L: f64 = 0.8;

/// Default horizontal reach of the survey in length scales: the GP's
/// prediction holds about that far from the data (the simulated atrium,
/// whose query walks stray from the survey's path: recall 0.62 with l / 2,
/// 0.76 with 2 l, 0.85 with 3 l; EXPERIMENTS.md 5.3).
pub const REACH_TIMES_L: f64 = 3.0;

/// The highest frequency the basis must hold, in units of 1 / l: the field
/// (the potential's gradient) has the spectrum `ω⁴ exp(−ω² l² / 2)` per
/// shell, of which `ω l > 3.5` holds 3 % (a χ distribution with five
/// degrees of freedom).
pub const OMEGA_TIMES_L: f64 = 3.5;

/// Most tiles one map may solve (the simulated corridor's 168 k samples
/// and fitted l of 0.36 m make 4 289): each is a dense solve of hundreds
/// of basis functions.
const MAX_TILES: usize = 200_000;

/// Largest number of lattice nodes one tile may predict (about 800 MB of
/// intermediate results): guards against a `lambda` far too fine for the tiles.
const MAX_NODES_PER_TILE: f64 = 1e7;

/// Default of [`BuildParams::max_std`] as a fraction of the prior std of the
/// field's variation, `σ_SE / l` per component: nodes are kept where the
/// survey removed some of the prior variance. On the real walks the
/// posterior std is optimistic (held-out z-scores of RMS 1.2–1.4,
/// `docs/map_build_results.md`, "Real surveys"), so a tighter threshold
/// drops nodes of a single walked pass that are as good as the rest (the
/// library: 0.6 kept 488 of the walked band's 845 nodes and halved the
/// recall); the survey support ([`BuildParams::max_distance`],
/// [`BuildParams::height_band`]) is what keeps nodes near the data.
pub const DEFAULT_STD_FRACTION: f64 = 1.0;

impl BuildParams {
    /// The tile core in use (m).
    pub fn core(&self) -> Vector3<f64> {
        self.core
            .unwrap_or_else(|| Vector3::repeat(CORE_TIMES_L * self.hyper.length_scale()))
    }

    /// The tile overlap in use (m).
    pub fn overlap(&self) -> Vector3<f64> {
        self.overlap
            .unwrap_or_else(|| Vector3::repeat(OVERLAP_TIMES_L * self.hyper.length_scale()))
    }

    /// The Dirichlet margin in use (m).
    pub fn margin(&self) -> f64 {
        self.margin.unwrap_or(1.5 * self.hyper.length_scale())
    }

    /// The horizontal reach of the survey in use (m).
    pub fn max_distance(&self) -> f64 {
        self.max_distance
            .unwrap_or((1.5 * self.lambda).max(REACH_TIMES_L * self.hyper.length_scale()))
    }

    /// The vertical band around the surveyed heights in use (m).
    pub fn height_band(&self) -> f64 {
        self.height_band.unwrap_or(0.5 * self.lambda)
    }

    /// The std threshold in use (µT).
    pub fn max_std(&self) -> f64 {
        self.max_std
            .unwrap_or_else(|| DEFAULT_STD_FRACTION * (self.hyper.sigma2_se / self.hyper.l2).sqrt())
    }

    /// The basis size for a tile on `domain`: the given one, or the number
    /// of eigenfunctions with `ω ≤ 3.5 / l` ([`OMEGA_TIMES_L`]), at least
    /// [`MIN_AUTO_BASIS`] and at most [`MAX_AUTO_BASIS`].
    pub fn basis_for(&self, domain: &Domain) -> usize {
        self.basis.unwrap_or_else(|| {
            let omega = OMEGA_TIMES_L / self.hyper.length_scale();
            Basis::count_below(domain, omega, MAX_AUTO_BASIS).max(MIN_AUTO_BASIS)
        })
    }

    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<()> {
        self.hyper.validate()?;
        if let Some(b) = self.basis.filter(|&b| b == 0 || b > MAX_BASIS) {
            return Err(Error::param(
                "basis",
                format!("must be between 1 and {MAX_BASIS}, got {b}"),
            ));
        }
        for d in 0..3 {
            let (c, o) = (self.core()[d], self.overlap()[d]);
            if !(c.is_finite() && c > 0.0) {
                return Err(Error::param(
                    "core",
                    format!("sizes must be positive, got {:?}", self.core().as_slice()),
                ));
            }
            // Beyond the core size a tile's own ramps would overlap and the
            // weights would no longer be a partition of unity.
            if !(o.is_finite() && o >= 0.0 && o <= c) {
                return Err(Error::param(
                    "overlap",
                    format!(
                        "must be between 0 and the domain size on each axis, got {:?} for domain {:?}",
                        self.overlap().as_slice(),
                        self.core().as_slice()
                    ),
                ));
            }
        }
        non_negative("margin", self.margin())?;
        positive("lambda", self.lambda)?;
        // Each tile predicts the nodes of its blend box; refuse a step that
        // would ask for an absurd number of them rather than run out of memory.
        let blend = self.core() + self.overlap();
        let per_tile = blend.product() / self.lambda.powi(3);
        if per_tile > MAX_NODES_PER_TILE {
            return Err(Error::param(
                "lambda",
                format!(
                    "{} is too fine for the domain {:?}: about {per_tile:.0} lattice nodes per tile \
                     (at most {MAX_NODES_PER_TILE:.0})",
                    self.lambda,
                    self.core().as_slice()
                ),
            ));
        }
        if self.max_std().is_nan() || self.max_std() <= 0.0 {
            return Err(Error::param(
                "max_std",
                format!("must be positive, got {}", self.max_std()),
            ));
        }
        positive("max_distance", self.max_distance())?;
        non_negative("height_band", self.height_band())?;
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
            core: params.core(),
            overlap: params.overlap(),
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

    /// For each solved tile (a key of `tiles`), the indices of the `nodes`
    /// it predicts: those where its weight is positive, in node order.
    pub fn nodes_per_tile(
        &self,
        nodes: &[Vector3<f64>],
        tiles: &BTreeMap<TileKey, Vec<u32>>,
    ) -> BTreeMap<TileKey, Vec<u32>> {
        let mut out: BTreeMap<TileKey, Vec<u32>> = BTreeMap::new();
        for (n, p) in nodes.iter().enumerate() {
            for key in self.tiles_containing(p) {
                if tiles.contains_key(&key) && self.weight(key, p) > 0.0 {
                    out.entry(key).or_default().push(n as u32);
                }
            }
        }
        out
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

/// The Dirichlet box of a tile: the bounding box of its samples grown by the
/// survey's reach and band (where it may predict) but not beyond its blend
/// box, and of `nodes` (the lattice nodes it does predict), grown by the
/// margin. A tile with data at
/// one height gets a box only about `band + 2 · margin` tall, so its basis
/// spends its functions on the horizontal detail of a planar survey.
pub fn tile_domain(
    params: &BuildParams,
    tiling: &Tiling,
    key: TileKey,
    samples: &[PlacedSample],
    indices: &[u32],
    nodes: &[Vector3<f64>],
) -> Option<Domain> {
    let first = samples.get(*indices.first()? as usize)?.position;
    let (lo, hi) = indices
        .iter()
        .map(|&i| samples[i as usize].position)
        .fold((first, first), |(lo, hi), p| (lo.inf(&p), hi.sup(&p)));
    // Where the tile may predict: the samples' reach, within its blend box.
    let reach = params.max_distance();
    let pad = Vector3::new(reach, reach, params.height_band());
    let (blo, bhi) = tiling.blend_box(key);
    let (plo, phi) = ((lo - pad).sup(&blo).inf(&lo), (hi + pad).inf(&bhi).sup(&hi));
    let (lo, hi) = nodes
        .iter()
        .fold((plo, phi), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
    let margin = Vector3::repeat(params.margin().max(1e-3));
    Some(Domain::from_corners(lo - margin, hi + margin))
}

/// Accumulates and solves one tile on `domain`.
fn solve_tile(
    params: &BuildParams,
    domain: Domain,
    samples: &[PlacedSample],
    indices: &[u32],
    progress: &dyn Progress,
) -> Result<Posterior> {
    let basis = Basis::new(domain, params.basis_for(&domain))?;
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

/// The result of [`build_map`].
#[derive(Debug, Clone)]
pub struct BuiltMap {
    /// The map, with the `std` column, nodes in lattice order.
    pub map: MagneticMap,
    /// Number of tiles solved.
    pub tiles: usize,
    /// Lattice nodes predicted (those the survey covers) before the
    /// `max_std` filter.
    pub predicted: usize,
    /// Smallest and largest basis size of the tiles.
    pub basis: (usize, usize),
    /// Whether some tile's basis was held at [`MAX_AUTO_BASIS`] below what
    /// the length scale asks for.
    pub basis_capped: bool,
}

/// One tile's contribution to one node: `(Σ w·mean, Σ w·std, Σ w)`.
type Contribution = (Vector3<f64>, f64, f64);

/// The nodes the survey covers ([`Support`]), in lattice order.
pub fn covered_nodes(samples: &[PlacedSample], params: &BuildParams) -> Result<Vec<Vector3<f64>>> {
    let support = Support::new(
        samples,
        params.lambda,
        params.max_distance(),
        params.height_band(),
    )?;
    let candidates = support.candidates()?;
    Ok(candidates
        .into_par_iter()
        .filter(|p| support.covers(p))
        .collect())
}

/// Builds the map of `samples` (positions and fields in `w`): the lattice
/// nodes within the survey's reach and height band ([`covered_nodes`]),
/// each predicted by every solved tile whose blend box holds it, blended,
/// and kept where the posterior std is below [`BuildParams::max_std`].
pub fn build_map(
    samples: &[PlacedSample],
    params: &BuildParams,
    progress: &dyn Progress,
) -> Result<BuiltMap> {
    params.validate()?;
    let tiling = Tiling::new(params);
    let tiles = tiling.assign(samples)?;
    if tiles.len() > MAX_TILES {
        return Err(Error::param(
            if params.core.is_some() {
                "domain"
            } else {
                "l2"
            },
            format!(
                "tiles of {:?} m cut the survey into {} tiles (at most {MAX_TILES}): a \
                 length scale of {:.3} m is far too short for this survey",
                params.core().as_slice(),
                tiles.len(),
                params.hyper.length_scale()
            ),
        ));
    }
    let nodes = covered_nodes(samples, params)?;
    let blocks = tiling.nodes_per_tile(&nodes, &tiles);
    if let Some(n) = blocks
        .values()
        .map(Vec::len)
        .max()
        .filter(|&n| n as f64 > MAX_NODES_PER_TILE)
    {
        return Err(Error::param(
            "lambda",
            format!(
                "{} is too fine for the domain {:?}: {n} lattice nodes in one tile \
                 (at most {MAX_NODES_PER_TILE:.0})",
                params.lambda,
                params.core().as_slice()
            ),
        ));
    }
    let empty = Vec::new();
    let work: Vec<(TileKey, &Vec<u32>, &Vec<u32>)> = tiles
        .iter()
        .map(|(key, idx)| (*key, idx, blocks.get(key).unwrap_or(&empty)))
        .collect();
    let total: usize = work.iter().map(|(_, i, n)| i.len() + n.len()).sum();
    progress.start(total as u64);
    let per_tile: Vec<(Vec<Contribution>, usize, bool)> = work
        .par_iter()
        .map(|(key, idx, block)| {
            let points: Vec<Vector3<f64>> = block.iter().map(|&n| nodes[n as usize]).collect();
            let Some(domain) = tile_domain(params, &tiling, *key, samples, idx, &points) else {
                return Ok((Vec::new(), 0, false));
            };
            let m = params.basis_for(&domain);
            let capped = params.basis.is_none()
                && m >= MAX_AUTO_BASIS
                && Basis::count_below(
                    &domain,
                    OMEGA_TIMES_L / params.hyper.length_scale(),
                    MAX_AUTO_BASIS + 1,
                ) > MAX_AUTO_BASIS;
            let posterior = solve_tile(params, domain, samples, idx, progress)?;
            let predictions = posterior.predict_many(&points);
            drop(posterior);
            progress.advance(points.len() as u64);
            let contributions = points
                .iter()
                .zip(predictions)
                .map(|(p, (mean, std))| {
                    let w = tiling.weight(*key, p);
                    (mean * w, std * w, w)
                })
                .collect();
            Ok((contributions, m, capped))
        })
        .collect::<Result<_>>()?;
    // Sum in tile order (the order of `per_tile`), whatever the threads did.
    let mut sums: Vec<Contribution> = vec![(Vector3::zeros(), 0.0, 0.0); nodes.len()];
    let (mut lo, mut hi, mut capped) = (usize::MAX, 0, false);
    for ((_, _, block), (contributions, m, c)) in work.iter().zip(&per_tile) {
        if *m > 0 {
            lo = lo.min(*m);
            hi = hi.max(*m);
        }
        capped |= *c;
        for (&n, (m, s, w)) in block.iter().zip(contributions) {
            let e = &mut sums[n as usize];
            e.0 += m;
            e.1 += s;
            e.2 += w;
        }
    }
    let lo = lo.min(hi);
    let h = &params.hyper;
    let max_std = params.max_std();
    let mut map = MagneticMap {
        meta: super::MapMeta::lattice(params.lambda)
            .with("builder", "gp")
            .with_number("sigma2_lin", h.sigma2_lin)
            .with_number("sigma2_se", h.sigma2_se)
            .with_number("l2", h.l2)
            .with_number("sigma2_noise", h.sigma2_noise)
            .with(
                "basis",
                if lo == hi {
                    lo.to_string()
                } else {
                    format!("{lo}-{hi}")
                },
            )
            .with_number("max_distance", params.max_distance())
            .with_number("height_band", params.height_band())
            .with_number("max_std", max_std),
        ..MagneticMap::default()
    };
    let mut std = Vec::new();
    let mut predicted = 0;
    for (p, (m, s, w)) in nodes.iter().zip(sums) {
        if w <= 0.0 {
            continue;
        }
        predicted += 1;
        let s = s / w;
        if s < max_std {
            map.positions.push(*p);
            map.fields.push(m / w);
            std.push(s);
        }
    }
    map.std = Some(std);
    Ok(BuiltMap {
        map,
        tiles: tiles.len(),
        predicted,
        basis: (lo, hi),
        basis_capped: capped,
    })
}

/// All solved tiles of a build kept in memory, to predict anywhere the
/// survey covers (for tests and analysis; [`build_map`] streams them
/// instead).
#[derive(Debug, Clone)]
pub struct TiledGp {
    tiling: Tiling,
    tiles: Vec<(TileKey, Posterior)>,
}

impl TiledGp {
    /// Solves every tile holding data, each on its [`tile_domain`].
    pub fn fit(samples: &[PlacedSample], params: &BuildParams) -> Result<TiledGp> {
        params.validate()?;
        let tiling = Tiling::new(params);
        let tiles: Vec<(TileKey, Vec<u32>)> = tiling.assign(samples)?.into_iter().collect();
        let tiles = tiles
            .par_iter()
            .filter_map(|(key, idx)| {
                let domain = tile_domain(params, &tiling, *key, samples, idx, &[])?;
                Some(solve_tile(params, domain, samples, idx, &()).map(|p| (*key, p)))
            })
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
    /// whose Dirichlet box holds `x` has a positive weight there.
    pub fn predict(&self, x: &Vector3<f64>) -> Option<(Vector3<f64>, f64)> {
        let (mut m, mut s, mut w) = (Vector3::zeros(), 0.0, 0.0);
        for (key, posterior) in &self.tiles {
            let wt = self.tiling.weight(*key, x);
            if wt > 0.0 && posterior.basis().domain().contains(x) {
                let p = posterior.predict(x);
                m += p.mean * wt;
                s += p.std() * wt;
                w += wt;
            }
        }
        (w > 0.0).then(|| (m / w, s / w))
    }
}
