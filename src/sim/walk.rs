//! Walks: from a route (a polyline of ground points through walkable space)
//! to a smooth, timed trajectory of a head- or hand-held sensor.
//!
//! 1. Dead-end U-turns are replaced by a small loop, so that the walker
//!    turns around instead of reversing on the spot.
//! 2. Corners are rounded with quadratic Bézier arcs (radius up to ≈ 1 m, as
//!    pedestrians cut corridor corners).
//! 3. The path is offset sideways by a smooth random amount (people do not
//!    walk on the centre line) and, for surveys, a weave across the
//!    corridor. Offsets are limited so that the sensor keeps a clearance to
//!    walls and obstacles and never loops on the inside of a corner.
//! 4. A speed profile: a nominal speed of about 1.2–1.5 m/s (Bohannon 1997:
//!    1.3–1.5 m/s for adults), slower in turns (lateral acceleration ≤ 1
//!    m/s²) and on stairs (0.55 m/s in plan), occasional stops of a few
//!    seconds, accelerations ≤ 0.8 m/s².
//! 5. Head motion: the sensor bobs with the steps (2–3 cm vertical at the
//!    step frequency, 1 cm sideways at half of it), and the head turns,
//!    nods and tilts relative to the walking direction (smooth processes of
//!    ~10°, 5° and 3°, plus glances aside of 20–60° every ~15 s); walkers
//!    look down on stairs.

use super::building::Building;
use super::random::{Bumps, SmoothProcess, uniform};
use crate::error::{Error, Result};
use crate::trajectory::StampedPose;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// Path resolution (m of plan length between path samples).
const DS: f64 = 0.05;
/// Largest lateral acceleration in turns (m/s²).
const LATERAL_ACCEL: f64 = 1.0;
/// Largest forward acceleration or deceleration (m/s²).
const ACCEL: f64 = 0.8;
/// Plan speed on stairs (m/s).
const STAIR_SPEED: f64 = 0.55;
/// Step length (m): the gait phase advances 2π per step of path.
const STEP_LENGTH: f64 = 0.7;

/// How someone walks (the survey operator and the query walker differ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct WalkStyle {
    /// Range of the nominal walking speed (m/s); one value is drawn per walk.
    pub speed: (f64, f64),
    /// Range of the sensor height above the ground (m); one value per walk.
    pub sensor_height: (f64, f64),
    /// Amplitude (m) of a slow sweep of the sensor height (a surveyor moving
    /// the sensor up and down to sample the vertical gradient).
    pub height_sweep: f64,
    /// Standard deviation (m) of the smooth random lateral offset.
    pub lateral_sigma: f64,
    /// Amplitude (m) of a sinusoidal weave across the walkway (surveys).
    pub weave: f64,
    /// Wavelength (m) of the weave.
    pub weave_period: f64,
    /// Mean path length (m) between stops (0: never stops).
    pub stop_every: f64,
    /// Range of stop durations (s).
    pub stop_duration: (f64, f64),
    /// Standard deviations (rad) of head yaw, pitch and roll relative to the
    /// walking direction.
    pub head_sigma: (f64, f64, f64),
    /// Mean interval (s) between glances aside (0: none).
    pub glance_every: f64,
    /// Range of glance amplitudes (rad).
    pub glance: (f64, f64),
    /// Clearance (m) the sensor keeps to walls and obstacles when offset.
    pub clearance: f64,
}

impl WalkStyle {
    /// Someone walking through the building with a helmet-mounted sensor.
    pub(crate) fn query() -> Self {
        Self {
            speed: (1.2, 1.5),
            sensor_height: (1.55, 1.75),
            height_sweep: 0.0,
            lateral_sigma: 0.25,
            weave: 0.0,
            weave_period: 1.0,
            stop_every: 90.0,
            stop_duration: (2.0, 6.0),
            head_sigma: (10f64.to_radians(), 5f64.to_radians(), 3f64.to_radians()),
            glance_every: 15.0,
            glance: (20f64.to_radians(), 60f64.to_radians()),
            clearance: 0.35,
        }
    }

