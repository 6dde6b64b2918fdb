//! The particle-filter baseline that the paper compares MagHT against
//! (section IV-C "Particle filter setup"): the bootstrap particle filter of
//! Solin et al. (2016), "Terrain navigation in the magnetic landscape",
//! with visual-inertial odometry in place of pedestrian dead reckoning.
//!
//! Each window (the same windows `[k·stride, k·stride + length]` as MagHT) is
//! filtered on its own, from a uniform prior, in time order:
//!
//! - **State** `X = (x, y, ψ)`: the sensor's horizontal position in the map
//!   frame `w` and the yaw ψ of `T_wa`, the rotation from the odometry frame
//!   `a` to `w` (the body's heading in `w` is ψ plus its heading in `a`, so
//!   this is the paper's state written relative to the odometry).
//! - **Height**: the paper's filter is 2-D, so z is not in the state. The
//!   sensor's height in `w` is a fixed walking height ([`PfParams::height`],
//!   by default the best-mapped height, [`best_mapped_height`]) plus the window's
//!   odometry z relative to its mean: the walk keeps its own ups and downs,
//!   and `T_wa`'s z is `height − mean z_a`.
//! - **Measurements**: the λ-down-sampled measurements of the window (the
//!   same smoothed fields MagHT uses), one update every
//!   `n = round(update_step / λ)` of them, counted back from the last one so
//!   that the filter always ends on the window's last measurement. With the
//!   default 1 m step a 12 m window gets 12 updates, so 6400 particles make
//!   about 77 000 map calls: the paper's "about 80 000".
//! - **Dynamics**: between two updates the odometry displacement `Δp_a`
//!   (horizontal part), rotated by each particle's ψ, plus Gaussian process
//!   noise that grows as the square root of the distance travelled (a random
//!   walk in position and in ψ).
//! - **Likelihood**: a Gaussian of standard deviation σ per component on the
//!   measured field rotated by ψ into `w` against the map field interpolated
//!   at the particle ([`Likelihood::Field`]), or on the yaw-invariant
//!   features `(|m_xy|, m_z)` as the paper describes its setup
//!   ([`Likelihood::Features`]). A constant floor is added (an outlier
//!   component, `exp(−floor²/2)`): a particle outside the map, or one hit by
//!   an outlier measurement, keeps a small weight instead of zero, which
//!   keeps the filter from collapsing on a few particles. The floor is also
//!   what lets the filter say `none`: where no place in the map explains the
//!   walk better than the floor, the weight stays with spread-out particles
//!   and the spread stays above the threshold (see [`PfParams::floor`]).
//! - **Initialisation**: positions uniform over the map's area at the walking
//!   height; ψ0 of each particle aligns the first measured horizontal field
//!   with the map's horizontal field at the particle ([`initial_yaw`]), plus
//!   Gaussian noise of the angular uncertainty `σ / |m_xy|` that σ implies;
//!   weights from the first measurement's likelihood.
//! - **Resampling**: stratified ([`stratified_resample`]) whenever the
//!   effective sample size falls below `0.5 N`.
//! - **Decision**: at the last measurement the filter has converged when the
//!   weighted standard deviations of x and y are both below 1 m; the window is
//!   then `found` with `T_wa` from the weighted-mean pose (circular mean of
//!   ψ), chosen so that it maps the odometry position of the last
//!   measurement onto the mean position: `t = p_w − Rz(ψ) p_a`. Otherwise it
//!   is `none`.
//!
//! Particles are stored as a structure of arrays and all buffers are reused
//! from window to window: no allocation happens per step. Windows run in
//! parallel (rayon), each serially on one thread with its own random stream
//! (ChaCha8 seeded by [`PfParams::seed`], stream = window index), so the
//! results do not depend on the number of threads, and the time of one
//! window is the one-core time the paper reports. The map lookups, nearly
//! all of the work, go through the map's [`FieldInterpolator`] (a node grid
//! for the nearest node, then its local harmonic model): one lookup costs a
//! fraction of a microsecond, where a reduced-rank Gaussian process map as
//! in the paper evaluates hundreds of basis functions per call.

use crate::error::{Error, Result};
use crate::localizer::WindowResult;
use crate::map::MagneticMap;
use crate::map::interp::FieldInterpolator;
use crate::params::Params;
use crate::recording::{Measurement, Recording, Window};
use crate::transform::{GravityTransform, wrap_angle};
use crate::validate::{count_within, fraction, non_negative, positive};
use nalgebra::Vector3;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::ops::Range;
use std::time::{Duration, Instant};

