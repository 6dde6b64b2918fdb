//! Magnetometer offsets (hard iron, optionally soft iron) estimated from one
//! recording, without ground truth and without a map (issue [R3]).
//!
//! # The model
//!
//! A magnetometer fixed to the body measures, in its own frame,
//! `y_i = S·m_i + b + n_i`, where `m_i` is the true field at the sensor, `b` a
//! constant device-fixed offset (hard iron, up to tens of µT), `S` a fixed
//! matrix (soft iron and axis gains, close to the identity) and `n_i` noise.
//! The odometry gives the rotation `R_i` from the magnetometer frame into the
//! gravity frame `a` (its pose's rotation times `body_from_mag`) and the
//! position `p_i` in `a`; only rotations and *relative* positions are used, so
//! the unknown yaw and origin of `a` do not matter. With `C = S⁻¹` the field in
//! `a` is
//!
//! ```text
//! R_i · C · (y_i − b) = F(p_i)
//! ```
//!
//! and the only thing known about `F` is that it is a field of *places*: it
//! does not depend on which way the device pointed when it passed there. So
//! `R_i·y_i = F(p_i) + R_i·b` (hard iron only): the offset turns with the
//! device in `a` while the field stays put, and every change of orientation
//! at (nearly) the same place — the samples of one turn, a device turned in
//! the hand, a place passed again with another heading — separates the two.
//!
//! # The estimator
//!
//! `F` is given a prior: `F(p) = F̄ + g(p)`, with `F̄` an unknown constant and
//! each component of `g` an independent zero-mean Gaussian process of
//! squared-exponential covariance `σ_f²·exp(−|p − p'|² / 2ℓ²)` (defaults
//! ℓ = 1 m, σ_f = 5 µT: indoor anomalies of a few µT that change over a metre)
//! plus white noise `σ_n` (1 µT: sensor noise, pose and timing errors). Given
//! that prior, the offset is a linear generalised-least-squares problem:
//! the best linear unbiased estimate of `b`, whatever the field, with its
//! covariance. This puts the classical constraints into one fit with their
//! right weights: consecutive samples with different orientations
//! (the field is smooth, its gradient is a priori bounded), revisits (samples
//! that are close in space are correlated, however far apart in time) and the
//! sphere fit (samples at one place share one field, whatever the rotation).
//!
//! To stay linear in the length of the walk:
//!
//! 1. the samples are cut into **bins** of `bin_length` (0.2 m) of odometry
//!    path or `bin_duration` (1 s), whichever comes first; within a bin the
//!    field is taken as constant, which gives an exact split of the fit into a
//!    *within-bin* term (the sphere fit of a device turned on the spot, and
//!    every sample's deviation from its bin mean) and the GP over **bin means**
//!    (the model is linear in `b`, so means of `R_i·y_i` and of `R_i` are its
//!    sufficient statistics);
//! 2. the GP runs over **blocks** of at most `block_bins` consecutive bins
//!    (each with its own `F̄`), whose information is summed: revisits farther
//!    apart than one block (100 m of path by default) are not used, which also
//!    keeps long-term odometry drift out of the fit.
//!
//! The fit is **robust**: iteratively reweighted least squares with Huber
//! weights on the standardised residuals of the samples (within bins) and of
//! the bins (leave-one-out residuals of the GP), which take out passing
//! disturbances (a lift, a person with a laptop). The covariance is the GLS
//! one, scaled up by the residual χ² per degree of freedom when that exceeds
//! one, and inflated, direction by direction, to a **jackknife** over
//! `jackknife_groups` contiguous segments of the walk when that is larger:
//! the spread of the estimate over the walk, which captures model errors
//! that the GLS covariance does not know about.
//!
//! # Observability
//!
//! Only a change of orientation shows the offset. The **rotation diversity**
//! of a body direction `v` is the mean square of `R_i·v` about its mean over
//! the walk (1 for a direction that points every way, 0 for one that never
//! moves); its eigen-decomposition over `v` gives the walk's well and weakly
//! observed directions. A handheld phone or a head-mounted sensor turns about
//! the vertical and hardly tilts, so the body direction that points up keeps
//! a diversity of about tilt² (0.002–0.007 on the Kok & Solin walks, where
//! the iPad's body *y* points up): the offset along it only shifts the
//! vertical field by a constant, which no map-free method can tell from the
//! field itself, and its faint signal through the small tilts is at the
//! level of the odometry's gravity-direction errors times the field (a
//! 1° tilt error × 50 µT ≈ 0.9 µT, against a diversity of 0.05 rad). Such a
//! direction (diversity below `min_diversity`, 0.05: about 13° rms) is
//! **reported, not guessed**: the offset is still fitted along it (so that
//! its effect through the tilts does not leak into the other axes), but the
//! reported `offset` holds its component at zero, and the joint fit's value
//! and σ come apart in [`BiasEstimate::weak`]. Each axis of the magnetometer
//! frame says how much of it lies along such directions
//! ([`AxisReport::weak_fraction`]). A recording with fewer than two observed
//! directions (a straight walk, or one too short to turn) is
//! [`BiasOutcome::Insufficient`], and so is one whose observed offset would
//! still be more uncertain than `max_sigma`.
//!
//! # Soft iron
//!
//! With `soft_iron` requested the model is `R_i·C·(y_i − b) = F(p_i)` with
//! `C = I + E`, `E` symmetric and trace-free (the overall scale of `C` is not
//! observable without knowing the field's magnitude, and a rotation part is
//! the job of `body_from_mag`): linear again, in `(E, C·b)`. It is fitted only
//! when every one of its eight directions (three offsets and the five entries
//! of `E`, each scaled by the field's magnitude) has a diversity of at least
//! `min_soft_diversity` (0.02), which takes a device turned through large
//! tilts (a calibration "figure eight", a phone waved in the hand), and the
//! fitted `E` is plausible (entries within ±25 %). Otherwise the outcome says
//! why ([`SoftIron::NotSupported`]) and the offset is fitted alone. A level
//! walk does not support it: the component of `S` that mixes the vertical
//! field into a horizontal axis acts exactly like an offset (the vertical
//! field is constant), so the offset fitted alone is the *effective* one
//! that gives the right field at the walk's tilt.
//!
//! # Measured
//!
//! On the Kok & Solin walks (`tests/mag_bias.rs`; iPad upright, body y up)
//! the query parts are within 0.5 µT (x) and 1.1 µT (z) of the reference
//! offsets of the data's README, which were fitted on each whole walk's
//! revisits with the ground-truth positions; the survey parts and the
//! query halves (15–80 s) are within 2 µT, at most about 2σ of the reported
//! σ. On simulated head-mounted walks of 120 s (the fixtures' slab-dipole
//! room) offsets up to 30 µT come out within 0.2 µT on the turning axes,
//! and with a device turned through ±45° tilts a 5 % soft iron and the
//! offset within 0.05 µT on every axis (unit tests below; the prototype and
//! its tables are in `scripts/mag_bias/`).
//!
//! That is not enough for the vote features on those walks: an error of
//! 1 µT on one horizontal axis, or the 0.6 µT of eight's up axis held at
//! zero, still loses most windows. `--mag-bias auto` therefore follows this
//! estimate with a fit against the map (`crate::bias_refine`), which fixes
//! every axis to about 0.4 µT (EXPERIMENTS.md, section 7).
//!
//! # Assumptions and limits
//!
//! The offset is constant over the recording (no temperature drift, no
//! magnet moved on the device); the odometry's rotations are accurate to
//! about a degree and its positions over one block to the GP length scale
//! (VIO: yes; a pedestrian dead reckoning with heading drift: worse); the
//! magnetometer and the odometry share a clock. The vertical offset
//! component is left to a map (the refinement against it), as nothing in
//! one recording fixes it when the device stays level. A level walk with
//! soft iron that differs between the two horizontal axes (an ellipse in
//! the horizontal plane) biases the offset by a fraction of that difference
//! times the horizontal field: up to about 1 µT for a 10 % difference in the
//! prototype's simulations. A disturbance that is there only while the
//! walker passes looks like part of the field; the robust fit limits its
//! pull and the jackknife σ grows with it.

use crate::error::{Error, Result};
use crate::recording::MagSample;
use crate::trajectory::Trajectory;
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3xX, SymmetricEigen, UnitQuaternion, Vector3};
use rayon::prelude::*;
use std::fmt;

/// Settings of [`estimate`]; the defaults are the module documentation's.
#[derive(Debug, Clone, PartialEq)]
pub struct BiasOptions {
    /// Also fit a soft-iron matrix, when the recording supports it.
    pub soft_iron: bool,
    /// GP length scale ℓ of the field's anomalies (m).
    pub length_scale: f64,
    /// GP standard deviation σ_f of the field's anomalies (µT per component).
    pub field_sigma: f64,
    /// White noise σ_n of one sample (µT per component): sensor noise plus
    /// the effect of pose and timing errors.
    pub noise_sigma: f64,
    /// Largest odometry path length of one bin (m).
    pub bin_length: f64,
    /// Largest duration of one bin (s).
    pub bin_duration: f64,
    /// Largest number of bins in one GP block.
    pub block_bins: usize,
    /// Smallest rotation diversity of an observed offset direction.
    pub min_diversity: f64,
    /// Smallest rotation diversity of every soft-iron direction for the
    /// soft-iron matrix to be fitted.
    pub min_soft_diversity: f64,
    /// Largest σ (µT) of an observed offset direction; a larger one makes the
    /// recording insufficient.
    pub max_sigma: f64,
    /// Huber threshold on standardised residuals; `None`: plain least squares.
    pub huber: Option<f64>,
    /// Reweighting iterations (at least 1).
    pub iterations: usize,
    /// Number of contiguous walk segments of the jackknife (0: none).
    pub jackknife_groups: usize,
    /// Smallest number of samples inside the odometry's span.
    pub min_samples: usize,
    /// Smallest number of bins.
    pub min_bins: usize,
}

