//! Step 3 of alignment: the consensus refined on the field residuals over
//! the overlap, symmetrically (see the [module documentation](super)).

use super::{AlignOptions, PreparedMap};
use crate::params::Params;
use crate::refine::{RefineOptions, refine};
use crate::transform::{GravityTransform, angle_diff};
use nalgebra::Vector3;

/// Outer passes of the overlap refinement (the overlap set is recomputed
/// between passes).
const REFINE_PASSES: usize = 3;

/// Every node of B inside A at `t`: `(index, field of A there)`.
pub(super) fn inside(
    a: &PreparedMap,
    b: &PreparedMap,
    t: &GravityTransform,
) -> Vec<(usize, Vector3<f64>)> {
    b.map
        .positions
        .iter()
        .enumerate()
        .filter_map(|(j, p)| {
            let q = t.apply(*p);
            if !a.covers(&q) {
                return None;
            }
            a.interp.field(&q).map(|f| (j, f))
        })
        .collect()
}

/// Refines `model_from_data` on the field residuals of `data`'s nodes that
/// land inside `model`, in `model`'s field model; `None` when the
/// refinement had too little overlap or was not accepted.
fn refine_one_sided(
    model: &PreparedMap,
    data: &PreparedMap,
    model_from_data: GravityTransform,
    params: &Params,
    options: &AlignOptions,
) -> Option<GravityTransform> {
    // Work in the data's frame re-centred at its centroid: the yaw then
    // turns about the overlap, not about an origin that may lie far away,
    // and the refinement's step bounds mean what they say.
    let c = data.centroid();
    let mut centred = model_from_data.compose(&GravityTransform::from_translation(c));
    let start = centred;
    let bound = 2.0 * options.consensus_eps;
    let refine_options = RefineOptions {
        huber: params.huber,
        max_shift: bound,
        max_turn: bound / params.yaw_scale,
        max_iterations: 30,
    };
    let mut accepted = false;
    for _ in 0..REFINE_PASSES {
        let current = centred.compose(&GravityTransform::from_translation(-c));
        let nodes = inside(model, data, &current);
        if nodes.len() < 4 {
            break;
        }
        let stride = nodes.len().div_ceil(options.max_refine_points);
        let points: Vec<(Vector3<f64>, Vector3<f64>)> = nodes
            .iter()
            .step_by(stride)
            .map(|&(j, _)| (data.map.positions[j] - c, data.map.fields[j]))
            .collect();
        let refined = refine(&model.interp, &points, centred, &refine_options);
        if !refined.accepted {
            break;
        }
        // Bound the total change too, not only each pass's.
        let total = (refined.transform.translation() - start.translation()).norm();
        let turn = angle_diff(refined.transform.yaw, start.yaw).abs();
        if total > bound || turn > bound / params.yaw_scale {
            break;
        }
        let step = (refined.transform.translation() - centred.translation()).norm()
            + params.yaw_scale * angle_diff(refined.transform.yaw, centred.yaw).abs();
        centred = refined.transform;
        accepted = true;
        if step < 1e-4 {
            break;
        }
    }
    accepted.then(|| centred.compose(&GravityTransform::from_translation(-c)))
}

/// The mean of two estimates of one transform of B's frame: the mean of
/// the points they map `pivot` to and the circular mean of their yaws.
pub(super) fn mean_transform(
    s: &GravityTransform,
    t: &GravityTransform,
    pivot: &Vector3<f64>,
) -> GravityTransform {
    let yaw = s.yaw + angle_diff(t.yaw, s.yaw) / 2.0;
    let q = (s.apply(*pivot) + t.apply(*pivot)) / 2.0;
    let rotated = GravityTransform::new(0.0, 0.0, 0.0, yaw).rotate(*pivot);
    GravityTransform::new(q.x - rotated.x, q.y - rotated.y, q.z - rotated.z, yaw)
}

/// The symmetric refinement of `a_from_b`: B's nodes in A's field model,
/// and A's nodes in B's. Each one-sided estimate is biased by the model
/// error of the map it interpolates (a local quadratic of a 1/r³ source
/// field, a few centimetres near strong sources in the sweep); the two
/// lattices see the same field from opposite sides, so their biases are
/// opposite and cancel to first order in the mean, taken at the overlap's
/// centroid. Returns the transform and whether refinement moved it.
pub(super) fn refine_symmetric(
    a: &PreparedMap,
    b: &PreparedMap,
    a_from_b: GravityTransform,
    params: &Params,
    options: &AlignOptions,
) -> (GravityTransform, bool) {
    let forward = refine_one_sided(a, b, a_from_b, params, options);
    let backward = refine_one_sided(b, a, a_from_b.inverse(), params, options).map(|t| t.inverse());
    match (forward, backward) {
        (Some(f), Some(g)) => {
            let nodes = inside(a, b, &f);
            let pivot = if nodes.is_empty() {
                b.centroid()
            } else {
                nodes
                    .iter()
                    .map(|&(j, _)| b.map.positions[j])
                    .sum::<Vector3<f64>>()
                    / nodes.len() as f64
            };
            (mean_transform(&f, &g, &pivot), true)
        }
        (Some(t), None) | (None, Some(t)) => (t, true),
        (None, None) => (a_from_b, false),
    }
}
