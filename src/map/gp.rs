//! The reduced-rank Gaussian process of Solin et al. (2018), "Modeling and
//! interpolation of the ambient magnetic field by Gaussian processes", as the
//! paper uses it to build its maps (section IV-A, "Magnetic map").
//!
//! # Model
//! The field is the negative gradient of a scalar potential,
//! `B = −∇φ` (a curl-free field, as a static field outside its sources is),
//! and the potential is a Gaussian process with kernel
//!
//! ```text
//! k(x, x') = σ²_lin x·x' + σ²_SE exp(−|x − x'|² / (2 l²)).
//! ```
//!
//! The linear part is exactly a constant field: `φ = −x·B₀` with
//! `B₀ ~ N(0, σ²_lin I₃)`, so it enters the design matrix as three columns of
//! the identity. The squared-exponential part is approximated on a box
//! `Ω = c + [−L₁, L₁] × [−L₂, L₂] × [−L₃, L₃]` by the Laplacian's Dirichlet
//! eigenfunctions (Solin & Särkkä 2020, Hilbert-space method, as in Solin et al.
//! 2018):
//!
//! ```text
//! φ_j(x) = Π_d L_d^{−1/2} sin(π n_jd (x_d − c_d + L_d) / (2 L_d)),
//! λ_j    = Σ_d (π n_jd / (2 L_d))²,
//! k_SE(x, x') ≈ Σ_j S(√λ_j) φ_j(x) φ_j(x'),
//! S(ω)   = σ²_SE (2π l²)^{3/2} exp(−ω² l² / 2)      (3-D SE spectral density),
//! ```
//!
//! keeping the `m` index triples `n_j ∈ {1, 2, …}³` of smallest `λ_j`. One
//! field sample then gives three rows of the design matrix `Φ` (one per
//! component): `[e_d | −∂φ_1/∂x_d … −∂φ_m/∂x_d]`, with weights
//! `w = (B₀, w_1 … w_m) ~ N(0, Λ)`, `Λ = diag(σ²_lin I₃, S(√λ_1) … S(√λ_m))`.
//!
//! # Solving
//! The posterior is `w | y ~ N(A⁻¹Φᵀy, σ²_noise A⁻¹)` with
//! `A = ΦᵀΦ + σ²_noise Λ⁻¹`. Only `ΦᵀΦ`, `Φᵀy` and `yᵀy` are needed, and they
//! do not depend on the hyperparameters, so [`NormalEquations`] accumulates
//! them sample by sample (in small batches, for cache-friendly matrix
//! products) and never stores `Φ`: memory is `O(m²)` whatever the number of
//! samples. For conditioning, the solve uses the whitened weights
//! `w = Λ^{1/2} w̃`, whose system matrix `Λ^{1/2} ΦᵀΦ Λ^{1/2} + σ²_noise I`
//! has all eigenvalues ≥ σ²_noise, instead of `A` whose `Λ⁻¹` spans many
//! orders of magnitude.

use crate::error::{Error, Result};
use nalgebra::{Cholesky, DMatrix, DVector, Dyn, Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Number of constant-field (linear kernel) weights ahead of the basis weights.
pub const LINEAR_WEIGHTS: usize = 3;

/// The GP hyperparameters (µT², m²). Defaults are the paper's (section IV-A).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Hyper {
    /// σ²_lin: prior variance of each component of the constant field (µT²). Paper: 650.
    pub sigma2_lin: f64,
    /// σ²_SE: magnitude of the squared-exponential potential kernel (µT²·m²,
    /// quoted as µT² in the paper). Paper: 200.
    pub sigma2_se: f64,
    /// l²_SE: squared length scale of the SE kernel (m²). Paper: 1.69.
    pub l2: f64,
    /// σ²_noise: variance of the measurement noise on each field component (µT²). Paper: 2.
    pub sigma2_noise: f64,
}

impl Default for Hyper {
    fn default() -> Self {
        Self {
            sigma2_lin: 650.0,
            sigma2_se: 200.0,
            l2: 1.69,
            sigma2_noise: 2.0,
        }
    }
}