/// What the likelihood compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Likelihood {
    /// The full 3-D field, rotated into `w` by the particle's yaw: yaw is
    /// observed by every measurement.
    #[default]
    Field,
    /// The yaw-invariant features `(|m_xy|, m_z)` (the paper's wording of its
    /// setup, after Solin et al.): yaw is observed only through the shape of
    /// the walk.
    Features,
}

/// Parameters of the particle filter. Defaults follow the paper where it
/// gives a value (particles, ESS threshold, convergence threshold) and are
/// documented choices otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PfParams {
    /// Number of particles N. Paper: 1600 (pf1600) or 6400 (pf6400).
    pub particles: usize,
    /// Seed of the random streams; window k uses stream k of this seed.
    pub seed: u64,
    /// What the likelihood compares.
    pub likelihood: Likelihood,
    /// Measurement noise σ per field component (µT). The paper's map noise
    /// is σ_noise² = 2 µT²; 2 µT leaves room for sensor noise and map
    /// interpolation error (the paper too had to raise the filter's noise to
    /// keep particle diversity).
    pub sigma: f64,
    /// The likelihood floor, as a residual in units of σ: the likelihood is
    /// `exp(−r²/2σ²) + exp(−floor²/2)`, so a particle whose residual norm
    /// exceeds `floor · σ`, or that lies outside the map, gets about the
    /// likelihood of that residual instead of less.
    ///
    /// The floor is the filter's hypothesis "this measurement is not
    /// explained by the map": for a field spread σ_f about the map's mean,
    /// the density of a measurement at that mean is `(σ²/(σ² + σ_f²))^{3/2}`
    /// times that of a perfect match, which is `exp(−2.5²/2)` for
    /// σ_f ≈ 2.6 σ (5 µT for σ = 2 µT, a typical indoor anomaly). A lower floor (4 σ) lets a mediocre match in
    /// the wrong place beat it at every step: on the fixtures' foreign-map
    /// and cropped-map walks the filter then converges on two windows out of
    /// three instead of one in fifteen.
    pub floor: f64,
    /// Path length between measurement updates (m), rounded to a whole
    /// number of λ-measurements (at least one). 1 m matches the paper's map
    /// call count, and is about the field's correlation length (the paper's
    /// map has l_SE = 1.3 m): closer updates are not independent evidence,
    /// and treating them as such makes the filter overconfident (at 0.5 m the
    /// fixtures' false positives rise from about 7 % to about 40 %).
    pub update_step: f64,
    /// Position process noise (m per √m travelled), per horizontal axis.
    pub pos_noise: f64,
    /// Yaw process noise (rad per √m travelled).
    pub yaw_noise: f64,
    /// Walking height in the map frame (m) at the window's mean odometry
    /// height; `None`: the best-mapped height ([`best_mapped_height`]: on a
    /// map of several storeys, a storey, not the stairwell between them).
    pub height: Option<f64>,
    /// Resample when the effective sample size falls below this fraction of
    /// N. Paper: 0.5.
    pub resample_ess: f64,
    /// Converged when the weighted standard deviations of x and y are both
    /// below this (m). Paper: 1.
    pub converge_std: f64,
}

impl Default for PfParams {
    fn default() -> Self {
        Self {
            particles: 1600,
            seed: 0,
            likelihood: Likelihood::Field,
            sigma: 2.0,
            floor: 2.5,
            update_step: 1.0,
            pos_noise: 0.1,
            yaw_noise: 0.02,
            height: None,
            resample_ess: 0.5,
            converge_std: 1.0,
        }
    }
}

/// Most particles a filter may run (about 100 MB of state; the paper's
/// largest is 6 400).
pub const MAX_PARTICLES: usize = 1_000_000;

impl PfParams {
    /// Checks every parameter's range; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        count_within("particles", self.particles, 2, MAX_PARTICLES)?;
        positive("sigma", self.sigma)?;
        positive("floor", self.floor)?;
        positive("update_step", self.update_step)?;
        non_negative("pos_noise", self.pos_noise)?;
        non_negative("yaw_noise", self.yaw_noise)?;
        if let Some(h) = self.height
            && !h.is_finite()
        {
            return Err(Error::param(
                "height",
                format!("must be a finite number, got {h}"),
            ));
        }
        fraction("resample_ess", self.resample_ess)?;
        positive("converge_std", self.converge_std)
    }
}