impl Default for BiasOptions {
    fn default() -> Self {
        Self {
            soft_iron: false,
            length_scale: 1.0,
            field_sigma: 5.0,
            noise_sigma: 1.0,
            bin_length: 0.2,
            bin_duration: 1.0,
            block_bins: 500,
            min_diversity: 0.05,
            min_soft_diversity: 0.02,
            max_sigma: 2.0,
            huber: Some(2.0),
            iterations: 4,
            jackknife_groups: 8,
            min_samples: 50,
            min_bins: 25,
        }
    }
}

impl BiasOptions {
    fn validate(&self) -> Result<()> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::param(
                    format!("mag_bias.{name}"),
                    format!("must be positive, got {v}"),
                ))
            }
        };
        positive("length_scale", self.length_scale)?;
        positive("field_sigma", self.field_sigma)?;
        positive("noise_sigma", self.noise_sigma)?;
        positive("bin_length", self.bin_length)?;
        positive("bin_duration", self.bin_duration)?;
        positive("min_diversity", self.min_diversity)?;
        positive("min_soft_diversity", self.min_soft_diversity)?;
        positive("max_sigma", self.max_sigma)?;
        if let Some(h) = self.huber {
            positive("huber", h)?;
        }
        if self.block_bins < 2 || self.iterations == 0 {
            return Err(Error::param(
                "mag_bias.block_bins",
                format!(
                    "must be at least 2 (and iterations at least 1), got {} ({})",
                    self.block_bins, self.iterations
                ),
            ));
        }
        Ok(())
    }
}

/// How well one axis of the magnetometer frame is observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Observability {
    /// Less than 10 % of the axis lies along weak directions.
    Observed,
    /// Between 10 % and 90 %: its reported component is partly held at zero.
    Weak,
    /// More than 90 %: its reported component is essentially held at zero.
    Unobserved,
}

/// One axis of the magnetometer frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisReport {
    /// σ (µT) of the reported offset component (its observed part only).
    pub sigma: f64,
    /// Squared length of the axis's projection on the weak directions (0–1).
    pub weak_fraction: f64,
    /// The verdict from `weak_fraction`.
    pub observability: Observability,
}

/// A direction of the magnetometer frame along which the recording turned
/// too little: its offset component is not reported (held at zero).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WeakDirection {
    /// Unit direction in the magnetometer frame (sign: largest entry positive).
    pub direction: Vector3<f64>,
    /// Its rotation diversity (see the module documentation).
    pub diversity: f64,
    /// The joint fit's offset component along it (µT): not trustworthy,
    /// for information.
    pub estimate: f64,
    /// Its σ (µT), GLS or jackknife, whichever is larger.
    pub sigma: f64,
}

/// Whether a soft-iron matrix was fitted.
#[derive(Debug, Clone, PartialEq)]
pub enum SoftIron {
    /// [`BiasOptions::soft_iron`] was off.
    NotRequested,
    /// Fitted: the field is `matrix · (y − offset)`, with `trace(matrix) = 3`
    /// (the overall scale is not observable).
    Fitted {
        /// The correction matrix `C` (symmetric, trace 3).
        matrix: Matrix3<f64>,
    },
    /// Requested, but the recording does not support it.
    NotSupported {
        /// Why, in words.
        reason: String,
    },
}

/// The estimated offset of one recording.
#[derive(Debug, Clone, PartialEq)]
pub struct BiasEstimate {
    /// The offset `b` of `y = S·m + b` (µT) in the magnetometer frame (the
    /// frame of the samples given), components along weak directions held at
    /// zero. Subtract it (see [`apply`]).
    pub offset: Vector3<f64>,
    /// The soft-iron matrix, or why there is none.
    pub soft_iron: SoftIron,
    /// Covariance of `offset` (µT²), observed part only.
    pub covariance: Matrix3<f64>,
    /// Per axis of the magnetometer frame.
    pub axes: [AxisReport; 3],
    /// Directions whose offset component is not reported.
    pub weak: Vec<WeakDirection>,
    /// Rotation diversities of the offset's directions, ascending.
    pub diversity: [f64; 3],
    /// Magnetometer samples inside the odometry's span.
    pub samples: usize,
    /// Bins the samples were grouped into.
    pub bins: usize,
    /// Samples and bins down-weighted by the robust fit.
    pub outliers: usize,
    /// Residual χ² per degree of freedom of the final fit.
    pub residual_scale: f64,
}

impl BiasEstimate {
    /// The corrected field of one magnetometer-frame sample: `C·(y − b)`.
    pub fn correct(&self, y: &Vector3<f64>) -> Vector3<f64> {
        match &self.soft_iron {
            SoftIron::Fitted { matrix } => matrix * (y - self.offset),
            _ => y - self.offset,
        }
    }

    /// The offset with the joint fit's components along the weak directions
    /// put back in: what the recording alone suggests for every axis, to be
    /// trusted along a weak direction only as far as its σ says (on
    /// simulated walks, where the poses are exact, to 0.1–0.2 µT; on the
    /// real handheld walks its jackknife σ is 2–17 µT).
    pub fn offset_including_weak(&self) -> Vector3<f64> {
        self.weak
            .iter()
            .fold(self.offset, |b, w| b + w.direction * w.estimate)
    }

    /// σ per axis (µT).
    pub fn sigma(&self) -> Vector3<f64> {
        Vector3::new(self.axes[0].sigma, self.axes[1].sigma, self.axes[2].sigma)
    }
}

/// Why a recording cannot be calibrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InsufficientReason {
    /// Too few samples or bins.
    TooShort,
    /// Fewer than two offset directions turned enough.
    TooLittleRotation,
    /// Turned enough, but the estimate is still too uncertain.
    TooUncertain,
}

/// A recording that does not determine the offset, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Insufficient {
    /// The reason, as a value.
    pub reason: InsufficientReason,
    /// The reason, in words, with the numbers behind it.
    pub message: String,
}

impl fmt::Display for Insufficient {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

/// What [`estimate`] found.
// One outcome per recording: boxing the estimate would only add noise.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum BiasOutcome {
    /// An estimate.
    Estimated(BiasEstimate),
    /// No estimate: the recording does not support one.
    Insufficient(Insufficient),
}

impl BiasOutcome {
    /// The estimate, or an [`Error::Input`] naming `source` (the magnetometer
    /// file) that says why there is none.
    pub fn into_result(self, source: &std::path::Path) -> Result<BiasEstimate> {
        match self {
            BiasOutcome::Estimated(e) => Ok(e),
            BiasOutcome::Insufficient(i) => Err(Error::input(
                source,
                format!("cannot estimate the magnetometer offset: {i}"),
            )),
        }
    }
}

/// The samples corrected by `estimate` (see [`BiasEstimate::correct`]).
pub fn apply(mag: &[MagSample], estimate: &BiasEstimate) -> Vec<MagSample> {
    mag.iter()
        .map(|m| MagSample {
            t: m.t,
            field: estimate.correct(&m.field),
        })
        .collect()
}

/// A fixed correction of the samples: the field is `matrix · (y − offset)`
/// (`matrix` the identity when absent), in the frame of the samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correction {
    /// The offset `b` (µT) to subtract.
    pub offset: Vector3<f64>,
    /// The soft-iron matrix `C`, when there is one.
    pub matrix: Option<Matrix3<f64>>,
}

impl Correction {
    /// The corrected field of one sample.
    pub fn correct(&self, y: &Vector3<f64>) -> Vector3<f64> {
        match &self.matrix {
            Some(c) => c * (y - self.offset),
            None => y - self.offset,
        }
    }
}

/// What to do about the magnetometer's offset (`--mag-bias`).
#[derive(Debug, Clone, PartialEq)]
pub enum MagBias {
    /// Use the samples as they are.
    None,
    /// Estimate the offset from the recording itself ([`estimate`]); when
    /// the recording does not determine it, use the samples as they are and
    /// say so in the [`BiasReport`].
    Auto,
    /// [`MagBias::Auto`] without the map step (`bias_refine`): the
    /// recording's own estimate only.
    AutoMapFree,
    /// Subtract a given offset (and apply a given matrix).
    Given {
        /// The correction.
        correction: Correction,
        /// Where it came from (a BIAS.json file), when not typed in.
        source: Option<String>,
    },
}

impl MagBias {
    /// The BIAS.json file the correction was read from, if any: an input of
    /// the command, which no output may overwrite.
    pub fn source_file(&self) -> Option<&std::path::Path> {
        match self {
            MagBias::Given {
                source: Some(path), ..
            } => Some(std::path::Path::new(path.as_str())),
            _ => None,
        }
    }

