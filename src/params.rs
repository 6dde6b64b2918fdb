//! The algorithm's parameters, with the paper's values as defaults
//! (section IV-B, "Parameters").

use crate::confidence::ConfidenceModel;
use crate::error::{Error, Result};
use crate::recording::WindowSpec;
use crate::validate::{fraction, non_negative, positive};
use serde::{Deserialize, Serialize};

/// The operating point of the rejection rule, chosen by `maght calibrate`
/// with the built-in model: the lowest threshold at which every simulated
/// scene and window length it was fitted on has at most 0.5 % false
/// positives on unmapped floors and at least 0.95 precision in mapped areas
/// (see EXPERIMENTS.md, section 8).
pub const DEFAULT_MIN_CONFIDENCE: f64 = 0.61;

/// MagHT parameters. Every field is a flag of `maght locate`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// Map lattice step and input down-sampling step λ (m). Paper: 0.5.
    pub lambda: f64,
    /// r: metres per radian of yaw in the vote distance. Paper: 5.0 at
    /// λ = 0.5; [`Params::with_lattice`] keeps r/λ (see there).
    pub yaw_scale: f64,
    /// DBSCAN radius ε in the R⁵ vote space; `None` means `= lambda` (paper).
    pub eps: Option<f64>,
    /// DBSCAN minimum number of points in an ε-neighbourhood (the point
    /// itself included) for a core point. Paper: 8, twice the vote DoF.
    pub min_pts: usize,
    /// α, the adaptive matching radius factor. Paper: 0.67.
    pub alpha: f64,
    /// δmax, the largest matching radius in feature space (µT). Paper: 3.0.
    pub delta_max: f64,
    /// Window length along the travelled path (m). Contract default: 12.
    pub length: f64,
    /// Distance along the path between window starts (m). Contract default: 1.
    pub stride: f64,
    /// Refine the cluster estimate by least squares on the field residuals
    /// (see [`refine`](crate::refine)); `false` gives the paper's plain centroid.
    pub refine: bool,
    /// Huber threshold of the refinement's robust loss (µT).
    pub huber: f64,
    /// Windows whose calibrated probability of being correct is below this
    /// are reported as `none` (see [`confidence`](crate::confidence)); 0 keeps every
    /// cluster, as the paper does.
    pub min_confidence: f64,
    /// The model that gives that probability.
    pub confidence_model: ConfidenceModel,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            lambda: 0.5,
            yaw_scale: 5.0,
            eps: None,
            min_pts: 8,
            alpha: 0.67,
            delta_max: 3.0,
            length: 12.0,
            stride: 1.0,
            refine: true,
            huber: 2.0,
            min_confidence: DEFAULT_MIN_CONFIDENCE,
            confidence_model: ConfidenceModel::default(),
        }
    }
}

/// The paper's yaw scale per metre of lattice step (r / λ = 5 / 0.5): the
/// DBSCAN ball of radius ε = λ then spans ε / r = 0.1 rad (5.7°) of yaw
/// whatever λ.
pub const YAW_SCALE_PER_LAMBDA: f64 = 10.0;

impl Params {
    /// These parameters for a map of lattice step `lambda`: `lambda` set,
    /// and the yaw scale r moved with it so that r / λ stays what it was
    /// (the paper's 10 per metre by default). The vote distance mixes
    /// metres and radians; with ε = λ and a fixed r, a 0.1 m lattice
    /// would accept votes only within ε / r = 1.1° of yaw, tighter than an
    /// odometry's heading drift over a window, and the right cluster falls
    /// apart (simulated lab, 6 m windows: recall 0.13 with r = 5, 0.89
    /// with r = 1; EXPERIMENTS.md, section 8).
    pub fn with_lattice(&self, lambda: f64) -> Params {
        Params {
            lambda,
            yaw_scale: self.yaw_scale * lambda / self.lambda,
            ..*self
        }
    }

    /// The DBSCAN radius actually used (`eps`, or `lambda` when unset).
    pub fn eps(&self) -> f64 {
        self.eps.unwrap_or(self.lambda)
    }

    /// How recordings are cut into windows (`length`, `stride`).
    pub fn windows(&self) -> WindowSpec {
        WindowSpec {
            length: self.length,
            stride: self.stride,
        }
    }

    /// Checks every parameter's range; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        positive("lambda", self.lambda)?;
        positive("yaw_scale", self.yaw_scale)?;
        positive("eps", self.eps())?;
        positive("delta_max", self.delta_max)?;
        positive("length", self.length)?;
        positive("stride", self.stride)?;
        positive("huber", self.huber)?;
        non_negative("alpha", self.alpha)?;
        fraction("min_confidence", self.min_confidence)?;
        if self.min_pts == 0 {
            return Err(Error::param("min_pts", "must be at least 1"));
        }
        if self.length < self.lambda {
            return Err(Error::param(
                "length",
                format!(
                    "({}) must be at least lambda ({})",
                    self.length, self.lambda
                ),
            ));
        }
        Ok(())
    }
}