/// The filter's outcome for one window: the shared [`WindowResult`] plus the
/// filter's own diagnostics.
///
/// In `result`, `samples` counts the measurement updates; `votes`,
/// `cluster_size` and `runner_up` are MagHT quantities and are 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PfWindow {
    /// The result in the contract's terms (status and `T_wa`).
    pub result: WindowResult,
    /// Weighted standard deviations of x and y at the last update (m); NaN
    /// when the window had no measurement.
    pub std_xy: [f64; 2],
    /// Effective sample size at the last update.
    pub ess: f64,
    /// Measurement updates (the initialisation included).
    pub updates: usize,
    /// Resampling steps.
    pub resamplings: usize,
    /// Map field evaluations (the initialisation's included).
    pub map_calls: usize,
    /// Time spent filtering this window on its thread (window extraction
    /// excluded, as MagHT's timing excludes `prepare`).
    pub elapsed: Duration,
}

/// The particle filter, prepared for one map: the map's field model, the
/// cells the prior samples from, and the parameters.
pub struct ParticleFilter {
    pf: PfParams,
    params: Params,
    interp: FieldInterpolator,
    /// Walking height in `w` (m).
    height: f64,
    /// Lower corners of the λ × λ cells whose centre is inside the map at
    /// the walking height: the uniform prior draws a cell, then a point in it.
    cells: Vec<[f64; 2]>,
    /// Cell side (m), = λ.
    cell: f64,
}

/// The particles of one window, as a structure of arrays, with the buffers
/// that resampling copies into. Reused from window to window.
#[derive(Default)]
struct Particles {
    x: Vec<f64>,
    y: Vec<f64>,
    yaw: Vec<f64>,
    w: Vec<f64>,
    idx: Vec<usize>,
    x2: Vec<f64>,
    y2: Vec<f64>,
    yaw2: Vec<f64>,
}

impl Particles {
    fn resize(&mut self, n: usize) {
        for v in [
            &mut self.x,
            &mut self.y,
            &mut self.yaw,
            &mut self.w,
            &mut self.x2,
            &mut self.y2,
            &mut self.yaw2,
        ] {
            v.resize(n, 0.0);
        }
        self.idx.resize(n, 0);
    }
}

/// The yaw ψ that rotates the horizontal part of `measured` (in `a`) onto
/// the horizontal part of `map_field` (in `w`): `Rz(ψ) m_xy ∥ b_xy`, same
/// direction. `None` when either field is (nearly) vertical and has no
/// horizontal direction.
pub fn initial_yaw(measured: &Vector3<f64>, map_field: &Vector3<f64>) -> Option<f64> {
    // 1 nT: far below any field a magnetometer measures, far above rounding.
    const MIN_HORIZONTAL: f64 = 1e-3;
    let (m, b) = (measured.xy().norm(), map_field.xy().norm());
    if !(m > MIN_HORIZONTAL && b > MIN_HORIZONTAL) {
        return None;
    }
    Some(wrap_angle(
        map_field.y.atan2(map_field.x) - measured.y.atan2(measured.x),
    ))
}

/// Stratified resampling: `out[i]` is the index of the particle that fills
/// slot `i`, drawn with one uniform number per stratum `[i/M, (i+1)/M)` of
/// the cumulative weights (M = `out.len()`). Each particle is expected
/// `M · w_i / Σw` times, with a lower variance than multinomial resampling.
/// The weights need not be normalised; they must be non-negative with a
/// positive, finite sum (otherwise `out` is filled with `0..M` cyclically,
/// so that callers never index out of range).
pub fn stratified_resample<R: Rng + ?Sized>(weights: &[f64], rng: &mut R, out: &mut [usize]) {
    let n = weights.len();
    let m = out.len();
    let total: f64 = weights.iter().sum();
    if n == 0 || !(total.is_finite() && total > 0.0) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = if n == 0 { 0 } else { i % n };
        }
        return;
    }
    let step = total / m as f64;
    let mut j = 0;
    let mut cumulative = weights[0];
    for (i, o) in out.iter_mut().enumerate() {
        let u = (i as f64 + rng.random::<f64>()) * step;
        // Rounding can leave the last cumulative sum just below `total`: the
        // `j + 1 < n` guard assigns such a slot to the last particle.
        while cumulative < u && j + 1 < n {
            j += 1;
            cumulative += weights[j];
        }
        *o = j;
    }
}

/// Rotates a vector about z by the yaw whose sine and cosine are given.
#[inline]
fn rotate(s: f64, c: f64, v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
}

