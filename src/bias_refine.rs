//! The magnetometer offset that the map-free estimate ([`crate::mag_bias`])
//! leaves, fitted against the map (`--mag-bias auto`'s second step, issue
//! [R3]).
//!
//! # Why
//!
//! One recording alone does not fix the offset along the axis that stays
//! vertical (a handheld phone hardly tilts), and fixes the other axes to
//! about 0.5–1 µT on the real walks; the vote features `(|m_xy|, m_z)` need
//! better than that (on the Kok & Solin *eight*, 0.6 µT along the vertical
//! axis costs three quarters of the windows at the default confidence). The
//! map knows the absolute field, so the windows it localizes tell the rest.
//!
//! # How
//!
//! Every window is localized with the confidence rejection off
//! (`min_confidence = 0`): each cluster gives a pose `T_wa`. For a window
//! whose samples lie mostly inside the map, the offset left in its samples is
//! the least-squares solution of `R_i·(y_i − δ) = F(T_wa·p_i)`, i.e. the mean
//! over its samples of `y_i − R_iᵀ·F(T_wa·p_i)` (`R_i` the magnetometer's
//! rotation into `w`, `F` the map's field). Windows localized wrongly give
//! arbitrary values: the **median** over windows, per axis of the body frame
//! (so that the result does not depend on how the magnetometer is mounted),
//! takes them out as long as most windows inside the map are right. `δ` is
//! subtracted and the whole repeated (the poses get better with the field)
//! until `δ` changes by less than `tolerance`. Too few usable windows (a walk
//! outside the map, a map that does not match): nothing is changed, and the
//! outcome says so.
//!
//! σ is the median's (1.25 · 1.4826 · MAD / √n), with `n` the number of
//! independent windows (the windows overlap: `n = used · spacing / length`,
//! at most `used`). A round localizes at most
//! [`MAP_STEP_WINDOWS`] windows, every k-th of a long recording (spacing
//! `k · stride`).

use crate::error::Result;
use crate::localizer::decision::decide;
use crate::localizer::{Localizer, PreparedWindow, WindowResult};
use crate::mag_bias::{BiasOptions, BiasReport, MagBias, resolve};
use crate::map::interp::FieldInterpolator;
use crate::recording::{MagSample, Recording};
use crate::trajectory::{StampedPose, Trajectory};
use nalgebra::{UnitQuaternion, Vector3};
use rayon::prelude::*;
use std::path::Path;

/// The most windows one round of [`refine_offset`] localizes; a recording
/// with more uses every k-th window (k the smallest that fits), so the map
/// step costs at most four times this many windows however long the
/// recording (a 10⁶-window recording: 0.1 % more work, instead of 4×).
pub const MAP_STEP_WINDOWS: usize = 256;

/// Settings of [`refine_offset`].
#[derive(Debug, Clone, PartialEq)]
pub struct MapRefineOptions {
    /// Largest number of localize-and-fit rounds.
    pub iterations: usize,
    /// Stop when a round changes the offset by less than this (µT).
    pub tolerance: f64,
    /// Smallest number of usable windows.
    pub min_windows: usize,
    /// Smallest fraction of a window's samples inside the map.
    pub min_inside: f64,
}

impl Default for MapRefineOptions {
    fn default() -> Self {
        Self {
            iterations: 4,
            tolerance: 0.05,
            min_windows: 5,
            min_inside: 0.5,
        }
    }
}

/// What [`refine_offset`] found.
#[derive(Debug, Clone, PartialEq)]
pub enum MapRefinement {
    /// The offset left in the samples given (µT, frame of the samples):
    /// subtract it.
    Fitted {
        /// The offset left.
        delta: Vector3<f64>,
        /// Its σ per axis (µT), from the last round.
        sigma: Vector3<f64>,
        /// Windows used in the last round.
        windows: usize,
        /// Rounds run.
        rounds: usize,
    },
    /// Too few windows could be used: nothing to subtract.
    NotEnough {
        /// Why, in words.
        reason: String,
    },
}

