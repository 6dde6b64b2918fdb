//! Step 4 and 5 of alignment: how well the two maps' fields agree over the
//! overlap the transform claims, the confidence score, and the decision
//! rule (see the [module documentation](super)).

use super::consensus::ProbeEvidence;
use super::refine::inside;
use super::{AlignOptions, PreparedMap};
use crate::stats::median;
use crate::transform::GravityTransform;
use nalgebra::Vector3;
use serde::{Serialize, Serializer};
use std::fmt;

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Aabb {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

/// How well map B's field agrees with map A's over the overlap a transform
/// claims.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct OverlapFit {
    /// RMS over the nodes of B inside A of the difference between the two
    /// maps' field models there, `|B_A(T p_j) − Rz(ψ) B_B(p_j)|` (µT).
    pub residual_rms: Option<f64>,
    /// Median over the same nodes of that difference (µT): unlike the RMS,
    /// not dominated by the few nodes next to strong sources where the two
    /// maps' local field models disagree most.
    pub residual_median: Option<f64>,
    /// The field spread over the overlap, `sqrt((var_A + var_B) / 2)` (µT).
    pub field_spread: Option<f64>,
    /// `residual_median / field_spread`, the fit quality the decision uses.
    pub residual_ratio: Option<f64>,
    /// The same with B's raw node values, `|B_A(T p_j) − Rz(ψ) m_j|` (µT):
    /// the quantity `expected_residual_rms` predicts.
    pub node_residual_rms: Option<f64>,
    /// The node residual RMS expected from the maps' `std` columns alone
    /// (µT), when both maps carry one.
    pub expected_residual_rms: Option<f64>,
    /// Nodes of B that land inside A.
    pub inside_nodes: usize,
    /// Nodes of B inside A with a residual below the inlier threshold.
    pub overlap_nodes: usize,
    /// `overlap_nodes` over B's node count.
    pub overlap_fraction_b: f64,
    /// A's nodes covered by B (at the candidate) over A's node count.
    pub overlap_fraction_a: f64,
    /// Bounding box in A's frame of B's inlier nodes.
    pub overlap_box: Option<Aabb>,
}

impl OverlapFit {
    /// The fit of B to A at `t` (nodes of B inside A; `inlier_residual` µT
    /// for an inlier node).
    pub(super) fn measure(
        a: &PreparedMap,
        b: &PreparedMap,
        t: &GravityTransform,
        inlier_residual: f64,
    ) -> OverlapFit {
        let nodes = inside(a, b, t);
        let mut sq = 0.0;
        let mut overlap_nodes = 0;
        let (mut lo, mut hi) = (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        );
        let (mut sum_a, mut sum_b) = (Vector3::zeros(), Vector3::zeros());
        let (mut sq_a, mut sq_b) = (0.0, 0.0);
        let (mut expected_sq, mut node_sq) = (0.0, 0.0);
        let mut residuals = Vec::with_capacity(nodes.len());
        for &(j, fa) in &nodes {
            let p = b.map.positions[j];
            // B's field model at its own node, like A's at the point it lands
            // on: the residual then compares the two maps' fields, not one
            // model with one noisy node.
            let fb = t.rotate(b.interp.field(&p).unwrap_or(b.map.fields[j]));
            let res = (fa - fb).norm();
            residuals.push(res);
            sq += res * res;
            node_sq += (fa - t.rotate(b.map.fields[j])).norm_squared();
            sum_a += fa;
            sum_b += fb;
            sq_a += fa.norm_squared();
            sq_b += fb.norm_squared();
            let q = t.apply(p);
            if let (Some(sa), Some(sb)) = (&a.map.std, &b.map.std) {
                let sa = sa[a.nearest(&q).0];
                // Per-component standard deviations: the residual vector has
                // three components.
                expected_sq += 3.0 * (sa * sa + sb[j] * sb[j]);
            }
            if res <= inlier_residual {
                overlap_nodes += 1;
                lo = lo.inf(&q);
                hi = hi.sup(&q);
            }
        }
        let n = nodes.len() as f64;
        let (residual_rms, node_residual_rms, field_spread, expected_residual_rms) =
            if nodes.is_empty() {
                (None, None, None, None)
            } else {
                let var_a = (sq_a / n - (sum_a / n).norm_squared()).max(0.0);
                let var_b = (sq_b / n - (sum_b / n).norm_squared()).max(0.0);
                (
                    Some((sq / n).sqrt()),
                    Some((node_sq / n).sqrt()),
                    Some(((var_a + var_b) / 2.0).sqrt()),
                    (a.map.std.is_some() && b.map.std.is_some()).then(|| (expected_sq / n).sqrt()),
                )
            };
        let b_from_a = t.inverse();
        let covered_a = a
            .map
            .positions
            .iter()
            .filter(|p| b.covers(&b_from_a.apply(**p)))
            .count();
        let residual_median = median(&residuals);
        OverlapFit {
            residual_rms,
            residual_median,
            field_spread,
            residual_ratio: match (residual_median, field_spread) {
                (Some(r), Some(s)) if s > 0.0 => Some(r / s),
                _ => None,
            },
            node_residual_rms,
            expected_residual_rms,
            inside_nodes: nodes.len(),
            overlap_nodes,
            overlap_fraction_b: overlap_nodes as f64 / b.map.len() as f64,
            overlap_fraction_a: covered_a as f64 / a.map.len() as f64,
            overlap_box: (overlap_nodes > 0).then(|| Aabb {
                min: [lo.x, lo.y, lo.z],
                max: [hi.x, hi.y, hi.z],
            }),
        }
    }
}