impl Hyper {
    /// Checks that every hyperparameter is finite and positive.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("sigma2_lin", self.sigma2_lin),
            ("sigma2_se", self.sigma2_se),
            ("l2", self.l2),
            ("sigma2_noise", self.sigma2_noise),
        ] {
            crate::validate::positive(name, v)?;
        }
        Ok(())
    }

    /// The SE length scale l (m).
    pub fn length_scale(&self) -> f64 {
        self.l2.sqrt()
    }

    /// The 3-D SE spectral density `S(ω) = σ²_SE (2π l²)^{3/2} exp(−ω² l² / 2)`.
    pub fn spectral_density(&self, omega: f64) -> f64 {
        self.sigma2_se * (2.0 * PI * self.l2).powf(1.5) * (-0.5 * omega * omega * self.l2).exp()
    }

    /// The exact SE part of the potential kernel, `σ²_SE exp(−|x − x'|² / (2l²))`.
    pub fn se_kernel(&self, x: &Vector3<f64>, y: &Vector3<f64>) -> f64 {
        self.sigma2_se * (-(x - y).norm_squared() / (2.0 * self.l2)).exp()
    }

    /// The exact prior covariance of the field between `x` and `y` implied by
    /// the full kernel: `σ²_lin I + ∇_x ∇_yᵀ k_SE(x, y)`, where for
    /// `r = x − y`, `∇_x ∇_yᵀ k_SE = k_SE(x, y) (I − r rᵀ / l²) / l²`.
    pub fn field_covariance(&self, x: &Vector3<f64>, y: &Vector3<f64>) -> Matrix3<f64> {
        let r = x - y;
        let k = self.se_kernel(x, y);
        Matrix3::identity() * self.sigma2_lin
            + (Matrix3::identity() - r * r.transpose() / self.l2) * (k / self.l2)
    }
}

/// The box `Ω = center + [−half, half]` on which the Dirichlet basis lives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Domain {
    /// Centre of the box (m, frame w).
    pub center: Vector3<f64>,
    /// Half-extents `(L₁, L₂, L₃)` (m), all positive.
    pub half: Vector3<f64>,
}

impl Domain {
    /// The box with corners `min` and `max`.
    pub fn from_corners(min: Vector3<f64>, max: Vector3<f64>) -> Self {
        Self {
            center: (min + max) / 2.0,
            half: (max - min) / 2.0,
        }
    }

    /// Whether `p` lies inside the closed box.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|d| (p[d] - self.center[d]).abs() <= self.half[d])
    }
}

/// The `m` Dirichlet Laplacian eigenfunctions of a [`Domain`] with the
/// smallest eigenvalues, and their evaluation.
#[derive(Debug, Clone)]
pub struct Basis {
    domain: Domain,
    /// Index triples `n_j` (each ≥ 1), by increasing eigenvalue.
    modes: Vec<[u32; 3]>,
    /// `√λ_j`, the angular frequency of each mode (rad/m).
    omega: Vec<f64>,
    /// Largest index used on each axis.
    n_max: [usize; 3],
}

impl Basis {
    /// The `m` eigenfunctions of `domain` with the smallest eigenvalues.
    /// Ties (degenerate eigenvalues, e.g. on a square box) are broken by the
    /// index triple, so the choice is deterministic.
    pub fn new(domain: Domain, m: usize) -> Result<Basis> {
        crate::validate::at_least("basis", m, 1)?;
        if !(0..3).all(|d| domain.half[d].is_finite() && domain.half[d] > 0.0) {
            return Err(Error::param(
                "domain",
                format!(
                    "half-extents must be positive, got {:?}",
                    domain.half.as_slice()
                ),
            ));
        }
        // Frequency step per index on each axis: ω_d = π n / (2 L_d).
        let k: [f64; 3] = std::array::from_fn(|d| PI / (2.0 * domain.half[d]));
        // The modes below ω fill an octant of an ellipsoid in index space:
        // about ω³ · 8 L₁L₂L₃ / (6π²) of them. Start just above that estimate
        // and widen until there are at least m.
        let volume = 8.0 * domain.half.x * domain.half.y * domain.half.z;
        let mut omega_cut = (6.0 * PI * PI * m as f64 / volume).cbrt() * 1.1
            + k.iter().cloned().fold(0.0, f64::max) * 2.0;
        let mut modes = loop {
            let mut found: Vec<(f64, [u32; 3])> = Vec::new();
            let c2 = omega_cut * omega_cut;
            let n1_max = (omega_cut / k[0]).floor() as u32;
            for n1 in 1..=n1_max {
                let e1 = (k[0] * n1 as f64).powi(2);
                let mut n2 = 1u32;
                while e1 + (k[1] * n2 as f64).powi(2) <= c2 {
                    let e2 = e1 + (k[1] * n2 as f64).powi(2);
                    let mut n3 = 1u32;
                    while e2 + (k[2] * n3 as f64).powi(2) <= c2 {
                        found.push((e2 + (k[2] * n3 as f64).powi(2), [n1, n2, n3]));
                        n3 += 1;
                    }
                    n2 += 1;
                }
            }
            if found.len() >= m {
                break found;
            }
            omega_cut *= 1.25;
        };
        modes.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        modes.truncate(m);
        let n_max =
            std::array::from_fn(|d| modes.iter().map(|(_, n)| n[d]).max().unwrap_or(1) as usize);
        Ok(Basis {
            domain,
            omega: modes.iter().map(|(e, _)| e.sqrt()).collect(),
            modes: modes.into_iter().map(|(_, n)| n).collect(),
            n_max,
        })
    }

