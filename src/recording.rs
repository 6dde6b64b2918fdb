//! From a recording (odometry + magnetometer) to input trajectories
//! ("windows"), as in the paper's section IV-B "Input trajectories
//! preprocessing" and the contract's "Windows".
//!
//! 1. Each magnetometer sample inside the odometry's time span gets the
//!    odometry pose interpolated at its timestamp (linear in position, slerp
//!    in rotation); its field is rotated from the body frame into the gravity
//!    frame `a`. Samples outside the span are dropped.
//! 2. The travelled path length `s` of the odometry is accumulated sample to
//!    sample.
//! 3. Smoothing and spatial down-sampling at λ, in one step: the path is cut
//!    into bins `[jλ, (j+1)λ)` of path length, and each non-empty bin gives one
//!    measurement, the mean position and mean field of its samples (a box
//!    filter of width λ along the path, evaluated every λ). Spatial rather
//!    than temporal sampling keeps a standing carrier from piling up votes.
//! 4. Window k covers the samples whose path length lies in
//!    `[k·stride, k·stride + length]`; its measurements are the bins that lie
//!    entirely inside that interval. Only full-length windows are made.
//! 5. The window's origin is moved to the barycentre of its measurements, to
//!    reduce the lever-arm effect of yaw errors on the votes.

use crate::error::{Error, Result};
use crate::trajectory::Trajectory;
use nalgebra::{UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// How a recording is cut into windows: window k covers the path lengths
/// `[k·stride, k·stride + length]` (the contract's "Windows").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowSpec {
    /// Window length along the travelled path (m). Contract default: 12.
    pub length: f64,
    /// Distance along the path between window starts (m). Contract default: 1.
    pub stride: f64,
}

impl Default for WindowSpec {
    fn default() -> Self {
        Self {
            length: 12.0,
            stride: 1.0,
        }
    }
}

/// One magnetometer sample in the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagSample {
    /// Timestamp (s), same clock as the odometry.
    pub t: f64,
    /// Calibrated field in the body frame (µT).
    pub field: Vector3<f64>,
}

/// A magnetometer sample placed in the odometry's gravity frame `a`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacedSample {
    /// Timestamp (s).
    pub t: f64,
    /// Sensor position in `a` (m).
    pub position: Vector3<f64>,
    /// Field in `a` (µT).
    pub field: Vector3<f64>,
    /// Travelled path length of the odometry up to this sample (m).
    pub path: f64,
}

/// One down-sampled measurement: the mean of the samples of one λ bin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Mean position (m).
    pub position: Vector3<f64>,
    /// Mean field (µT).
    pub field: Vector3<f64>,
}

/// An input trajectory: the measurements of one window, re-centred.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// Window index k, from 0.
    pub index: usize,
    /// Timestamp of the window's first magnetometer sample.
    pub t_start: f64,
    /// Timestamp of the window's last magnetometer sample.
    pub t_end: f64,
    /// The barycentre of the measurements in the original frame `a`: the
    /// origin of the re-centred frame the measurements are expressed in.
    pub origin: Vector3<f64>,
    /// Measurements with positions relative to `origin`, in path order.
    pub measurements: Vec<Measurement>,
}

impl Window {
    /// Window `index` over `[t_start, t_end]` holding the measurements
    /// `absolute` (positions in the original frame), re-centred on their
    /// barycentre (the origin is 0 when there are none).
    pub fn centred(index: usize, t_start: f64, t_end: f64, absolute: Vec<Measurement>) -> Window {
        let origin = if absolute.is_empty() {
            Vector3::zeros()
        } else {
            absolute.iter().map(|m| m.position).sum::<Vector3<f64>>() / absolute.len() as f64
        };
        Window {
            index,
            t_start,
            t_end,
            origin,
            measurements: absolute
                .into_iter()
                .map(|m| Measurement {
                    position: m.position - origin,
                    field: m.field,
                })
                .collect(),
        }
    }
}

/// The most windows one recording is cut into: beyond it the stride is
/// far too small for the path (`--stride 1e-9`), and the results alone
/// would not fit in memory.
pub const MAX_WINDOWS: usize = 10_000_000;