    /// Parses the words and numbers of `--mag-bias`: `none`, `auto` or
    /// `bx,by,bz` (µT). `None` when `text` is none of these (it may be the
    /// path of a BIAS.json file: see `io::bias::parse_mag_bias`).
    pub fn parse_words(text: &str) -> Option<std::result::Result<MagBias, String>> {
        let text = text.trim();
        match text {
            "none" => return Some(Ok(MagBias::None)),
            "auto" => return Some(Ok(MagBias::Auto)),
            "auto-map-free" => return Some(Ok(MagBias::AutoMapFree)),
            _ => {}
        }
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        if parts.len() != 3 {
            return None;
        }
        let values: std::result::Result<Vec<f64>, _> =
            parts.iter().map(|p| p.parse::<f64>()).collect();
        Some(match values {
            Ok(v) if v.iter().all(|x| x.is_finite()) => Ok(MagBias::Given {
                correction: Correction {
                    offset: Vector3::new(v[0], v[1], v[2]),
                    matrix: None,
                },
                source: None,
            }),
            _ => Err(format!(
                "'{text}' is not three finite numbers bx,by,bz (µT)"
            )),
        })
    }

    /// The spec's name in outputs: `none`, `auto`, `auto-map-free` or `given`.
    pub fn mode(&self) -> &'static str {
        match self {
            MagBias::None => "none",
            MagBias::Auto => "auto",
            MagBias::AutoMapFree => "auto-map-free",
            MagBias::Given { .. } => "given",
        }
    }
}

/// What was done about the offset of one recording: printed on stderr
/// ([`BiasReport::describe`]) and kept in the JSON outputs.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BiasReport {
    /// `none`, `auto`, `auto-map-free` or `given`: what was asked for.
    pub mode: &'static str,
    /// `none` (nothing subtracted), `estimated`, `given`, or `insufficient`
    /// (`auto` on a recording that does not determine the offset: nothing
    /// subtracted).
    pub status: &'static str,
    /// The offset subtracted (µT, frame of the samples); absent when none.
    pub offset: Option<[f64; 3]>,
    /// σ per axis of an estimated offset (µT).
    pub sigma: Option<[f64; 3]>,
    /// Per axis of an estimated offset: `observed`, `weak` or `unobserved`
    /// (a weak or unobserved axis's component is held at zero).
    pub observability: Option<[&'static str; 3]>,
    /// The soft-iron matrix applied, rows first.
    pub soft_iron: Option<[[f64; 3]; 3]>,
    /// Why there is no estimate (`insufficient`), or why no soft-iron matrix
    /// was fitted.
    pub note: Option<String>,
    /// The BIAS.json file a given correction came from.
    pub source: Option<String>,
    /// The map-free estimate (µT) when a map step changed it (then
    /// `offset` and `sigma` are the map step's).
    pub map_free_offset: Option<[f64; 3]>,
    /// σ per axis of the map-free estimate (µT).
    pub map_free_sigma: Option<[f64; 3]>,
    /// Windows the map step used (see `bias_refine`).
    pub map_windows: Option<usize>,
    /// Why the map step changed nothing, when it was tried.
    pub map_note: Option<String>,
}

fn observability_name(o: Observability) -> &'static str {
    match o {
        Observability::Observed => "observed",
        Observability::Weak => "weak",
        Observability::Unobserved => "unobserved",
    }
}

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[(i, j)]))
}

impl BiasReport {
    /// The report of samples used as they are, for the spec named `mode`.
    pub fn none(mode: &'static str) -> Self {
        BiasReport {
            mode,
            status: "none",
            offset: None,
            sigma: None,
            observability: None,
            soft_iron: None,
            note: None,
            source: None,
            map_free_offset: None,
            map_free_sigma: None,
            map_windows: None,
            map_note: None,
        }
    }

    /// One line for stderr: what was subtracted, with σ and observability
    /// per axis, or why nothing was.
    pub fn describe(&self) -> String {
        let v = |a: &[f64; 3]| format!("({:.2}, {:.2}, {:.2})", a[0], a[1], a[2]);
        match self.status {
            "none" => "mag bias: none (samples used as they are)".to_string(),
            "given" => {
                let mut s = format!(
                    "mag bias: given offset {} µT subtracted",
                    v(&self.offset.unwrap_or_default())
                );
                if self.soft_iron.is_some() {
                    s.push_str(", soft-iron matrix applied");
                }
                if let Some(src) = &self.source {
                    s.push_str(&format!(" (from {src})"));
                }
                s
            }
            "estimated" => {
                let b = self.offset.unwrap_or_default();
                let sigma = self.sigma.unwrap_or_default();
                let obs = self.observability.unwrap_or(["?"; 3]);
                let axes: Vec<String> = ["x", "y", "z"]
                    .iter()
                    .enumerate()
                    .map(|(i, a)| {
                        if obs[i] == "observed" || self.map_windows.is_some() {
                            format!("{a} {:+.2} ± {:.2}", b[i], sigma[i])
                        } else {
                            format!(
                                "{a} {:+.2} ± {:.2} ({} axis: its part along the weak \
                                 direction held at 0)",
                                b[i], sigma[i], obs[i]
                            )
                        }
                    })
                    .collect();
                let mut s = format!(
                    "mag bias: {}: estimated offset (µT, 1σ) {}; subtracted",
                    self.mode,
                    axes.join(", ")
                );
                if let (Some(b0), Some(s0), Some(n)) =
                    (self.map_free_offset, self.map_free_sigma, self.map_windows)
                {
                    s.push_str(&format!(
                        " (map-free estimate {} ± {}, then fitted against the map on {n} \
                         windows)",
                        v(&b0),
                        v(&s0)
                    ));
                }
                if let Some(n) = &self.map_note {
                    s.push_str(&format!(" (map-free only: {n})"));
                }
                match (&self.soft_iron, &self.note) {
                    (Some(_), _) => s.push_str("; soft-iron matrix fitted and applied"),
                    (None, Some(n)) => s.push_str(&format!("; no soft iron: {n}")),
                    _ => {}
                }
                s
            }
            _ => format!(
                "mag bias: {}: WARNING: the recording does not determine the offset ({}); \
                 NO correction applied (samples used as they are, as with --mag-bias none)",
                self.mode,
                self.note.as_deref().unwrap_or("insufficient")
            ),
        }
    }
}

/// The samples of one recording after `spec`, and what was done.
///
/// `Auto` runs [`estimate`] (with `options`); a recording that does not
/// determine the offset is not an error: its samples are returned as they
/// are, with status `insufficient` and the reason in the report. Errors: those
/// of [`estimate`].
pub fn resolve(
    spec: &MagBias,
    odometry: &Trajectory,
    mag: &[MagSample],
    body_from_mag: &UnitQuaternion<f64>,
    options: &BiasOptions,
) -> Result<(Vec<MagSample>, BiasReport)> {
    let mut report = BiasReport::none(spec.mode());
    match spec {
        MagBias::None => Ok((mag.to_vec(), report)),
        MagBias::Given { correction, source } => {
            report.status = "given";
            report.offset = Some(correction.offset.into());
            report.soft_iron = correction.matrix.as_ref().map(rows);
            report.source = source.clone();
            let out = mag
                .iter()
                .map(|m| MagSample {
                    t: m.t,
                    field: correction.correct(&m.field),
                })
                .collect();
            Ok((out, report))
        }
        MagBias::Auto | MagBias::AutoMapFree => {
            match estimate(odometry, mag, body_from_mag, options)? {
                BiasOutcome::Insufficient(i) => {
                    report.status = "insufficient";
                    report.note = Some(i.message);
                    Ok((mag.to_vec(), report))
                }
                BiasOutcome::Estimated(e) => {
                    report.status = "estimated";
                    report.offset = Some(e.offset.into());
                    report.sigma = Some(e.sigma().into());
                    report.observability =
                        Some(e.axes.map(|a| observability_name(a.observability)));
                    match &e.soft_iron {
                        SoftIron::Fitted { matrix } => report.soft_iron = Some(rows(matrix)),
                        SoftIron::NotSupported { reason } => report.note = Some(reason.clone()),
                        SoftIron::NotRequested => {}
                    }
                    Ok((apply(mag, &e), report))
                }
            }
        }
    }
}

/// Basis of the symmetric trace-free matrices `E` (orthonormal in the
/// Frobenius sense up to a factor 2).
fn soft_basis() -> [Matrix3<f64>; 5] {
    let s = 1.0 / 3f64.sqrt();
    [
        Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        Matrix3::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0),
        Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0),
        Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0),
        Matrix3::new(s, 0.0, 0.0, 0.0, s, 0.0, 0.0, 0.0, -2.0 * s),
    ]
}

/// One sample placed in `a`.
struct Placed {
    /// `R_i·y_i`.
    z: Vector3<f64>,
    /// World-frame effect of each fitted parameter (3 × k).
    x: Matrix3xX<f64>,
}

/// `d = a − b` for two 3 × k matrices, into the column-major slice `d`.
fn difference_into(d: &mut [f64], a: &Matrix3xX<f64>, b: &Matrix3xX<f64>) {
    debug_assert!(a.len() == d.len() && b.len() == d.len());
    for ((d, &a), &b) in d.iter_mut().zip(a.as_slice()).zip(b.as_slice()) {
        *d = a - b;
    }
}

/// `acc += (dᵀ·d)·f` for the 3 × k column-major slice `d` (`acc` k × k).
///
/// The fit's per-sample loops run this instead of nalgebra's
/// `d.transpose() * &d * f`, which allocates three matrices per sample
/// (`malloc` and `free` were 45 % of the map-free estimate's instructions). The
/// operations and their order are nalgebra's (its product of matrices
/// this small is one axpy per row of `d`: `((d₀ᵢd₀ⱼ + d₁ᵢd₁ⱼ) + d₂ᵢd₂ⱼ)`,
/// then the scaling, then the sum), so results are the same to the bit.
fn add_gram(acc: &mut DMatrix<f64>, d: &[f64], f: f64) {
    let k = acc.nrows();
    for j in 0..k {
        let dj = &d[3 * j..3 * j + 3];
        for i in 0..k {
            let di = &d[3 * i..3 * i + 3];
            acc[(i, j)] += (di[0] * dj[0] + di[1] * dj[1] + di[2] * dj[2]) * f;
        }
    }
}

