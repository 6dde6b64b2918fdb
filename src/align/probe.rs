//! Step 1 of alignment: map B cut into probe walks, prepared by the
//! localizer's own code (see the [module documentation](super)).

use super::{AlignOptions, PreparedMap};
use crate::localizer::{Localizer, PreparedWindow};
use crate::params::Params;
use crate::recording::{Measurement, Window};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// Largest heading change of a probe walk per λ step (rad): curves of a
/// few metres' radius, like a person walking.
const PROBE_MAX_TURN: f64 = 0.25;

/// Mixed into the user's seed so that seed 0 does not start ChaCha at zero.
const PROBE_SEED_SALT: u64 = 0xA11C_4E55_9E37_79B9;

/// The shortest probe the default rule picks (m).
pub const MIN_PROBE_LENGTH: f64 = 4.0;

/// The probe length (m): `options.probe_length` when given; else the
/// localizer's window length, capped at 4/3 of map B's smaller horizontal
/// extent (at least [`MIN_PROBE_LENGTH`]). A probe walk turns away from B's
/// edges but is dropped when they stop it before half its length: 12 m
/// probes in a 6 m room mostly are, and those that survive wind around the
/// walls (issue R1: "no overlap" with the defaults on two maps of one lab).
pub fn probe_length(b: &PreparedMap, params: &Params, options: &AlignOptions) -> f64 {
    if let Some(l) = options.probe_length {
        return l;
    }
    let extent = b
        .map
        .bounds()
        .map(|(lo, hi)| (hi.x - lo.x).min(hi.y - lo.y))
        .unwrap_or(0.0);
    params
        .length
        .min((extent * 4.0 / 3.0).max(MIN_PROBE_LENGTH))
}

/// Cuts map B into probe walks (see the module documentation), in
/// deterministic order. Each window's measurements are relative to its
/// barycentre `origin`, in B's frame; `t_start` is 0 and `t_end` the walk's
/// length in metres (probes have no clock). Walks that B's edges stop
/// before half the probe length are dropped, so fewer than
/// `options.probes` windows may come back.
pub fn probe_windows(b: &PreparedMap, params: &Params, options: &AlignOptions) -> Vec<Window> {
    let lambda = params.lambda;
    let length = probe_length(b, params, options);
    let steps = ((length / lambda).round() as usize).max(1);
    let n = b.map.len();
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed ^ PROBE_SEED_SALT);
    let mut windows = Vec::with_capacity(options.probes);
    for _ in 0..options.probes {
        let start = b.map.positions[rng.random_range(0..n)];
        let mut heading: f64 = rng.random_range(-PI..PI);
        let mut points = vec![start];
        let mut p = start;
        for _ in 0..steps {
            heading += rng.random_range(-PROBE_MAX_TURN..PROBE_MAX_TURN);
            // Which way to try first when the edge is ahead; drawn every
            // step so the stream does not depend on where edges are.
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let next = (0..=4)
                .flat_map(|k| {
                    let turn = k as f64 * PI / 4.0;
                    [side * turn, -side * turn]
                })
                .map(|turn| heading + turn)
                .map(|h| (h, p + lambda * Vector3::new(h.cos(), h.sin(), 0.0)))
                .find(|(_, q)| b.covers(q));
            match next {
                Some((h, q)) => {
                    heading = h;
                    p = q;
                    points.push(q);
                }
                None => break,
            }
        }
        if points.len() * 2 < steps + 1 {
            continue;
        }
        let measurements: Vec<Measurement> = points
            .iter()
            .filter_map(|q| {
                b.interp.field(q).map(|field| Measurement {
                    position: *q,
                    field,
                })
            })
            .collect();
        if measurements.is_empty() {
            continue;
        }
        let travelled = (points.len() - 1) as f64 * lambda;
        windows.push(Window::centred(windows.len(), 0.0, travelled, measurements));
    }
    windows
}

/// The probes of map B prepared for matching by `localizer` (only its
/// parameters matter: any localizer with the same [`Params`] prepares the
/// same probes).
pub fn probes(
    localizer: &Localizer,
    b: &PreparedMap,
    options: &AlignOptions,
) -> Vec<PreparedWindow> {
    probe_windows(b, localizer.params(), options)
        .iter()
        .map(|w| localizer.prepare(w))
        .collect()
}