    /// How many Dirichlet eigenfunctions of `domain` have an angular
    /// frequency `√λ_j` of at most `omega` (rad/m): the basis size that
    /// represents the SE spectrum up to `omega` (see
    /// [`super::build::BuildParams::basis_for`]). Counted exactly, by
    /// enumerating the index triples; saturates at `limit`.
    pub fn count_below(domain: &Domain, omega: f64, limit: usize) -> usize {
        let k: [f64; 3] = std::array::from_fn(|d| PI / (2.0 * domain.half[d]));
        let c2 = omega * omega;
        let mut count = 0usize;
        let mut n1 = 1u32;
        while (k[0] * n1 as f64).powi(2) <= c2 {
            let e1 = (k[0] * n1 as f64).powi(2);
            let mut n2 = 1u32;
            while e1 + (k[1] * n2 as f64).powi(2) <= c2 {
                let e2 = e1 + (k[1] * n2 as f64).powi(2);
                // n3 from 1 to the largest with e2 + (k3 n3)² ≤ ω².
                let n3 = ((c2 - e2).sqrt() / k[2]).floor() as usize;
                // The count falls with n2 (and with n1): once a pair has
                // no n3, no later one has, so stop there instead of
                // visiting millions of empty pairs (a short l on a thin
                // box).
                if n3 == 0 {
                    break;
                }
                count += n3;
                if count >= limit {
                    return limit;
                }
                n2 += 1;
            }
            if n2 == 1 {
                break;
            }
            n1 += 1;
        }
        count
    }

    /// Number of basis functions m.
    pub fn len(&self) -> usize {
        self.modes.len()
    }

    /// Whether there are no basis functions (never, for a constructed basis).
    pub fn is_empty(&self) -> bool {
        self.modes.is_empty()
    }

    /// Number of weights of the full model: the constant field plus the basis.
    pub fn weights(&self) -> usize {
        LINEAR_WEIGHTS + self.len()
    }

    /// The box the basis lives on.
    pub fn domain(&self) -> &Domain {
        &self.domain
    }

    /// The index triples `n_j`, by increasing eigenvalue.
    pub fn modes(&self) -> &[[u32; 3]] {
        &self.modes
    }

    /// `√λ_j` for each basis function (rad/m).
    pub fn frequencies(&self) -> &[f64] {
        &self.omega
    }

    /// Prior variances of all weights: `σ²_lin` for the three constant-field
    /// weights, then `S(√λ_j)` for each basis function (the diagonal of Λ).
    pub fn prior_variances(&self, hyper: &Hyper) -> DVector<f64> {
        DVector::from_iterator(
            self.weights(),
            std::iter::repeat_n(hyper.sigma2_lin, LINEAR_WEIGHTS)
                .chain(self.omega.iter().map(|&w| hyper.spectral_density(w))),
        )
    }