/// `acc += (dᵀ·v)·f` for the 3 × k column-major slice `d` (see [`add_gram`]).
fn add_projection(acc: &mut DVector<f64>, d: &[f64], v: &Vector3<f64>, f: f64) {
    for (i, a) in acc.iter_mut().enumerate() {
        let di = &d[3 * i..3 * i + 3];
        *a += (di[0] * v[0] + di[1] * v[1] + di[2] * v[2]) * f;
    }
}

/// `d·β` for the 3 × k column-major slice `d`, in nalgebra's order (one
/// axpy per column: `(d₀β₀ + d₁β₁) + …`).
fn times(d: &[f64], beta: &DVector<f64>) -> Vector3<f64> {
    let mut y = Vector3::zeros();
    for (j, &b) in beta.iter().enumerate() {
        let dj = &d[3 * j..3 * j + 3];
        for c in 0..3 {
            y[c] = if j == 0 { dj[c] * b } else { dj[c] * b + y[c] };
        }
    }
    y
}

/// Per-bin weighted means.
struct Bins {
    /// Bin of each sample.
    of: Vec<usize>,
    /// Unweighted mean position of each bin.
    position: Vec<Vector3<f64>>,
}

fn make_bins(t: &[f64], positions: &[Vector3<f64>], options: &BiasOptions) -> Bins {
    let mut of = Vec::with_capacity(t.len());
    let mut sums: Vec<(Vector3<f64>, usize)> = Vec::new();
    let (mut path, mut s0, mut t0) = (0.0, 0.0, f64::NEG_INFINITY);
    for (i, (&ti, p)) in t.iter().zip(positions).enumerate() {
        if i > 0 {
            path += (p - positions[i - 1]).norm();
        }
        if sums.is_empty() || path - s0 >= options.bin_length || ti - t0 >= options.bin_duration {
            sums.push((Vector3::zeros(), 0));
            s0 = path;
            t0 = ti;
        }
        let last = sums.len() - 1;
        sums[last].0 += p;
        sums[last].1 += 1;
        of.push(last);
    }
    Bins {
        of,
        position: sums.into_iter().map(|(p, n)| p / n as f64).collect(),
    }
}

/// The normal equations of a set of bins for the fitted parameters `β`
/// (the blocks' own `F̄` eliminated), and what the residuals need.
struct Normal {
    a: DMatrix<f64>,
    r: DVector<f64>,
}

impl Normal {
    fn zeros(k: usize) -> Self {
        Self {
            a: DMatrix::zeros(k, k),
            r: DVector::zeros(k),
        }
    }
    fn add(&mut self, o: &Normal) {
        self.a += &o.a;
        self.r += &o.r;
    }
}

/// Everything the fit needs, fixed for the whole IRLS.
struct Problem<'a> {
    samples: &'a [Placed],
    bins: &'a Bins,
    k: usize,
    options: &'a BiasOptions,
}

/// Weighted bin means of `z` and `x`, with the sample weights `w`,
/// restricted to the samples whose bin is kept.
struct Means {
    count: Vec<f64>,
    z: Vec<Vector3<f64>>,
    x: Vec<Matrix3xX<f64>>,
}

impl Problem<'_> {
    fn n_bins(&self) -> usize {
        self.bins.position.len()
    }

    fn means(&self, w: &[f64]) -> Means {
        let nb = self.n_bins();
        let mut m = Means {
            count: vec![0.0; nb],
            z: vec![Vector3::zeros(); nb],
            x: vec![Matrix3xX::zeros(self.k); nb],
        };
        for (i, s) in self.samples.iter().enumerate() {
            let b = self.bins.of[i];
            m.count[b] += w[i];
            m.z[b] += s.z * w[i];
            for (acc, &v) in m.x[b].as_mut_slice().iter_mut().zip(s.x.as_slice()) {
                *acc += v * w[i];
            }
        }
        for b in 0..nb {
            if m.count[b] > 0.0 {
                m.z[b] /= m.count[b];
                m.x[b] /= m.count[b];
            }
        }
        m
    }

    /// Within-bin normal equations of the samples whose bin satisfies `keep`.
    fn within(&self, w: &[f64], means: &Means, keep: &dyn Fn(usize) -> bool) -> Normal {
        let mut n = Normal::zeros(self.k);
        let s2 = self.options.noise_sigma.powi(2);
        let mut dx = vec![0.0; 3 * self.k];
        for (i, s) in self.samples.iter().enumerate() {
            let b = self.bins.of[i];
            if !keep(b) || w[i] == 0.0 {
                continue;
            }
            difference_into(&mut dx, &s.x, &means.x[b]);
            let dz = s.z - means.z[b];
            add_gram(&mut n.a, &dx, w[i] / s2);
            add_projection(&mut n.r, &dx, &dz, w[i] / s2);
        }
        n
    }

    /// The GP over the bins `ids` (one block): its Cholesky factor and the
    /// solves the normal equations and residuals need.
    fn block(&self, ids: &[usize], wb: &[f64], means: &Means) -> Option<Block> {
        let n = ids.len();
        let o = self.options;
        let (sf2, sn2, l2) = (
            o.field_sigma.powi(2),
            o.noise_sigma.powi(2),
            o.length_scale.powi(2),
        );
        let mut kmat = DMatrix::zeros(n, n);
        for (a, &i) in ids.iter().enumerate() {
            for (b, &j) in ids.iter().enumerate().take(a + 1) {
                let d2 = (self.bins.position[i] - self.bins.position[j]).norm_squared();
                let v = sf2 * (-0.5 * d2 / l2).exp();
                kmat[(a, b)] = v;
                kmat[(b, a)] = v;
            }
            kmat[(a, a)] += sn2 / (means.count[i] * wb[i]).max(1e-12);
        }
        let chol = kmat.cholesky()?;
        let k = self.k;
        // Columns per component c: [1, x_c (k columns), z_c].
        let width = k + 2;
        let mut y = DMatrix::zeros(n, 3 * width);
        for (a, &i) in ids.iter().enumerate() {
            for c in 0..3 {
                y[(a, c * width)] = 1.0;
                for j in 0..k {
                    y[(a, c * width + 1 + j)] = means.x[i][(c, j)];
                }
                y[(a, c * width + k + 1)] = means.z[i][c];
            }
        }
        let gram = y.transpose() * chol.solve(&y);
        let mut normal = Normal::zeros(k);
        for c in 0..3 {
            let o0 = c * width;
            let s11 = gram[(o0, o0)];
            for i in 0..k {
                let xi1 = gram[(o0 + 1 + i, o0)];
                for j in 0..k {
                    normal.a[(i, j)] +=
                        gram[(o0 + 1 + i, o0 + 1 + j)] - xi1 * gram[(o0, o0 + 1 + j)] / s11;
                }
                normal.r[i] += gram[(o0 + 1 + i, o0 + k + 1)] - xi1 * gram[(o0, o0 + k + 1)] / s11;
            }
        }
        Some(Block {
            ids: ids.to_vec(),
            chol,
            gram,
            normal,
        })
    }
}

struct Block {
    ids: Vec<usize>,
    chol: nalgebra::Cholesky<f64, nalgebra::Dyn>,
    /// `[1, x_c, z_c]ᵀ·K⁻¹·[1, x_c, z_c]`, the components side by side.
    gram: DMatrix<f64>,
    normal: Normal,
}

impl Block {
    /// Residual χ² of the block at `beta`, and, when `loo`, the
    /// leave-one-out standardised residual of each of its bins
    /// (`[K⁻¹r]_b / √[K⁻¹]_bb`, per component, RMS over the components).
    fn residuals(&self, beta: &DVector<f64>, means: &Means, loo: bool) -> (f64, Vec<f64>) {
        let k = beta.len();
        let width = k + 2;
        let n = self.ids.len();
        let diag = loo.then(|| inverse_diagonal(self.chol.l_dirty()));
        let mut chi2 = 0.0;
        let mut e2 = vec![0.0; n];
        for c in 0..3 {
            let o0 = c * width;
            let mut fz = self.gram[(o0, o0 + k + 1)];
            for j in 0..k {
                fz -= self.gram[(o0, o0 + 1 + j)] * beta[j];
            }
            let f = fz / self.gram[(o0, o0)];
            let r = DVector::from_iterator(
                n,
                self.ids.iter().map(|&i| {
                    means.z[i][c] - f - (0..k).map(|j| means.x[i][(c, j)] * beta[j]).sum::<f64>()
                }),
            );
            let a = self.chol.solve(&r);
            chi2 += r.dot(&a);
            if let Some(d) = &diag {
                for b in 0..n {
                    e2[b] += a[b] * a[b] / d[b];
                }
            }
        }
        (chi2, e2.into_iter().map(|e| (e / 3.0).sqrt()).collect())
    }
}

