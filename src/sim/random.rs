//! Seeded random streams and smooth random processes for the simulator.
//!
//! Every random choice of a simulation draws from its own ChaCha8 stream of
//! the one user seed (sources, walks, odometry, sensors, ...), so that
//! changing one part (e.g. the query duration or the mode) leaves the others
//! bit-identical: the building of `corridor` with seed 7 is the same whether
//! its map or its query walk is asked for.

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::f64::consts::PI;

/// The random streams of one simulation, one per purpose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub(crate) enum Stream {
    /// Magnetic sources of the building.
    Sources = 1,
    /// Which movable objects the `changed` mode moves.
    Changes = 2,
    /// Map noise.
    MapNoise = 3,
    /// The survey walk.
    MappingWalk = 4,
    /// The query walk.
    QueryWalk = 5,
    /// Odometry drift and the frame `a`.
    Odometry = 6,
    /// Magnetometer noise and bias of the query.
    QuerySensor = 7,
    /// Magnetometer noise and bias of the survey.
    MappingSensor = 8,
}

/// The ChaCha8 generator of `stream` for `seed`.
pub(crate) fn rng(seed: u64, stream: Stream) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream as u64);
    r
}

/// A standard normal draw.
pub(crate) fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// A vector of independent normal components of standard deviation `sigma`.
pub(crate) fn normal3(rng: &mut ChaCha8Rng, sigma: f64) -> Vector3<f64> {
    Vector3::new(normal(rng), normal(rng), normal(rng)) * sigma
}

/// A uniform draw in `[lo, hi)` (or `lo` when the range is empty).
pub(crate) fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// A random sign.
pub(crate) fn sign(rng: &mut ChaCha8Rng) -> f64 {
    if rng.random_bool(0.5) { 1.0 } else { -1.0 }
}

/// A smooth zero-mean random process `x(u) = Σ a_k sin(2π f_k u + φ_k)`:
/// a cheap, deterministic, infinitely differentiable stand-in for a
/// band-limited Gaussian process, used for head motion, lateral offsets and
/// speed variations. Frequencies are log-uniform in `[f_lo, f_hi]`, so the
/// process has motion at all scales of that band; its standard deviation is
/// `sigma`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SmoothProcess {
    terms: Vec<(f64, f64, f64)>,
}

impl SmoothProcess {
    /// A process of `k` sinusoids with frequencies in `[f_lo, f_hi]`
    /// (cycles per unit of the argument) and standard deviation `sigma`.
    pub(crate) fn new(rng: &mut ChaCha8Rng, sigma: f64, f_lo: f64, f_hi: f64, k: usize) -> Self {
        // Each sinusoid of amplitude a has variance a²/2; k equal ones give
        // sigma² when a = sigma·sqrt(2/k).
        let a = sigma * (2.0 / k.max(1) as f64).sqrt();
        let terms = (0..k)
            .map(|_| {
                let f = (uniform(rng, f_lo.ln(), f_hi.ln())).exp();
                (a, 2.0 * PI * f, uniform(rng, 0.0, 2.0 * PI))
            })
            .collect();
        Self { terms }
    }

    /// The process at `u`.
    pub(crate) fn at(&self, u: f64) -> f64 {
        self.terms
            .iter()
            .map(|&(a, w, p)| a * (w * u + p).sin())
            .sum()
    }
}

/// Occasional smooth excursions ("look aside and back"): raised-cosine bumps
/// `A·½(1 − cos(2π(t − t0)/D))` at Poisson times.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Bumps {
    /// `(t0, duration, amplitude)`, sorted by `t0`.
    events: Vec<(f64, f64, f64)>,
}

impl Bumps {
    /// Bumps over `[0, horizon]` at a mean interval of `interval`, with
    /// durations in `duration` and absolute amplitudes in `amplitude`
    /// (random sign).
    pub(crate) fn new(
        rng: &mut ChaCha8Rng,
        horizon: f64,
        interval: f64,
        duration: (f64, f64),
        amplitude: (f64, f64),
    ) -> Self {
        let mut events = Vec::new();
        let mut t = 0.0;
        if interval > 0.0 {
            loop {
                // Exponential waiting time for a Poisson process.
                t += -interval * (1.0 - uniform(rng, 0.0, 1.0)).ln();
                if t > horizon {
                    break;
                }
                let d = uniform(rng, duration.0, duration.1);
                let a = sign(rng) * uniform(rng, amplitude.0, amplitude.1);
                events.push((t, d, a));
                t += d;
            }
        }
        Self { events }
    }

    /// The sum of the bumps at `t`.
    pub(crate) fn at(&self, t: f64) -> f64 {
        // Events do not overlap (each starts after the previous ended).
        let i = self.events.partition_point(|e| e.0 <= t);
        if i == 0 {
            return 0.0;
        }
        let (t0, d, a) = self.events[i - 1];
        if t - t0 < d {
            a * 0.5 * (1.0 - (2.0 * PI * (t - t0) / d).cos())
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_process_has_the_stated_spread() {
        let mut r = rng(3, Stream::QueryWalk);
        let p = SmoothProcess::new(&mut r, 2.0, 0.05, 0.5, 12);
        let n = 200_000;
        let var = (0..n).map(|i| p.at(i as f64 * 0.1).powi(2)).sum::<f64>() / n as f64;
        assert!((var.sqrt() - 2.0).abs() < 0.3, "std {}", var.sqrt());
    }

    #[test]
    fn streams_are_independent_and_reproducible() {
        let a: f64 = rng(1, Stream::Sources).random();
        let b: f64 = rng(1, Stream::Sources).random();
        let c: f64 = rng(1, Stream::QueryWalk).random();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn bumps_return_to_zero() {
        let mut r = rng(5, Stream::QueryWalk);
        let b = Bumps::new(&mut r, 100.0, 10.0, (1.0, 2.0), (0.5, 1.0));
        assert!(!b.events.is_empty());
        for &(t0, d, a) in &b.events {
            assert!(b.at(t0 + 0.5 * d).abs() > 0.99 * a.abs());
            assert!(b.at(t0 + d + 1e-9).abs() < 1e-6);
        }
    }
}