/// A recording placed in its odometry frame `a`, ready to be cut into windows.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The samples inside the odometry span, in time order.
    pub samples: Vec<PlacedSample>,
    /// Measurements of the non-empty λ bins, as (bin index, measurement)
    /// in increasing bin order: sparse, so that memory follows the number
    /// of samples, not the path length over λ (a pose far away would
    /// otherwise ask for billions of empty bins).
    bins: Vec<(u64, Measurement)>,
    lambda: f64,
    /// Where the magnetometer data came from, for error messages.
    source: PathBuf,
    /// Where the odometry came from, when known, for error messages.
    odometry_source: Option<PathBuf>,
    /// The odometry's own path length over its whole span (m).
    odometry_path: f64,
}

impl Recording {
    /// Places the magnetometer samples in `a` using the odometry, and
    /// down-samples them at `lambda`.
    ///
    /// `body_from_mag` rotates magnetometer-frame vectors into the body frame
    /// of the odometry poses (identity when the magnetometer is the body).
    /// `source` names the magnetometer file in errors.
    pub fn new(
        odometry: &Trajectory,
        mag: &[MagSample],
        body_from_mag: &UnitQuaternion<f64>,
        lambda: f64,
        source: &Path,
    ) -> Result<Recording> {
        Self::build(odometry, mag, body_from_mag, lambda, source, None)
    }

    /// Like [`Recording::new`], with the odometry's file too, so that an
    /// error caused by the odometry (too short, no time overlap) names it.
    pub fn from_files(
        odometry: &Trajectory,
        odometry_source: &Path,
        mag: &[MagSample],
        mag_source: &Path,
        body_from_mag: &UnitQuaternion<f64>,
        lambda: f64,
    ) -> Result<Recording> {
        Self::build(
            odometry,
            mag,
            body_from_mag,
            lambda,
            mag_source,
            Some(odometry_source),
        )
    }

    fn build(
        odometry: &Trajectory,
        mag: &[MagSample],
        body_from_mag: &UnitQuaternion<f64>,
        lambda: f64,
        source: &Path,
        odometry_source: Option<&Path>,
    ) -> Result<Recording> {
        let mut samples = Vec::with_capacity(mag.len());
        let mut path = 0.0;
        for m in mag {
            let Some(pose) = odometry.interpolate(m.t) else {
                continue;
            };
            if let Some(prev) = samples.last() {
                let prev: &PlacedSample = prev;
                path += (pose.position - prev.position).norm();
            }
            samples.push(PlacedSample {
                t: m.t,
                position: pose.position,
                field: pose.rotation * (body_from_mag * m.field),
                path,
            });
        }
        if samples.is_empty() {
            let (t0, t1) = odometry.span().unwrap_or((f64::NAN, f64::NAN));
            let (m0, m1) = match (mag.first(), mag.last()) {
                (Some(a), Some(b)) => (a.t, b.t),
                _ => (f64::NAN, f64::NAN),
            };
            // Both files are named: either may be the wrong one.
            let message = match odometry_source {
                Some(odo) => format!(
                    "no magnetometer sample (time span [{m0}, {m1}]) lies within the time span \
                     [{t0}, {t1}] of the odometry {}",
                    odo.display()
                ),
                None => format!(
                    "no magnetometer sample (time span [{m0}, {m1}]) lies within the \
                     odometry's time span [{t0}, {t1}]"
                ),
            };
            // The file with a single instant of data is the one at fault
            // when there is one; else the magnetometer's.
            let at_fault = match odometry_source {
                Some(odo) if t0 == t1 && m0 != m1 => odo,
                _ => source,
            };
            return Err(Error::input(at_fault, message));
        }
        let odometry_path = odometry
            .poses
            .windows(2)
            .map(|w| (w[1].position - w[0].position).norm())
            .sum();
        let bins = down_sample(&samples, lambda);
        Ok(Recording {
            samples,
            bins,
            lambda,
            source: source.to_path_buf(),
            odometry_source: odometry_source.map(Path::to_path_buf),
            odometry_path,
        })
    }

    /// The down-sampling step λ the measurements were binned with (m).
    pub fn lambda(&self) -> f64 {
        self.lambda
    }

