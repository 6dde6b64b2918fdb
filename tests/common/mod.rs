//! Shared by the GPU tests: one device per test binary, or a skip.
#![allow(dead_code)]

use maght::gpu::Gpu;
use maght::layout::Vote;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::f32::consts::PI;
use std::sync::{Arc, OnceLock};

/// The GPU of this test binary, opened once; `None` (after printing why)
/// when there is no adapter. With `MAGHT_REQUIRE_GPU=1` a missing adapter
/// fails the test instead.
pub fn gpu() -> Option<Arc<Gpu>> {
    static GPU: OnceLock<Result<Arc<Gpu>, String>> = OnceLock::new();
    let opened = GPU.get_or_init(|| Gpu::new().map(Arc::new).map_err(|e| e.to_string()));
    match opened {
        Ok(g) => Some(Arc::clone(g)),
        Err(e) => {
            let required = std::env::var("MAGHT_REQUIRE_GPU").is_ok_and(|v| v == "1");
            assert!(!required, "MAGHT_REQUIRE_GPU=1 but no GPU adapter: {e}");
            eprintln!("skipping: no GPU adapter ({e})");
            None
        }
    }
}

/// `let Some(gpu) = require_gpu!() else { return };` in one line.
#[macro_export]
macro_rules! gpu_or_skip {
    () => {
        match common::gpu() {
            Some(g) => g,
            None => return,
        }
    };
}

/// Clustered votes in many windows: clusters at random poses (yaw near 0,
/// ±π/4, ±π/2, ±π included), noise, empty and tiny windows.
pub fn clustered_windows(
    r: &mut ChaCha8Rng,
    n_windows: usize,
    eps: f32,
    yaw_scale: f32,
) -> (Vec<Vote>, Vec<u32>) {
    let special = [
        0.0,
        PI,
        -PI + 1e-4,
        PI - 1e-4,
        PI / 4.0,
        -PI / 2.0,
        1e-4,
        -1e-4,
    ];
    let mut votes = Vec::new();
    let mut offsets = vec![0u32];
    for w in 0..n_windows {
        match w % 7 {
            0 => {}
            1 => {
                for _ in 0..r.random_range(1..6) {
                    votes.push(vote_at(r, [1.0, 2.0, 0.0], 0.5, eps, yaw_scale));
                }
            }
            _ => {
                for _ in 0..r.random_range(0..5) {
                    let centre = [
                        r.random_range(-30.0..30.0),
                        r.random_range(-30.0..30.0),
                        r.random_range(-1.0..1.0),
                    ];
                    let yaw = if r.random_bool(0.5) {
                        special[r.random_range(0..special.len())]
                    } else {
                        r.random_range(-PI..PI)
                    };
                    for _ in 0..r.random_range(3..40) {
                        votes.push(vote_at(r, centre, yaw, eps, yaw_scale));
                    }
                }
                for _ in 0..r.random_range(0..300) {
                    let centre = [
                        r.random_range(-30.0..30.0),
                        r.random_range(-30.0..30.0),
                        r.random_range(-1.0..1.0),
                    ];
                    let yaw = r.random_range(-PI..PI);
                    votes.push(vote_at(r, centre, yaw, 0.0, yaw_scale));
                }
            }
        }
        // Shuffle within the window so that clusters are not contiguous.
        let start = *offsets.last().unwrap() as usize;
        let slice = &mut votes[start..];
        for i in (1..slice.len()).rev() {
            slice.swap(i, r.random_range(0..=i));
        }
        offsets.push(votes.len() as u32);
    }
    (votes, offsets)
}

fn vote_at(r: &mut ChaCha8Rng, centre: [f32; 3], yaw: f32, eps: f32, yaw_scale: f32) -> Vote {
    let j = |r: &mut ChaCha8Rng| r.random_range(-0.7..0.7) * eps;
    let psi = yaw + j(r) / yaw_scale;
    Vote {
        x: centre[0] + j(r),
        y: centre[1] + j(r),
        z: centre[2] + j(r),
        c: psi.cos(),
        s: psi.sin(),
    }
}