    /// `sin(n θ_d)` and `cos(n θ_d)` for n = 0..=n_max_d on each axis, with
    /// `θ_d = π (x_d − c_d + L_d) / (2 L_d)`, and the per-axis frequency step.
    fn trig(&self, x: &Vector3<f64>) -> [(Vec<f64>, Vec<f64>, f64); 3] {
        std::array::from_fn(|d| {
            let k = PI / (2.0 * self.domain.half[d]);
            let theta = k * (x[d] - self.domain.center[d] + self.domain.half[d]);
            let (s, c) = (0..=self.n_max[d])
                .map(|n| (n as f64 * theta).sin_cos())
                .unzip();
            (s, c, k)
        })
    }

    fn scale(&self) -> f64 {
        1.0 / (self.domain.half.x * self.domain.half.y * self.domain.half.z).sqrt()
    }

    /// The basis functions `φ_j(x)` (length m) — the potential, for checking
    /// the kernel approximation.
    pub fn potential(&self, x: &Vector3<f64>, out: &mut [f64]) {
        let [(s1, _, _), (s2, _, _), (s3, _, _)] = self.trig(x);
        let scale = self.scale();
        for (o, n) in out.iter_mut().zip(&self.modes) {
            let [a, b, c] = n.map(|v| v as usize);
            *o = scale * s1[a] * s2[b] * s3[c];
        }
    }

    /// The design block of one field sample at `x`: three columns of length
    /// [`Basis::weights`], stored one after the other in `out` (column `d`
    /// at `out[d·M .. (d+1)·M]`). Column `d` is the observation of field
    /// component `d`: `e_d` for the constant field, then `−∂φ_j/∂x_d`.
    pub fn design(&self, x: &Vector3<f64>, out: &mut [f64]) {
        let m = self.weights();
        debug_assert_eq!(out.len(), 3 * m);
        let [(s1, c1, k1), (s2, c2, k2), (s3, c3, k3)] = self.trig(x);
        let scale = -self.scale();
        let (col0, rest) = out.split_at_mut(m);
        let (col1, col2) = rest.split_at_mut(m);
        for (d, col) in [&mut *col0, &mut *col1, &mut *col2].into_iter().enumerate() {
            col[..LINEAR_WEIGHTS].fill(0.0);
            col[d] = 1.0;
        }
        for (j, n) in self.modes.iter().enumerate() {
            let [a, b, c] = n.map(|v| v as usize);
            let (sa, sb, sc) = (s1[a], s2[b], s3[c]);
            let i = LINEAR_WEIGHTS + j;
            col0[i] = scale * k1 * a as f64 * c1[a] * sb * sc;
            col1[i] = scale * sa * k2 * b as f64 * c2[b] * sc;
            col2[i] = scale * sa * sb * k3 * c as f64 * c3[c];
        }
    }
}

/// Samples per batch of the streamed accumulation: `3 × BATCH` design
/// columns are formed, then folded into `ΦᵀΦ` by one matrix product, which
/// runs near peak speed where sample-by-sample rank-3 updates would not.
const BATCH: usize = 128;
/// Column block width of the lower-triangular update of `ΦᵀΦ` (only the
/// lower triangle is accumulated; it is mirrored once at the end).
const BLOCK: usize = 64;

/// The streamed normal equations `ΦᵀΦ`, `Φᵀy`, `yᵀy` of one domain.
#[derive(Debug, Clone)]
pub struct NormalEquations {
    basis: Basis,
    /// Lower triangle of ΦᵀΦ accumulated so far (upper part undefined).
    gram: DMatrix<f64>,
    rhs: DVector<f64>,
    yty: f64,
    samples: usize,
    /// Design columns of the samples not yet folded in (M × 3·BATCH).
    pending: DMatrix<f64>,
    pending_y: DVector<f64>,
    pending_len: usize,
}

impl NormalEquations {
    /// Empty normal equations for `basis`.
    pub fn new(basis: Basis) -> Self {
        let m = basis.weights();
        Self {
            gram: DMatrix::zeros(m, m),
            rhs: DVector::zeros(m),
            yty: 0.0,
            samples: 0,
            pending: DMatrix::zeros(m, 3 * BATCH),
            pending_y: DVector::zeros(3 * BATCH),
            pending_len: 0,
            basis,
        }
    }

    /// Adds one field sample `field` (µT) observed at `position` (m).
    pub fn push(&mut self, position: &Vector3<f64>, field: &Vector3<f64>) {
        let m = self.basis.weights();
        let c = 3 * self.pending_len;
        self.basis.design(
            position,
            &mut self.pending.as_mut_slice()[c * m..(c + 3) * m],
        );
        for d in 0..3 {
            self.pending_y[c + d] = field[d];
        }
        self.pending_len += 1;
        self.samples += 1;
        if self.pending_len == BATCH {
            self.flush();
        }
    }

