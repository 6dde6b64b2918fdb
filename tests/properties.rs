//! Property tests of the algebra and of the search structures against
//! brute-force oracles.

use maght::cluster::{Dbscan, dbscan_brute_force, dbscan_points, embed_all};
use maght::features::{
    FeatureIndex, NodeSet, adaptive_radius, feature, heading, matches_brute_force,
};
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
    fn feature_index_equals_brute_force(
        feats in prop::collection::vec((0.0..40.0f32, -60.0..0.0f32), 1..400),
        queries in prop::collection::vec((0.0..40.0f32, -60.0..0.0f32, 0.0..4.0f32), 1..30),
        snap in prop::bool::ANY,
    ) {
        // With `snap`, features sit on a coarse grid so that many ties and
        // boundary cases (distance exactly δ) occur.
        let q = |v: f32| if snap { (v * 2.0).round() / 2.0 } else { v };
        let nodes: Vec<MapNode> = feats.iter().map(|&(a, b)| feature_node(q(a), q(b))).collect();
        let index = FeatureIndex::build(&nodes);
        for &(a, b, d) in &queries {
            let sample = feature_sample(q(a), q(b), q(d));
            let mut got = Vec::new();
            MATCH_SET.with_borrow_mut(|set| index.matches(&sample, &nodes, set, &mut got));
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
        assert_dbscan_exact(&pts, eps, min_pts)?;
    }
}

/// A node with the given features (the rest does not enter matching).
fn feature_node(fxy: f32, fz: f32) -> MapNode {
    MapNode {
        px: 0.0,
        py: 0.0,
        pz: 0.0,
        hx: 1.0,
        hy: 0.0,
        fxy,
        fz,
        pad: 0.0,
    }
}

/// A sample with the given features and radius.
fn feature_sample(fxy: f32, fz: f32, delta: f32) -> Sample {
    Sample {
        px: 0.0,
        py: 0.0,
        pz: 0.0,
        hx: 1.0,
        hy: 0.0,
        fxy,
        fz,
        delta,
    }
}