/// The middle of the map's largest storey: the height a 2-D filter covers
/// best. A storey is a run of node heights, each within `lambda` of the
/// next, each holding at least half as many nodes as the fullest height;
/// the largest holds the most nodes (ties: the lower). On a one-storey map
/// this is the middle of its vertical extent, which on a building of
/// several would fall between the storeys (the simulated offices: a
/// stairwell of 11 m² at 3.1 m between two floors). `None` for an empty
/// map.
pub fn best_mapped_height(map: &MagneticMap, lambda: f64) -> Option<f64> {
    let mut z: Vec<f64> = map.positions.iter().map(|p| p.z).collect();
    z.sort_by(f64::total_cmp);
    // Distinct heights and their node counts, in increasing order.
    let levels: Vec<(f64, usize)> = z.chunk_by(|a, b| a == b).map(|c| (c[0], c.len())).collect();
    let fullest = levels.iter().map(|l| l.1).max()?;
    let full = |l: &(f64, usize)| 2 * l.1 >= fullest;
    levels
        .chunk_by(|a, b| full(a) && full(b) && b.0 - a.0 <= lambda)
        .filter(|storey| full(&storey[0]))
        .map(|storey| {
            let nodes: usize = storey.iter().map(|l| l.1).sum();
            (nodes, 0.5 * (storey[0].0 + storey[storey.len() - 1].0))
        })
        // The first of the largest: the lowest on a tie.
        .fold(None, |best: Option<(usize, f64)>, s| match best {
            Some(b) if b.0 >= s.0 => Some(b),
            _ => Some(s),
        })
        .map(|(_, height)| height)
}

impl ParticleFilter {
    /// Prepares `map` for the filter. `params` gives the lattice step λ (of
    /// the map and of the down-sampled measurements) and the window
    /// definition. Fails when a parameter is out of range or when the map has
    /// no node near the walking height.
    pub fn new(map: &MagneticMap, params: &Params, pf: PfParams) -> Result<ParticleFilter> {
        params.validate()?;
        pf.validate()?;
        let (lo, hi) = map.bounds().ok_or(Error::EmptyMap)?;
        let height = pf
            .height
            .or_else(|| best_mapped_height(map, params.lambda))
            .unwrap_or(0.5 * (lo.z + hi.z));
        let interp = FieldInterpolator::new(map, params.lambda);
        // The particles roam the whole map: fit every node's model now, on
        // all cores, rather than one at a time as particles reach them.
        interp.fit_all();
        let cell = params.lambda;
        let nx = ((hi.x - lo.x) / cell).floor() as usize + 1;
        let ny = ((hi.y - lo.y) / cell).floor() as usize + 1;
        // Cells are centred on the lattice columns' grid (half a cell below
        // the first node), so each node column owns one cell.
        let (x0, y0) = (lo.x - 0.5 * cell, lo.y - 0.5 * cell);
        let cells: Vec<[f64; 2]> = (0..nx)
            .flat_map(|i| (0..ny).map(move |j| [x0 + i as f64 * cell, y0 + j as f64 * cell]))
            .filter(|c| {
                let centre = Vector3::new(c[0] + 0.5 * cell, c[1] + 0.5 * cell, height);
                interp.field(&centre).is_some()
            })
            .collect();
        if cells.is_empty() {
            return Err(Error::param(
                "height",
                format!(
                    "{height:.3} m is not near any map node (the map spans z from {:.3} to {:.3} m): \
                     the particle filter walks at one height; choose one inside the map",
                    lo.z, hi.z
                ),
            ));
        }
        Ok(ParticleFilter {
            pf,
            params: *params,
            interp,
            height,
            cells,
            cell,
        })
    }

    /// The filter's parameters.
    pub fn pf_params(&self) -> &PfParams {
        &self.pf
    }

    /// The walking height in the map frame used for every window (m).
    pub fn height(&self) -> f64 {
        self.height
    }

    /// Area of the map the prior covers at the walking height (m²).
    pub fn prior_area(&self) -> f64 {
        self.cells.len() as f64 * self.cell * self.cell
    }

    /// Filters window `k` of `recording`.
    pub fn locate_window(&self, recording: &Recording, k: usize) -> PfWindow {
        self.locate(&recording.window(k, &self.params.windows()))
    }

    /// Filters every window of `recording`, in parallel over windows; the
    /// output is in window order and does not depend on the thread count.
    pub fn locate_all(&self, recording: &Recording) -> Vec<PfWindow> {
        self.locate_range(recording, 0..recording.window_count(&self.params.windows()))
    }

    /// Filters windows `range` of `recording` (indices past the last window
    /// give empty windows, which are `none`), in parallel like
    /// [`ParticleFilter::locate_all`]: a caller can process a long recording
    /// in chunks (for progress reports) and get the same results.
    pub fn locate_range(&self, recording: &Recording, range: Range<usize>) -> Vec<PfWindow> {
        range
            .into_par_iter()
            .map_init(Particles::default, |particles, k| {
                self.run(&recording.window(k, &self.params.windows()), particles)
            })
            .collect()
    }