/// The diagonal of `K⁻¹` from the Cholesky factor `L` of `K` (only its lower
/// triangle is read): `[K⁻¹]_jj = |L⁻¹·e_j|²`, each column of `L⁻¹` by
/// forward substitution from row `j` down (its rows above `j` are zero).
/// A sixth of the work of the full inverse that the leave-one-out residuals
/// used to take, which was half the time of the map-free estimate.
///
/// The columns are substituted [`LANES`] at a time, side by side, so that
/// each column of `L` is read once per group instead of once per column
/// (the loop was bound by those reads). A column started at the group's
/// first row has only zeros above its own `j`, and substituting zeros
/// leaves every value as it was (`x − l·0 = x`, `0/l = 0`: `L` is a
/// Cholesky factor, finite with a positive diagonal), so each column's
/// operations and results are those of substituting it alone (tested
/// against that, bit for bit).
fn inverse_diagonal(l: &DMatrix<f64>) -> DVector<f64> {
    let n = l.nrows();
    // Row-major n × LANES: row i holds the group's columns' entries i.
    let mut x = vec![[0.0f64; LANES]; n];
    let mut diag = DVector::zeros(n);
    for j0 in (0..n).step_by(LANES) {
        let lanes = LANES.min(n - j0);
        for row in &mut x[j0..] {
            *row = [0.0; LANES];
        }
        for b in 0..lanes {
            x[j0 + b][b] = 1.0;
        }
        // Column-oriented: column `c` of `L` is contiguous in memory.
        for c in j0..n {
            let d = l[(c, c)];
            let mut v = x[c];
            for vb in &mut v {
                *vb /= d;
            }
            x[c] = v;
            let col = l.column(c);
            for (xi, &lic) in x[c + 1..].iter_mut().zip(col.as_slice()[c + 1..].iter()) {
                for (xib, &vb) in xi.iter_mut().zip(&v) {
                    *xib -= lic * vb;
                }
            }
        }
        for b in 0..lanes {
            diag[j0 + b] = x[j0 + b..].iter().map(|row| row[b] * row[b]).sum();
        }
    }
    diag
}

/// Columns of `L⁻¹` that [`inverse_diagonal`] substitutes together: enough
/// that a row's lanes amortise each read of `L` eightfold, few enough that
/// the group's rows (8 doubles each, a 500-bin block's in 32 KB) stay in L1.
const LANES: usize = 8;

/// A fit in one parameterisation: the parameters, their covariance and what
/// the robust fit did.
struct Fit {
    beta: DVector<f64>,
    /// GLS covariance (scaled by the residual χ² per degree of freedom when
    /// above one), inflated per parameter to the jackknife's variance when
    /// that is larger.
    cov: DMatrix<f64>,
    outliers: usize,
    scale: f64,
}

/// Total normal equations of the bins that satisfy `keep`: within-bin terms
/// and the blocks, recomputed without the dropped bins where a block has any.
fn total_normal(
    problem: &Problem,
    w: &[f64],
    wb: &[f64],
    means: &Means,
    blocks: &[Block],
    keep: &dyn Fn(usize) -> bool,
) -> Option<Normal> {
    let mut total = problem.within(w, means, keep);
    for b in blocks {
        if b.ids.iter().all(|&i| keep(i)) {
            total.add(&b.normal);
        } else {
            let ids: Vec<usize> = b.ids.iter().copied().filter(|&i| keep(i)).collect();
            if !ids.is_empty() {
                total.add(&problem.block(&ids, wb, means)?.normal);
            }
        }
    }
    Some(total)
}

fn huber_weight(e: f64, h: f64) -> f64 {
    if e <= h { 1.0 } else { h / e }
}

/// IRLS on `problem`; `None` when a matrix is not positive definite (a
/// degenerate parameterisation).
fn fit(problem: &Problem) -> Option<Fit> {
    let o = problem.options;
    let (n, nb, k) = (problem.samples.len(), problem.n_bins(), problem.k);
    let sn2 = o.noise_sigma.powi(2);
    let block_ids: Vec<Vec<usize>> = (0..nb)
        .step_by(o.block_bins)
        .map(|s| (s..(s + o.block_bins).min(nb)).collect())
        .collect();
    let mut w = vec![1.0; n];
    let mut wb = vec![1.0; nb];
    for it in 0..o.iterations {
        let last = it + 1 == o.iterations || o.huber.is_none();
        let means = problem.means(&w);
        // The blocks are independent: factored in parallel, kept in order
        // (so every sum below runs in the same order as on one thread).
        let blocks: Vec<Block> = block_ids
            .par_iter()
            .map(|ids| problem.block(ids, &wb, &means))
            .collect::<Option<_>>()?;
        let total = total_normal(problem, &w, &wb, &means, &blocks, &|_| true)?;
        let beta = total.a.clone().cholesky()?.solve(&total.r);
        // Residuals: within bins, then of the bins.
        let mut chi2 = 0.0;
        let mut e_samples = vec![0.0; n];
        let mut dx = vec![0.0; 3 * k];
        for (i, s) in problem.samples.iter().enumerate() {
            let b = problem.bins.of[i];
            difference_into(&mut dx, &s.x, &means.x[b]);
            let r = (s.z - means.z[b]) - times(&dx, &beta);
            chi2 += w[i] * r.norm_squared() / sn2;
            e_samples[i] = r.norm() / (3.0 * sn2).sqrt();
        }
        let mut e_bins = vec![0.0; nb];
        let residuals: Vec<(f64, Vec<f64>)> = blocks
            .par_iter()
            .map(|b| b.residuals(&beta, &means, !last))
            .collect();
        for (b, (c, e)) in blocks.iter().zip(residuals) {
            chi2 += c;
            for (&i, e) in b.ids.iter().zip(e) {
                e_bins[i] = e;
            }
        }
        if !last {
            let h = o.huber.unwrap_or(f64::INFINITY);
            for (wi, &e) in w.iter_mut().zip(&e_samples) {
                *wi = huber_weight(e, h);
            }
            for (wi, &e) in wb.iter_mut().zip(&e_bins) {
                *wi = huber_weight(e, h);
            }
            continue;
        }
        let dof = (3 * (n - nb) + 3 * nb)
            .saturating_sub(3 * blocks.len() + k)
            .max(1);
        let scale = (chi2 / dof as f64).max(1.0);
        let mut cov = total.a.clone().try_inverse()? * scale;
        // Jackknife over contiguous segments of the walk.
        let groups = o.jackknife_groups.min(nb / 10);
        if groups >= 3 {
            let parts: Vec<Normal> = (0..groups)
                .into_par_iter()
                .map(|g| {
                    let (lo, hi) = (g * nb / groups, (g + 1) * nb / groups);
                    let keep = |i: usize| i < lo || i >= hi;
                    total_normal(problem, &w, &wb, &means, &blocks, &keep)
                })
                .collect::<Option<_>>()?;
            let estimates: Vec<DVector<f64>> = parts
                .into_iter()
                .filter_map(|part| Some(part.a.clone().cholesky()?.solve(&part.r)))
                .collect();
            if estimates.len() >= 3 {
                let g = estimates.len() as f64;
                let mean = estimates.iter().fold(DVector::zeros(k), |a, e| a + e) / g;
                let jack = estimates.iter().fold(DMatrix::zeros(k, k), |a, e| {
                    let d = e - &mean;
                    a + &d * d.transpose()
                }) * ((g - 1.0) / g);
                for j in 0..k {
                    cov[(j, j)] = cov[(j, j)].max(jack[(j, j)]);
                }
            }
        }
        let outliers =
            w.iter().filter(|&&x| x < 1.0).count() + wb.iter().filter(|&&x| x < 1.0).count();
        return Some(Fit {
            beta,
            cov,
            outliers,
            scale,
        });
    }
    None
}

/// Mean square deviation of the parameters' world-frame effects over the
/// samples: `(1/N)·Σ (X_i − X̄)ᵀ(X_i − X̄)`.
fn diversity(x: &[Matrix3xX<f64>]) -> DMatrix<f64> {
    let k = x[0].ncols();
    let n = x.len() as f64;
    let mut mean = Matrix3xX::zeros(k);
    for xi in x {
        mean += xi;
    }
    mean /= n;
    let mut acc = DMatrix::zeros(k, k);
    let mut d = vec![0.0; 3 * k];
    for xi in x {
        difference_into(&mut d, xi, &mean);
        add_gram(&mut acc, &d, 1.0);
    }
    acc / n
}

/// Eigenvalues ascending, with their eigenvectors as columns.
fn eigen_ascending(m: DMatrix<f64>) -> (Vec<f64>, DMatrix<f64>) {
    let e = SymmetricEigen::new(m);
    let mut order: Vec<usize> = (0..e.eigenvalues.len()).collect();
    order.sort_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
    let values = order.iter().map(|&i| e.eigenvalues[i]).collect();
    let vectors = DMatrix::from_columns(
        &order
            .iter()
            .map(|&i| e.eigenvectors.column(i).into_owned())
            .collect::<Vec<_>>(),
    );
    (values, vectors)
}

/// Directions with a diversity below this are left out of the fit altogether
/// (numerically degenerate); they are reported as weak like the others.
const FIT_FLOOR: f64 = 1e-5;

/// Largest soft-iron entry believed (25 %): larger ones are the fit
/// explaining something else.
const MAX_SOFT_ENTRY: f64 = 0.25;

/// A placed recording: rotation into `a`, position and field of each sample.
struct Placed3 {
    t: Vec<f64>,
    position: Vec<Vector3<f64>>,
    rotation: Vec<Matrix3<f64>>,
    y: Vec<Vector3<f64>>,
}