    /// A surveyor mapping the building: steadier, weaving across corridors
    /// and sweeping the sensor height so that a map builder sees the field's
    /// variation over the walkway's width and the map's height band.
    pub(crate) fn survey() -> Self {
        Self {
            speed: (1.0, 1.2),
            sensor_height: (1.55, 1.65),
            height_sweep: 0.3,
            lateral_sigma: 0.1,
            weave: 0.55,
            weave_period: 9.0,
            stop_every: 0.0,
            stop_duration: (0.0, 0.0),
            head_sigma: (5f64.to_radians(), 3f64.to_radians(), 2f64.to_radians()),
            glance_every: 0.0,
            glance: (0.0, 0.0),
            clearance: 0.35,
        }
    }
}

/// One sample of a timed path.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PathSample {
    /// Time (s).
    t: f64,
    /// Plan path length (m).
    s: f64,
    /// Ground point under the walker (m).
    ground: Vector3<f64>,
    /// Walking direction (rad, unwrapped).
    heading: f64,
    /// Speed (m/s).
    speed: f64,
    /// Ground slope |dz/ds| (stairs).
    slope: f64,
}

/// A timed walk: where the sensor is and how it is oriented at any time.
#[derive(Debug, Clone)]
pub struct Walk {
    samples: Vec<PathSample>,
    sensor_height: f64,
    height_sweep: SmoothProcess,
    head_yaw: SmoothProcess,
    head_pitch: SmoothProcess,
    head_roll: SmoothProcess,
    glances: Bumps,
}

impl Walk {
    /// Duration (s).
    pub fn duration(&self) -> f64 {
        self.samples.last().map_or(0.0, |s| s.t)
    }

    /// Plan path length (m).
    pub fn length(&self) -> f64 {
        self.samples.last().map_or(0.0, |s| s.s)
    }