/// The windows of the oracle scenario of `seed` (a random `T_wa` of up to
/// 50 m), prepared by the localizer of its map, with the paper's parameters.
pub fn oracle_windows(seed: u64) -> (maght::Localizer, Vec<maght::PreparedWindow>) {
    use maght::sim::room::random_transform;
    use maght::testkit::oracle;
    let scenario = oracle(seed, random_transform(seed, 50.0));
    let params = maght::Params::default();
    let recording = maght::recording::Recording::new(
        &scenario.odometry,
        &scenario.mag,
        &nalgebra::UnitQuaternion::identity(),
        params.lambda,
        std::path::Path::new("oracle"),
    )
    .expect("the oracle recording is valid");
    let localizer = maght::Localizer::new(&scenario.map, &params).expect("the oracle map is valid");
    let windows = recording
        .windows(&params.windows())
        .iter()
        .map(|w| localizer.prepare(w))
        .collect();
    (localizer, windows)
}

/// What the parity tests compare of a window's outcome: index, samples,
/// votes, cluster size, runner-up, time span and pose.
pub trait Outcome {
    /// The compared fields.
    fn outcome(
        &self,
    ) -> (
        usize,
        usize,
        usize,
        usize,
        usize,
        f64,
        f64,
        Option<maght::GravityTransform>,
    );
}

impl Outcome for maght::Candidate {
    fn outcome(
        &self,
    ) -> (
        usize,
        usize,
        usize,
        usize,
        usize,
        f64,
        f64,
        Option<maght::GravityTransform>,
    ) {
        let pose = self.cluster.map(|p| p.map_from_odom);
        (
            self.window,
            self.samples,
            self.votes,
            self.cluster_size,
            self.runner_up,
            self.t_start,
            self.t_end,
            pose,
        )
    }
}

impl Outcome for maght::WindowResult {
    fn outcome(
        &self,
    ) -> (
        usize,
        usize,
        usize,
        usize,
        usize,
        f64,
        f64,
        Option<maght::GravityTransform>,
    ) {
        (
            self.window,
            self.samples,
            self.votes,
            self.cluster_size,
            self.runner_up,
            self.t_start,
            self.t_end,
            self.pose,
        )
    }
}

/// Asserts the GPU outcomes (candidates or decided results) equal the CPU
/// ones: same statuses, vote counts and cluster sizes; poses within 1e-3 m
/// and 1e-4 rad. Returns how many poses are bit-identical.
pub fn assert_same_results<T: Outcome>(gpu: &[T], cpu: &[T]) -> usize {
    assert_eq!(gpu.len(), cpu.len());
    let mut identical = 0;
    for (g, c) in gpu.iter().zip(cpu) {
        let (gw, gs, gv, gc, gr, gt0, gt1, gp) = g.outcome();
        let (w, cs, cv, cc, cr, ct0, ct1, cp) = c.outcome();
        assert_eq!(gw, w);
        assert_eq!(gs, cs, "window {w}: samples");
        assert_eq!(gv, cv, "window {w}: votes");
        assert_eq!(gc, cc, "window {w}: cluster size");
        assert_eq!(gr, cr, "window {w}: runner-up");
        assert!(gt0.to_bits() == ct0.to_bits() && gt1.to_bits() == ct1.to_bits());
        match (gp, cp) {
            (None, None) => identical += 1,
            (Some(a), Some(b)) => {
                let dt = (a.translation() - b.translation()).norm();
                let dyaw = maght::transform::angle_diff(a.yaw, b.yaw).abs();
                assert!(dt <= 1e-3 && dyaw <= 1e-4, "window {w}: {a:?} vs {b:?}");
                identical += usize::from(a == b);
            }
            (a, b) => panic!("window {w}: status differs: gpu {a:?}, cpu {b:?}"),
        }
    }
    identical
}
