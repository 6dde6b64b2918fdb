//! Stage-level parity: every shader's output equals its CPU mirror on the
//! same seeded random inputs, edge cases included. Skips without a GPU
//! adapter, fails instead with `MAGHT_REQUIRE_GPU=1`.

mod common;

use common::clustered_windows;
use maght::features::{FeatureIndex, NodeSet, matches_brute_force};
use maght::gpu::feature_grid::{FeatureLevels, GridPlan, LEVEL_RATIO, MAX_LEVELS, grid_plan};
use maght::gpu::grid_count::{VoteGrid, compact, grid_count};
use maght::gpu::layout::{CountParams, Dispatch, GridParams, Slot};
use maght::gpu::prefix_sum::prefix_sum;
use maght::gpu::range_match::{candidate_cells, nodes_scanned, range_match};
use maght::gpu::vote::{grid_matches, vote};
use maght::gpu::{Gpu, shaders};
use maght::layout::{MapNode, Sample, Vote};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f32::consts::PI;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Nodes with features around the oracle's (|m_xy| ≈ 19, m_z ≈ −44) and a
/// few outliers, unit headings, positions over a 40 m floor.
fn random_nodes(r: &mut ChaCha8Rng, n: usize) -> Vec<MapNode> {
    (0..n)
        .map(|_| {
            let th: f32 = r.random_range(-PI..PI);
            let spread = if r.random_bool(0.05) { 40.0 } else { 6.0 };
            MapNode {
                px: r.random_range(-20.0..20.0),
                py: r.random_range(-20.0..20.0),
                pz: r.random_range(-0.5..0.5),
                hx: th.cos(),
                hy: th.sin(),
                fxy: (19.0 + r.random_range(-spread..spread) as f32).abs(),
                fz: -44.0 + r.random_range(-spread..spread) as f32,
                pad: 0.0,
            }
        })
        .collect()
}

fn random_samples(r: &mut ChaCha8Rng, n: usize, delta_max: f32) -> Vec<Sample> {
    (0..n)
        .map(|_| {
            let th: f32 = r.random_range(-PI..PI);
            Sample {
                px: r.random_range(-6.0..6.0),
                py: r.random_range(-6.0..6.0),
                pz: r.random_range(-0.1..0.1),
                hx: th.cos(),
                hy: th.sin(),
                fxy: (19.0 + r.random_range(-9.0..9.0) as f32).abs(),
                fz: -44.0 + r.random_range(-9.0..9.0) as f32,
                delta: match r.random_range(0..10) {
                    0 => delta_max,
                    1 => 0.0,
                    2 => -1.0,
                    _ => r.random_range(0.0..delta_max),
                },
            }
        })
        .collect()
}

fn plan_and_grid(nodes: &[MapNode], delta_max: f64) -> (GridPlan, FeatureLevels) {
    let plan = grid_plan(nodes, delta_max, u64::MAX);
    let grid = FeatureLevels::build(nodes, &plan);
    (plan, grid)
}

