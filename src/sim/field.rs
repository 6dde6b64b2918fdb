//! Physical magnetic field models: a uniform background (Earth's field) plus
//! magnetised steel, as point dipoles and as straight bars of uniform dipole
//! density (reinforcing bars, beams, rails).
//!
//! Outside its sources a static magnetic field is both divergence-free and
//! curl-free. Every model here is the gradient of a harmonic scalar
//! potential, so sums of them are too, and the simulated maps obey the
//! physics a real magnetometer sees:
//!
//! - a dipole of moment `m` (A·m²): `B = μ0/4π · (3(m·r̂)r̂ − m)/r³`, decaying
//!   as 1/r³;
//! - a segment from `A` to `B` carrying a moment `m'` per metre (A·m): the
//!   integral of dipoles along it, in closed form `B = μ0/4π · ∇∇L · m'`
//!   with `L(p) = ∫ ds/|p − x(s)| = ln((R₁+R₂+ℓ)/(R₁+R₂−ℓ))` the potential of
//!   a uniformly charged segment (`R₁, R₂` the distances to its ends). `L` is
//!   harmonic off the segment, so its Hessian is symmetric (curl-free) and
//!   traceless (divergence-free). Near a long bar the field decays as 1/r²,
//!   far from it as 1/r³ like a dipole of moment `ℓ·m'`.
//!
//! Points closer than [`NEAR_FIELD_CLAMP`] to a source are evaluated as if
//! they were that far (moved radially away from it), so a walk that grazes a
//! source sees a large but finite field; the field stays exactly physical
//! everywhere else.
//!
//! [`SourceField`] evaluates many points fast: per cell of space, sources
//! near it are summed exactly and the far ones enter as one harmonic
//! first-order expansion, so the field stays exactly curl- and
//! divergence-free inside every cell and within a few thousandths of a µT
//! of the exact sum (stated in each simulation's `scene.json`).

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// μ0/4π expressed so that a moment in A·m² at a distance in m gives µT
/// (10⁻⁷ T·m/A = 0.1 µT·m³/(A·m²)).
pub const MU0_OVER_4PI_UT: f64 = 0.1;

/// Distance (m) below which a source's near field is clamped.
pub const NEAR_FIELD_CLAMP: f64 = 0.05;

/// Default near radius (m) of [`SourceField`]: sources within it are summed
/// exactly, farther ones through the far-field expansion.
pub const DEFAULT_NEAR_RADIUS: f64 = 7.0;

/// A static magnetic field that can be evaluated anywhere (µT): what a
/// simulated magnetometer records ([`crate::sim::sensor`]) and what a
/// simulated map samples.
pub trait Field: Sync {
    /// The field at `p` (µT).
    fn field_at(&self, p: &Vector3<f64>) -> Vector3<f64>;

    /// The field at each of `points`, in input order; fields with a faster
    /// batch evaluation override it, with the same values.
    fn field_at_many(&self, points: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        points.iter().map(|p| self.field_at(p)).collect()
    }
}

impl Field for DipoleField {
    fn field_at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        DipoleField::field_at(self, p)
    }
}

impl Field for SourceField {
    fn field_at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        SourceField::field_at(self, p)
    }

    fn field_at_many(&self, points: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        SourceField::field_at_many(self, points)
    }
}

/// A point magnetic dipole.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dipole {
    /// Position (m).
    pub position: Vector3<f64>,
    /// Magnetic moment (A·m²).
    pub moment: Vector3<f64>,
}

impl Dipole {
    /// The dipole's field at `p` (µT): `μ0/4π · (3(m·r̂)r̂ − m) / |r|³`.
    /// Points closer than [`NEAR_FIELD_CLAMP`] are treated as that far away,
    /// so that a walk that grazes a source sees a large but finite field.
    pub fn field_at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let r = p - self.position;
        let n = r.norm();
        let d = n.max(NEAR_FIELD_CLAMP);
        let u = r / n.max(1e-12);
        (3.0 * self.moment.dot(&u) * u - self.moment) * (MU0_OVER_4PI_UT / (d * d * d))
    }
}