/// The index on a map large enough for hundreds of columns, with many
/// nodes on shared feature values (ties, empty columns between dense
/// ones), and on the values where arithmetic stops being finite: nodes
/// with NaN or infinite features, samples with an infinite or NaN feature,
/// radii whose square overflows f32, zero and subnormal radii.
#[test]
fn feature_index_equals_brute_force_on_large_and_extreme_inputs() {
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut nodes: Vec<MapNode> = (0..60_000)
        .map(|k| {
            let (a, b) = (uniform() * 60.0, uniform() * 80.0 - 70.0);
            // A third on a 0.25 µT grid, a few in two tight clumps.
            match k % 6 {
                0 | 1 => feature_node((a * 4.0).round() / 4.0, (b * 4.0).round() / 4.0),
                2 => feature_node(12.5 + a * 1e-6, -30.0 + b * 1e-6),
                _ => feature_node(a, b),
            }
        })
        .collect();
    let special = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        1e30,
        -1e30,
        1e-40,
    ];
    for (k, &v) in special.iter().enumerate() {
        nodes[k * 997] = feature_node(v, -20.0);
        nodes[k * 997 + 1] = feature_node(20.0, v);
    }
    let index = FeatureIndex::build(&nodes);
    let mut set = NodeSet::default();
    let mut samples: Vec<Sample> = (0..300)
        .map(|k| {
            let (a, b) = (uniform() * 64.0 - 2.0, uniform() * 84.0 - 72.0);
            let delta = [0.0, 0.25, 0.7, 3.0, uniform() * 3.0][k % 5];
            if k % 3 == 0 {
                feature_sample((a * 4.0).round() / 4.0, (b * 4.0).round() / 4.0, delta)
            } else {
                feature_sample(a, b, delta)
            }
        })
        .collect();
    for &v in &special {
        samples.push(feature_sample(v, -20.0, 1.0));
        samples.push(feature_sample(20.0, v, 1.0));
        samples.push(feature_sample(20.0, -20.0, v));
        samples.push(feature_sample(v, -20.0, f32::INFINITY));
    }
    samples.push(feature_sample(12.5, -30.0, 1e-7));
    samples.push(feature_sample(12.5, -30.0, 2e19));
    for s in &samples {
        let mut got = Vec::new();
        index.matches(s, &nodes, &mut set, &mut got);
        let want = if s.delta >= 0.0 {
            matches_brute_force(s, &nodes)
        } else {
            Vec::new()
        };
        assert_eq!(got, want, "sample {s:?}");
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

thread_local! {
    /// One [`NodeSet`] for all queries of all cases (maps of every size),
    /// as a localizer thread keeps one for sample after sample.
    static MATCH_SET: std::cell::RefCell<NodeSet> = std::cell::RefCell::default();
    /// One [`Dbscan`] for all the cases a test runs on its thread, as a
    /// localizer thread keeps one for window after window: anything left
    /// over from an earlier point set would show as a difference.
    static REUSED: std::cell::RefCell<Dbscan> = std::cell::RefCell::default();
}

/// The labels of [`dbscan_points`] and of the oracle, compared label for
/// label, with the point set in the message when they differ; and those of
/// a [`Dbscan`] reused from case to case, which must be the same.
fn assert_dbscan_exact(pts: &[[f32; 5]], eps: f64, min_pts: usize) -> Result<(), TestCaseError> {
    let fast = dbscan_points(pts, eps, min_pts);
    let reused = REUSED.with_borrow_mut(|d| d.points(pts, eps, min_pts).clone());
    prop_assert_eq!(&reused, &fast, "a reused Dbscan differs from a fresh one");
    let slow = dbscan_brute_force(pts, eps, min_pts);
    prop_assert_eq!(
        &fast.core,
        &slow.core,
        "core; eps {} min_pts {}",
        eps,
        min_pts
    );
    prop_assert_eq!(
        &fast.labels,
        &slow.labels,
        "labels; eps {} min_pts {}",
        eps,
        min_pts
    );
    prop_assert_eq!(fast.n_clusters, slow.n_clusters);
    Ok(())
}

/// A vote at a place and yaw, embedded with r = 5.
fn embedded(x: f32, y: f32, z: f32, yaw: f32) -> [f32; 5] {
    let v = Vote {
        x,
        y,
        z,
        c: yaw.cos(),
        s: yaw.sin(),
    };
    embed_all(&[v], 5.0)[0]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(192))]

    /// Dense clusters far above `min_pts` (the dense-cell shortcut: all
    /// core, one component, their pairs never enumerated), exact
    /// duplicates, clusters touching each other and the yaw cut, with a
    /// halo of points around them at about ε (border points, and points
    /// that reach a dense cell through part of its box only).
    #[test]
    fn dbscan_dense_clusters_equal_brute_force(
        centres in prop::collection::vec(
            (-1.5..1.5f32, -1.5..1.5f32, -0.3..0.3f32, prop_oneof![-3.3..3.3f32, 3.0..3.3f32, -3.3..-3.0f32]),
            1..4,
        ),
        sizes in prop::collection::vec(0usize..150, 4),
        spread in prop_oneof![Just(0.0f32), 0.0..0.04f32, 0.0..0.3f32],
        halo in prop::collection::vec((0usize..4, -1.0..1.0f32, -1.0..1.0f32, -0.5..0.5f32, -0.12..0.12f32), 0..80),
        jitter in prop::collection::vec((-1.0..1.0f32, -1.0..1.0f32, -1.0..1.0f32, -1.0..1.0f32), 64),
        min_pts in prop_oneof![1usize..4, 4usize..40],
        eps in 0.2..0.8f64,
    ) {
        let mut pts = Vec::new();
        let mut k = 0;
        for (c, &(x, y, z, yaw)) in centres.iter().enumerate() {
            for _ in 0..sizes[c] {
                let j = jitter[k % jitter.len()];
                k += 1;
                let s = spread * eps as f32;
                pts.push(embedded(x + s * j.0, y + s * j.1, z + s * j.2, yaw + s * j.3 / 5.0));
            }
        }
        for &(c, dx, dy, dz, dyaw) in &halo {
            let (x, y, z, yaw) = centres[c % centres.len()];
            let e = eps as f32;
            pts.push(embedded(x + e * dx, y + e * dy, z + e * dz, yaw + dyaw));
        }
        // Shuffle deterministically so that dense cells are not index runs.
        let n = pts.len();
        if n > 1 {
            for i in 0..n {
                pts.swap(i, (i * 7919 + 13) % n);
            }
        }
        assert_dbscan_exact(&pts, eps, min_pts)?;
    }

    /// Points on a lattice of step ε/4 (with ε a power of two, so that the
    /// steps are exact in f32), nudged by a few ulps or not: many pairs at
    /// exactly ε and just over or under it, and many points on the
    /// boundaries of the search cells and of the fine cells.
    #[test]
    fn dbscan_at_eps_and_cell_boundaries_equals_brute_force(
        cells in prop::collection::vec((0i32..12, 0i32..12, 0i32..4, 0i32..8, 0i32..8, -2i32..3), 1..250),
        dup in prop::collection::vec(0usize..250, 0..40),
        eps_exp in -3i32..1,
        min_pts in 1usize..10,
        nudge in prop::bool::ANY,
    ) {
        let eps = 2f64.powi(eps_exp);
        let step = (eps / 4.0) as f32;
        let ulps = |v: f32, k: i32| if nudge && v != 0.0 { f32::from_bits((v.to_bits() as i32 + k) as u32) } else { v };
        let mut pts: Vec<[f32; 5]> = cells
            .iter()
            .map(|&(x, y, z, c, s, k)| {
                [ulps(x as f32 * step, k), y as f32 * step, z as f32 * step, c as f32 * step, ulps(s as f32 * step, -k)]
            })
            .collect();
        for &d in &dup {
            let p = pts[d % pts.len()];
            pts.push(p);
        }
        assert_dbscan_exact(&pts, eps, min_pts)?;
        // The same set far from the origin: the cell coordinates then come
        // from large numbers.
        let far: Vec<[f32; 5]> = pts.iter().map(|p| [p[0] + 4096.0, p[1] - 2048.0, p[2], p[3], p[4]]).collect();
        assert_dbscan_exact(&far, eps, min_pts)?;
    }

    /// Votes spread over a window-sized area and yaw, as on a map: the
    /// search grid's coarser cells (small sets over large areas) and the
    /// fine ones, and the yaw cut.
    #[test]
    fn dbscan_window_like_votes_equal_brute_force(
        spots in prop::collection::vec((-30.0..30.0f32, -30.0..30.0f32, -1.0..1.0f32, -3.2..3.2f32, 1usize..30), 1..40),
        jitter in prop::collection::vec((-0.3..0.3f32, -0.3..0.3f32, -0.2..0.2f32, -0.08..0.08f32), 97),
        min_pts in 2usize..12,
        eps in 0.3..0.7f64,
    ) {
        let mut pts = Vec::new();
        let mut k = 0;
        for &(x, y, z, yaw, m) in &spots {
            for _ in 0..m {
                let j = jitter[k % jitter.len()];
                k += 1;
                pts.push(embedded(x + j.0, y + j.1, z + j.2, yaw + j.3));
            }
        }
        assert_dbscan_exact(&pts, eps, min_pts)?;
    }
}