fn close(a: f32, b: f32) -> bool {
    a == b || (a - b).abs() <= 1e-5 * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn layouts_match_the_wgsl_structs() {
    // The Rust structs, field by field: name, offset and scalar type (the
    // closure checks that the field really has that type).
    macro_rules! layout {
        ($t:ty { $($f:ident: $k:ident),* $(,)? }) => {{
            $(let _: fn(&$t) -> &$k = |s| &s.$f;)*
            (
                stringify!($t),
                std::mem::size_of::<$t>(),
                vec![$((stringify!($f), std::mem::offset_of!($t, $f), stringify!($k))),*],
            )
        }};
    }
    let rust = [
        layout!(MapNode {
            px: f32,
            py: f32,
            pz: f32,
            hx: f32,
            hy: f32,
            fxy: f32,
            fz: f32,
            pad: f32
        }),
        layout!(Sample {
            px: f32,
            py: f32,
            pz: f32,
            hx: f32,
            hy: f32,
            fxy: f32,
            fz: f32,
            delta: f32
        }),
        layout!(Vote {
            x: f32,
            y: f32,
            z: f32,
            c: f32,
            s: f32
        }),
        layout!(GridParams {
            lo_x: f32,
            lo_y: f32,
            inv_cell: f32,
            reach: f32,
            nx: u32,
            ny: u32,
            n_grid: u32,
            zero: u32,
        }),
        layout!(Dispatch {
            n: u32,
            begin: u32,
            base: u32,
            pad: u32
        }),
        layout!(CountParams {
            n_windows: u32,
            min_pts: u32,
            n_bins: u32,
            k_sub: u32,
            inv_cell: f32,
            n_votes: u32,
            yaw_scale: f32,
            t2: f32,
            budget: u32,
            zero: u32,
            pad0: u32,
            pad1: u32,
        }),
        layout!(Slot {
            key: u32,
            count: u32
        }),
    ];
    assert_eq!(rust.clone().map(|(_, s, _)| s), [32, 32, 20, 32, 16, 48, 8]);
    // ... equal naga's layout of the WGSL structs, in every stage: the same
    // members in the same order at the same offsets with the same types
    // (swapping two fields on one side fails), and the same size.
    for source in [
        shaders::FEATURE_GRID,
        shaders::RANGE_MATCH,
        shaders::VOTE,
        shaders::GRID_COUNT,
        shaders::COMPACT,
        shaders::PREFIX_SUM,
    ] {
        let module =
            naga::front::wgsl::parse_str(source).expect("valid WGSL (checked by build.rs)");
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).expect("layout");
        for (name, size, fields) in &rust {
            let (handle, ty) = module
                .types
                .iter()
                .find(|(_, t)| t.name.as_deref() == Some(*name))
                .unwrap_or_else(|| panic!("struct {name} missing from layout.wgsl"));
            assert_eq!(layouter[handle].size as usize, *size, "size of {name}");
            let naga::TypeInner::Struct { members, .. } = &ty.inner else {
                panic!("{name} is not a struct in layout.wgsl");
            };
            let wgsl: Vec<(String, usize, &str)> = members
                .iter()
                .map(|m| {
                    let scalar = match module.types[m.ty].inner {
                        naga::TypeInner::Scalar(s) | naga::TypeInner::Atomic(s) => s,
                        ref other => panic!("{name}.{:?}: not a scalar: {other:?}", m.name),
                    };
                    let kind = match (scalar.kind, scalar.width) {
                        (naga::ScalarKind::Float, 4) => "f32",
                        (naga::ScalarKind::Uint, 4) => "u32",
                        (naga::ScalarKind::Sint, 4) => "i32",
                        other => panic!("{name}.{:?}: unexpected scalar {other:?}", m.name),
                    };
                    (m.name.clone().unwrap_or_default(), m.offset as usize, kind)
                })
                .collect();
            let rust: Vec<(String, usize, &str)> = fields
                .iter()
                .map(|&(f, o, k)| (f.to_string(), o, k))
                .collect();
            assert_eq!(wgsl, rust, "members of {name}");
        }
    }
}

#[test]
fn prefix_sum_matches_mirror() {
    let gpu = gpu_or_skip!();
    let mut r = rng(1);
    // Empty, single, block edges, two and three scan levels.
    for n in [0usize, 1, 2, 1023, 1024, 1025, 4097, 300_000, 1_100_000] {
        let data: Vec<u32> = (0..n).map(|_| r.random_range(0..20)).collect();
        let mut want = data.clone();
        prefix_sum(&mut want);
        assert_eq!(gpu.prefix_sum(&data).unwrap(), want, "n = {n}");
    }
}

fn check_grid(gpu: &Gpu, nodes: &[MapNode], delta_max: f64) -> FeatureLevels {
    let (plan, want) = plan_and_grid(nodes, delta_max);
    for (k, level) in want.levels.iter().enumerate() {
        let got = gpu.feature_grid(nodes, &plan, k).unwrap();
        assert_eq!(&got, level, "level {k}");
        // CSR invariants: every candidate node once, ascending within a cell.
        assert_eq!(level.nodes.len(), plan.candidates.len());
        for c in 0..level.start.len() - 1 {
            let cell = &level.nodes[level.start[c] as usize..level.start[c + 1] as usize];
            assert!(cell.windows(2).all(|w| w[0] < w[1]));
        }
    }
    want
}

#[test]
fn feature_grid_matches_mirror() {
    let gpu = gpu_or_skip!();
    let mut r = rng(2);
    check_grid(&gpu, &random_nodes(&mut r, 5000), 3.0);
    // One feature.
    check_grid(&gpu, &random_nodes(&mut r, 1), 3.0);
    // No node at all.
    check_grid(&gpu, &[], 3.0);
    // Many nodes with the same feature (one crowded cell), and non-finite
    // features, which are left out.
    let mut nodes = random_nodes(&mut r, 3000);
    for n in nodes.iter_mut().step_by(3) {
        n.fxy = 20.0;
        n.fz = -40.0;
    }
    nodes[7].fxy = f32::NAN;
    nodes[11].fz = f32::INFINITY;
    let grid = check_grid(&gpu, &nodes, 3.0);
    assert_eq!(grid.levels[0].nodes.len(), nodes.len() - 2);
    // A tiny δmax: the grid is coarsened to its cell budget.
    check_grid(&gpu, &random_nodes(&mut r, 2000), 1e-4);
}

