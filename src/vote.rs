//! Pose voting (paper, section III-B-2).
//!
//! A measured vector `m_i` in `a` and a map vector `m_j` in `w` that match in
//! feature space are taken to be the same physical field seen from two
//! gravity frames. Each defines a magnetic frame `h` at its position with x
//! along its horizontal field, so the match votes for
//! `T̃_wa = T_wh_j · T_h_i a`:
//!
//! ```text
//! ψ = θ_j − θ_i,        t = p_j − Rz(ψ) · p_i
//! ```
//!
//! `cos ψ` and `sin ψ` come from the headings' unit vectors by the angle
//! difference identities, so a vote costs a few multiplications and no
//! trigonometry. The same f32 expression is in `shaders/vote.wgsl`.

use crate::layout::{MapNode, Sample, Vote};
use crate::prefetch::{AHEAD, prefetch};

/// The vote of one matched pair (input measurement, map node).
#[inline]
pub fn cast_vote(sample: &Sample, node: &MapNode) -> Vote {
    // cos(θj − θi) and sin(θj − θi) from the unit heading vectors.
    let c = node.hx * sample.hx + node.hy * sample.hy;
    let s = node.hy * sample.hx - node.hx * sample.hy;
    // t = p_j − Rz(ψ) p_i
    let rx = c * sample.px - s * sample.py;
    let ry = s * sample.px + c * sample.py;
    Vote {
        x: node.px - rx,
        y: node.py - ry,
        z: node.pz - sample.pz,
        c,
        s,
    }
}

/// All votes of a window, in canonical (sample, node) order: for each sample
/// in order, its matched nodes in increasing index order.
///
/// `matches` is a CSR list: the nodes matched by sample `i` are
/// `nodes_matched[offsets[i]..offsets[i + 1]]`.
pub fn cast_votes(
    samples: &[Sample],
    nodes: &[MapNode],
    offsets: &[u32],
    nodes_matched: &[u32],
    out: &mut Vec<Vote>,
) {
    for (i, sample) in samples.iter().enumerate() {
        let matched = &nodes_matched[offsets[i] as usize..offsets[i + 1] as usize];
        out.extend(matched.iter().enumerate().map(|(k, &j)| {
            // A sample's matches on a large map are scattered across it
            // (at 10⁶ nodes, one in fifty): ask for the node ahead.
            if let Some(&ahead) = matched.get(k + AHEAD) {
                prefetch(&nodes[ahead as usize]);
            }
            cast_vote(sample, &nodes[j as usize])
        }));
    }
}

/// A vote's image in R⁵, `f(x, y, z, ψ) = (x, y, z, r cos ψ, r sin ψ)`
/// (paper, eq. 3), where Euclidean distance approximates the pose distance.
/// In f32, like the votes: DBSCAN's distances are defined on these values.
#[inline]
pub fn embed(vote: &Vote, yaw_scale: f32) -> [f32; 5] {
    [
        vote.x,
        vote.y,
        vote.z,
        yaw_scale * vote.c,
        yaw_scale * vote.s,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vote_aligns_the_pair() {
        // A sample at p_i with heading θ_i, a node at p_j with heading θ_j:
        // the vote maps p_i onto p_j and rotates θ_i onto θ_j.
        let (ti, tj) = (0.3f32, 2.1f32);
        let sample = Sample {
            px: 1.0,
            py: -2.0,
            pz: 0.5,
            hx: ti.cos(),
            hy: ti.sin(),
            fxy: 0.0,
            fz: 0.0,
            delta: 0.0,
        };
        let node = MapNode {
            px: 10.0,
            py: 3.0,
            pz: 1.5,
            hx: tj.cos(),
            hy: tj.sin(),
            fxy: 0.0,
            fz: 0.0,
            pad: 0.0,
        };
        let v = cast_vote(&sample, &node);
        let psi = v.s.atan2(v.c);
        assert!((psi - (tj - ti)).abs() < 1e-6);
        let mapped_x = v.c * sample.px - v.s * sample.py + v.x;
        let mapped_y = v.s * sample.px + v.c * sample.py + v.y;
        assert!((mapped_x - node.px).abs() < 1e-5);
        assert!((mapped_y - node.py).abs() < 1e-5);
        assert!((sample.pz + v.z - node.pz).abs() < 1e-6);
    }
}