/// The per-window offsets left in `mag` given the windows' poses, in the
/// body frame (`body_from_mag` times the magnetometer-frame offset).
/// `poses` holds the odometry interpolated at each sample's time (`None`
/// outside its span), computed once for every round: the windows overlap,
/// so each sample lies in up to `length / stride` of them.
fn window_offsets(
    interp: &FieldInterpolator,
    results: &[WindowResult],
    poses: &[Option<StampedPose>],
    mag: &[MagSample],
    body_from_mag: &UnitQuaternion<f64>,
    min_inside: f64,
) -> Vec<Vector3<f64>> {
    results
        .iter()
        .filter_map(|r| {
            let map_from_odom = r.pose?;
            let first = mag.partition_point(|m| m.t < r.t_start);
            let end = mag.partition_point(|m| m.t <= r.t_end);
            let (mut sum, mut inside, mut total) = (Vector3::zeros(), 0usize, 0usize);
            for (m, pose) in mag[first..end].iter().zip(&poses[first..end]) {
                let Some(pose) = pose else {
                    continue;
                };
                total += 1;
                let body_rotation = map_from_odom.rotation() * pose.rotation;
                if let Some(f) = interp.field(&map_from_odom.apply(pose.position)) {
                    sum += body_from_mag * m.field - body_rotation.inverse() * f;
                    inside += 1;
                }
            }
            (inside > 0 && inside as f64 >= min_inside * total as f64).then(|| sum / inside as f64)
        })
        .collect()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Fits the offset left in `mag` (already corrected by the map-free
/// estimate) against the map of `localizer`, localizing with its parameters
/// but no confidence rejection. `source` names the magnetometer file in
/// errors.
///
/// The caller's localizer is the one its own run uses afterwards: one
/// feature index serves both, and the field models the map step fits are
/// already there for the run's refinement (a batch builds one for all its
/// recordings).
///
/// Errors: those of [`Recording::new`] and [`Recording::require_windows`].
pub fn refine_offset(
    localizer: &Localizer,
    odometry: &Trajectory,
    mag: &[MagSample],
    body_from_mag: &UnitQuaternion<f64>,
    source: &Path,
    options: &MapRefineOptions,
) -> Result<MapRefinement> {
    // `decide` below gets no confidence threshold: the localizer itself
    // does not depend on it.
    let params = localizer.params();
    // The localizer's own field models (the same map and λ): one set of
    // fits serves both the windows' refinement and the offset's residuals.
    let interp = localizer.field_model();
    let spec = params.windows();
    let poses: Vec<Option<StampedPose>> = mag.iter().map(|m| odometry.interpolate(m.t)).collect();
    let mut delta = Vector3::zeros();
    let mut outcome = MapRefinement::NotEnough {
        reason: "no round was run".into(),
    };
    for round in 1..=options.iterations.max(1) {
        let current: Vec<MagSample> = mag
            .iter()
            .map(|m| MagSample {
                t: m.t,
                field: m.field - delta,
            })
            .collect();
        let recording = Recording::new(odometry, &current, body_from_mag, params.lambda, source)?;
        // The localizer's own bound on the work, before any of it (a stride
        // of 1e-9 m must be an error here too, not hours of localizing).
        let n = recording.require_windows(&spec)?;
        // At most MAP_STEP_WINDOWS windows, evenly spread: a median needs no
        // more, and a long recording must not pay four extra localizations.
        let every = n.div_ceil(MAP_STEP_WINDOWS).max(1);
        let prepared: Vec<PreparedWindow> = (0..n)
            .step_by(every)
            .collect::<Vec<_>>()
            .into_par_iter()
            .map(|k| localizer.prepare(&recording.window(k, &spec)))
            .collect();
        // With no rejection every window with a cluster gives its pose; the
        // agreement feature, which needs all neighbours, changes only the
        // (unused) confidence.
        let results = decide(
            &localizer.candidate_batch(&prepared),
            &[],
            &[],
            &params.confidence_model,
            0.0,
        );
        let windows_per_independent = (params.length / (every as f64 * params.stride)).max(1.0);
        let offsets = window_offsets(
            interp,
            &results,
            &poses,
            &current,
            body_from_mag,
            options.min_inside,
        );
        if offsets.len() < options.min_windows {
            if round == 1 {
                return Ok(MapRefinement::NotEnough {
                    reason: format!(
                        "{} of {} windows localized with at least {:.0} % of their samples \
                         inside the map, fewer than {}",
                        offsets.len(),
                        results.len(),
                        100.0 * options.min_inside,
                        options.min_windows
                    ),
                });
            }
            break;
        }
        let n_eff = (offsets.len() as f64 / windows_per_independent).max(1.0);
        // The medians per axis of the body frame, not the magnetometer's: a
        // median per axis depends on the axes, and the body's are the ones
        // the walk defines (a magnetometer mounted turned, with its rotation
        // given, gives the result of the same samples turned into the body).
        let mut step_body = Vector3::zeros();
        let mut sigma_body = Vector3::zeros();
        for axis in 0..3 {
            let mut v: Vec<f64> = offsets.iter().map(|o| o[axis]).collect();
            let m = median(&mut v);
            let mut dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
            step_body[axis] = m;
            sigma_body[axis] = 1.2533 * 1.4826 * median(&mut dev) / n_eff.sqrt();
        }
        let mag_from_body = body_from_mag.inverse();
        let step = mag_from_body * step_body;
        // σ per magnetometer axis, the body axes' errors taken independent.
        let r = mag_from_body.to_rotation_matrix().into_inner();
        let sigma = Vector3::from_fn(|i, _| {
            (0..3)
                .map(|j| (r[(i, j)] * sigma_body[j]).powi(2))
                .sum::<f64>()
                .sqrt()
        });
        delta += step;
        outcome = MapRefinement::Fitted {
            delta,
            sigma,
            windows: offsets.len(),
            rounds: round,
        };
        if step.norm() < options.tolerance {
            break;
        }
    }
    Ok(outcome)
}

/// `mag_bias::resolve`, then, for an `auto` estimate, [`refine_offset`]
/// against the map of `localizer`: the samples corrected by both, and the
/// report of both. A map step that cannot be made leaves the map-free
/// estimate, with the reason in `map_note`.
pub fn resolve_with_map(
    spec: &MagBias,
    localizer: &Localizer,
    odometry: &Trajectory,
    mag: &[MagSample],
    body_from_mag: &UnitQuaternion<f64>,
    source: &Path,
    options: &BiasOptions,
) -> Result<(Vec<MagSample>, BiasReport)> {
    let (corrected, mut report) = resolve(spec, odometry, mag, body_from_mag, options)?;
    if report.status != "estimated" || *spec == MagBias::AutoMapFree {
        return Ok((corrected, report));
    }
    match refine_offset(
        localizer,
        odometry,
        &corrected,
        body_from_mag,
        source,
        &MapRefineOptions::default(),
    )? {
        MapRefinement::NotEnough { reason } => {
            report.map_note = Some(reason);
            Ok((corrected, report))
        }
        MapRefinement::Fitted {
            delta,
            sigma,
            windows,
            ..
        } => {
            let b0 = Vector3::from(report.offset.unwrap_or_default());
            // The samples were corrected as C·(y − b0); subtracting δ after
            // that is the offset b0 + C⁻¹·δ.
            let extra = match report.soft_iron {
                Some(rows) => {
                    let c = nalgebra::Matrix3::from_fn(|i, j| rows[i][j]);
                    c.try_inverse().map_or(delta, |ci| ci * delta)
                }
                None => delta,
            };
            report.map_free_offset = report.offset;
            report.map_free_sigma = report.sigma;
            report.offset = Some((b0 + extra).into());
            report.sigma = Some(sigma.into());
            report.map_windows = Some(windows);
            let out = corrected
                .iter()
                .map(|m| MagSample {
                    t: m.t,
                    field: m.field - delta,
                })
                .collect();
            Ok((out, report))
        }
    }
}