/// Nodes and samples exactly on the cell borders of grid level `level`
/// (features at lo + k·cell), samples at that level's reach.
fn border_case(r: &mut ChaCha8Rng, level: usize) -> (Vec<MapNode>, Vec<Sample>, f64) {
    let delta_max = 2.0;
    let mut nodes = random_nodes(r, 400);
    let (plan, _) = plan_and_grid(&nodes, delta_max);
    let p = plan.levels[level.min(plan.levels.len() - 1)];
    let cell = 1.0 / p.inv_cell;
    let (lo_x, lo_y) = (p.lo_x, p.lo_y);
    for (k, n) in nodes.iter_mut().enumerate().skip(1) {
        n.fxy = lo_x + (k % 7) as f32 * cell;
        n.fz = lo_y + (k % 5) as f32 * cell;
    }
    // Keep the grid's origin where it was.
    nodes[0].fxy = lo_x;
    nodes[0].fz = lo_y;
    let mut samples = random_samples(r, 300, delta_max as f32);
    for (k, s) in samples.iter_mut().enumerate() {
        s.fxy = lo_x + (k % 9) as f32 * cell + [0.0, p.reach, -p.reach][k % 3];
        s.fz = lo_y + (k % 6) as f32 * cell;
        s.delta = if k % 2 == 0 { p.reach } else { s.delta };
    }
    (nodes, samples, delta_max)
}

#[test]
fn range_match_matches_mirror_and_kd_tree() {
    let gpu = gpu_or_skip!();
    let mut r = rng(3);
    let mut cases = vec![
        (
            random_nodes(&mut r, 4000),
            random_samples(&mut r, 3000, 3.0),
            3.0,
        ),
        (
            random_nodes(&mut r, 1),
            random_samples(&mut r, 50, 3.0),
            3.0,
        ),
        (Vec::new(), random_samples(&mut r, 20, 3.0), 3.0),
        (random_nodes(&mut r, 100), Vec::new(), 3.0),
    ];
    for level in [0, 1, 4] {
        cases.push(border_case(&mut r, level));
    }
    // Samples far outside the features' box.
    let mut far = random_samples(&mut r, 30, 3.0);
    for (k, s) in far.iter_mut().enumerate() {
        s.fxy = 1e4 * k as f32;
        s.fz = -1e4 * k as f32;
    }
    cases.push((random_nodes(&mut r, 200), far, 3.0));
    // A cell too crowded for the GPU build (built on the host instead).
    let mut crowded = random_nodes(&mut r, 6000);
    for n in crowded.iter_mut().take(5000) {
        n.fxy = 20.0;
        n.fz = -40.0;
    }
    let mut near = random_samples(&mut r, 40, 3.0);
    for s in near.iter_mut().step_by(2) {
        s.fxy = 20.5;
        s.fz = -40.5;
    }
    cases.push((crowded, near, 3.0));
    for (case, (nodes, samples, delta_max)) in cases.iter().enumerate() {
        let (plan, grid) = plan_and_grid(nodes, *delta_max);
        assert!(nodes.len() < 100 || plan.levels.len() > 4, "case {case}");
        let gpu_grid = gpu.build_feature_grid(nodes, &plan, &grid).unwrap();
        let want = range_match(&grid, nodes, samples);
        assert_eq!(
            gpu.range_match(&gpu_grid, samples).unwrap(),
            want,
            "case {case}"
        );
        // The grid finds exactly what the feature index and brute force find.
        let index = FeatureIndex::build(nodes);
        let mut set = NodeSet::default();
        for (s, &count) in samples.iter().zip(&want) {
            let mut indexed = Vec::new();
            index.matches(s, nodes, &mut set, &mut indexed);
            let brute = if s.delta >= 0.0 {
                matches_brute_force(s, nodes)
            } else {
                Vec::new()
            };
            assert_eq!(indexed, brute, "case {case}");
            assert_eq!(grid_matches(&grid, nodes, s), brute, "case {case}");
            assert_eq!(count as usize, brute.len(), "case {case}");
        }
    }
}