/// Why the evidence does not support an overlap: the first rule of the
/// decision (module documentation, step 4) that fails.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rejection {
    /// No [`CONSENSUS_MIN_PTS`](super::CONSENSUS_MIN_PTS) found probes agree
    /// on a transform.
    NoConsensus {
        /// Probes found.
        found: usize,
    },
    /// Too few agreeing probes inside A.
    TooFewAgreeing {
        /// Agreeing probes inside A.
        agreeing_inside: usize,
        /// Agreeing probes in all.
        agreeing: usize,
        /// The threshold, [`AlignOptions::min_agreeing`].
        min_agreeing: usize,
    },
    /// A competing consensus is too close in size.
    Ambiguous {
        /// Agreeing probes.
        agreeing: usize,
        /// The largest competing consensus.
        competing: usize,
        /// The threshold, [`AlignOptions::ratio`].
        ratio: f64,
    },
    /// Too few of the probes the transform puts inside A agree with it.
    FewAgreeInside {
        /// Agreeing probes inside A.
        agreeing_inside: usize,
        /// Probes inside A.
        probes_inside: usize,
        /// The threshold, [`AlignOptions::min_agreeing_fraction`].
        min_fraction: f64,
    },
    /// Too few of B's nodes inside A fit A's field.
    SmallOverlap {
        /// Inlier nodes.
        overlap_nodes: usize,
        /// The inlier threshold (µT), [`AlignOptions::inlier_residual`].
        inlier_residual: f64,
        /// The threshold, [`AlignOptions::min_overlap_nodes`].
        min_overlap_nodes: usize,
    },
    /// The fields disagree: the median residual is too large a part of the
    /// field spread over the overlap.
    PoorFit {
        /// The median residual (µT; NaN when unknown).
        residual_median: f64,
        /// Its ratio to the field spread.
        ratio: f64,
        /// The threshold, [`AlignOptions::max_residual_ratio`].
        max_ratio: f64,
    },
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Rejection::NoConsensus { found } => write!(
                f,
                "no {} of the {found} found probes agree on a transform",
                super::CONSENSUS_MIN_PTS
            ),
            Rejection::TooFewAgreeing {
                agreeing_inside,
                agreeing,
                min_agreeing,
            } => write!(
                f,
                "only {agreeing_inside} probes inside A agree with the consensus \
                 (--min-agreeing {min_agreeing}; {agreeing} agree in all)"
            ),
            Rejection::Ambiguous {
                agreeing,
                competing,
                ratio,
            } => write!(
                f,
                "ambiguous: {agreeing} agreeing probes against a competing consensus of \
                 {competing} (--ratio {ratio})"
            ),
            Rejection::FewAgreeInside {
                agreeing_inside,
                probes_inside,
                min_fraction,
            } => write!(
                f,
                "only {agreeing_inside} of the {probes_inside} probes the consensus puts inside A \
                 agree with it (--min-agreeing-fraction {min_fraction})"
            ),
            Rejection::SmallOverlap {
                overlap_nodes,
                inlier_residual,
                min_overlap_nodes,
            } => write!(
                f,
                "only {overlap_nodes} nodes of B land inside A with a residual below \
                 {inlier_residual} µT (--min-overlap-nodes {min_overlap_nodes})"
            ),
            Rejection::PoorFit {
                residual_median,
                ratio,
                max_ratio,
            } => write!(
                f,
                "the median field residual ({residual_median:.2} µT) is {ratio:.2} times the \
                 field spread over the overlap (--max-residual-ratio {max_ratio})"
            ),
        }
    }
}

/// The outcome of aligning map B to map A.
#[derive(Debug, Clone, PartialEq)]
pub struct Alignment {
    /// Why there is no overlap; `None` when the evidence supports one.
    pub rejection: Option<Rejection>,
    /// The consensus transform after refinement, whether or not accepted.
    pub candidate: Option<GravityTransform>,
    /// The confidence score in [0, 1].
    pub confidence: f64,
    /// What the probes say about the candidate.
    pub probes: ProbeEvidence,
    /// How well the fields agree over the overlap the candidate claims.
    pub fit: OverlapFit,
    /// Whether the refinement moved the consensus transform.
    pub refined: bool,
}