/// Fits the parameters `θ = V·β` (`V`: columns over the `k` parameters) and
/// returns `θ`, its covariance and the fit's bookkeeping.
fn fit_in(
    placed: &Placed3,
    bins: &Bins,
    x_full: &[Matrix3xX<f64>],
    v: &DMatrix<f64>,
    options: &BiasOptions,
) -> Option<(DVector<f64>, DMatrix<f64>, Fit)> {
    let samples: Vec<Placed> = (0..placed.t.len())
        .map(|i| Placed {
            z: placed.rotation[i] * placed.y[i],
            x: &x_full[i] * v,
        })
        .collect();
    let problem = Problem {
        samples: &samples,
        bins,
        k: v.ncols(),
        options,
    };
    let f = fit(&problem)?;
    let theta = v * &f.beta;
    let cov = v * &f.cov * v.transpose();
    Some((theta, cov, f))
}

/// Estimates the magnetometer offset of one recording (see the module
/// documentation): `odometry` gives the body poses in a gravity frame `a`,
/// `mag` the magnetometer samples in the magnetometer frame, which
/// `body_from_mag` rotates into the body frame. Samples outside the
/// odometry's span are dropped.
///
/// Errors: invalid `options` or a non-finite sample. A recording that does
/// not determine the offset is [`BiasOutcome::Insufficient`], not an error.
pub fn estimate(
    odometry: &Trajectory,
    mag: &[MagSample],
    body_from_mag: &UnitQuaternion<f64>,
    options: &BiasOptions,
) -> Result<BiasOutcome> {
    options.validate()?;
    let q = body_from_mag.to_rotation_matrix().into_inner();
    let mut placed = Placed3 {
        t: Vec::new(),
        position: Vec::new(),
        rotation: Vec::new(),
        y: Vec::new(),
    };
    for (i, m) in mag.iter().enumerate() {
        if !(m.t.is_finite() && m.field.iter().all(|v| v.is_finite())) {
            return Err(Error::param(
                "mag",
                format!("sample {i} (t = {}) is not finite", m.t),
            ));
        }
        let Some(pose) = odometry.interpolate(m.t) else {
            continue;
        };
        placed.t.push(m.t);
        placed.position.push(pose.position);
        placed
            .rotation
            .push(pose.rotation.to_rotation_matrix().into_inner() * q);
        placed.y.push(m.field);
    }
    let insufficient =
        |reason, message: String| Ok(BiasOutcome::Insufficient(Insufficient { reason, message }));
    let n = placed.t.len();
    if n < options.min_samples.max(2) {
        return insufficient(
            InsufficientReason::TooShort,
            format!(
                "only {n} magnetometer samples lie within the odometry's time span; \
                 at least {} are needed",
                options.min_samples.max(2)
            ),
        );
    }
    let bins = make_bins(&placed.t, &placed.position, options);
    let nb = bins.position.len();
    if nb < options.min_bins {
        let path: f64 = placed
            .position
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .sum();
        return insufficient(
            InsufficientReason::TooShort,
            format!(
                "the recording is too short: {nb} bins ({path:.1} m of path in {:.1} s), \
                 at least {} are needed",
                placed.t[n - 1] - placed.t[0],
                options.min_bins
            ),
        );
    }

    // Rotation diversity of the offset's directions.
    let x_hard: Vec<Matrix3xX<f64>> = placed
        .rotation
        .iter()
        .map(|r| Matrix3xX::from_column_slice(r.as_slice()))
        .collect();
    let (div, dirs) = eigen_ascending(diversity(&x_hard));
    let observed: Vec<bool> = div.iter().map(|&d| d >= options.min_diversity).collect();
    let degrees = |d: f64| d.max(0.0).sqrt().to_degrees();
    if observed.iter().filter(|&&o| o).count() < 2 {
        return insufficient(
            InsufficientReason::TooLittleRotation,
            format!(
                "the device turned too little: the rotation diversity of the offset's \
                 directions is {:.4}, {:.4}, {:.4} (about {:.0}°, {:.0}°, {:.0}° rms) and at \
                 least two must reach {} (about {:.0}°); walk a loop or turn the device",
                div[0],
                div[1],
                div[2],
                degrees(div[0]),
                degrees(div[1]),
                degrees(div[2]),
                options.min_diversity,
                degrees(options.min_diversity)
            ),
        );
    }

    // Soft iron, when asked for and supported.
    let yscale = (placed.y.iter().map(|y| y.norm_squared()).sum::<f64>() / n as f64).sqrt();
    let mut soft_iron = SoftIron::NotRequested;
    let mut solution: Option<(Vector3<f64>, Matrix3<f64>, Fit)> = None;
    if options.soft_iron {
        let basis = soft_basis();
        let x_soft: Vec<Matrix3xX<f64>> = (0..n)
            .map(|i| {
                let r = &placed.rotation[i];
                let mut x = Matrix3xX::zeros(8);
                x.fixed_columns_mut::<3>(0).copy_from(r);
                for (j, e) in basis.iter().enumerate() {
                    x.set_column(3 + j, &(-(r * e * placed.y[i]) / yscale));
                }
                x
            })
            .collect();
        let (div8, _) = eigen_ascending(diversity(&x_soft));
        if div8[0] < options.min_soft_diversity {
            soft_iron = SoftIron::NotSupported {
                reason: format!(
                    "the device did not turn through enough tilts: the weakest of the eight \
                     soft-iron directions has a diversity of {:.4}, below {}",
                    div8[0], options.min_soft_diversity
                ),
            };
        } else {
            let v = DMatrix::identity(8, 8);
            match fit_in(&placed, &bins, &x_soft, &v, options) {
                None => {
                    soft_iron = SoftIron::NotSupported {
                        reason: "the soft-iron fit is degenerate".into(),
                    }
                }
                Some((theta, cov, f)) => {
                    let e = (0..5).fold(Matrix3::zeros(), |a, j| {
                        a + basis[j] * (theta[3 + j] / yscale)
                    });
                    let largest = e.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                    let c = Matrix3::identity() + e;
                    match c.try_inverse() {
                        Some(ci) if largest <= MAX_SOFT_ENTRY => {
                            let cb = Vector3::new(theta[0], theta[1], theta[2]);
                            let cov_cb: Matrix3<f64> = cov.fixed_view::<3, 3>(0, 0).into_owned();
                            solution = Some((ci * cb, ci * cov_cb * ci.transpose(), f));
                            soft_iron = SoftIron::Fitted { matrix: c };
                        }
                        _ => {
                            soft_iron = SoftIron::NotSupported {
                                reason: format!(
                                    "the fitted soft-iron matrix is implausible (an entry of \
                                     {:.0} %, more than {:.0} %): the recording does not \
                                     separate it from the field",
                                    100.0 * largest,
                                    100.0 * MAX_SOFT_ENTRY
                                ),
                            }
                        }
                    }
                }
            }
        }
    }
    let (b, cov_b, f) = match solution {
        Some(s) => s,
        None => {
            let keep: Vec<usize> = (0..3).filter(|&j| div[j] >= FIT_FLOOR).collect();
            let v = DMatrix::from_columns(
                &keep
                    .iter()
                    .map(|&j| dirs.column(j).into_owned())
                    .collect::<Vec<_>>(),
            );
            let Some((theta, cov, f)) = fit_in(&placed, &bins, &x_hard, &v, options) else {
                return insufficient(
                    InsufficientReason::TooLittleRotation,
                    "the offset fit is degenerate".into(),
                );
            };
            (
                Vector3::new(theta[0], theta[1], theta[2]),
                cov.fixed_view::<3, 3>(0, 0).into_owned(),
                f,
            )
        }
    };

    // Weak directions held at zero.
    let mut p = Matrix3::zeros();
    let mut weak = Vec::new();
    for j in 0..3 {
        let mut d: Vector3<f64> = Vector3::new(dirs[(0, j)], dirs[(1, j)], dirs[(2, j)]);
        if observed[j] {
            p += d * d.transpose();
        } else {
            let big = d.iamax();
            if d[big] < 0.0 {
                d = -d;
            }
            weak.push(WeakDirection {
                direction: d,
                diversity: div[j],
                estimate: d.dot(&b),
                sigma: (d.transpose() * cov_b * d)[(0, 0)].max(0.0).sqrt(),
            });
        }
    }
    let offset = p * b;
    let covariance = p * cov_b * p;
    for j in 0..3 {
        if observed[j] {
            let d: Vector3<f64> = Vector3::new(dirs[(0, j)], dirs[(1, j)], dirs[(2, j)]);
            let sigma = (d.transpose() * covariance * d)[(0, 0)].max(0.0).sqrt();
            if sigma > options.max_sigma {
                return insufficient(
                    InsufficientReason::TooUncertain,
                    format!(
                        "the offset along ({:.2}, {:.2}, {:.2}) would have a σ of {sigma:.2} µT, \
                         more than {} µT: the walk's turns do not separate the offset from the \
                         field's variation",
                        d.x, d.y, d.z, options.max_sigma
                    ),
                );
            }
        }
    }
    let axes = std::array::from_fn(|i| {
        let weak_fraction: f64 = weak.iter().map(|w| w.direction[i].powi(2)).sum();
        AxisReport {
            sigma: covariance[(i, i)].max(0.0).sqrt(),
            weak_fraction,
            observability: if weak_fraction < 0.1 {
                Observability::Observed
            } else if weak_fraction <= 0.9 {
                Observability::Weak
            } else {
                Observability::Unobserved
            },
        }
    });
    Ok(BiasOutcome::Estimated(BiasEstimate {
        offset,
        soft_iron,
        covariance,
        axes,
        weak,
        diversity: [div[0], div[1], div[2]],
        samples: n,
        bins: nb,
        outliers: f.outliers,
        residual_scale: f.scale,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::room as fixtures;
    use crate::sim::sensor::ideal_magnetometer;
    use crate::trajectory::StampedPose;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// The bit patterns of `v`: equal only if every value is the same to
    /// the bit (`==` takes −0 for +0).
    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn the_slice_loops_are_nalgebras_expressions_bit_for_bit() {
        // What the fit's per-sample loops replaced, on random 3 × k
        // matrices with zeros and both signs (k = 8: soft iron).
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let u = rand_distr::Uniform::new(-3.0, 3.0).unwrap();
        for k in [1, 2, 3, 8] {
            for case in 0..50 {
                let mut draw = |_, _| {
                    let v: f64 = u.sample(&mut rng);
                    if case % 7 == 0 && v < -2.0 { 0.0 } else { v }
                };
                let (a, b) = (
                    Matrix3xX::from_fn(k, &mut draw),
                    Matrix3xX::from_fn(k, &mut draw),
                );
                let z = Vector3::from_fn(&mut draw);
                let beta = DVector::from_fn(k, |i, _| draw(i, 0));
                let f = draw(0, 0).abs() + 0.1;
                let start = DMatrix::from_fn(k, k, &mut draw);
                let r0 = DVector::from_fn(k, |i, _| draw(i, 0));
                let mut d = vec![0.0; 3 * k];
                difference_into(&mut d, &a, &b);
                let dx = &a - &b;
                let (mut acc, mut r) = (start.clone(), r0.clone());
                add_gram(&mut acc, &d, f);
                add_projection(&mut r, &d, &z, f);
                let want = &start + dx.transpose() * &dx * f;
                assert_eq!(bits(acc.as_slice()), bits(want.as_slice()), "k {k}");
                let want = &r0 + dx.transpose() * z * f;
                assert_eq!(bits(r.as_slice()), bits(want.as_slice()), "k {k}");
                let want = &dx * &beta;
                assert_eq!(
                    bits(times(&d, &beta).as_slice()),
                    bits(want.as_slice()),
                    "k {k}"
                );
                let mut g = start.clone();
                add_gram(&mut g, &d, 1.0);
                let want = &start + dx.transpose() * &dx;
                assert_eq!(bits(g.as_slice()), bits(want.as_slice()), "k {k}");
            }
        }
    }

    /// [`inverse_diagonal`] one column at a time (its earlier form).
    fn inverse_diagonal_by_columns(l: &DMatrix<f64>) -> DVector<f64> {
        let n = l.nrows();
        let mut x = vec![0.0; n];
        DVector::from_iterator(
            n,
            (0..n).map(|j| {
                x[j..].fill(0.0);
                x[j] = 1.0;
                for c in j..n {
                    let v = x[c] / l[(c, c)];
                    x[c] = v;
                    let col = l.column(c);
                    for (xi, &lic) in x[c + 1..].iter_mut().zip(col.as_slice()[c + 1..].iter()) {
                        *xi -= lic * v;
                    }
                }
                x[j..].iter().map(|v| v * v).sum()
            }),
        )
    }

    #[test]
    fn inverse_diagonal_is_that_of_the_inverse() {
        // A GP covariance of random points (as the blocks build it) and a
        // random SPD matrix: the forward substitution against the inverse.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let u = rand_distr::Uniform::new(0.0, 5.0).unwrap();
        for n in [1, 2, 7, 8, 9, 60, 133] {
            let p: Vec<Vector3<f64>> = (0..n)
                .map(|_| Vector3::new(u.sample(&mut rng), u.sample(&mut rng), 0.0))
                .collect();
            let gp = DMatrix::from_fn(n, n, |a, b| {
                25.0 * (-0.5 * (p[a] - p[b]).norm_squared()).exp() + if a == b { 0.3 } else { 0.0 }
            });
            let m = DMatrix::from_fn(n, n, |_, _| u.sample(&mut rng) - 2.5);
            let spd = &m * m.transpose() + DMatrix::identity(n, n);
            for k in [gp, spd] {
                let chol = k.clone().cholesky().unwrap();
                let fast = inverse_diagonal(chol.l_dirty());
                // Bit for bit what substituting one column at a time gives.
                let by_columns = inverse_diagonal_by_columns(chol.l_dirty());
                assert_eq!(bits(fast.as_slice()), bits(by_columns.as_slice()), "n {n}");
                let full = chol.inverse().diagonal();
                for j in 0..n {
                    assert!(
                        (fast[j] - full[j]).abs() <= 1e-10 * full[j].abs(),
                        "n {n}, j {j}: {} vs {}",
                        fast[j],
                        full[j]
                    );
                }
            }
        }
    }

    /// A 20 m room of slab dipoles (the fixtures' field) walked for `seconds`
    /// by a head-mounted sensor (the fixtures' walk: yaw sway, small pitch and
    /// roll), turned in addition through ±`tilt` rad of pitch and roll when
    /// `tilt > 0` (a device turned in the hand). The magnetometer reads
    /// `S·m + b` plus 0.4 µT of white noise at 100 Hz; the odometry is the
    /// true poses at 30 Hz in a random gravity frame.
    fn recording(
        seed: u64,
        b: Vector3<f64>,
        s: Matrix3<f64>,
        seconds: f64,
        tilt: f64,
    ) -> (Trajectory, Vec<MagSample>) {
        let field = fixtures::dipole_field(seed, 20.0, 40);
        let mut gt = fixtures::walk(seed, 20.0, seconds, 30.0);
        for p in &mut gt.poses {
            let (t, a) = (p.t, tilt);
            let extra = UnitQuaternion::from_euler_angles(
                a * (1.9 * t + 1.0).sin(),
                a * (1.3 * t + 0.4).sin(),
                0.0,
            );
            p.rotation *= extra;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xb1a5);
        let noise = Normal::new(0.0, 0.4).unwrap();
        let mag = ideal_magnetometer(&field, &gt, 100.0)
            .into_iter()
            .map(|m| MagSample {
                t: m.t,
                field: s * m.field + b + Vector3::from_fn(|_, _| noise.sample(&mut rng)),
            })
            .collect();
        let odometry = fixtures::to_odometry(&gt, &fixtures::random_transform(seed, 30.0));
        (odometry, mag)
    }

    fn run(odo: &Trajectory, mag: &[MagSample], options: &BiasOptions) -> BiasOutcome {
        estimate(odo, mag, &UnitQuaternion::identity(), options).unwrap()
    }

    fn estimated(outcome: BiasOutcome) -> BiasEstimate {
        match outcome {
            BiasOutcome::Estimated(e) => e,
            BiasOutcome::Insufficient(i) => panic!("insufficient: {i}"),
        }
    }

    #[test]
    fn offsets_up_to_30_ut_are_recovered_on_the_axes_the_walk_turns() {
        let cases = [
            (1, Vector3::new(30.0, -30.0, 30.0)),
            (2, Vector3::new(-25.0, 12.0, -8.0)),
            (3, Vector3::new(7.0, 28.0, -30.0)),
        ];
        for (seed, b) in cases {
            let (odo, mag) = recording(seed, b, Matrix3::identity(), 120.0, 0.0);
            let e = estimated(run(&odo, &mag, &BiasOptions::default()));
            let err = e.offset - b;
            eprintln!(
                "seed {seed}: offset {:.2?} err {:.2?} σ {:.2?} weak {:.3?} diversity {:.4?}",
                e.offset.as_slice(),
                err.as_slice(),
                e.sigma().as_slice(),
                e.weak,
                e.diversity
            );
            // The head-mounted sensor turns about its z axis: x and y are
            // observed, z is not and is held at zero.
            assert!(
                err.x.abs() < 0.5 && err.y.abs() < 0.5,
                "seed {seed}: {err:?}"
            );
            assert_eq!(e.axes[0].observability, Observability::Observed);
            assert_eq!(e.axes[1].observability, Observability::Observed);
            assert_eq!(e.axes[2].observability, Observability::Unobserved);
            assert_eq!(e.weak.len(), 1);
            assert!(e.weak[0].direction.z > 0.99);
            assert!(e.offset.z.abs() < 0.5);
            // The joint fit found it all the same (the poses are exact here).
            assert!((e.weak[0].estimate - b.z).abs() < 0.5, "{:?}", e.weak);
            assert!((e.offset_including_weak() - b).amax() < 0.5);
            assert!(e.axes[0].sigma < 0.5 && e.axes[1].sigma < 0.5);
            assert!(matches!(e.soft_iron, SoftIron::NotRequested));
        }
    }

    #[test]
    fn soft_iron_of_5_percent_is_recovered_when_the_device_tilts() {
        let s = Matrix3::new(1.05, 0.02, -0.01, 0.02, 0.95, 0.015, -0.01, 0.015, 1.03);
        let b = Vector3::new(-22.0, 30.0, 14.0);
        let (odo, mag) = recording(4, b, s, 120.0, 0.8);
        let options = BiasOptions {
            soft_iron: true,
            ..BiasOptions::default()
        };
        let e = estimated(run(&odo, &mag, &options));
        let err = e.offset - b;
        eprintln!(
            "soft: err {:.3?} σ {:.3?} {:?}",
            err.as_slice(),
            e.sigma().as_slice(),
            e.soft_iron
        );
        let SoftIron::Fitted { matrix } = e.soft_iron else {
            panic!("soft iron not fitted: {:?}", e.soft_iron);
        };
        assert!(err.amax() < 0.5, "{err:?}");
        assert!(e.weak.is_empty());
        // C·S is the identity up to the unobservable scale.
        let cs = matrix * s;
        let cs = cs / (cs.trace() / 3.0);
        assert!((cs - Matrix3::identity()).amax() < 0.01, "{cs}");
        // Without the soft-iron model the same recording is off by more.
        let hard = estimated(run(&odo, &mag, &BiasOptions::default()));
        assert!((hard.offset - b).amax() > 0.5);
    }

    #[test]
    fn a_level_walk_does_not_support_soft_iron_and_still_finds_the_offset() {
        // 5 % scaling between the horizontal axes and the up axis.
        let s = Matrix3::from_diagonal(&Vector3::new(1.05, 1.05, 0.95));
        let b = Vector3::new(18.0, -11.0, 25.0);
        let (odo, mag) = recording(5, b, s, 120.0, 0.0);
        let options = BiasOptions {
            soft_iron: true,
            ..BiasOptions::default()
        };
        let e = estimated(run(&odo, &mag, &options));
        let err = e.offset - b;
        eprintln!("level: err {:.3?} {:?}", err.as_slice(), e.soft_iron);
        assert!(matches!(e.soft_iron, SoftIron::NotSupported { .. }));
        assert!(err.x.abs() < 0.5 && err.y.abs() < 0.5, "{err:?}");
    }

    #[test]
    fn a_constant_added_to_the_samples_moves_the_offset_by_its_observed_part() {
        let b = Vector3::new(4.0, -6.0, 9.0);
        let (odo, mag) = recording(11, b, Matrix3::identity(), 60.0, 0.0);
        let c = Vector3::new(-13.0, 7.0, 20.0);
        let shifted: Vec<MagSample> = mag
            .iter()
            .map(|m| MagSample {
                t: m.t,
                field: m.field + c,
            })
            .collect();
        let e = estimated(run(&odo, &mag, &BiasOptions::default()));
        let f = estimated(run(&odo, &shifted, &BiasOptions::default()));
        // The hard-iron fit is linear in the samples (the robust weights
        // depend on residuals only), so the whole estimate shifts by c.
        let moved = f.offset_including_weak() - e.offset_including_weak();
        assert!((moved - c).amax() < 1e-6, "{moved:?}");
        assert!((f.sigma() - e.sigma()).amax() < 1e-6);
    }

    #[test]
    fn the_robust_fit_resists_passing_disturbances() {
        // Two 3 s disturbances of a 45 µT field that is there only while the
        // walker passes (a lift, a trolley): consistent with places, so only
        // its size and the rest of the walk give it away, and the turns
        // inside it still pull the fit.
        let b = Vector3::new(15.0, -20.0, 10.0);
        let (odo, mut mag) = recording(12, b, Matrix3::identity(), 120.0, 0.0);
        let disturbance = Vector3::new(40.0, 0.0, -20.0);
        for m in &mut mag {
            if (30.0..33.0).contains(&m.t) || (80.0..83.0).contains(&m.t) {
                let pose = odo.interpolate(m.t).unwrap();
                m.field += pose.rotation.inverse() * disturbance;
            }
        }
        let robust = estimated(run(&odo, &mag, &BiasOptions::default()));
        let er = (robust.offset - b).xy().amax();
        let plain = run(
            &odo,
            &mag,
            &BiasOptions {
                huber: None,
                ..BiasOptions::default()
            },
        );
        eprintln!(
            "disturbed: robust err {er:.2} σ {:.2?} ({} outliers); plain: {plain:?}",
            robust.sigma().as_slice(),
            robust.outliers
        );
        // Off by about a µT, and its σ (the jackknife's) says so.
        let sigma = robust.sigma().xy().amax();
        assert!(er < 1.5 && er < 2.0 * sigma, "robust {er}, σ {sigma}");
        // Plain least squares is thrown off, and its jackknife notices.
        match plain {
            BiasOutcome::Estimated(p) => assert!((p.offset - b).xy().amax() > 2.0 * er),
            BiasOutcome::Insufficient(i) => assert_eq!(i.reason, InsufficientReason::TooUncertain),
        }
        assert!(robust.outliers > 0);
    }

    #[test]
    fn calibrated_data_gives_an_offset_near_zero() {
        let (odo, mag) = recording(6, Vector3::zeros(), Matrix3::identity(), 120.0, 0.0);
        let e = estimated(run(&odo, &mag, &BiasOptions::default()));
        assert!(e.offset.amax() < 0.5, "{:?}", e.offset);
    }

    #[test]
    fn a_straight_walk_is_insufficient() {
        // 60 s straight ahead with the hand's few degrees of sway.
        let poses = (0..1800)
            .map(|i| {
                let t = i as f64 / 30.0;
                StampedPose {
                    t,
                    position: Vector3::new(1.2 * t, 0.0, 1.3),
                    rotation: UnitQuaternion::from_euler_angles(
                        0.03 * (1.9 * t).sin(),
                        0.03 * (1.3 * t).sin(),
                        0.05 * (0.7 * t).sin(),
                    ),
                }
            })
            .collect();
        let gt = Trajectory::new(poses);
        let field = fixtures::dipole_field(7, 80.0, 100);
        let mag: Vec<MagSample> = ideal_magnetometer(&field, &gt, 100.0)
            .into_iter()
            .map(|m| MagSample {
                t: m.t,
                field: m.field + Vector3::new(10.0, -5.0, 3.0),
            })
            .collect();
        let BiasOutcome::Insufficient(i) = run(&gt, &mag, &BiasOptions::default()) else {
            panic!("a straight walk gave an estimate");
        };
        eprintln!("{i}");
        assert_eq!(i.reason, InsufficientReason::TooLittleRotation);
        assert!(i.message.contains("turned too little"));
    }

    #[test]
    fn a_short_recording_is_insufficient() {
        let (odo, mag) = recording(
            8,
            Vector3::new(5.0, 5.0, 5.0),
            Matrix3::identity(),
            3.0,
            0.0,
        );
        let BiasOutcome::Insufficient(i) = run(&odo, &mag, &BiasOptions::default()) else {
            panic!("3 s gave an estimate");
        };
        assert_eq!(i.reason, InsufficientReason::TooShort);
        // No sample inside the odometry's span at all.
        let late: Vec<MagSample> = mag
            .iter()
            .map(|m| MagSample {
                t: m.t + 100.0,
                field: m.field,
            })
            .collect();
        let BiasOutcome::Insufficient(i) = run(&odo, &late, &BiasOptions::default()) else {
            panic!("no overlap gave an estimate");
        };
        assert_eq!(i.reason, InsufficientReason::TooShort);
        assert!(
            BiasOutcome::Insufficient(i)
                .into_result(std::path::Path::new("mag.csv"))
                .unwrap_err()
                .to_string()
                .starts_with("mag.csv: cannot estimate")
        );
    }

    #[test]
    fn bad_input_is_an_error() {
        let (odo, mut mag) = recording(9, Vector3::zeros(), Matrix3::identity(), 5.0, 0.0);
        let options = BiasOptions {
            length_scale: -1.0,
            ..BiasOptions::default()
        };
        assert!(estimate(&odo, &mag, &UnitQuaternion::identity(), &options).is_err());
        mag[10].field.x = f64::NAN;
        assert!(
            estimate(
                &odo,
                &mag,
                &UnitQuaternion::identity(),
                &BiasOptions::default()
            )
            .is_err()
        );
    }

    #[test]
    fn apply_subtracts_the_offset_and_applies_the_matrix() {
        let mut e = BiasEstimate {
            offset: Vector3::new(1.0, 2.0, 3.0),
            soft_iron: SoftIron::NotRequested,
            covariance: Matrix3::zeros(),
            axes: [AxisReport {
                sigma: 0.0,
                weak_fraction: 0.0,
                observability: Observability::Observed,
            }; 3],
            weak: Vec::new(),
            diversity: [1.0; 3],
            samples: 0,
            bins: 0,
            outliers: 0,
            residual_scale: 1.0,
        };
        let mag = [MagSample {
            t: 0.5,
            field: Vector3::new(11.0, 12.0, 13.0),
        }];
        assert_eq!(apply(&mag, &e)[0].field, Vector3::new(10.0, 10.0, 10.0));
        assert_eq!(apply(&mag, &e)[0].t, 0.5);
        e.soft_iron = SoftIron::Fitted {
            matrix: Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, 0.0)),
        };
        assert_eq!(e.correct(&mag[0].field), Vector3::new(20.0, 10.0, 0.0));
    }

    #[test]
    fn body_from_mag_rotates_the_frame_of_the_offset() {
        // The same recording with the magnetometer turned 90° about z in the
        // body: the offset comes out in the magnetometer's own frame.
        let b = Vector3::new(20.0, -10.0, 0.0);
        let (odo, mag) = recording(10, b, Matrix3::identity(), 120.0, 0.0);
        let body_from_mag =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5 * std::f64::consts::PI);
        let mag_frame: Vec<MagSample> = mag
            .iter()
            .map(|m| MagSample {
                t: m.t,
                field: body_from_mag.inverse() * m.field,
            })
            .collect();
        let outcome = estimate(&odo, &mag_frame, &body_from_mag, &BiasOptions::default()).unwrap();
        let e = estimated(outcome);
        let expected = body_from_mag.inverse() * b;
        assert!(
            (e.offset - expected).xy().amax() < 0.5,
            "{:?} vs {expected:?}",
            e.offset
        );
    }
}