/// The grid levels and the column/row cut find exactly the brute-force
/// matches, without a GPU: random nodes, cell borders of several levels,
/// duplicated features with δ = 0 and radii far below the finest reach.
#[test]
fn grid_matches_equal_brute_force_on_the_cpu() {
    let mut r = rng(7);
    let mut cases = vec![(
        random_nodes(&mut r, 4000),
        random_samples(&mut r, 3000, 3.0),
        3.0,
    )];
    for level in [0, 1, 4, 9] {
        cases.push(border_case(&mut r, level));
    }
    // Samples on nodes' features exactly, with δ = 0, 1e-30 and tiny radii.
    let nodes = random_nodes(&mut r, 500);
    let mut samples = random_samples(&mut r, 400, 3.0);
    for (k, s) in samples.iter_mut().enumerate() {
        let n = &nodes[k % nodes.len()];
        s.fxy = n.fxy;
        s.fz = n.fz;
        s.delta = [0.0, 1e-30, 1e-6, 1e-3][k % 4];
    }
    let mut doubled = nodes.clone();
    doubled.extend_from_slice(&nodes[..100]);
    cases.push((doubled, samples, 3.0));
    for (case, (nodes, samples, delta_max)) in cases.iter().enumerate() {
        let (_, levels) = plan_and_grid(nodes, *delta_max);
        let counts = range_match(&levels, nodes, samples);
        let mut matched = 0;
        for (s, &count) in samples.iter().zip(&counts) {
            let brute = if s.delta >= 0.0 {
                matches_brute_force(s, nodes)
            } else {
                Vec::new()
            };
            assert_eq!(grid_matches(&levels, nodes, s), brute, "case {case}: {s:?}");
            assert_eq!(count as usize, brute.len(), "case {case}");
            matched += brute.len();
        }
        assert!(matched > 0, "case {case}: nothing matched");
    }
}

/// The scan counter of `maght bench` (issue C2) is the size of the cells
/// the shader walks, and never less than the matches it finds there.
#[test]
fn nodes_scanned_is_the_size_of_the_candidate_cells() {
    let mut r = rng(4);
    let mut cases = vec![
        (
            random_nodes(&mut r, 4000),
            random_samples(&mut r, 2000, 3.0),
            3.0,
        ),
        (
            random_nodes(&mut r, 300),
            random_samples(&mut r, 200, 0.5),
            0.5,
        ),
        (Vec::new(), random_samples(&mut r, 20, 3.0), 3.0),
    ];
    cases.push(border_case(&mut r, 0));
    for (case, (nodes, samples, delta_max)) in cases.iter().enumerate() {
        let (_, levels) = plan_and_grid(nodes, *delta_max);
        let matches = range_match(&levels, nodes, samples);
        let mut some_scanned = false;
        for (s, &m) in samples.iter().zip(&matches) {
            let grid = levels.for_sample(s);
            let cells: usize = candidate_cells(grid, s).map(|c| c.len()).sum();
            let scanned = nodes_scanned(grid, s);
            assert_eq!(scanned, cells, "case {case}");
            assert!(scanned >= m as usize, "case {case}");
            some_scanned |= scanned > m as usize;
        }
        assert!(
            nodes.is_empty() || some_scanned,
            "case {case}: the cells hold only matches"
        );
    }
}