    /// Total travelled path length (m).
    pub fn path_length(&self) -> f64 {
        self.samples.last().map_or(0.0, |s| s.path)
    }

    /// Number of full-length windows: k = 0, 1, ... while `k·stride + length`
    /// does not exceed the path length.
    pub fn window_count(&self, spec: &WindowSpec) -> usize {
        let total = self.path_length();
        if total + 1e-9 < spec.length {
            0
        } else {
            // Saturates (a float-to-int cast does) for absurd strides;
            // `require_windows` turns that into an error.
            (((total - spec.length) / spec.stride + 1e-9).floor() as usize).saturating_add(1)
        }
    }

    /// Like [`Recording::window_count`], but a recording too short for a
    /// single window is an error naming the file (the odometry when its
    /// own path is too short, else the magnetometer, whose samples cover
    /// too little of it), and so is one of more than [`MAX_WINDOWS`]
    /// windows.
    pub fn require_windows(&self, spec: &WindowSpec) -> Result<usize> {
        match self.window_count(spec) {
            0 => {
                let (file, whose) = match &self.odometry_source {
                    Some(odo) if self.odometry_path + 1e-9 < spec.length => {
                        (odo, "the odometry's path length")
                    }
                    _ => (
                        &self.source,
                        "the path length under the magnetometer samples",
                    ),
                };
                let path = if file == &self.source {
                    self.path_length()
                } else {
                    self.odometry_path
                };
                // `+ 0.0` prints a zero path as 0.00, not -0.00.
                let path = path.max(0.0) + 0.0;
                Err(Error::input(
                    file,
                    format!(
                        "recording too short: {whose} is {path:.2} m, less than one window ({} m); \
                         use shorter windows",
                        spec.length
                    ),
                ))
            }
            _ => self.bounded_window_count(spec),
        }
    }

    /// Like [`Recording::window_count`], but more than [`MAX_WINDOWS`]
    /// windows (a stride far too small for the path) is an error naming
    /// `--stride`; none is not.
    pub fn bounded_window_count(&self, spec: &WindowSpec) -> Result<usize> {
        match self.window_count(spec) {
            n if n > MAX_WINDOWS => Err(Error::param(
                "stride",
                format!(
                    "{} m cuts the {:.1} m path of {} into {n} windows, more than the limit of \
                     {MAX_WINDOWS}; use a larger stride",
                    spec.stride,
                    self.path_length(),
                    self.source.display()
                ),
            )),
            n => Ok(n),
        }
    }

    /// Window `k` (see the module documentation).
    pub fn window(&self, k: usize, spec: &WindowSpec) -> Window {
        let s0 = k as f64 * spec.stride;
        let s1 = s0 + spec.length;
        // Raw samples in [s0, s1] give the window's time span.
        let first = self.samples.partition_point(|s| s.path < s0);
        let end = self.samples.partition_point(|s| s.path <= s1);
        let (t_start, t_end) = if first < end {
            (self.samples[first].t, self.samples[end - 1].t)
        } else {
            (f64::NAN, f64::NAN)
        };
        // Bins [jλ, (j+1)λ) entirely inside [s0, s1].
        let tol = 1e-9;
        let j0 = ((s0 / self.lambda) - tol).ceil().max(0.0) as u64;
        let j1 = ((s1 / self.lambda) + tol).floor().max(0.0) as u64;
        let first_bin = self.bins.partition_point(|(j, _)| *j < j0);
        let end_bin = self.bins.partition_point(|(j, _)| *j < j1);
        let absolute: Vec<Measurement> = self.bins[first_bin..end_bin.max(first_bin)]
            .iter()
            .map(|(_, m)| *m)
            .collect();
        Window::centred(k, t_start, t_end, absolute)
    }

    /// All windows, in order.
    pub fn windows(&self, spec: &WindowSpec) -> Vec<Window> {
        (0..self.window_count(spec))
            .map(|k| self.window(k, spec))
            .collect()
    }
}