    /// The sensor pose in `w` at time `t` (clamped to the walk's span).
    pub fn pose_at(&self, t: f64) -> StampedPose {
        let n = self.samples.len();
        let t = t.clamp(0.0, self.duration());
        let hi = self
            .samples
            .partition_point(|s| s.t <= t)
            .clamp(1, n.max(2) - 1);
        let (a, b) = (&self.samples[hi - 1], &self.samples[hi.min(n - 1)]);
        let u = if b.t > a.t {
            ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let lerp = |x: f64, y: f64| x + (y - x) * u;
        let ground = a.ground.lerp(&b.ground, u);
        let heading = lerp(a.heading, b.heading);
        let speed = lerp(a.speed, b.speed);
        let s = lerp(a.s, b.s);
        let slope = lerp(a.slope, b.slope);
        // Gait: vertical bob at the step frequency, sideways sway at half of
        // it, both vanishing when standing.
        let phase = 2.0 * PI * s / STEP_LENGTH;
        let gait = (speed / 1.35).min(1.2);
        let bob = 0.025 * gait * phase.cos();
        let sway = 0.012 * gait * (0.5 * phase).sin();
        let left = Vector3::new(-heading.sin(), heading.cos(), 0.0);
        let height = self.sensor_height + self.height_sweep.at(s);
        let position = ground + left * sway + Vector3::new(0.0, 0.0, height + bob);
        // Walkers look down at the steps (positive pitch is nose down).
        let stair_pitch = 15f64.to_radians() * (slope / 0.5).min(1.0);
        let yaw = heading + self.head_yaw.at(t) + self.glances.at(t);
        let pitch = self.head_pitch.at(t) + stair_pitch + 0.01 * gait * phase.sin();
        let roll = self.head_roll.at(t) + 0.01 * gait * (0.5 * phase).sin();
        StampedPose {
            t,
            position,
            rotation: UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        }
    }

    /// Poses at `rate` Hz over the whole walk: `t = k / rate`.
    pub fn sample(&self, rate: f64) -> Vec<StampedPose> {
        let n = (self.duration() * rate + 1e-9).floor() as usize + 1;
        (0..n).map(|k| self.pose_at(k as f64 / rate)).collect()
    }
}

/// Turns a route into a timed walk, at most `max_duration` seconds long.
/// Fails when the route leaves walkable space (a scene bug, not user input).
pub(crate) fn plan(
    building: &Building,
    route: &[Vector3<f64>],
    style: &WalkStyle,
    rng: &mut ChaCha8Rng,
    max_duration: Option<f64>,
) -> Result<Walk> {
    let mut pts: Vec<Vector3<f64>> = Vec::with_capacity(route.len());
    for p in route {
        if pts
            .last()
            .is_none_or(|q: &Vector3<f64>| (p - q).norm() > 1e-6)
        {
            pts.push(*p);
        }
    }
    if pts.len() < 2 {
        return Err(Error::Internal(
            "a walk needs a route of at least two points".into(),
        ));
    }
    let pts = round_corners(&loop_u_turns(&pts));
    let centre = resample(&pts);
    let height = uniform(rng, style.sensor_height.0, style.sensor_height.1);
    let ground = |p: Vector3<f64>| -> Vector3<f64> {
        let z = building.ground_near(p.x, p.y, p.z).unwrap_or(p.z);
        Vector3::new(p.x, p.y, z)
    };
    let centre: Vec<Vector3<f64>> = centre.into_iter().map(ground).collect();
    for p in &centre {
        let sensor = p + Vector3::new(0.0, 0.0, height);
        if !building.is_free(&sensor, 0.25) {
            return Err(Error::Internal(format!(
                "scene bug: the route leaves walkable space at ({:.2}, {:.2}, {:.2})",
                p.x, p.y, p.z
            )));
        }
    }
    let path = offset_path(building, &centre, style, height, rng);
    let speed_process = SmoothProcess::new(rng, 0.05, 1.0 / 60.0, 1.0 / 10.0, 5);
    let base_speed = uniform(rng, style.speed.0, style.speed.1);
    let samples = time_path(&path, base_speed, &speed_process, style, rng, max_duration);
    let horizon = samples.last().map_or(0.0, |s| s.t) + 1.0;
    let (sy, sp, sr) = style.head_sigma;
    Ok(Walk {
        samples,
        sensor_height: height,
        height_sweep: SmoothProcess::new(
            rng,
            style.height_sweep / 2f64.sqrt(),
            1.0 / 25.0,
            1.0 / 12.0,
            3,
        ),
        head_yaw: SmoothProcess::new(rng, sy, 0.03, 0.4, 8),
        head_pitch: SmoothProcess::new(rng, sp, 0.05, 0.6, 8),
        head_roll: SmoothProcess::new(rng, sr, 0.05, 0.6, 8),
        glances: Bumps::new(rng, horizon, style.glance_every, (1.5, 3.5), style.glance),
    })
}

/// Unit plan direction from `a` to `b`.
fn dir(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector2<f64> {
    let d = Vector2::new(b.x - a.x, b.y - a.y);
    let n = d.norm();
    if n > 1e-12 { d / n } else { Vector2::x() }
}

/// Replaces each sharp reversal (> 150°) at a vertex `P` reached along `u`
/// by a loop `P − 0.5u + 0.4n, P, P − 0.5u − 0.4n`: the walker turns
/// around through a tight loop instead of reversing in place.
fn loop_u_turns(pts: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let mut out = vec![pts[0]];
    for k in 1..pts.len() - 1 {
        let (u, v) = (dir(&pts[k - 1], &pts[k]), dir(&pts[k], &pts[k + 1]));
        if u.dot(&v) < (150f64).to_radians().cos() {
            let n = Vector3::new(-u.y, u.x, 0.0);
            let u3 = Vector3::new(u.x, u.y, 0.0);
            out.push(pts[k] - u3 * 0.5 + n * 0.4);
            out.push(pts[k]);
            out.push(pts[k] - u3 * 0.5 - n * 0.4);
        } else {
            out.push(pts[k]);
        }
    }
    out.push(pts[pts.len() - 1]);
    out
}

/// Rounds every corner with a quadratic Bézier arc from `P − d·u` to
/// `P + d·v` (control point `P`), `d ≤ 1.5 m` and at most 45 % of each
/// adjacent leg so that neighbouring arcs never overlap; returns a dense
/// polyline (≤ 2 cm between points on arcs).
fn round_corners(pts: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let mut out = vec![pts[0]];
    for k in 1..pts.len() - 1 {
        let (a, p, b) = (pts[k - 1], pts[k], pts[k + 1]);
        let (u, v) = (dir(&a, &p), dir(&p, &b));
        if u.dot(&v) > 0.9998 {
            out.push(p);
            continue;
        }
        let plan = |x: Vector3<f64>, y: Vector3<f64>| (x.xy() - y.xy()).norm();
        let d = 1.5f64.min(0.45 * plan(p, a)).min(0.45 * plan(b, p));
        let q0 = p + (a - p) * (d / plan(p, a));
        let q1 = p + (b - p) * (d / plan(b, p));
        let n = ((2.0 * d) / 0.02).ceil().max(2.0) as usize;
        for i in 0..=n {
            let t = i as f64 / n as f64;
            out.push(q0 * ((1.0 - t) * (1.0 - t)) + p * (2.0 * t * (1.0 - t)) + q1 * (t * t));
        }
    }
    out.push(pts[pts.len() - 1]);
    out
}

/// Resamples a polyline every [`DS`] metres of plan length.
fn resample(pts: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let mut cum = vec![0.0];
    for w in pts.windows(2) {
        let last = *cum.last().unwrap_or(&0.0);
        cum.push(last + (w[1].xy() - w[0].xy()).norm());
    }
    let total = *cum.last().unwrap_or(&0.0);
    let n = (total / DS).floor() as usize;
    let mut out = Vec::with_capacity(n + 2);
    let mut seg = 0;
    for i in 0..=n {
        let s = i as f64 * DS;
        while seg + 2 < cum.len() && cum[seg + 1] < s {
            seg += 1;
        }
        let len = cum[seg + 1] - cum[seg];
        let u = if len > 0.0 {
            ((s - cum[seg]) / len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(pts[seg].lerp(&pts[seg + 1], u));
    }
    if total - n as f64 * DS > 1e-6 {
        out.push(pts[pts.len() - 1]);
    }
    out
}

/// Plan headings (unwrapped) and signed curvatures of a resampled path.
fn headings(path: &[Vector3<f64>]) -> (Vec<f64>, Vec<f64>) {
    let n = path.len();
    let span = 3;
    let mut heading = Vec::with_capacity(n);
    for i in 0..n {
        let (a, b) = (i.saturating_sub(span), (i + span).min(n - 1));
        let d = path[b].xy() - path[a].xy();
        let h = d.y.atan2(d.x);
        let h = match heading.last() {
            Some(&prev) => prev + crate::transform::wrap_angle(h - prev),
            None => h,
        };
        heading.push(h);
    }
    let curvature = (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(span), (i + span).min(n - 1));
            let ds: f64 = (a..b)
                .map(|k| (path[k + 1].xy() - path[k].xy()).norm())
                .sum();
            if ds > 1e-9 {
                (heading[b] - heading[a]) / ds
            } else {
                0.0
            }
        })
        .collect();
    (heading, curvature)
}

/// Offsets the centre path sideways (smooth random offset plus weave),
/// within the room left by walls, obstacles and the corner radius.
fn offset_path(
    building: &Building,
    centre: &[Vector3<f64>],
    style: &WalkStyle,
    height: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<Vector3<f64>> {
    let n = centre.len();
    let (heading, curvature) = headings(centre);
    let normal = |i: usize| Vector3::new(-heading[i].sin(), heading[i].cos(), 0.0);
    let lateral = SmoothProcess::new(rng, style.lateral_sigma, 1.0 / 40.0, 1.0 / 6.0, 6);
    let weave_phase = uniform(rng, 0.0, 2.0 * PI);
    let desired: Vec<f64> = (0..n)
        .map(|i| {
            let s = i as f64 * DS;
            lateral.at(s) + style.weave * (2.0 * PI * s / style.weave_period + weave_phase).sin()
        })
        .collect();
    let max_offset = desired.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    // Room on each side: walk outwards in 5 cm steps while free.
    let room = |i: usize, side: f64| -> f64 {
        let mut ok = 0.0;
        let mut d = 0.05;
        while d <= max_offset + 0.05 {
            let q = centre[i] + normal(i) * (side * d) + Vector3::new(0.0, 0.0, height);
            if !building.is_free(&q, style.clearance) {
                break;
            }
            ok = d;
            d += 0.05;
        }
        ok
    };
    let mut left = Vec::with_capacity(n);
    let mut right = Vec::with_capacity(n);
    for (i, &k) in curvature.iter().enumerate() {
        let (mut l, mut r) = if max_offset > 0.0 {
            (room(i, 1.0), room(i, -1.0))
        } else {
            (0.0, 0.0)
        };
        // Stay outside the centre of curvature on the inner side of a turn.
        if k > 1e-6 {
            l = l.min(0.8 / k);
        } else if k < -1e-6 {
            r = r.min(0.8 / -k);
        }
        left.push(l);
        right.push(r);
    }
    // Smooth: limits are min-filtered over ±1 m, offsets clamped and then
    // averaged over ±0.5 m; each average stays within the centre's limits
    // because every averaged offset obeys a limit no larger than it.
    let min_filter = |v: &[f64], w: usize| -> Vec<f64> {
        (0..n)
            .map(|i| {
                v[i.saturating_sub(w)..(i + w + 1).min(n)]
                    .iter()
                    .fold(f64::INFINITY, |a, &b| a.min(b))
            })
            .collect()
    };
    let (wl, wa) = ((1.0 / DS) as usize, (0.5 / DS) as usize);
    let (left, right) = (min_filter(&left, wl), min_filter(&right, wl));
    let clamped: Vec<f64> = (0..n)
        .map(|i| desired[i].clamp(-right[i], left[i]))
        .collect();
    (0..n)
        .map(|i| {
            let w = &clamped[i.saturating_sub(wa)..(i + wa + 1).min(n)];
            let o = w.iter().sum::<f64>() / w.len() as f64;
            let q = centre[i] + normal(i) * o;
            let z = building
                .ground_near(q.x, q.y, centre[i].z)
                .unwrap_or(centre[i].z);
            Vector3::new(q.x, q.y, z)
        })
        .collect()
}

/// Speeds, stops and times along the path.
fn time_path(
    path: &[Vector3<f64>],
    base_speed: f64,
    speed_process: &SmoothProcess,
    style: &WalkStyle,
    rng: &mut ChaCha8Rng,
    max_duration: Option<f64>,
) -> Vec<PathSample> {
    let n = path.len();
    let (heading, curvature) = headings(path);
    let mut s = vec![0.0; n];
    for i in 1..n {
        s[i] = s[i - 1] + (path[i].xy() - path[i - 1].xy()).norm();
    }
    let slope: Vec<f64> = (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(4), (i + 4).min(n - 1));
            if s[b] > s[a] {
                ((path[b].z - path[a].z) / (s[b] - s[a])).abs()
            } else {
                0.0
            }
        })
        .collect();
    let mut v: Vec<f64> = (0..n)
        .map(|i| {
            let nominal = base_speed * (1.0 + speed_process.at(s[i]));
            let turn = (LATERAL_ACCEL / curvature[i].abs().max(1e-6)).sqrt();
            let stairs = if slope[i] > 0.2 {
                STAIR_SPEED
            } else {
                f64::INFINITY
            };
            nominal.min(turn).min(stairs).max(0.2)
        })
        .collect();
    // Stops at Poisson positions along the path, never on stairs.
    let mut dwell = vec![0.0; n];
    if style.stop_every > 0.0 {
        let mut next = -style.stop_every * (1.0 - uniform(rng, 0.0, 1.0)).ln();
        for i in 1..n - 1 {
            if s[i] >= next {
                if slope[i] < 0.05 {
                    dwell[i] = uniform(rng, style.stop_duration.0, style.stop_duration.1);
                    v[i] = 0.0;
                }
                next = s[i] - style.stop_every * (1.0 - uniform(rng, 0.0, 1.0)).ln();
            }
        }
    }
    v[0] = 0.0;
    v[n - 1] = 0.0;
    for i in 1..n {
        let ds = s[i] - s[i - 1];
        v[i] = v[i].min((v[i - 1] * v[i - 1] + 2.0 * ACCEL * ds).sqrt());
    }
    for i in (0..n - 1).rev() {
        let ds = s[i + 1] - s[i];
        v[i] = v[i].min((v[i + 1] * v[i + 1] + 2.0 * ACCEL * ds).sqrt());
    }
    let mut out = Vec::with_capacity(n + 16);
    let mut t = 0.0;
    for i in 0..n {
        if i > 0 {
            let ds = s[i] - s[i - 1];
            let vm = 0.5 * (v[i] + v[i - 1]);
            t += if vm > 1e-9 { ds / vm } else { 0.0 };
        }
        let sample = PathSample {
            t,
            s: s[i],
            ground: path[i],
            heading: heading[i],
            speed: v[i],
            slope: slope[i],
        };
        if out.last().is_some_and(|p: &PathSample| p.t >= t) {
            continue;
        }
        out.push(sample);
        if dwell[i] > 0.0 {
            t += dwell[i];
            out.push(PathSample { t, ..sample });
        }
        if max_duration.is_some_and(|m| t >= m) {
            break;
        }
    }
    if let Some(m) = max_duration {
        // Cut exactly at the requested duration.
        while out.len() > 2 && out[out.len() - 2].t >= m {
            out.pop();
        }
        let k = out.len();
        if k >= 2 && out[k - 1].t > m {
            let (a, b) = (out[k - 2], out[k - 1]);
            let u = (m - a.t) / (b.t - a.t);
            out[k - 1] = PathSample {
                t: m,
                s: a.s + (b.s - a.s) * u,
                ground: a.ground.lerp(&b.ground, u),
                heading: a.heading + (b.heading - a.heading) * u,
                speed: a.speed + (b.speed - a.speed) * u,
                slope: a.slope + (b.slope - a.slope) * u,
            };
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::building::{Area, AreaKind, Ground, Rect};
    use crate::sim::random::{Stream, rng};

    fn l_corridor() -> Building {
        Building {
            floors: vec![0.0],
            storey_height: 3.0,
            areas: vec![
                Area {
                    kind: AreaKind::Corridor,
                    rect: Rect::new(-1.1, -1.1, 20.0, 1.1),
                    ground: Ground::Flat(0.0),
                    floor: 0,
                    zone: 0,
                },
                Area {
                    kind: AreaKind::Corridor,
                    rect: Rect::new(17.8, -1.1, 20.0, 15.0),
                    ground: Ground::Flat(0.0),
                    floor: 0,
                    zone: 0,
                },
            ],
            obstacles: vec![],
        }
    }

    #[test]
    fn walks_are_smooth_free_and_at_walking_speed() {
        let b = l_corridor();
        let route = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(18.9, 0.0, 0.0),
            Vector3::new(18.9, 13.5, 0.0),
            Vector3::new(18.9, 0.0, 0.0),
            Vector3::new(0.5, 0.0, 0.0),
        ];
        for (style, seed) in [(WalkStyle::query(), 1), (WalkStyle::survey(), 2)] {
            let mut r = rng(seed, Stream::QueryWalk);
            let w = plan(&b, &route, &style, &mut r, None).unwrap();
            let poses = w.sample(50.0);
            let mut max_step: f64 = 0.0;
            for p in &poses {
                assert!(b.is_free(&p.position, 0.2), "{:?}", p.position);
            }
            for pair in poses.windows(2) {
                max_step = max_step.max((pair[1].position - pair[0].position).norm());
            }
            // Never faster than ~1.8 m/s between samples (no jumps).
            assert!(max_step < 1.8 / 50.0 + 0.01, "step {max_step}");
            let mean_speed = w.length() / w.duration();
            assert!((0.7..1.5).contains(&mean_speed), "mean speed {mean_speed}");
        }
    }

    #[test]
    fn duration_cut_is_exact() {
        let b = l_corridor();
        let route = [Vector3::new(0.0, 0.0, 0.0), Vector3::new(18.9, 0.0, 0.0)];
        let mut r = rng(4, Stream::QueryWalk);
        let w = plan(&b, &route, &WalkStyle::query(), &mut r, Some(7.5)).unwrap();
        assert_eq!(w.duration(), 7.5);
        assert_eq!(w.sample(10.0).len(), 76);
    }
}