    /// Number of samples added.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Folds the pending design columns into the sums.
    fn flush(&mut self) {
        let r = 3 * self.pending_len;
        if r == 0 {
            return;
        }
        let m = self.basis.weights();
        let p = self.pending.columns(0, r);
        let pt = p.transpose();
        // Lower block columns only: ΦᵀΦ[jb.., jb..jb+nb] += P[jb.., :] Pᵀ[:, jb..jb+nb].
        for jb in (0..m).step_by(BLOCK) {
            let nb = BLOCK.min(m - jb);
            self.gram.view_mut((jb, jb), (m - jb, nb)).gemm(
                1.0,
                &p.rows(jb, m - jb),
                &pt.columns(jb, nb),
                1.0,
            );
        }
        let y = self.pending_y.rows(0, r);
        self.rhs.gemv(1.0, &p, &y, 1.0);
        self.yty += y.norm_squared();
        self.pending_len = 0;
    }

    /// The finished sums.
    pub fn finish(mut self) -> Gram {
        self.flush();
        self.gram.fill_upper_triangle_with_lower_triangle();
        Gram {
            basis: self.basis,
            gram: self.gram,
            rhs: self.rhs,
            yty: self.yty,
            samples: self.samples,
        }
    }
}

/// Accumulated `ΦᵀΦ`, `Φᵀy`, `yᵀy` of one domain: everything needed for the
/// posterior and the marginal likelihood under any hyperparameters (the
/// basis depends on the domain only, not on the hyperparameters).
#[derive(Debug, Clone)]
pub struct Gram {
    basis: Basis,
    gram: DMatrix<f64>,
    rhs: DVector<f64>,
    yty: f64,
    samples: usize,
}

/// The whitened system `Ã = D ΦᵀΦ D + σ²_noise I` (D = Λ^{1/2}), its
/// Cholesky factor and the whitened mean weights `w̃ = Ã⁻¹ D Φᵀy`.
struct Whitened {
    sqrt_prior: DVector<f64>,
    chol: Cholesky<f64, Dyn>,
    rhs: DVector<f64>,
    weights: DVector<f64>,
}

impl Gram {
    /// The basis the sums were accumulated with.
    pub fn basis(&self) -> &Basis {
        &self.basis
    }

    /// Number of field samples (each is 3 observations).
    pub fn samples(&self) -> usize {
        self.samples
    }

    fn whiten(&self, hyper: &Hyper) -> Result<Whitened> {
        hyper.validate()?;
        let sqrt_prior = self.basis.prior_variances(hyper).map(f64::sqrt);
        let m = sqrt_prior.len();
        let mut a = self.gram.clone();
        for j in 0..m {
            for i in 0..m {
                a[(i, j)] *= sqrt_prior[i] * sqrt_prior[j];
            }
            a[(j, j)] += hyper.sigma2_noise;
        }
        let chol = Cholesky::new(a).ok_or_else(|| {
            Error::param(
                "hyperparameters",
                format!("make the GP normal equations not positive definite ({hyper:?})"),
            )
        })?;
        let rhs = self.rhs.component_mul(&sqrt_prior);
        let weights = chol.solve(&rhs);
        Ok(Whitened {
            sqrt_prior,
            chol,
            rhs,
            weights,
        })
    }

    /// The posterior under `hyper`.
    pub fn posterior(&self, hyper: &Hyper) -> Result<Posterior> {
        let w = self.whiten(hyper)?;
        Ok(Posterior {
            basis: self.basis.clone(),
            mean: w.weights.component_mul(&w.sqrt_prior),
            sqrt_prior: w.sqrt_prior,
            chol: w.chol,
            sigma2_noise: hyper.sigma2_noise,
        })
    }

