//! One map from two aligned maps, on A's lattice.
//!
//! The merged map is expressed in A's frame and keeps A's nodes where A is:
//!
//! - **Overlap**: every node of A that B covers (a node of B within
//!   [`COVER_RADIUS`] λ of it, mapped into B by `b_from_a`) gets B's field
//!   there from B's own field model ([`FieldInterpolator`]), rotated into A
//!   by the yaw (a field is a vector: positions *and* field vectors change
//!   frame). When both maps carry a `std` column the lower-variance value is
//!   kept (B's standard deviation taken from its nearest node; ties keep A);
//!   otherwise the two are averaged.
//! - **B beyond A**: nodes of B that A does not cover are appended as they
//!   are (position mapped into A, field rotated), after A's nodes, in B's
//!   order. They are not snapped to A's lattice: that would need A's lattice
//!   origin and parity, which a map file does not carry, and resampling
//!   would smooth B's data a second time; "not covered" means more than
//!   0.8 λ from every A node, so appended nodes never crowd A's.
//!
//! The output has a `std` column only when both inputs have one (an average
//! of two values has no `std` of its own in the file format).
//!
//! [`COVER_RADIUS`]: super::COVER_RADIUS
//! [`FieldInterpolator`]: crate::map::interp::FieldInterpolator

use super::PreparedMap;
use crate::map::MagneticMap;
use crate::transform::GravityTransform;

/// How the nodes of a merged map came about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct MergeStats {
    /// Nodes of A kept unchanged (outside B).
    pub a_only: usize,
    /// Nodes of A fused with B's field.
    pub fused: usize,
    /// Of the fused nodes, those where B's lower variance won.
    pub took_b: usize,
    /// Nodes of B appended beyond A.
    pub b_only: usize,
}

/// Merges B into A (see the module documentation); `a_from_b` maps B's
/// frame into A's.
pub fn merge(
    a: &PreparedMap,
    b: &PreparedMap,
    a_from_b: &GravityTransform,
) -> (MagneticMap, MergeStats) {
    let b_from_a = a_from_b.inverse();
    let with_std = match (&a.map.std, &b.map.std) {
        (Some(sa), Some(sb)) => Some((sa, sb)),
        _ => None,
    };
    let mut stats = MergeStats::default();
    let mut out = MagneticMap {
        positions: Vec::with_capacity(a.map.len() + b.map.len()),
        fields: Vec::with_capacity(a.map.len() + b.map.len()),
        std: with_std.map(|_| Vec::with_capacity(a.map.len() + b.map.len())),
        // The nominal node spacing of both maps (alignment needs one λ);
        // B's nodes beyond A are not on A's lattice.
        meta: a.map.meta.clone(),
    };
    for (i, (p, m)) in a.map.positions.iter().zip(&a.map.fields).enumerate() {
        let q = b_from_a.apply(*p);
        let from_b = b
            .covers(&q)
            .then(|| b.interp.field(&q))
            .flatten()
            .map(|f| a_from_b.rotate(f));
        let (field, std) = match (from_b, with_std) {
            (None, _) => {
                stats.a_only += 1;
                (*m, with_std.map(|(sa, _)| sa[i]))
            }
            (Some(fb), Some((sa, sb))) => {
                stats.fused += 1;
                let sb = sb[b.nearest(&q).0];
                if sb < sa[i] {
                    stats.took_b += 1;
                    (fb, Some(sb))
                } else {
                    (*m, Some(sa[i]))
                }
            }
            (Some(fb), None) => {
                stats.fused += 1;
                ((m + fb) / 2.0, None)
            }
        };
        out.positions.push(*p);
        out.fields.push(field);
        if let (Some(s), Some(v)) = (out.std.as_mut(), std) {
            s.push(v);
        }
    }
    for (j, (p, m)) in b.map.positions.iter().zip(&b.map.fields).enumerate() {
        let q = a_from_b.apply(*p);
        if a.covers(&q) {
            continue;
        }
        stats.b_only += 1;
        out.positions.push(q);
        out.fields.push(a_from_b.rotate(*m));
        if let (Some(s), Some((_, sb))) = (out.std.as_mut(), with_std) {
            s.push(sb[j]);
        }
    }
    (out, stats)
}