/// A uniform background field plus dipoles.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DipoleField {
    /// The uniform background (µT), e.g. Earth's field.
    pub background: Vector3<f64>,
    /// The sources.
    pub dipoles: Vec<Dipole>,
}

impl DipoleField {
    /// The field at `p` (µT).
    pub fn field_at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.dipoles
            .iter()
            .fold(self.background, |acc, d| acc + d.field_at(p))
    }
}

/// A straight magnetised bar: a segment of uniform dipole density, the model
/// of reinforcing bars in columns and beams, steel studs, rails and door
/// frames. See the module documentation for the closed form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineSegment {
    /// One end (m).
    pub start: Vector3<f64>,
    /// The other end (m).
    pub end: Vector3<f64>,
    /// Magnetic moment per unit length (A·m²/m = A·m): the magnetisation
    /// of the steel times its cross-section.
    pub moment_per_length: Vector3<f64>,
}

impl LineSegment {
    /// The segment's length (m).
    pub fn length(&self) -> f64 {
        (self.end - self.start).norm()
    }

    /// The point of the segment closest to `p`.
    pub fn closest_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let axis = self.end - self.start;
        let l2 = axis.norm_squared();
        if l2 == 0.0 {
            return self.start;
        }
        let u = ((p - self.start).dot(&axis) / l2).clamp(0.0, 1.0);
        self.start + axis * u
    }

    /// The distance from `p` to the segment (m).
    pub fn distance_to(&self, p: &Vector3<f64>) -> f64 {
        (p - self.closest_point(p)).norm()
    }

    /// `p`, or, closer than [`NEAR_FIELD_CLAMP`] to the bar, the point that
    /// far from it in the same direction.
    fn clamped(&self, p: &Vector3<f64>, l: f64) -> Vector3<f64> {
        let c = self.closest_point(p);
        let d = (p - c).norm();
        if d >= NEAR_FIELD_CLAMP {
            return *p;
        }
        let away = if d > 1e-12 {
            (p - c) / d
        } else {
            // On the bar itself: any direction perpendicular to it.
            let axis = (self.end - self.start) / l;
            let helper = if axis.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            axis.cross(&helper).normalize()
        };
        c + away * NEAR_FIELD_CLAMP
    }

    /// The field at `p` (µT): `μ0/4π · ∇∇L(p) · m'` (module documentation).
    /// Points closer than [`NEAR_FIELD_CLAMP`] to the segment are moved
    /// radially out to that distance first.
    pub fn field_at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let l = self.length();
        let m = self.moment_per_length;
        if l == 0.0 {
            return Vector3::zeros();
        }
        // Only points within the clamp radius of the bar can move; a bound
        // through the midpoint skips the test for almost all of them.
        let mid = (self.start + self.end) * 0.5;
        let q = if (p - mid).norm_squared() < (0.5 * l + NEAR_FIELD_CLAMP).powi(2) {
            self.clamped(p, l)
        } else {
            *p
        };
        let (r1, r2) = (q - self.start, q - self.end);
        let (n1, n2) = (r1.norm(), r2.norm());
        let (u1, u2) = (r1 / n1, r2 / n2);
        let s = n1 + n2;
        // S² − ℓ² without cancellation: (S − ℓ)(S + ℓ), S − ℓ > 0 off the bar.
        let s2l2 = (s - l) * (s + l);
        // L = f(S), f(S) = ln((S+ℓ)/(S−ℓ)): f' = −2ℓ/(S²−ℓ²), f'' = 4ℓS/(S²−ℓ²)².
        let f1 = -2.0 * l / s2l2;
        let f2 = 4.0 * l * s / (s2l2 * s2l2);
        let g = u1 + u2;
        // ∇∇L·m = f''(g·m)g + f'[(m − u1(u1·m))/R1 + (m − u2(u2·m))/R2].
        let hm =
            g * (f2 * g.dot(&m)) + ((m - u1 * u1.dot(&m)) / n1 + (m - u2 * u2.dot(&m)) / n2) * f1;
        hm * MU0_OVER_4PI_UT
    }
}