/// Mean position and field of the samples in each non-empty path-length
/// bin of width λ, in bin order (the samples' path lengths never decrease).
fn down_sample(samples: &[PlacedSample], lambda: f64) -> Vec<(u64, Measurement)> {
    let mut bins: Vec<(u64, Measurement)> = Vec::new();
    let mut current: Option<(u64, Vector3<f64>, Vector3<f64>, usize)> = None;
    let flush = |bins: &mut Vec<(u64, Measurement)>,
                 (j, p, m, n): (u64, Vector3<f64>, Vector3<f64>, usize)| {
        bins.push((
            j,
            Measurement {
                position: p / n as f64,
                field: m / n as f64,
            },
        ));
    };
    for s in samples {
        let j = (s.path / lambda).floor().max(0.0) as u64;
        match &mut current {
            Some((cj, p, m, n)) if *cj == j => {
                *p += s.position;
                *m += s.field;
                *n += 1;
            }
            _ => {
                if let Some(done) = current.take() {
                    flush(&mut bins, done);
                }
                current = Some((j, s.position, s.field, 1));
            }
        }
    }
    if let Some(done) = current {
        flush(&mut bins, done);
    }
    bins
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::StampedPose;

    fn straight_walk(speed: f64, seconds: f64, yaw: f64) -> Trajectory {
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        Trajectory::new(
            (0..=(seconds * 10.0) as usize)
                .map(|i| {
                    let t = i as f64 * 0.1;
                    StampedPose {
                        t,
                        position: q * Vector3::new(speed * t, 0.0, 1.5),
                        rotation: q,
                    }
                })
                .collect(),
        )
    }

    #[test]
    fn field_is_rotated_into_a_and_windows_cut_by_path() {
        let yaw = 0.8;
        let odo = straight_walk(1.0, 20.0, yaw);
        // Body-frame field pointing along body x: in `a` it points at `yaw`.
        let mag: Vec<MagSample> = (0..2000)
            .map(|i| MagSample {
                t: i as f64 * 0.01,
                field: Vector3::new(10.0, 0.0, -40.0),
            })
            .collect();
        let rec =
            Recording::new(&odo, &mag, &UnitQuaternion::identity(), 0.5, Path::new("m")).unwrap();
        let f = rec.samples[100].field;
        assert!((f.y.atan2(f.x) - yaw).abs() < 1e-9);
        let params = WindowSpec::default();
        // 19.99 m of path: windows k = 0..=7 (k + 12 <= 19.99).
        assert_eq!(rec.window_count(&params), 8);
        let w = rec.window(3, &params);
        assert_eq!(w.measurements.len(), 24);
        // Path 3 m is reached at t = 3 s and 15 m at 15 s; a sample exactly on
        // the boundary may fall either side of it by rounding of the path sum.
        assert!((w.t_start - 3.0).abs() < 0.0101 && (w.t_end - 15.0).abs() < 0.0101);
        let centroid: Vector3<f64> = w.measurements.iter().map(|m| m.position).sum();
        assert!(centroid.norm() < 1e-9);
        // The barycentre is 9 m along the walk.
        let expected =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * Vector3::new(9.0, 0.0, 1.5);
        assert!((w.origin - expected).norm() < 0.02);
    }

    #[test]
    fn standing_still_does_not_add_measurements() {
        // 5 s walking, 10 s standing, 10 s walking.
        let poses: Vec<StampedPose> = (0..=250)
            .map(|i| {
                let t = i as f64 * 0.1;
                let x = if t < 5.0 {
                    t
                } else if t < 15.0 {
                    5.0
                } else {
                    t - 10.0
                };
                StampedPose {
                    t,
                    position: Vector3::new(x, 0.0, 0.0),
                    rotation: UnitQuaternion::identity(),
                }
            })
            .collect();
        let mag: Vec<MagSample> = (0..2500)
            .map(|i| MagSample {
                t: i as f64 * 0.01,
                field: Vector3::new(1.0, 0.0, 0.0),
            })
            .collect();
        let rec = Recording::new(
            &Trajectory::new(poses),
            &mag,
            &UnitQuaternion::identity(),
            0.5,
            Path::new("m"),
        )
        .unwrap();
        let params = WindowSpec::default();
        let w = rec.window(0, &params);
        assert_eq!(w.measurements.len(), 24);
    }
}