    /// The log marginal likelihood `log p(y | hyper)` of the reduced-rank
    /// model (Solin & Särkkä 2020, "Hilbert space methods for reduced-rank
    /// Gaussian process regression", in whitened form). With
    /// `n = 3·samples` observations and `M` weights:
    ///
    /// ```text
    /// log p(y) = −½ [ (n − M) log σ² + log|Ã| + (yᵀy − ỹᵀÃ⁻¹ỹ)/σ² + n log 2π ],
    /// ```
    ///
    /// where `ỹ = Λ^{1/2} Φᵀy`; `|Ã| = |Λ| |ΦᵀΦ + σ²Λ⁻¹|` makes this the
    /// determinant lemma applied to `ΦΛΦᵀ + σ²I`, and the quadratic term is
    /// the Woodbury identity.
    pub fn log_marginal_likelihood(&self, hyper: &Hyper) -> Result<f64> {
        let w = self.whiten(hyper)?;
        let n = 3.0 * self.samples as f64;
        let m = w.sqrt_prior.len() as f64;
        let s2 = hyper.sigma2_noise;
        let quad = (self.yty - w.rhs.dot(&w.weights)) / s2;
        Ok(-0.5 * ((n - m) * s2.ln() + w.chol.ln_determinant() + quad + n * (2.0 * PI).ln()))
    }
}

/// The gradient of [`Gram::log_marginal_likelihood`] with respect to the
/// logarithms of the hyperparameters, `∂ log p / ∂ log θ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogGradient {
    /// With respect to log σ²_lin.
    pub sigma2_lin: f64,
    /// With respect to log σ²_SE (l² fixed).
    pub sigma2_se: f64,
    /// With respect to log l² (σ²_SE fixed).
    pub l2: f64,
    /// With respect to log σ²_noise.
    pub sigma2_noise: f64,
}

impl Gram {
    /// The log marginal likelihood and its analytic gradient with respect to
    /// the log hyperparameters. With the whitened system of
    /// [`Gram::log_marginal_likelihood`] (`Ã w̃ = ỹ`, prior variances `λ_j`,
    /// `σ² = σ²_noise`), `Z = ΦΛΦᵀ + σ²I` and `μ = Λ^{1/2} w̃`:
    ///
    /// ```text
    /// ∂(−2 log p)/∂λ_j · λ_j = 1 − σ² (Ã⁻¹)_jj − w̃_j²
    ///                        (= λ_j [(ΦᵀZ⁻¹Φ)_jj − (ΦᵀZ⁻¹y)_j²],
    ///                          ΦᵀZ⁻¹Φ = Λ⁻¹ − σ²Λ⁻¹A⁻¹Λ⁻¹, ΦᵀZ⁻¹y = Λ⁻¹μ)
    /// ∂(−2 log p)/∂ log σ²   = (n − M) + σ² tr Ã⁻¹ − (yᵀy − ỹᵀw̃)/σ² + |w̃|²
    /// ```
    ///
    /// and the chain rule through `log λ_j`: 1 for σ²_lin (constant-field
    /// weights) and σ²_SE (basis weights), `3/2 − ω_j² l²/2` for l². Costs
    /// one Cholesky factorisation and one triangular inverse (`⅔ M³`).
    pub fn log_marginal_likelihood_and_gradient(
        &self,
        hyper: &Hyper,
    ) -> Result<(f64, LogGradient)> {
        let w = self.whiten(hyper)?;
        let n = 3.0 * self.samples as f64;
        let m = w.sqrt_prior.len();
        let s2 = hyper.sigma2_noise;
        let fit = w.rhs.dot(&w.weights);
        let quad = (self.yty - fit) / s2;
        let value = -0.5
            * ((n - m as f64) * s2.ln() + w.chol.ln_determinant() + quad + n * (2.0 * PI).ln());
        // diag(Ã⁻¹) = squared column norms of L⁻¹ (Ã⁻¹ = L⁻ᵀ L⁻¹).
        let mut inv_l = DMatrix::identity(m, m);
        solve_lower_blocked(w.chol.l_dirty(), &mut inv_l.columns_mut(0, m));
        let diag: Vec<f64> = (0..m).map(|j| inv_l.column(j).norm_squared()).collect();
        let (mut g_lin, mut g_se, mut g_l2) = (0.0, 0.0, 0.0);
        let mut trace = 0.0;
        for (j, &d) in diag.iter().enumerate() {
            trace += d;
            let g = 1.0 - s2 * d - w.weights[j] * w.weights[j];
            if j < LINEAR_WEIGHTS {
                g_lin += g;
            } else {
                let omega = self.basis.omega[j - LINEAR_WEIGHTS];
                g_se += g;
                g_l2 += g * (1.5 - 0.5 * omega * omega * hyper.l2);
            }
        }
        let g_noise = (n - m as f64) + s2 * trace - quad + w.weights.norm_squared();
        Ok((
            value,
            LogGradient {
                sigma2_lin: -0.5 * g_lin,
                sigma2_se: -0.5 * g_se,
                l2: -0.5 * g_l2,
                sigma2_noise: -0.5 * g_noise,
            },
        ))
    }
}