    /// Filters one window on the calling thread.
    pub fn locate(&self, window: &Window) -> PfWindow {
        self.run(window, &mut Particles::default())
    }

    /// The measurements the filter updates on, in time order: every n-th,
    /// counted back from the last.
    fn schedule<'w>(&self, window: &'w Window) -> impl Iterator<Item = &'w Measurement> + use<'w> {
        let n = ((self.pf.update_step / self.params.lambda).round() as usize).max(1);
        let len = window.measurements.len();
        let first = if len == 0 { 0 } else { (len - 1) % n };
        window.measurements[first..].iter().step_by(n)
    }

    /// The likelihood of `measured` (in `a`) for a particle of yaw
    /// (sin, cos) whose map field is `map_field`, floor included.
    #[inline]
    fn likelihood(
        &self,
        s: f64,
        c: f64,
        measured: &Vector3<f64>,
        map_field: Option<Vector3<f64>>,
        inv_two_var: f64,
        floor: f64,
    ) -> f64 {
        let Some(b) = map_field else {
            return floor;
        };
        let r2 = match self.pf.likelihood {
            Likelihood::Field => (rotate(s, c, measured) - b).norm_squared(),
            Likelihood::Features => {
                let dxy = measured.xy().norm() - b.xy().norm();
                let dz = measured.z - b.z;
                dxy * dxy + dz * dz
            }
        };
        (-r2 * inv_two_var).exp() + floor
    }

    fn run(&self, window: &Window, p: &mut Particles) -> PfWindow {
        let start = Instant::now();
        let n = self.pf.particles;
        let mut rng = ChaCha8Rng::seed_from_u64(self.pf.seed);
        rng.set_stream(window.index as u64);
        let inv_two_var = 0.5 / (self.pf.sigma * self.pf.sigma);
        let floor = (-0.5 * self.pf.floor * self.pf.floor).exp();
        let mut out = PfWindow {
            result: WindowResult {
                window: window.index,
                t_start: window.t_start,
                t_end: window.t_end,
                pose: None,
                samples: 0,
                votes: 0,
                cluster_size: 0,
                runner_up: 0,
                confidence: None,
            },
            std_xy: [f64::NAN; 2],
            ess: 0.0,
            updates: 0,
            resamplings: 0,
            map_calls: 0,
            elapsed: Duration::ZERO,
        };
        let mut schedule = self.schedule(window);
        let Some(first) = schedule.next() else {
            out.elapsed = start.elapsed();
            return out;
        };
        p.resize(n);

        out.map_calls += self.initialise(first, p, &mut rng, inv_two_var, floor);
        out.updates = 1;
        let mut prev = first;
        let mut ess = self.normalise(p);
        for m in schedule {
            if ess < self.pf.resample_ess * n as f64 {
                self.resample(p, &mut rng);
                out.resamplings += 1;
            }
            let d = m.position - prev.position;
            let travelled = d.norm().sqrt();
            let (sigma_pos, sigma_yaw) =
                (self.pf.pos_noise * travelled, self.pf.yaw_noise * travelled);
            let z = self.height + m.position.z;
            for i in 0..n {
                let yaw = p.yaw[i] + sigma_yaw * rng.sample::<f64, _>(StandardNormal);
                let (s, c) = yaw.sin_cos();
                let x =
                    p.x[i] + c * d.x - s * d.y + sigma_pos * rng.sample::<f64, _>(StandardNormal);
                let y =
                    p.y[i] + s * d.x + c * d.y + sigma_pos * rng.sample::<f64, _>(StandardNormal);
                let field = self.interp.field(&Vector3::new(x, y, z));
                p.x[i] = x;
                p.y[i] = y;
                p.yaw[i] = yaw;
                p.w[i] *= self.likelihood(s, c, &m.field, field, inv_two_var, floor);
            }
            out.map_calls += n;
            out.updates += 1;
            ess = self.normalise(p);
            prev = m;
        }
        out.ess = ess;
        out.result.samples = out.updates;

        // The weighted-mean pose at the last measurement and its spread.
        let (mut mx, mut my, mut ms, mut mc) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let w = p.w[i];
            mx += w * p.x[i];
            my += w * p.y[i];
            let (s, c) = p.yaw[i].sin_cos();
            ms += w * s;
            mc += w * c;
        }
        let (mut vx, mut vy) = (0.0, 0.0);
        for i in 0..n {
            let w = p.w[i];
            vx += w * (p.x[i] - mx) * (p.x[i] - mx);
            vy += w * (p.y[i] - my) * (p.y[i] - my);
        }
        out.std_xy = [vx.sqrt(), vy.sqrt()];
        let converged = out.std_xy.iter().all(|s| *s < self.pf.converge_std);
        if converged && (ms != 0.0 || mc != 0.0) {
            let yaw = ms.atan2(mc);
            let p_a = window.origin + prev.position;
            let rotated = rotate(yaw.sin(), yaw.cos(), &p_a);
            // p_w.z = height + (z_a − mean z_a): T_wa's z is height − mean z_a.
            out.result.pose = Some(GravityTransform::new(
                mx - rotated.x,
                my - rotated.y,
                self.height - window.origin.z,
                yaw,
            ));
        }
        out.elapsed = start.elapsed();
        out
    }

    /// Draws the prior: positions uniform over the map at the walking
    /// height, yaw aligned on the first measured horizontal field (plus the
    /// noise σ implies), weights from the first measurement's likelihood
    /// (not normalised). Returns the number of map calls.
    fn initialise(
        &self,
        first: &Measurement,
        p: &mut Particles,
        rng: &mut ChaCha8Rng,
        inv_two_var: f64,
        floor: f64,
    ) -> usize {
        let mut calls = 0;
        let z = self.height + first.position.z;
        let yaw_spread = (self.pf.sigma / first.field.xy().norm()).min(PI);
        for i in 0..p.x.len() {
            let mut field = None;
            let (mut x, mut y) = (0.0, 0.0);
            // A cell's centre is inside the map; points near its corners may
            // not be. A few redraws keep the prior uniform over the map.
            for _ in 0..16 {
                let c = self.cells[rng.random_range(0..self.cells.len())];
                x = c[0] + self.cell * rng.random::<f64>();
                y = c[1] + self.cell * rng.random::<f64>();
                calls += 1;
                field = self.interp.field(&Vector3::new(x, y, z));
                if field.is_some() {
                    break;
                }
            }
            let yaw = match field.and_then(|b| initial_yaw(&first.field, &b)) {
                Some(aligned) => {
                    wrap_angle(aligned + yaw_spread * rng.sample::<f64, _>(StandardNormal))
                }
                None => rng.random_range(-PI..PI),
            };
            let (s, c) = yaw.sin_cos();
            p.x[i] = x;
            p.y[i] = y;
            p.yaw[i] = yaw;
            p.w[i] = self.likelihood(s, c, &first.field, field, inv_two_var, floor);
        }
        calls
    }

    /// Normalises the weights to sum 1 and returns the effective sample size
    /// `1 / Σw²`. The likelihood floor keeps the sum positive; should it ever
    /// not be (NaN input), the weights are reset to uniform.
    fn normalise(&self, p: &mut Particles) -> f64 {
        let total: f64 = p.w.iter().sum();
        let n = p.w.len() as f64;
        if !(total.is_finite() && total > 0.0) {
            p.w.fill(1.0 / n);
            return n;
        }
        let inv = 1.0 / total;
        let mut sq = 0.0;
        for w in &mut p.w {
            *w *= inv;
            sq += *w * *w;
        }
        1.0 / sq
    }

    /// Stratified resampling into the spare buffers, then a swap.
    fn resample(&self, p: &mut Particles, rng: &mut ChaCha8Rng) {
        stratified_resample(&p.w, rng, &mut p.idx);
        for (i, &j) in p.idx.iter().enumerate() {
            p.x2[i] = p.x[j];
            p.y2[i] = p.y[j];
            p.yaw2[i] = p.yaw[j];
        }
        std::mem::swap(&mut p.x, &mut p.x2);
        std::mem::swap(&mut p.y, &mut p.y2);
        std::mem::swap(&mut p.yaw, &mut p.yaw2);
        let uniform = 1.0 / p.w.len() as f64;
        p.w.fill(uniform);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::room::{dipole_field, lattice_map};
    use crate::transform::angle_diff;

    const WEIGHTS: [f64; 6] = [0.05, 0.3, 0.0, 0.15, 0.42, 0.08];

    fn counts(idx: &[usize], n: usize) -> Vec<usize> {
        let mut c = vec![0; n];
        for &i in idx {
            c[i] += 1;
        }
        c
    }

    #[test]
    fn stratified_resampling_is_unbiased_with_low_variance() {
        let (n, m, runs) = (WEIGHTS.len(), 50, 20_000);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut out = vec![0; m];
        let mut sum = vec![0.0; n];
        let mut sum_sq = vec![0.0; n];
        // The same draws through multinomial resampling (independent
        // inverse-CDF draws), for the variance comparison.
        let mut multi_sq = vec![0.0; n];
        let cdf: Vec<f64> = WEIGHTS
            .iter()
            .scan(0.0, |c, w| {
                *c += w;
                Some(*c)
            })
            .collect();
        for _ in 0..runs {
            // Unnormalised weights: the function must normalise.
            let scaled: Vec<f64> = WEIGHTS.iter().map(|w| 3.0 * w).collect();
            stratified_resample(&scaled, &mut rng, &mut out);
            let c = counts(&out, n);
            let mut mc = vec![0usize; n];
            for _ in 0..m {
                let u: f64 = rng.random();
                mc[cdf.partition_point(|&c| c < u).min(n - 1)] += 1;
            }
            for i in 0..n {
                let e = m as f64 * WEIGHTS[i];
                sum[i] += c[i] as f64;
                sum_sq[i] += (c[i] as f64 - e).powi(2);
                multi_sq[i] += (mc[i] as f64 - e).powi(2);
                // Stratification: a particle's count never strays more than
                // two from its expectation (one stratum per 1/M of weight).
                assert!((c[i] as f64 - e).abs() <= 2.0, "particle {i}: {c:?}");
            }
            assert_eq!(c[2], 0, "a zero-weight particle was drawn");
        }
        for i in 0..n {
            let mean = sum[i] / runs as f64;
            let e = m as f64 * WEIGHTS[i];
            // The standard error of the mean is below 0.01 here.
            assert!(
                (mean - e).abs() < 0.03,
                "particle {i}: mean {mean}, expected {e}"
            );
            if WEIGHTS[i] > 0.0 {
                let (var, multi) = (sum_sq[i] / runs as f64, multi_sq[i] / runs as f64);
                assert!(
                    var < 0.5 * multi,
                    "particle {i}: variance {var} vs multinomial {multi}"
                );
            }
        }
    }

    #[test]
    fn stratified_resampling_is_deterministic_and_safe() {
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut out = vec![0; 40];
            stratified_resample(&WEIGHTS, &mut rng, &mut out);
            out
        };
        assert_eq!(draw(9), draw(9));
        assert_ne!(draw(9), draw(10));
        assert!(draw(9).windows(2).all(|w| w[0] <= w[1]), "slots are sorted");
        // Degenerate weights never index out of range.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut out = vec![7; 5];
        stratified_resample(&[0.0, 0.0], &mut rng, &mut out);
        assert_eq!(out, [0, 1, 0, 1, 0]);
        stratified_resample(&[f64::NAN, 1.0], &mut rng, &mut out);
        assert!(out.iter().all(|&i| i < 2));
        // One dominant weight takes every slot.
        stratified_resample(&[0.0, 1.0, 0.0], &mut rng, &mut out);
        assert_eq!(out, [1; 5]);
    }

    #[test]
    fn initial_yaw_aligns_the_horizontal_fields() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..1000 {
            let v = |rng: &mut ChaCha8Rng| {
                Vector3::new(
                    rng.random_range(-30.0..30.0),
                    rng.random_range(-30.0..30.0),
                    rng.random_range(-50.0..50.0),
                )
            };
            let (m, b) = (v(&mut rng), v(&mut rng));
            let yaw = initial_yaw(&m, &b).unwrap();
            let r = rotate(yaw.sin(), yaw.cos(), &m);
            // Same direction: zero cross product, positive dot product.
            let cross = r.x * b.y - r.y * b.x;
            assert!(cross.abs() < 1e-9 * r.xy().norm() * b.xy().norm());
            assert!(r.x * b.x + r.y * b.y > 0.0);
            assert_eq!(r.z, m.z);
        }
        let vertical = Vector3::new(0.0, 0.0, -40.0);
        assert!(initial_yaw(&vertical, &Vector3::new(1.0, 0.0, 0.0)).is_none());
        assert!(initial_yaw(&Vector3::new(1.0, 0.0, 0.0), &vertical).is_none());
    }

    #[test]
    fn the_default_height_is_a_storey_not_the_stairwell() {
        // Two 10 m storeys 3.5 m apart joined by a 1 m² stairwell: the
        // middle of the map's vertical extent lies in the stairwell.
        let field = dipole_field(4, 10.0, 10);
        let lower = lattice_map(&field, 10.0, (0.75, 1.75), 0.5);
        let upper = lattice_map(&field, 10.0, (4.25, 5.25), 0.5);
        let stairs = lattice_map(&field, 1.0, (2.25, 3.75), 0.5);
        let mut map = lower.clone();
        for m in [&upper, &stairs] {
            map.positions.extend(&m.positions);
            map.fields.extend(&m.fields);
        }
        let filter = ParticleFilter::new(&map, &Params::default(), PfParams::default()).unwrap();
        // Both storeys hold the same nodes: the lower one, in its middle.
        assert!(
            (filter.height() - 1.25).abs() < 1e-12,
            "{}",
            filter.height()
        );
        assert!(filter.prior_area() > 90.0, "{}", filter.prior_area());
        // With the upper storey larger, the filter walks there.
        let big = lattice_map(&field, 12.0, (4.25, 5.25), 0.5);
        let mut map = lower.clone();
        for m in [&big, &stairs] {
            map.positions.extend(&m.positions);
            map.fields.extend(&m.fields);
        }
        assert_eq!(best_mapped_height(&map, 0.5), Some(4.75));
        // One storey: the middle of the map's vertical extent.
        assert_eq!(best_mapped_height(&lower, 0.5), Some(1.25));
        assert_eq!(
            best_mapped_height(&MagneticMap::new(vec![], vec![]), 0.5),
            None
        );
        // A given height is kept.
        let pf = PfParams {
            height: Some(3.0),
            ..PfParams::default()
        };
        let filter = ParticleFilter::new(&map, &Params::default(), pf).unwrap();
        assert_eq!(filter.height(), 3.0);
        assert!(filter.prior_area() < 5.0, "{}", filter.prior_area());
    }

    #[test]
    fn prior_is_uniform_over_the_map_with_aligned_yaw() {
        let field = dipole_field(4, 10.0, 10);
        let map = lattice_map(&field, 10.0, (0.75, 1.75), 0.5);
        let pf = PfParams {
            particles: 4000,
            ..PfParams::default()
        };
        let filter = ParticleFilter::new(&map, &Params::default(), pf).unwrap();
        assert!((filter.height() - 1.25).abs() < 1e-12);
        let first = Measurement {
            position: Vector3::new(0.0, 0.0, 0.1),
            field: Vector3::new(12.0, -15.0, -40.0),
        };
        let mut p = Particles::default();
        p.resize(pf.particles);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        filter.initialise(&first, &mut p, &mut rng, 0.125, 0.0);
        let spread = pf.sigma / first.field.xy().norm();
        let mut misalignment = Vector3::<f64>::zeros();
        let mut quadrants = [0usize; 4];
        for i in 0..pf.particles {
            let z = filter.height() + first.position.z;
            let b = filter
                .interp
                .field(&Vector3::new(p.x[i], p.y[i], z))
                .expect("particles start inside the map");
            let r = rotate(p.yaw[i].sin(), p.yaw[i].cos(), &first.field);
            let e = angle_diff(b.y.atan2(b.x), r.y.atan2(r.x));
            // Aligned up to the Gaussian noise: nothing beyond 5 σ.
            assert!(e.abs() < 5.0 * spread, "particle {i}: {e} rad off");
            misalignment += Vector3::new(e, e * e, 1.0);
            quadrants[(p.x[i] > 5.0) as usize * 2 + (p.y[i] > 5.0) as usize] += 1;
        }
        let mean = misalignment.x / misalignment.z;
        let std = (misalignment.y / misalignment.z - mean * mean).sqrt();
        assert!(mean.abs() < 0.1 * spread, "mean misalignment {mean}");
        assert!(
            (std / spread - 1.0).abs() < 0.1,
            "std {std} for σ_ψ {spread}"
        );
        // Uniform in position: each quadrant of the 10 m map holds a quarter.
        for q in quadrants {
            assert!(
                (q as f64 / pf.particles as f64 - 0.25).abs() < 0.03,
                "{quadrants:?}"
            );
        }
    }

    #[test]
    fn params_are_validated_and_serialised() {
        let ok = PfParams::default();
        assert!(ok.validate().is_ok());
        let json = serde_json::to_string(&ok).unwrap();
        assert!(json.contains("\"particles\":1600") && json.contains("\"likelihood\":\"field\""));
        for bad in [
            PfParams { particles: 1, ..ok },
            PfParams { sigma: 0.0, ..ok },
            PfParams {
                update_step: f64::NAN,
                ..ok
            },
            PfParams {
                pos_noise: -1.0,
                ..ok
            },
            PfParams {
                resample_ess: 1.5,
                ..ok
            },
            PfParams {
                height: Some(f64::INFINITY),
                ..ok
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        // A walking height the map does not reach is an error, not a panic.
        let field = dipole_field(4, 10.0, 10);
        let map = lattice_map(&field, 10.0, (0.75, 1.75), 0.5);
        let high = PfParams {
            height: Some(20.0),
            ..ok
        };
        assert!(ParticleFilter::new(&map, &Params::default(), high).is_err());
        assert!(ParticleFilter::new(&MagneticMap::default(), &Params::default(), ok).is_err());
    }
}
