//! The grid_count filter is exact: DBSCAN on the kept votes gives the same
//! clustering (restricted to them) and the same estimate as DBSCAN on all
//! votes. Checked on the CPU mirror always, and on the GPU when there is one.

mod common;

use common::clustered_windows;
use maght::cluster::{Clustering, DbscanParams, NOISE, dbscan, dbscan_brute_force, embed_all};
use maght::estimate::estimate;
use maght::gpu::grid_count::{GridCountOutput, VoteGrid, candidate_filter};
use maght::layout::Vote;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Checks the filter's output window by window; returns (kept, total).
fn check_exact(
    votes: &[Vote],
    offsets: &[u32],
    out: &GridCountOutput,
    dp: &DbscanParams,
) -> (usize, usize) {
    let mut kept_total = 0;
    for w in 0..offsets.len() - 1 {
        let all = &votes[offsets[w] as usize..offsets[w + 1] as usize];
        let keep = &out.keep[offsets[w] as usize..offsets[w + 1] as usize];
        let kept = &out.compact[out.window_kept[w] as usize..out.window_kept[w + 1] as usize];
        let index: Vec<usize> = (0..all.len()).filter(|&i| keep[i] == 1).collect();
        assert_eq!(index.len(), kept.len(), "window {w}");
        assert!(
            index.iter().zip(kept).all(|(&i, v)| all[i] == *v),
            "window {w}: order"
        );
        kept_total += kept.len();

        let full = dbscan(all, dp);
        let part = dbscan(kept, dp);
        if all.len() <= 400 {
            // The fast DBSCAN agrees with the sequential oracle.
            assert_eq!(
                full,
                dbscan_brute_force(&embed_all(all, dp.yaw_scale), dp.eps, dp.min_pts)
            );
        }
        assert_restricts(&full, &part, &index, w);
        assert_eq!(
            estimate(all, &full),
            estimate(kept, &part),
            "window {w}: estimate"
        );
    }
    (kept_total, votes.len())
}

fn assert_restricts(full: &Clustering, part: &Clustering, index: &[usize], w: usize) {
    assert_eq!(
        full.n_clusters, part.n_clusters,
        "window {w}: cluster count"
    );
    for (k, &i) in index.iter().enumerate() {
        assert_eq!(
            full.labels[i], part.labels[k],
            "window {w}: label of vote {i}"
        );
        assert_eq!(
            full.core[i], part.core[k],
            "window {w}: core status of vote {i}"
        );
    }
    let dropped_members = (0..full.labels.len())
        .filter(|i| index.binary_search(i).is_err())
        .filter(|&i| full.labels[i] != NOISE)
        .count();
    assert_eq!(
        dropped_members, 0,
        "window {w}: a cluster member was filtered out"
    );
}

fn params() -> Vec<(DbscanParams, usize)> {
    let p = |eps, yaw_scale, min_pts| DbscanParams {
        eps,
        min_pts,
        yaw_scale,
    };
    // (params, windows): the paper's, a single yaw bin, fine yaw bins, min_pts = 1.
    vec![
        (p(0.5, 5.0, 8), 200),
        (p(1.0, 0.3, 4), 80),
        (p(0.2, 20.0, 3), 80),
        (p(0.5, 5.0, 1), 30),
    ]
}

#[test]
fn mirror_filter_is_exact_on_random_clustered_votes() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut kept, mut total) = (0, 0);
    for (dp, n) in params() {
        let (votes, offsets) = clustered_windows(&mut rng, n, dp.eps as f32, dp.yaw_scale as f32);
        let mut grid = VoteGrid::new(dp.eps, dp.yaw_scale, dp.min_pts, 40.0);
        let out = candidate_filter(&grid, &votes, &offsets);
        let (k, t) = check_exact(&votes, &offsets, &out, &dp);
        kept += k;
        total += t;
        // A tiny budget leaves many votes undecided: more are kept, and the
        // result is still exact.
        grid.params.budget = 12;
        let coarse = candidate_filter(&grid, &votes, &offsets);
        let (kc, _) = check_exact(&votes, &offsets, &coarse, &dp);
        assert!(kc >= k);
    }
    // The filter must filter, or the test proves nothing.
    assert!(kept * 2 < total, "kept {kept} of {total}");
    eprintln!("mirror filter kept {kept} of {total} votes");
}