/// One tight cluster of 1500 votes (most of them exact duplicates) with a
/// sparse halo: the dense-cell path at scale.
#[test]
fn dbscan_large_dense_cluster_equals_brute_force() {
    let mut pts = Vec::new();
    for i in 0..1500 {
        let f = (i % 7) as f32 * 0.002;
        pts.push(embedded(1.0 + f, -2.0, 0.5, 3.1 - f));
    }
    for i in 0..200 {
        let a = i as f32 * 0.0314;
        let r = 0.3 + (i % 5) as f32 * 0.1;
        pts.push(embedded(
            1.0 + r * a.cos(),
            -2.0 + r * a.sin(),
            0.5,
            3.1 + 0.02 * (i % 3) as f32,
        ));
    }
    for min_pts in [1, 2, 8, 1500, 1501] {
        let fast = dbscan_points(&pts, 0.5, min_pts);
        assert_eq!(
            fast,
            dbscan_brute_force(&pts, 0.5, min_pts),
            "min_pts {min_pts}"
        );
    }
}

/// Sets the cell argument does not cover (a NaN or infinite coordinate,
/// ε² zero, subnormal or infinite) are searched whole, and agree with the
/// oracle, which calls a NaN point nobody's neighbour, not even its own.
#[test]
fn dbscan_degenerate_inputs_equal_brute_force() {
    let mut pts: Vec<[f32; 5]> = (0..40)
        .map(|i| {
            let f = i as f32;
            [0.1 * (f % 6.0), 0.1 * (f / 6.0).floor(), 0.0, 5.0, 0.0]
        })
        .collect();
    pts.push([f32::NAN, 0.0, 0.0, 5.0, 0.0]);
    pts.push([0.0, f32::INFINITY, 0.0, 5.0, 0.0]);
    pts.push([0.0, f32::INFINITY, 0.0, 5.0, 0.0]);
    pts.push([f32::NEG_INFINITY, 0.0, 0.0, 5.0, 0.0]);
    for &eps in &[0.25, 1e-30, 1e-20, 1e20, f64::NAN] {
        for min_pts in [0, 1, 2, 5] {
            let fast = dbscan_points(&pts, eps, min_pts);
            assert_eq!(
                fast,
                dbscan_brute_force(&pts, eps, min_pts),
                "eps {eps} min_pts {min_pts}"
            );
            let finite = &pts[..40];
            let fast = dbscan_points(finite, eps, min_pts);
            assert_eq!(
                fast,
                dbscan_brute_force(finite, eps, min_pts),
                "finite, eps {eps} min_pts {min_pts}"
            );
        }
    }
    assert_eq!(dbscan_points(&[], 0.5, 8), dbscan_brute_force(&[], 0.5, 8));
}