impl Alignment {
    /// Whether the evidence supports an overlap.
    pub fn overlap(&self) -> bool {
        self.rejection.is_none() && self.candidate.is_some()
    }

    /// The accepted transform `a_from_b`, `None` without an overlap.
    pub fn a_from_b(&self) -> Option<GravityTransform> {
        if self.overlap() { self.candidate } else { None }
    }

    /// No overlap for want of a consensus.
    pub(super) fn no_consensus(probes: usize, found: usize) -> Alignment {
        Alignment {
            rejection: Some(Rejection::NoConsensus { found }),
            candidate: None,
            confidence: 0.0,
            probes: ProbeEvidence::none(probes, found),
            fit: OverlapFit::default(),
            refined: false,
        }
    }

    /// The decision on candidate `t` from its evidence: the confidence
    /// score and the first rule that fails, if any.
    pub(super) fn decide(
        t: GravityTransform,
        refined: bool,
        probes: ProbeEvidence,
        fit: OverlapFit,
        options: &AlignOptions,
    ) -> Alignment {
        let ratio = fit.residual_ratio.unwrap_or(f64::INFINITY);
        let fraction = probes.agreeing_fraction.unwrap_or(0.0);
        let ProbeEvidence {
            agreeing,
            competing,
            probes_inside,
            agreeing_inside,
            ..
        } = probes;
        let k = agreeing as f64;
        let confidence = if agreeing == 0 {
            0.0
        } else {
            (1.0 - (-(agreeing_inside as f64) / options.min_agreeing as f64).exp())
                * (k / (k + competing as f64))
                * fraction
                * (1.0 - ratio / std::f64::consts::SQRT_2).max(0.0)
        };
        let rejection = if agreeing_inside < options.min_agreeing {
            Some(Rejection::TooFewAgreeing {
                agreeing_inside,
                agreeing,
                min_agreeing: options.min_agreeing,
            })
        } else if k < options.ratio * competing as f64 {
            Some(Rejection::Ambiguous {
                agreeing,
                competing,
                ratio: options.ratio,
            })
        } else if fraction < options.min_agreeing_fraction {
            Some(Rejection::FewAgreeInside {
                agreeing_inside,
                probes_inside,
                min_fraction: options.min_agreeing_fraction,
            })
        } else if fit.overlap_nodes < options.min_overlap_nodes {
            Some(Rejection::SmallOverlap {
                overlap_nodes: fit.overlap_nodes,
                inlier_residual: options.inlier_residual,
                min_overlap_nodes: options.min_overlap_nodes,
            })
        } else if ratio > options.max_residual_ratio {
            Some(Rejection::PoorFit {
                residual_median: fit.residual_median.unwrap_or(f64::NAN),
                ratio,
                max_ratio: options.max_residual_ratio,
            })
        } else {
            None
        };
        Alignment {
            rejection,
            candidate: Some(t),
            confidence,
            probes,
            fit,
            refined,
        }
    }
}

/// A transform with its yaw also in degrees, as `ALIGN.json` shows it.
#[derive(Serialize)]
struct PoseJson {
    x: f64,
    y: f64,
    z: f64,
    yaw: f64,
    yaw_deg: f64,
}

/// The layout of `ALIGN.json`: the contract's keys first (`overlap, x, y,
/// z, yaw, confidence, probes, agreeing`; the pose null without an
/// overlap), then the evidence.
#[derive(Serialize)]
struct AlignmentJson<'a> {
    overlap: bool,
    x: Option<f64>,
    y: Option<f64>,
    z: Option<f64>,
    yaw: Option<f64>,
    confidence: f64,
    #[serde(flatten)]
    probes: &'a ProbeEvidence,
    reason: Option<String>,
    candidate: Option<PoseJson>,
    refined: bool,
    #[serde(flatten)]
    fit: &'a OverlapFit,
}

impl Serialize for Alignment {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let pose = self.a_from_b();
        AlignmentJson {
            overlap: self.overlap(),
            x: pose.map(|t| t.x),
            y: pose.map(|t| t.y),
            z: pose.map(|t| t.z),
            yaw: pose.map(|t| t.yaw),
            confidence: self.confidence,
            probes: &self.probes,
            reason: self.rejection.map(|r| r.to_string()),
            candidate: self.candidate.map(|t| PoseJson {
                x: t.x,
                y: t.y,
                z: t.z,
                yaw: t.yaw,
                yaw_deg: t.yaw.to_degrees(),
            }),
            refined: self.refined,
            fit: &self.fit,
        }
        .serialize(s)
    }
}
