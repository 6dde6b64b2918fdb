//! Physical magnetic field models: a uniform background (Earth's field) plus
//! magnetic dipoles.
//!
//! Outside its sources a static magnetic field is both divergence-free and
//! curl-free; a sum of a uniform field and point dipoles is exactly that, so
//! the simulated maps obey the physics a real magnetometer sees.

use nalgebra::Vector3;

/// μ0/4π expressed so that a moment in A·m² at a distance in m gives µT
/// (10⁻⁷ T·m/A = 0.1 µT·m³/(A·m²)).
pub const MU0_OVER_4PI_UT: f64 = 0.1;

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
    /// Points closer than 5 cm are treated as 5 cm away, so that a walk that
    /// grazes a source sees a large but finite field.
    pub fn field_at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let r = p - self.position;
        let d = r.norm().max(0.05);
        let u = r / r.norm().max(1e-12);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Central-difference divergence and curl of the field at `p`.
    fn div_curl(f: &DipoleField, p: Vector3<f64>) -> (f64, Vector3<f64>) {
        let h = 1e-4;
        let d = |i: usize| {
            let mut e = Vector3::zeros();
            e[i] = h;
            (f.field_at(&(p + e)) - f.field_at(&(p - e))) / (2.0 * h)
        };
        let (dx, dy, dz) = (d(0), d(1), d(2));
        (
            dx.x + dy.y + dz.z,
            Vector3::new(dy.z - dz.y, dz.x - dx.z, dx.y - dy.x),
        )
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
            let (div, curl) = div_curl(&f, p);
            let scale = f.field_at(&p).norm();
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
}
