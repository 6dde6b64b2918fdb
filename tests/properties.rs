//! Property tests of the algebra and of the search structures against
//! brute-force oracles.

use maght::cluster::{dbscan_brute_force, dbscan_points, embed_all};
use maght::features::{FeatureIndex, adaptive_radius, feature, heading, matches_brute_force};
use maght::layout::{MapNode, Sample, Vote};
use maght::transform::{GravityTransform, angle_diff, wrap_angle};
use nalgebra::Vector3;
use proptest::prelude::*;
use std::f64::consts::PI;

fn transform() -> impl Strategy<Value = GravityTransform> {
    (
        -100.0..100.0f64,
        -100.0..100.0f64,
        -10.0..10.0f64,
        -10.0..10.0f64,
    )
        .prop_map(|(x, y, z, yaw)| GravityTransform::new(x, y, z, yaw))
}

fn point() -> impl Strategy<Value = Vector3<f64>> {
    (-50.0..50.0f64, -50.0..50.0f64, -5.0..5.0f64).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

proptest! {
    #[test]
    fn inverse_round_trips(t in transform(), p in point()) {
        let back = t.inverse().apply(t.apply(p));
        prop_assert!((back - p).norm() < 1e-9);
        let id = t.compose(&t.inverse());
        prop_assert!(id.translation().norm() < 1e-9);
        prop_assert!(angle_diff(id.yaw, 0.0).abs() < 1e-12);
    }

    #[test]
    fn compose_is_associative_and_applies_in_order(a in transform(), b in transform(), c in transform(), p in point()) {
        let left = a.compose(&b).compose(&c);
        let right = a.compose(&b.compose(&c));
        prop_assert!((left.apply(p) - right.apply(p)).norm() < 1e-8);
        prop_assert!((left.apply(p) - a.apply(b.apply(c.apply(p)))).norm() < 1e-8);
    }

    #[test]
    fn yaw_wraps_into_half_open_range(k in -20i32..20, base in -PI..PI) {
        let w = wrap_angle(base + k as f64 * 2.0 * PI);
        prop_assert!((-PI..PI).contains(&w));
        prop_assert!(angle_diff(w, base).abs() < 1e-9);
        // Near ±π the wrapped value must land on the same side of the cut.
        let t = GravityTransform::new(0.0, 0.0, 0.0, PI + 1e-9 + k as f64 * 2.0 * PI);
        prop_assert!(t.yaw < -PI + 1e-6);
    }

    #[test]
    fn alignment_recovers_any_transform(t in transform(), pts in prop::collection::vec(point(), 3..30)) {
        // Points must not all lie on one vertical line for yaw to be observable.
        let spread = pts.iter().map(|p| (p.xy() - pts[0].xy()).norm()).fold(0.0, f64::max);
        prop_assume!(spread > 1.0);
        let to: Vec<_> = pts.iter().map(|p| t.apply(*p)).collect();
        let est = GravityTransform::align(&pts, &to).unwrap();
        prop_assert!((est.translation() - t.translation()).norm() < 1e-6);
        prop_assert!(angle_diff(est.yaw, t.yaw).abs() < 1e-9);
    }

    /// Features and adaptive radii do not change when the whole input is
    /// yawed: this is what makes matching possible without knowing T_wa.
    #[test]
    fn features_are_yaw_invariant(
        fields in prop::collection::vec((-60.0..60.0f64, -60.0..60.0f64, -60.0..60.0f64), 2..20),
        yaw in -PI..PI,
    ) {
        let rot = GravityTransform::new(0.0, 0.0, 0.0, yaw);
        let m: Vec<Vector3<f64>> = fields.iter().map(|&(x, y, z)| Vector3::new(x, y, z)).collect();
        let r: Vec<Vector3<f64>> = m.iter().map(|v| rot.rotate(*v)).collect();
        for (a, b) in m.iter().zip(&r) {
            let (fa, fb) = (feature(a), feature(b));
            prop_assert!((fa[0] - fb[0]).abs() < 1e-9 && (fa[1] - fb[1]).abs() < 1e-12);
            if let (Some(ha), Some(hb)) = (heading(a), heading(b)) {
                // The heading turns by exactly the yaw.
                let d = angle_diff(hb[1].atan2(hb[0]), ha[1].atan2(ha[0]));
                prop_assert!(angle_diff(d, yaw).abs() < 1e-9);
            }
        }
        let (da, db) = (adaptive_radius(&m, 0.67, 3.0), adaptive_radius(&r, 0.67, 3.0));
        for (a, b) in da.iter().zip(&db) {
            prop_assert!((a - b).abs() < 1e-9);
        }
    }

    #[test]
    fn kd_range_search_equals_brute_force(
        feats in prop::collection::vec((0.0..40.0f32, -60.0..0.0f32), 1..400),
        queries in prop::collection::vec((0.0..40.0f32, -60.0..0.0f32, 0.0..4.0f32), 1..30),
        snap in prop::bool::ANY,
    ) {
        // With `snap`, features sit on a coarse grid so that many ties and
        // boundary cases (distance exactly δ) occur.
        let q = |v: f32| if snap { (v * 2.0).round() / 2.0 } else { v };
        let nodes: Vec<MapNode> = feats.iter().map(|&(a, b)| MapNode {
            px: 0.0, py: 0.0, pz: 0.0, hx: 1.0, hy: 0.0, fxy: q(a), fz: q(b), pad: 0.0,
        }).collect();
        let index = FeatureIndex::build(&nodes);
        for &(a, b, d) in &queries {
            let sample = Sample { px: 0.0, py: 0.0, pz: 0.0, hx: 1.0, hy: 0.0, fxy: q(a), fz: q(b), delta: q(d) };
            let mut got = Vec::new();
            index.matches(&sample, &nodes, &mut got);
            prop_assert_eq!(got, matches_brute_force(&sample, &nodes));
        }
    }

    /// DBSCAN equals the classic sequential algorithm on random vote sets
    /// made of a few tight clusters, chains and uniform noise, including
    /// yaws on both sides of ±π.
    #[test]
    fn dbscan_equals_brute_force(
        centres in prop::collection::vec((-5.0..5.0f32, -5.0..5.0f32, -1.0..1.0f32, -3.3..3.3f32), 0..5),
        per_cluster in 0usize..25,
        noise in prop::collection::vec((-6.0..6.0f32, -6.0..6.0f32, -1.0..1.0f32, -3.2..3.2f32), 0..150),
        jitter in prop::collection::vec((-0.4..0.4f32, -0.4..0.4f32, -0.2..0.2f32, -0.1..0.1f32), 125),
        min_pts in 2usize..10,
        eps in 0.2..0.8f64,
    ) {
        let mut votes = Vec::new();
        let mut k = 0;
        for &(x, y, z, psi) in &centres {
            for _ in 0..per_cluster {
                let j = jitter[k % jitter.len()];
                k += 1;
                let a = psi + j.3;
                votes.push(Vote { x: x + j.0, y: y + j.1, z: z + j.2, c: a.cos(), s: a.sin() });
            }
        }
        for &(x, y, z, psi) in &noise {
            votes.push(Vote { x, y, z, c: psi.cos(), s: psi.sin() });
        }
        let pts = embed_all(&votes, 5.0);
        let fast = dbscan_points(&pts, eps, min_pts);
        let slow = dbscan_brute_force(&pts, eps, min_pts);
        prop_assert_eq!(&fast.core, &slow.core);
        prop_assert_eq!(&fast.labels, &slow.labels);
        prop_assert_eq!(fast.n_clusters, slow.n_clusters);
    }
}

/// Points spread over a large area trigger the coarse-cell path of the
/// DBSCAN index; it must agree with the brute force as well.
#[test]
fn dbscan_sparse_layout_equals_brute_force() {
    let mut votes = Vec::new();
    for i in 0..300 {
        let f = i as f32;
        let (x, y) = ((f * 37.1) % 500.0, (f * 91.7) % 500.0);
        for j in 0..(i % 12) {
            let a = 3.1 + 0.01 * j as f32;
            votes.push(Vote {
                x: x + 0.05 * j as f32,
                y,
                z: 0.0,
                c: a.cos(),
                s: a.sin(),
            });
        }
    }
    let pts = embed_all(&votes, 5.0);
    let fast = dbscan_points(&pts, 0.5, 8);
    let slow = dbscan_brute_force(&pts, 0.5, 8);
    assert_eq!(fast, slow);
    assert!(fast.n_clusters > 10);
}

/// The yaw embedding must join votes on both sides of ±π into one cluster.
#[test]
fn dbscan_joins_clusters_across_the_yaw_cut() {
    let votes: Vec<Vote> = (0..20)
        .map(|i| {
            let a = if i % 2 == 0 {
                PI as f32 - 0.01
            } else {
                -(PI as f32) + 0.01
            };
            Vote {
                x: 0.01 * i as f32,
                y: 0.0,
                z: 0.0,
                c: a.cos(),
                s: a.sin(),
            }
        })
        .collect();
    let c = dbscan_points(&embed_all(&votes, 5.0), 0.5, 8);
    assert_eq!(c.n_clusters, 1);
    assert!(c.labels.iter().all(|&l| l == 0));
}