/// The posterior of one domain: mean weights and the factor of their
/// covariance, for predictions anywhere in the domain.
#[derive(Debug, Clone)]
pub struct Posterior {
    basis: Basis,
    /// Posterior mean of the weights `(B₀, w_1 … w_m)`.
    mean: DVector<f64>,
    sqrt_prior: DVector<f64>,
    /// Cholesky factor of `Ã = D ΦᵀΦ D + σ²I`; `Cov(w) = σ² D Ã⁻¹ D`.
    chol: Cholesky<f64, Dyn>,
    sigma2_noise: f64,
}

/// A posterior field prediction at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Posterior mean of the field (µT).
    pub mean: Vector3<f64>,
    /// Posterior covariance of the field (µT²) — of the field itself, not of
    /// a noisy measurement of it.
    pub covariance: Matrix3<f64>,
}

impl Prediction {
    /// The scalar std written to maps: the RMS over the three components of
    /// the per-component posterior std, `√(tr Cov / 3)` (µT).
    pub fn std(&self) -> f64 {
        (self.covariance.trace() / 3.0).max(0.0).sqrt()
    }
}

impl Posterior {
    /// The basis of the domain.
    pub fn basis(&self) -> &Basis {
        &self.basis
    }

    /// Posterior mean of the weights: the constant field `B₀` then the basis weights.
    pub fn mean_weights(&self) -> &DVector<f64> {
        &self.mean
    }

    /// Posterior mean and covariance of the field at `x`.
    pub fn predict(&self, x: &Vector3<f64>) -> Prediction {
        let m = self.basis.weights();
        let mut p = DMatrix::zeros(m, 3);
        self.basis.design(x, p.as_mut_slice());
        let mean = Vector3::from_iterator((0..3).map(|d| p.column(d).dot(&self.mean)));
        for d in 0..3 {
            p.column_mut(d).component_mul_assign(&self.sqrt_prior);
        }
        // Cov = σ² (DP)ᵀ Ã⁻¹ (DP) = σ² XᵀX with X = L⁻¹ D P.
        self.chol.l_dirty().solve_lower_triangular_mut(&mut p);
        let c = p.transpose() * &p * self.sigma2_noise;
        Prediction {
            mean,
            covariance: Matrix3::from_iterator(c.iter().cloned()),
        }
    }

    /// Mean field and scalar std ([`Prediction::std`]) at many points, in
    /// batches so the triangular solves run over many right-hand sides.
    pub fn predict_many(&self, points: &[Vector3<f64>]) -> Vec<(Vector3<f64>, f64)> {
        const CHUNK: usize = 128;
        let m = self.basis.weights();
        let mut out = Vec::with_capacity(points.len());
        let mut p = DMatrix::zeros(m, 3 * CHUNK);
        for chunk in points.chunks(CHUNK) {
            let cols = 3 * chunk.len();
            for (i, x) in chunk.iter().enumerate() {
                self.basis
                    .design(x, &mut p.as_mut_slice()[3 * i * m..3 * (i + 1) * m]);
            }
            let means: Vec<Vector3<f64>> = (0..chunk.len())
                .map(|i| {
                    Vector3::from_iterator((0..3).map(|d| p.column(3 * i + d).dot(&self.mean)))
                })
                .collect();
            let mut x = p.columns_mut(0, cols);
            for mut col in x.column_iter_mut() {
                col.component_mul_assign(&self.sqrt_prior);
            }
            solve_lower_blocked(self.chol.l_dirty(), &mut x);
            for (i, mean) in means.into_iter().enumerate() {
                let var: f64 = (0..3).map(|d| x.column(3 * i + d).norm_squared()).sum();
                out.push((mean, (self.sigma2_noise * var / 3.0).sqrt()));
            }
        }
        out
    }
}