/// A uniform background field plus dipoles and bars, evaluated fast by
/// splitting space into cubic cells of side [`CELL_SIZE`]:
///
/// - sources within `near_radius` (plus the cell's half-diagonal) of a
///   cell's centre are summed exactly at every point of the cell;
/// - all farther sources enter as one first-order expansion about the
///   cell's centre, `B₀ + G·(p − c)`, with `G` their field's gradient made
///   exactly symmetric and traceless, so that this part too is curl- and
///   divergence-free.
///
/// Within a cell the field is thus exactly a static field; between cells it
/// jumps by the expansion's error, and it differs from the exact sum by the
/// same: with far sources at least `near_radius` = [`DEFAULT_NEAR_RADIUS`]
/// away and points at most 1.7 m from the centre, the second-order terms
/// left out are ~(1.7/7)² of a far field of a few tenths of a µT: about
/// 0.02 µT RMS and 0.05 µT at most in the scenes, against 0.14 µT RMS for
/// simply dropping the far sources (the test
/// `far_field_expansion_is_accurate` and every simulation's `scene.json`
/// measure it).
///
/// [`SourceField::field_at`] and [`SourceField::field_at_many`] give
/// bit-identical results.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceField {
    /// The uniform background (µT), e.g. Earth's field.
    pub background: Vector3<f64>,
    /// Point dipoles.
    pub dipoles: Vec<Dipole>,
    /// Magnetised bars.
    pub lines: Vec<LineSegment>,
    /// Sources within this distance (m) of a cell are summed exactly.
    pub near_radius: f64,
}

/// Side of the cells of [`SourceField`] (m): cell `(i, j, k)` is
/// `[2i, 2i + 2) × [2j, 2j + 2) × [2k, 2k + 2)`.
pub const CELL_SIZE: f64 = 2.0;

/// The exact sources of one cell and its far-field expansion.
struct CellSources {
    centre: Vector3<f64>,
    dipoles: Vec<u32>,
    lines: Vec<u32>,
    far: Vector3<f64>,
    gradient: Matrix3<f64>,
}

impl SourceField {
    /// A field with the given sources and near radius.
    pub fn new(
        background: Vector3<f64>,
        dipoles: Vec<Dipole>,
        lines: Vec<LineSegment>,
        near_radius: f64,
    ) -> Self {
        Self {
            background,
            dipoles,
            lines,
            near_radius,
        }
    }

    /// The field at `p` from all sources, summed exactly (µT). Slow: for
    /// checks and oracles.
    pub fn field_at_exact(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let b = self
            .dipoles
            .iter()
            .fold(self.background, |acc, d| acc + d.field_at(p));
        self.lines.iter().fold(b, |acc, l| acc + l.field_at(p))
    }

    /// The cell holding `p` (see [`CELL_SIZE`]).
    pub fn cell_of(p: &Vector3<f64>) -> [i64; 3] {
        [0, 1, 2].map(|i| {
            let c = (p[i] / CELL_SIZE).floor();
            // Non-finite points share one cell; their field is NaN anyway.
            if c.is_finite() { c as i64 } else { i64::MIN }
        })
    }