/// The levels of the feature grid (issue C2): each reaches a power of
/// `LEVEL_RATIO` less than the one before with strictly smaller cells, level 0 is
/// the one-level grid of δmax, the byte limit drops finer levels, and a
/// sample goes to the finest level that still reaches its δ.
#[test]
fn grid_levels_shrink_and_samples_pick_the_finest_that_reaches() {
    let mut r = rng(6);
    let nodes = random_nodes(&mut r, 4000);
    let plan = grid_plan(&nodes, 3.0, u64::MAX);
    assert!(plan.levels.len() > 4 && plan.levels.len() <= MAX_LEVELS);
    assert_eq!(plan.levels[0].reach, 3.0);
    for (k, w) in plan.levels.windows(2).enumerate() {
        assert!(w[1].inv_cell > w[0].inv_cell, "level {}", k + 1);
        // A whole number of steps of LEVEL_RATIO (a step whose cells the
        // cell budget kept as large is left out).
        let ratio = f64::from(w[1].reach) / f64::from(w[0].reach);
        let steps = (ratio.ln() / LEVEL_RATIO.ln()).round();
        assert!(steps >= 1.0, "level {}", k + 1);
        assert!(
            (ratio - LEVEL_RATIO.powf(steps)).abs() < 1e-6,
            "level {}",
            k + 1
        );
        // The cell side covers the reach (the 3×3 argument).
        assert!(1.0 / w[1].inv_cell >= w[1].reach);
    }
    // The byte limit: each level's cell starts and the levels' features.
    let n = plan.candidates.len() as u64;
    let limit = 3 * 8 * n;
    let small = grid_plan(&nodes, 3.0, limit);
    assert_eq!(small.levels[..], plan.levels[..small.levels.len()]);
    assert!(small.levels.len() <= 3);
    let one = grid_plan(&nodes, 3.0, 0);
    assert_eq!(one.levels.len(), 1);
    // A single node and no node: the level count is still bounded.
    assert!(grid_plan(&nodes[..1], 3.0, u64::MAX).levels.len() <= MAX_LEVELS);
    assert!(!grid_plan(&[], 3.0, u64::MAX).levels.is_empty());

    let levels = FeatureLevels::build(&nodes, &plan);
    let reaches: Vec<f32> = plan.levels.iter().map(|l| l.reach).collect();
    let mut sample = random_samples(&mut r, 1, 3.0)[0];
    for delta in [3.0, 2.9, 1.0, reaches[2], reaches[2] + 1e-6, 1e-3, 0.0] {
        sample.delta = delta;
        let got = levels.for_sample(&sample);
        let k = reaches.iter().rposition(|&d| d >= delta).unwrap();
        assert_eq!(got.params, plan.levels[k], "δ = {delta}");
        // No finer level would still reach δ.
        assert!(k + 1 == reaches.len() || reaches[k + 1] < delta);
    }
}

/// What the matching scans stays within 4× what it matches on the bench
/// room's windows (issue C2's goal), where one grid of δmax cells scans
/// more than twice as much (the adaptive radius is mostly far below δmax).
#[test]
fn grid_levels_keep_the_scan_within_four_times_the_matches() {
    let scene = maght::bench::scene(11_000, 1, &maght::Params::default(), 60).unwrap();
    let nodes = scene.localizer.nodes();
    let delta_max = scene.localizer.params().delta_max;
    let plan = grid_plan(nodes, delta_max, u64::MAX);
    let levels = FeatureLevels::build(nodes, &plan);
    let one = FeatureLevels {
        levels: levels.levels[..1].to_vec(),
    };
    let samples: Vec<Sample> = scene
        .windows
        .iter()
        .flat_map(|w| w.samples.iter().copied())
        .collect();
    let matches: u64 = range_match(&levels, nodes, &samples)
        .iter()
        .map(|&m| u64::from(m))
        .sum();
    assert_eq!(
        range_match(&one, nodes, &samples),
        range_match(&levels, nodes, &samples)
    );
    let scanned = |l: &FeatureLevels| -> u64 {
        samples
            .iter()
            .map(|s| nodes_scanned(l.for_sample(s), s) as u64)
            .sum()
    };
    let (with_levels, single) = (scanned(&levels), scanned(&one));
    let ratio = with_levels as f64 / matches as f64;
    eprintln!(
        "{} samples, {matches} matches; scanned with {} levels {with_levels} ({ratio:.2}×), \
         with one {single} ({:.2}×)",
        samples.len(),
        plan.levels.len(),
        single as f64 / matches as f64
    );
    assert!(ratio <= 4.0, "{ratio}");
    assert!(single > 2 * with_levels);
}

#[test]
fn vote_matches_mirror() {
    let gpu = gpu_or_skip!();
    let mut r = rng(4);
    let mut cases = vec![
        (
            random_nodes(&mut r, 3000),
            random_samples(&mut r, 2000, 3.0),
            3.0,
        ),
        (
            random_nodes(&mut r, 1),
            random_samples(&mut r, 40, 3.0),
            3.0,
        ),
    ];
    for level in [0, 2] {
        cases.push(border_case(&mut r, level));
    }
    let (mut bitwise, mut total) = (0usize, 0usize);
    for (case, (nodes, samples, delta_max)) in cases.iter().enumerate() {
        let (plan, grid) = plan_and_grid(nodes, *delta_max);
        let gpu_grid = gpu.build_feature_grid(nodes, &plan, &grid).unwrap();
        let mut offsets = range_match(&grid, nodes, samples);
        offsets.push(0);
        prefix_sum(&mut offsets);
        let want = vote(&grid, nodes, samples, &offsets);
        let got = gpu.vote(&gpu_grid, samples, &offsets).unwrap();
        assert_eq!(got.len(), want.len(), "case {case}");
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            let ok = [(g.x, w.x), (g.y, w.y), (g.z, w.z), (g.c, w.c), (g.s, w.s)]
                .iter()
                .all(|&(a, b)| close(a, b));
            assert!(ok, "case {case}, vote {k}: {g:?} vs {w:?}");
            bitwise += usize::from(bytemuck::bytes_of(g) == bytemuck::bytes_of(w));
        }
        total += want.len();
        // A sub-range of samples (as the batch driver dispatches it): the
        // votes of samples 5.. start at offsets[5].
        if samples.len() > 10 {
            let sub = vote(&grid, nodes, &samples[5..], &offsets[5..]);
            assert_eq!(sub.len(), want.len() - offsets[5] as usize);
            assert!(
                sub.iter()
                    .zip(&want[offsets[5] as usize..])
                    .all(|(a, b)| a == b)
            );
        }
    }
    assert!(
        total > 10_000,
        "the cases should cast many votes, got {total}"
    );
    eprintln!("vote parity: {bitwise} of {total} votes bit-identical");
}