/// Chains of votes exactly ε apart (inclusive neighbours), across cell
/// edges in x and in yaw, including across the yaw bins' wrap at 0. Each
/// link holds ⌈min_pts / 3⌉ equal votes, so that a vote's neighbours (its
/// link and the two next to it) just reach min_pts.
fn chains(eps: f32, yaw_scale: f32, min_pts: usize) -> (Vec<Vote>, Vec<u32>) {
    let grid = VoteGrid::new(f64::from(eps), f64::from(yaw_scale), min_pts, 40.0);
    let cell = 1.0 / grid.params.inv_cell;
    let copies = min_pts.div_ceil(3);
    let mut votes = Vec::new();
    let mut offsets = vec![0];
    for start in [0.0, cell - 1e-4, cell, 3.0 * cell + 0.5 * eps, -cell] {
        for k in 0..(min_pts + 2) {
            for _ in 0..copies {
                votes.push(Vote {
                    x: start + k as f32 * eps,
                    y: 1.0,
                    z: 0.0,
                    c: 1.0,
                    s: 0.0,
                });
            }
        }
        offsets.push(votes.len() as u32);
    }
    // Along yaw, around 0 (where bins wrap) and around π.
    let step = 2.0 * (eps / (2.0 * yaw_scale)).asin() * 0.999;
    for centre in [0.0f32, std::f32::consts::PI, 1e-3, -1e-3] {
        for k in 0..(min_pts + 2) {
            let psi = centre + (k as f32 - (min_pts as f32 + 1.0) / 2.0) * step;
            for _ in 0..copies {
                votes.push(Vote {
                    x: 2.0,
                    y: 2.0,
                    z: 0.0,
                    c: psi.cos(),
                    s: psi.sin(),
                });
            }
        }
        offsets.push(votes.len() as u32);
    }
    (votes, offsets)
}

#[test]
fn mirror_filter_is_exact_on_chains_at_exactly_eps() {
    for (eps, yaw_scale, min_pts) in [(0.5f32, 5.0f32, 3usize), (0.5, 5.0, 8), (0.25, 2.0, 2)] {
        let (votes, offsets) = chains(eps, yaw_scale, min_pts);
        let dp = DbscanParams {
            eps: f64::from(eps),
            min_pts,
            yaw_scale: f64::from(yaw_scale),
        };
        let grid = VoteGrid::new(dp.eps, dp.yaw_scale, min_pts, 40.0);
        let out = candidate_filter(&grid, &votes, &offsets);
        check_exact(&votes, &offsets, &out, &dp);
        // The chains are clusters: the filter must keep them whole.
        for w in 0..offsets.len() - 1 {
            let full = dbscan(&votes[offsets[w] as usize..offsets[w + 1] as usize], &dp);
            assert!(full.n_clusters >= 1, "chain {w} should cluster");
        }
    }
}

#[test]
fn gpu_filter_is_exact_on_random_clustered_votes() {
    let gpu = gpu_or_skip!();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for (dp, n) in params() {
        let (votes, offsets) = clustered_windows(&mut rng, n, dp.eps as f32, dp.yaw_scale as f32);
        let grid = VoteGrid::new(dp.eps, dp.yaw_scale, dp.min_pts, 40.0);
        let out = gpu.grid_count(&grid, &votes, &offsets).unwrap();
        check_exact(&votes, &offsets, &out, &dp);
    }
    // Undecided votes (a tiny budget) on the GPU too.
    let (votes, offsets) = clustered_windows(&mut rng, 60, 0.5, 5.0);
    let mut grid = VoteGrid::new(0.5, 5.0, 8, 40.0);
    grid.params.budget = 12;
    let dp8 = DbscanParams {
        eps: 0.5,
        min_pts: 8,
        yaw_scale: 5.0,
    };
    check_exact(
        &votes,
        &offsets,
        &gpu.grid_count(&grid, &votes, &offsets).unwrap(),
        &dp8,
    );
    let (votes, offsets) = chains(0.5, 5.0, 8);
    let dp = DbscanParams {
        eps: 0.5,
        min_pts: 8,
        yaw_scale: 5.0,
    };
    let grid = VoteGrid::new(0.5, 5.0, 8, 40.0);
    check_exact(
        &votes,
        &offsets,
        &gpu.grid_count(&grid, &votes, &offsets).unwrap(),
        &dp,
    );
}

#[test]
fn dense_single_window_stays_exact() {
    // One window of many votes in few cells: long probe chains, many
    // candidates, merged clusters.
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let dp = DbscanParams {
        eps: 0.5,
        min_pts: 8,
        yaw_scale: 5.0,
    };
    let votes: Vec<Vote> = (0..3000)
        .map(|_| {
            let psi: f32 = rng.random_range(-0.3..0.3);
            Vote {
                x: rng.random_range(-2.0..2.0),
                y: rng.random_range(-2.0..2.0),
                z: rng.random_range(-0.3..0.3),
                c: psi.cos(),
                s: psi.sin(),
            }
        })
        .collect();
    let offsets = vec![0, votes.len() as u32];
    let grid = VoteGrid::new(dp.eps, dp.yaw_scale, dp.min_pts, 40.0);
    let out = candidate_filter(&grid, &votes, &offsets);
    check_exact(&votes, &offsets, &out, &dp);
    if let Some(gpu) = common::gpu() {
        assert_eq!(gpu.grid_count(&grid, &votes, &offsets).unwrap(), out);
    }
}