    /// The field at `p` (µT): its cell's exact near sources plus the far
    /// expansion. Costs a pass over all sources; use
    /// [`SourceField::field_at_many`] for many points.
    pub fn field_at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.evaluate(&self.cell(Self::cell_of(p)), p)
    }

    /// The field at each of `points` (µT), in parallel over cells. The
    /// output is in input order and does not depend on the number of
    /// threads.
    pub fn field_at_many(&self, points: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        let mut order: Vec<usize> = (0..points.len()).collect();
        order.sort_by_key(|&i| Self::cell_of(&points[i]));
        let mut groups: Vec<&[usize]> = Vec::new();
        let mut rest = &order[..];
        while let Some(&first) = rest.first() {
            let k = Self::cell_of(&points[first]);
            let n = rest.partition_point(|&i| Self::cell_of(&points[i]) == k);
            let (group, tail) = rest.split_at(n);
            groups.push(group);
            rest = tail;
        }
        let fields: Vec<Vec<Vector3<f64>>> = groups
            .par_iter()
            .map(|group| {
                let cell = self.cell(Self::cell_of(&points[group[0]]));
                group
                    .iter()
                    .map(|&i| self.evaluate(&cell, &points[i]))
                    .collect()
            })
            .collect();
        let mut out = vec![Vector3::zeros(); points.len()];
        for (group, f) in groups.iter().zip(fields) {
            for (&i, b) in group.iter().zip(f) {
                out[i] = b;
            }
        }
        out
    }

    /// The near sources of cell `key` and the expansion of the others.
    fn cell(&self, key: [i64; 3]) -> CellSources {
        let centre = Vector3::new(
            (key[0] as f64 + 0.5) * CELL_SIZE,
            (key[1] as f64 + 0.5) * CELL_SIZE,
            (key[2] as f64 + 0.5) * CELL_SIZE,
        );
        let reach = self.near_radius + CELL_SIZE * 3f64.sqrt() / 2.0;
        let mut dipoles = Vec::new();
        let mut lines = Vec::new();
        // The far sum at the centre and at ±h along each axis, in one pass.
        let h = 0.25;
        let probes: [Vector3<f64>; 7] = [
            centre,
            centre + Vector3::x() * h,
            centre - Vector3::x() * h,
            centre + Vector3::y() * h,
            centre - Vector3::y() * h,
            centre + Vector3::z() * h,
            centre - Vector3::z() * h,
        ];
        let mut far = [Vector3::zeros(); 7];
        for (i, d) in self.dipoles.iter().enumerate() {
            if (d.position - centre).norm() <= reach {
                dipoles.push(i as u32);
            } else {
                for (f, q) in far.iter_mut().zip(&probes) {
                    *f += d.field_at(q);
                }
            }
        }
        for (i, l) in self.lines.iter().enumerate() {
            if l.distance_to(&centre) <= reach {
                lines.push(i as u32);
            } else {
                for (f, q) in far.iter_mut().zip(&probes) {
                    *f += l.field_at(q);
                }
            }
        }
        // Central differences give the gradient up to O(h²/r²); projecting
        // it onto symmetric traceless matrices makes the expansion exactly
        // curl- and divergence-free.
        let columns = [0, 1, 2].map(|j| (far[1 + 2 * j] - far[2 + 2 * j]) / (2.0 * h));
        let g = Matrix3::from_columns(&columns);
        let sym = (g + g.transpose()) * 0.5;
        let gradient = sym - Matrix3::identity() * (sym.trace() / 3.0);
        CellSources {
            centre,
            dipoles,
            lines,
            far: far[0],
            gradient,
        }
    }

    fn evaluate(&self, cell: &CellSources, p: &Vector3<f64>) -> Vector3<f64> {
        let mut b = self.background + cell.far + cell.gradient * (p - cell.centre);
        for &i in &cell.dipoles {
            b += self.dipoles[i as usize].field_at(p);
        }
        for &i in &cell.lines {
            b += self.lines[i as usize].field_at(p);
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central-difference divergence and curl of `f` at `p`, and the norm
    /// of its Jacobian there (the scale to judge them by).
    fn div_curl(
        f: impl Fn(&Vector3<f64>) -> Vector3<f64>,
        p: Vector3<f64>,
    ) -> (f64, Vector3<f64>, f64) {
        let h = 1e-4;
        let col = |i: usize| {
            let mut e = Vector3::zeros();
            e[i] = h;
            (f(&(p + e)) - f(&(p - e))) / (2.0 * h)
        };
        let j = Matrix3::from_columns(&[col(0), col(1), col(2)]);
        let curl = Vector3::new(
            j[(2, 1)] - j[(1, 2)],
            j[(0, 2)] - j[(2, 0)],
            j[(1, 0)] - j[(0, 1)],
        );
        (j.trace(), curl, j.norm())
    }

    #[test]
    fn dipole_field_is_divergence_and_curl_free() {
        let f = DipoleField {
            background: Vector3::new(20.0, 0.0, -40.0),
            dipoles: vec![
                Dipole {
                    position: Vector3::new(0.0, 0.0, 0.0),
                    moment: Vector3::new(3.0, -1.0, 5.0),
                },
                Dipole {
                    position: Vector3::new(2.0, 1.0, -0.5),
                    moment: Vector3::new(-2.0, 4.0, 1.0),
                },
            ],
        };
        for p in [Vector3::new(1.0, 0.5, 1.2), Vector3::new(-0.7, 2.0, 0.3)] {
            let (div, curl, scale) = div_curl(|q| f.field_at(q), p);
            assert!(div.abs() < 1e-5 * scale, "div {div}");
            assert!(curl.norm() < 1e-5 * scale, "curl {curl}");
        }
    }

    #[test]
    fn on_axis_field_is_two_mu_over_r_cubed() {
        let d = Dipole {
            position: Vector3::zeros(),
            moment: Vector3::new(0.0, 0.0, 10.0),
        };
        let b = d.field_at(&Vector3::new(0.0, 0.0, 2.0));
        assert!((b.z - 0.1 * 2.0 * 10.0 / 8.0).abs() < 1e-12);
    }

    fn bar() -> LineSegment {
        LineSegment {
            start: Vector3::new(0.3, -0.2, 0.0),
            end: Vector3::new(0.5, 0.4, 3.0),
            moment_per_length: Vector3::new(4.0, -7.0, 12.0),
        }
    }

    #[test]
    fn segment_equals_a_dense_chain_of_dipoles() {
        let s = bar();
        let n = 4000;
        let l = s.length();
        let chain: Vec<Dipole> = (0..n)
            .map(|i| Dipole {
                position: s.start + (s.end - s.start) * ((i as f64 + 0.5) / n as f64),
                moment: s.moment_per_length * (l / n as f64),
            })
            .collect();
        let f = DipoleField {
            background: Vector3::zeros(),
            dipoles: chain,
        };
        for p in [
            Vector3::new(1.5, 0.2, 1.0),
            Vector3::new(-0.4, 0.9, 2.7),
            Vector3::new(0.4, 0.1, -0.8),
            Vector3::new(5.0, -3.0, 6.0),
        ] {
            let (a, b) = (s.field_at(&p), f.field_at(&p));
            assert!(
                (a - b).norm() < 1e-5 * b.norm().max(1e-3),
                "{a} vs {b} at {p}"
            );
        }
    }

    #[test]
    fn long_bar_decays_as_inverse_square() {
        // A 200 m bar magnetised across its axis: in its middle it looks like
        // an infinite line dipole, B = μ0/4π · 2m'/r² on the moment's axis.
        let s = LineSegment {
            start: Vector3::new(0.0, 0.0, -100.0),
            end: Vector3::new(0.0, 0.0, 100.0),
            moment_per_length: Vector3::new(5.0, 0.0, 0.0),
        };
        for r in [0.5, 1.0, 2.0] {
            let b = s.field_at(&Vector3::new(r, 0.0, 0.0));
            let expected = MU0_OVER_4PI_UT * 2.0 * 5.0 / (r * r);
            assert!(
                (b.x - expected).abs() < 1e-3 * expected,
                "{} vs {expected}",
                b.x
            );
        }
    }

    #[test]
    fn segment_field_is_divergence_and_curl_free() {
        let s = bar();
        for p in [
            Vector3::new(1.5, 0.2, 1.0),
            Vector3::new(-0.4, 0.9, 2.7),
            Vector3::new(0.45, 0.25, 3.4),
            Vector3::new(0.9, -0.6, 0.1),
        ] {
            let (div, curl, scale) = div_curl(|q| s.field_at(q), p);
            assert!(div.abs() < 1e-5 * scale, "div {div} at {p}");
            assert!(curl.norm() < 1e-5 * scale, "curl {curl} at {p}");
        }
    }

    #[test]
    fn near_field_is_clamped_and_finite() {
        let s = bar();
        let on = s.start + (s.end - s.start) * 0.5;
        let b_on = s.field_at(&on);
        assert!(b_on.iter().all(|v| v.is_finite()));
        let d = Dipole {
            position: Vector3::zeros(),
            moment: Vector3::new(1.0, 2.0, 3.0),
        };
        assert!(d.field_at(&Vector3::zeros()).iter().all(|v| v.is_finite()));
        // Inside the clamp radius the magnitude does not exceed the one at the radius.
        let axis = (s.end - s.start).normalize();
        let perp = axis.cross(&Vector3::x()).normalize();
        let at_clamp = s.field_at(&(on + perp * NEAR_FIELD_CLAMP)).norm();
        assert!(s.field_at(&(on + perp * 0.01)).norm() <= at_clamp * (1.0 + 1e-9));
    }

    /// A slab-like field: 1 600 random dipoles on a 1 m grid, a few bars.
    fn slab_field() -> SourceField {
        let dipoles: Vec<Dipole> = (0..1600)
            .map(|i| {
                let (x, y) = ((i % 40) as f64 + 0.5, (i / 40) as f64 + 0.5);
                Dipole {
                    position: Vector3::new(x, y, -0.05),
                    moment: Vector3::new((1.3 * x).sin(), (0.7 * y + x).cos(), (x * y).sin())
                        * 15.0,
                }
            })
            .collect();
        let lines = (0..8)
            .map(|i| {
                let x = 5.0 * i as f64 + 1.0;
                LineSegment {
                    start: Vector3::new(x, 10.0, 0.0),
                    end: Vector3::new(x, 10.0, 3.5),
                    moment_per_length: Vector3::new(10.0, -5.0, -20.0 + i as f64),
                }
            })
            .collect();
        SourceField::new(
            Vector3::new(19.0, 2.0, -44.0),
            dipoles,
            lines,
            DEFAULT_NEAR_RADIUS,
        )
    }

    fn sample_points(n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|i| {
                let t = i as f64 * 0.37;
                Vector3::new(
                    20.0 + 15.0 * t.sin(),
                    20.0 + 15.0 * (1.3 * t).cos(),
                    1.0 + 0.9 * (0.3 * t).sin(),
                )
            })
            .collect()
    }

    #[test]
    fn batch_and_single_point_evaluation_agree_bitwise() {
        let f = slab_field();
        let points = sample_points(60);
        let many = f.field_at_many(&points);
        for (p, b) in points.iter().zip(&many) {
            assert_eq!(*b, f.field_at(p));
        }
    }

    #[test]
    fn far_field_expansion_is_accurate() {
        let f = slab_field();
        let points = sample_points(300);
        let many = f.field_at_many(&points);
        let mut worst: f64 = 0.0;
        for (p, b) in points.iter().zip(&many) {
            worst = worst.max((b - f.field_at_exact(p)).norm());
        }
        assert!(worst < 0.01, "largest error {worst} µT");
        // Without the far expansion, the error would be an order larger.
        let cut: f64 = points
            .iter()
            .map(|p| {
                let key = SourceField::cell_of(p);
                let cell = f.cell(key);
                let near = f.evaluate(&cell, p) - cell.far - cell.gradient * (p - cell.centre);
                (near - f.field_at_exact(p)).norm()
            })
            .fold(0.0, f64::max);
        assert!(
            cut > 10.0 * worst,
            "truncation alone {cut} µT vs {worst} µT"
        );
    }

    #[test]
    fn evaluated_field_is_static_inside_each_cell() {
        let f = slab_field();
        let mut checked = 0;
        for p in sample_points(200) {
            // Only points whose difference stencil stays in one cell.
            let key = SourceField::cell_of(&p);
            let offsets = [Vector3::x(), Vector3::y(), Vector3::z()].map(|e| e * 1e-3);
            if offsets.iter().any(|e| {
                SourceField::cell_of(&(p + e)) != key || SourceField::cell_of(&(p - e)) != key
            }) {
                continue;
            }
            let (div, curl, scale) = div_curl(|q| f.field_at(q), p);
            assert!(div.abs() < 1e-6 * scale, "div {div} vs {scale} at {p}");
            assert!(curl.norm() < 1e-6 * scale, "curl {curl} vs {scale} at {p}");
            checked += 1;
        }
        assert!(checked > 150);
    }
}
