//! The lattice step λ of a map: from its metadata line when maght wrote it,
//! otherwise detected from the node positions, so that a command never
//! localizes a 0.2 m map with the default 0.5 m step without saying so.
//!
//! Detection: on the paper's BCO lattice (and on any square lattice) the
//! columns stand at `(x0 + iλ, y0 + jλ)`. λ is taken as the most common gap
//! between consecutive distinct column coordinates, and accepted only if
//! every node's x and y are whole multiples of it from the first (within
//! 10⁻⁴ λ) and its heights whole multiples of λ/2 (the BCO lattice's
//! half-step columns).

use super::MagneticMap;
use crate::error::{Error, Result};
use nalgebra::Vector3;

/// Relative tolerance of a coordinate on the lattice.
const TOLERANCE: f64 = 1e-4;

/// How a map's lattice step was found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepSource {
    /// From the map's metadata line.
    Metadata,
    /// Detected from the node positions.
    Detected,
}

/// The lattice step of `map` (m) and where it comes from; `None` when the
/// map says nothing and its nodes are not on a square lattice.
pub fn lattice_step(map: &MagneticMap) -> Option<(f64, StepSource)> {
    if let Some(l) = map.meta.lambda {
        return Some((l, StepSource::Metadata));
    }
    detect_step(map).map(|l| (l, StepSource::Detected))
}

/// The lattice step detected from the node positions (see the module
/// documentation).
pub fn detect_step(map: &MagneticMap) -> Option<f64> {
    if map.positions.is_empty() {
        return None;
    }
    // The most common gap (in units of 10⁻⁶ m); ties go to the smaller.
    let gap = |coord: &dyn Fn(usize) -> f64| -> Option<f64> {
        let mut v: Vec<f64> = (0..map.len()).map(coord).collect();
        v.sort_by(f64::total_cmp);
        let mut gaps: Vec<i64> = v
            .windows(2)
            .map(|w| ((w[1] - w[0]) * 1e6).round() as i64)
            .filter(|&d| d > 0)
            .collect();
        gaps.sort_unstable();
        let mut best: Option<(usize, i64)> = None;
        for run in gaps.chunk_by(|a, b| a == b) {
            if best.is_none_or(|(n, _)| run.len() > n) {
                best = Some((run.len(), run[0]));
            }
        }
        best.map(|(_, d)| d as f64 / 1e6)
    };
    let step = match (gap(&|i| map.positions[i].x), gap(&|i| map.positions[i].y)) {
        (Some(a), Some(b)) if (a - b).abs() <= TOLERANCE * a.max(b) => a.min(b),
        (Some(a), None) | (None, Some(a)) => a,
        _ => return None,
    };
    off_lattice(&map.positions, step).is_none().then_some(step)
}

/// The index of the first position that is not on a lattice of step `step`
/// through the first position: x and y whole multiples of `step` from it,
/// z of `step / 2` (within 10⁻⁴ of the unit); `None` when all are.
pub fn off_lattice(positions: &[Vector3<f64>], step: f64) -> Option<usize> {
    let first = *positions.first()?;
    let whole = |d: f64, unit: f64| ((d / unit) - (d / unit).round()).abs() <= TOLERANCE;
    positions.iter().position(|p| {
        !(whole(p.x - first.x, step)
            && whole(p.y - first.y, step)
            && whole(p.z - first.z, step / 2.0))
    })
}

/// Whether two lattice steps are the same (within the tolerance of a
/// coordinate on the lattice, relative to `b`).
pub fn same_step(a: f64, b: f64) -> bool {
    (a - b).abs() <= TOLERANCE * b
}

/// The λ to localize `map` with: the map's own step, unless `requested`
/// (the user's explicit choice) contradicts it, which is an error naming
/// both; `requested`, or `fallback` when neither says anything. Returns the
/// step and a sentence for the user saying where it came from.
pub fn resolve_step(
    map: &MagneticMap,
    requested: Option<f64>,
    fallback: f64,
) -> Result<(f64, String)> {
    match (lattice_step(map), requested) {
        (Some((step, source)), Some(r)) => {
            if !same_step(r, step) {
                return Err(Error::param(
                    "lambda",
                    format!(
                        "{r} contradicts the map, whose lattice step is {step} m ({}); \
                         leave it out to use the map's",
                        describe(source)
                    ),
                ));
            }
            Ok((step, format!("λ = {step} m (given, and the map's)")))
        }
        (Some((step, source)), None) => Ok((step, format!("λ = {step} m ({})", describe(source)))),
        (None, Some(r)) => Ok((
            r,
            format!("λ = {r} m (given; the map's nodes are not on a lattice)"),
        )),
        (None, None) => Ok((
            fallback,
            format!(
                "λ = {fallback} m (the default: the map has no metadata line and its nodes are \
                 not on a lattice)"
            ),
        )),
    }
}

fn describe(source: StepSource) -> &'static str {
    match source {
        StepSource::Metadata => "from its metadata line",
        StepSource::Detected => "detected from its nodes",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::{MapMeta, bco_lattice};

    fn lattice(lambda: f64, origin: Vector3<f64>) -> MagneticMap {
        let nodes = bco_lattice(origin, origin + Vector3::new(3.0, 2.0, 1.0), lambda);
        let fields = vec![Vector3::new(20.0, 0.0, -40.0); nodes.len()];
        MagneticMap::new(nodes, fields)
    }

    #[test]
    fn detects_the_bco_step_anywhere() {
        for lambda in [0.1, 0.2, 0.25, 0.5, 1.0] {
            for origin in [Vector3::zeros(), Vector3::new(-12.3, 45.6, 1.1)] {
                let map = lattice(lambda, origin);
                let got = detect_step(&map).expect("a lattice");
                assert!((got - lambda).abs() < 1e-9, "{lambda}: {got}");
            }
        }
        // A subset of a lattice (a walked band) keeps its step.
        let band = lattice(0.2, Vector3::zeros()).filter(|i| i % 7 != 3 && i % 5 != 1);
        assert!((detect_step(&band).unwrap() - 0.2).abs() < 1e-9);
    }

    #[test]
    fn scattered_nodes_have_no_step() {
        let mut map = lattice(0.5, Vector3::zeros());
        map.positions[3].x += 0.123;
        assert_eq!(detect_step(&map), None);
        assert_eq!(detect_step(&MagneticMap::default()), None);
    }

    #[test]
    fn metadata_wins_and_contradictions_are_errors() {
        let mut map = lattice(0.2, Vector3::zeros());
        assert_eq!(lattice_step(&map), Some((0.2, StepSource::Detected)));
        assert_eq!(resolve_step(&map, None, 0.5).unwrap().0, 0.2);
        assert_eq!(resolve_step(&map, Some(0.2), 0.5).unwrap().0, 0.2);
        let e = resolve_step(&map, Some(0.5), 0.5).unwrap_err().to_string();
        assert!(e.contains("0.5") && e.contains("0.2"), "{e}");
        map.meta = MapMeta::lattice(0.25);
        assert_eq!(lattice_step(&map), Some((0.25, StepSource::Metadata)));
        map.meta = MapMeta::default();
        map.positions[0].x += 0.01;
        let (l, why) = resolve_step(&map, None, 0.5).unwrap();
        assert_eq!(l, 0.5);
        assert!(why.contains("default"), "{why}");
    }
}