/// Solves `L X = B` in place for lower-triangular `L` (its strict upper part
/// is ignored) by blocks: a small triangular solve per diagonal block, then
/// one matrix product updates all rows below it. Same result as nalgebra's
/// column-by-column `solve_lower_triangular_mut` up to rounding, but the bulk
/// of the work runs in the fast matrix product.
fn solve_lower_blocked(l: &DMatrix<f64>, x: &mut nalgebra::DMatrixViewMut<'_, f64>) {
    const NB: usize = 32;
    let m = l.nrows();
    for ib in (0..m).step_by(NB) {
        let nb = NB.min(m - ib);
        let diag = l.view((ib, ib), (nb, nb));
        {
            let mut top = x.rows_mut(ib, nb);
            // The diagonal of a Cholesky factor is positive.
            diag.solve_lower_triangular_mut(&mut top);
        }
        let rest = m - ib - nb;
        if rest > 0 {
            let solved = x.rows(ib, nb).clone_owned();
            x.rows_mut(ib + nb, rest)
                .gemm(-1.0, &l.view((ib + nb, ib), (rest, nb)), &solved, 1.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocked_triangular_solve_matches_nalgebra() {
        let m = 150;
        let a = DMatrix::from_fn(m, m, |i, j| ((i * 7 + j * 13) % 17) as f64 / 17.0);
        let spd = &a * a.transpose() + DMatrix::identity(m, m) * m as f64;
        let l = Cholesky::new(spd).unwrap().l();
        let b = DMatrix::from_fn(m, 5, |i, j| (i as f64 - j as f64 * 3.0).sin());
        let mut expected = b.clone();
        l.solve_lower_triangular_mut(&mut expected);
        let mut got = b.clone();
        solve_lower_blocked(&l, &mut got.columns_mut(0, 5));
        assert!((got - expected).amax() < 1e-12);
    }

    #[test]
    fn modes_are_the_smallest_eigenvalues() {
        let domain = Domain {
            center: Vector3::zeros(),
            half: Vector3::new(3.0, 2.0, 1.0),
        };
        let b = Basis::new(domain, 100).unwrap();
        assert_eq!(b.len(), 100);
        assert!(b.frequencies().windows(2).all(|w| w[0] <= w[1]));
        // Brute force: no triple left out has a smaller eigenvalue.
        let largest = *b.frequencies().last().unwrap();
        let k: Vec<f64> = (0..3).map(|d| PI / (2.0 * domain.half[d])).collect();
        let mut below = 0;
        for n1 in 1..40u32 {
            for n2 in 1..40u32 {
                for n3 in 1..40u32 {
                    let e = (k[0] * n1 as f64).powi(2)
                        + (k[1] * n2 as f64).powi(2)
                        + (k[2] * n3 as f64).powi(2);
                    if e.sqrt() < largest - 1e-12 {
                        below += 1;
                        assert!(b.modes().contains(&[n1, n2, n3]));
                    }
                }
            }
        }
        assert!(below <= 100);
    }

    #[test]
    fn design_is_minus_gradient_of_potential() {
        let domain = Domain {
            center: Vector3::new(1.0, -2.0, 0.5),
            half: Vector3::new(4.0, 3.0, 2.0),
        };
        let b = Basis::new(domain, 60).unwrap();
        let x = Vector3::new(0.3, -1.1, 1.2);
        let mut design = vec![0.0; 3 * b.weights()];
        b.design(&x, &mut design);
        let h = 1e-6;
        for d in 0..3 {
            let mut e = Vector3::zeros();
            e[d] = h;
            let (mut up, mut down) = (vec![0.0; b.len()], vec![0.0; b.len()]);
            b.potential(&(x + e), &mut up);
            b.potential(&(x - e), &mut down);
            let col = &design[d * b.weights()..(d + 1) * b.weights()];
            for (lin, &v) in col[..LINEAR_WEIGHTS].iter().enumerate() {
                assert_eq!(v, if lin == d { 1.0 } else { 0.0 });
            }
            for j in 0..b.len() {
                let numeric = -(up[j] - down[j]) / (2.0 * h);
                assert!(
                    (col[LINEAR_WEIGHTS + j] - numeric).abs() < 1e-6,
                    "d {d} j {j}"
                );
            }
        }
    }
}
