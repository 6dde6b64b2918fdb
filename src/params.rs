//! The algorithm's parameters, with the paper's values as defaults
//! (section IV-B, "Parameters").

use crate::confidence::ConfidenceModel;
use crate::error::{Error, Result};

/// The operating point of the rejection rule, chosen by `maght calibrate`:
/// the lowest threshold at which every simulated scene has at most 0.5 %
/// false positives on unmapped floors and at least 0.95 precision in mapped
/// areas (see EXPERIMENTS.md).
pub const DEFAULT_MIN_CONFIDENCE: f64 = 0.86;
use serde::{Deserialize, Serialize};

/// MagHT parameters. Every field is a flag of `maght locate`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// Map lattice step and input down-sampling step λ (m). Paper: 0.5.
    pub lambda: f64,
    /// r: metres per radian of yaw in the vote distance. Paper: 5.0.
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
    /// (see [`crate::refine`]); `false` gives the paper's plain centroid.
    pub refine: bool,
    /// Huber threshold of the refinement's robust loss (µT).
    pub huber: f64,
    /// Windows whose calibrated probability of being correct is below this
    /// are reported as `none` (see [`crate::confidence`]); 0 keeps every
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

impl Params {
    /// The DBSCAN radius actually used (`eps`, or `lambda` when unset).
    pub fn eps(&self) -> f64 {
        self.eps.unwrap_or(self.lambda)
    }

    /// Checks every parameter's range; the error names the flag.
    pub fn validate(&self) -> Result<()> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::Param(format!(
                    "--{name} must be a positive number, got {v}"
                )))
            }
        };
        positive("lambda", self.lambda)?;
        positive("yaw-scale", self.yaw_scale)?;
        positive("eps", self.eps())?;
        positive("delta-max", self.delta_max)?;
        positive("length", self.length)?;
        positive("stride", self.stride)?;
        positive("huber", self.huber)?;
        if !(self.alpha.is_finite() && self.alpha >= 0.0) {
            return Err(Error::Param(format!(
                "--alpha must be a non-negative number, got {}",
                self.alpha
            )));
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return Err(Error::Param(format!(
                "--min-confidence must be between 0 and 1, got {}",
                self.min_confidence
            )));
        }
        if self.min_pts == 0 {
            return Err(Error::Param("--min-pts must be at least 1".into()));
        }
        if self.length < self.lambda {
            return Err(Error::Param(format!(
                "--length ({}) must be at least --lambda ({})",
                self.length, self.lambda
            )));
        }
        Ok(())
    }
}