#[test]
fn grid_count_and_compact_match_mirror() {
    let gpu = gpu_or_skip!();
    let mut r = rng(5);
    // Paper parameters, a coarse yaw (a single bin), a fine one, and a tiny
    // budget (undecided votes).
    for (eps, yaw_scale, min_pts, budget) in [
        (0.5, 5.0, 8, None),
        (1.0, 0.3, 4, None),
        (0.2, 20.0, 3, None),
        (0.5, 5.0, 8, Some(10)),
    ] {
        let (votes, offsets) = clustered_windows(&mut r, 150, eps, yaw_scale);
        let mut grid = VoteGrid::new(eps as f64, yaw_scale as f64, min_pts, 40.0);
        if let Some(b) = budget {
            grid.params.budget = b;
        }
        let keep = grid_count(&grid, &votes, &offsets);
        let (window_kept, kept) = compact(&votes, &keep, &offsets);
        let got = gpu.grid_count(&grid, &votes, &offsets).unwrap();
        assert_eq!(got.keep, keep, "eps {eps}");
        assert_eq!(got.window_kept, window_kept, "eps {eps}");
        assert_eq!(got.compact, kept, "eps {eps}");
        let n = kept.len();
        assert!(
            n > 0 && n < votes.len(),
            "the filter should keep some, not all: {n} of {}",
            votes.len()
        );
    }
    // No votes at all, and windows that are all empty.
    let grid = VoteGrid::new(0.5, 5.0, 8, 40.0);
    let got = gpu.grid_count(&grid, &[], &[0, 0, 0]).unwrap();
    assert_eq!(got.window_kept, vec![0, 0, 0]);
    assert!(got.compact.is_empty());
}

#[test]
fn yaw_bins_are_periodic_and_cover_neighbourhoods() {
    // No GPU needed: the bin function shared by the shader and the mirror.
    let eps = 0.5f64;
    let r = 5.0f64;
    let grid = VoteGrid::new(eps, r, 8, 40.0);
    let n = grid.params.n_bins as i64;
    assert!(
        n >= 8,
        "the paper's parameters should give several yaw bins, got {n}"
    );
    let mut rng = rng(6);
    for _ in 0..200_000 {
        let a: f64 = rng.random_range(-4.0..4.0);
        // Two directions whose R⁵ yaw distance is at most ε.
        let max_angle = 2.0 * (eps / (2.0 * r)).asin();
        let b = a + rng.random_range(-1.0..1.0) * max_angle;
        let ba = grid.yaw_bin(a.cos() as f32, a.sin() as f32) as i64;
        let bb = grid.yaw_bin(b.cos() as f32, b.sin() as f32) as i64;
        let d = (ba - bb).rem_euclid(n);
        assert!(
            d <= 1 || d == n - 1,
            "angles {a} and {b}: bins {ba} and {bb} of {n}"
        );
        assert!((0..n).contains(&ba));
    }
    // Bins increase counterclockwise and wrap once.
    let bins: Vec<u32> = (0..4000)
        .map(|k| {
            let t = k as f64 / 4000.0 * std::f64::consts::TAU;
            grid.yaw_bin(t.cos() as f32, t.sin() as f32)
        })
        .collect();
    let steps = bins.windows(2).filter(|w| w[1] != w[0]).count();
    assert!(bins.windows(2).all(|w| w[1] == w[0] || w[1] == w[0] + 1));
    assert_eq!(steps as i64, n - 1);
}
