//! Simulation of buildings, their magnetic fields, and recordings with
//! ground truth: the data MagHT is evaluated on, made to order.
//!
//! [`simulate`] builds a [`scene::Scene`] (geometry and magnetised steel),
//! and from it:
//!
//! - the **map**: the paper's BCO lattice (λ = 0.5 by default, origin at
//!   (0, 0, 0)) over the surveyed walkable volume: nodes inside the
//!   mapped zones' corridors, rooms, halls and stairs, 15 cm or more from
//!   their walls, at heights [`scene::MAP_BAND`] (0.75–2 m) above the
//!   ground (the survey passes within 0.6–0.8 m of the median node, within
//!   1.4 m of 90 % of them and 2.5 m of all); the field there plus map
//!   errors: a registration error (the field of places displaced by a
//!   smooth random 8 cm per axis, as a map built from a survey with
//!   imperfect poses holds; it grows with the field's gradient), a smooth
//!   error (random plane waves of 3–12 m wavelength, σ 0.5 µT per axis,
//!   like the slowly varying error of a Gaussian-process map) and a white
//!   one (σ 0.3 µT per axis);
//! - the **survey** (`mapping/`): a dense walk over the mapped area (every
//!   walkway there and back, twice, weaving ±0.55 m across it, or the
//!   atrium's lawnmower with lanes 1.25 m apart, the sensor height sweeping
//!   1.3–1.9 m) with true poses in
//!   `w` and body-frame magnetometer samples, the input of a map builder;
//! - the **query**: a walk with a head-mounted sensor (see [`walk`]), as
//!   drifting odometry in a random gravity frame `a` (see [`odometry`]),
//!   body-frame magnetometer samples (white noise σ 0.4 µT per axis, a
//!   constant hard-iron residual bias of σ 0.3 µT per axis plus a slow
//!   random walk, a 0.5 % soft-iron residual), and the true poses in `w`;
//! - metadata: the true `T_wa` at the start, the drift drawn, counts,
//!   bounds, floors, source inventory, the measured error of the fast
//!   field evaluation, and the objects the `changed` mode moved.
//!
//! Everything is deterministic in `(scene, seed, options)`: seeded ChaCha
//! streams, ordered containers, and parallel field evaluation whose result
//! does not depend on the number of threads; [`Simulation::write`] writes
//! byte-identical files for identical inputs.
//!
//! ```no_run
//! use maght::sim::{SimOptions, scene::SceneKind, simulate};
//! let sim = simulate(&SimOptions::new(SceneKind::Corridor, 7))?;
//! sim.write(std::path::Path::new("out/corridor-7"))?;
//! # Ok::<(), maght::Error>(())
//! ```

pub mod building;
pub mod field;
pub mod odometry;
mod random;
pub mod room;
pub mod scene;
pub mod sensor;
pub mod walk;

pub use sensor::SensorParams;

use crate::error::{Error, Result};
use crate::io::dataset::{Dataset, write_dataset};
use crate::map::MagneticMap;
use crate::recording::MagSample;
use crate::stats::percentile;
use crate::trajectory::{StampedPose, Trajectory};
use crate::transform::GravityTransform;
use crate::validate::{non_negative, positive, within};
use field::SourceField;
use nalgebra::Vector3;
use odometry::{DriftParams, DriftRealisation};
use rand_chacha::ChaCha8Rng;
use random::{Stream, normal3, rng, uniform};
use scene::{Change, Mode, Scene, SceneKind};
use sensor::Magnetometer;
use serde::Serialize;
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::Path;
use walk::Walk;

/// What to simulate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimOptions {
    /// The building.
    pub scene: SceneKind,
    /// Seed of every random choice.
    pub seed: u64,
    /// What the query meets.
    pub mode: Mode,
    /// Query duration (s); `None`: the scene's default
    /// ([`SceneKind::default_duration`]).
    pub duration: Option<f64>,
    /// Magnetometer rate (Hz).
    pub rate: f64,
    /// Odometry and ground-truth pose rate (Hz): a VIO's camera rate.
    pub odometry_rate: f64,
    /// Map lattice step λ (m).
    pub lambda: f64,
    /// Smooth map error (µT per axis, σ).
    pub map_noise_smooth: f64,
    /// White map error (µT per axis, σ).
    pub map_noise_white: f64,
    /// Registration error of the map (m per axis, σ): the map holds the
    /// field at `p + e(p)` for a smooth random displacement `e` of 5–20 m
    /// wavelength, as a map built from a survey with imperfect poses does.
    pub map_position_error: f64,
    /// Magnetometer noise of both recordings.
    pub sensor: SensorParams,
    /// Odometry drift of the query.
    pub drift: DriftParams,
    /// Whether to simulate the survey walk (the map does not need it).
    pub mapping: bool,
}

impl SimOptions {
    /// The defaults for `scene` and `seed`: normal mode, default duration,
    /// magnetometer at 100 Hz, poses at 30 Hz, the scene's
    /// [`default_lambda`](SceneKind::default_lambda), survey included.
    pub fn new(scene: SceneKind, seed: u64) -> Self {
        Self {
            scene,
            seed,
            mode: Mode::Normal,
            duration: None,
            rate: 100.0,
            odometry_rate: 30.0,
            lambda: scene.default_lambda(),
            map_noise_smooth: 0.5,
            map_noise_white: 0.3,
            map_position_error: 0.08,
            sensor: SensorParams::default(),
            drift: DriftParams::default(),
            mapping: true,
        }
    }

    /// Checks the options' ranges; the error names the option.
    pub fn validate(&self) -> Result<()> {
        // Upper bounds keep a typo from asking for gigabytes.
        if let Some(d) = self.duration {
            positive("duration", d)?;
            within("duration", d, 0.0, 36_000.0)?;
        }
        positive("rate", self.rate)?;
        within("rate", self.rate, 0.0, 1000.0)?;
        positive("odometry_rate", self.odometry_rate)?;
        within("odometry_rate", self.odometry_rate, 0.0, 1000.0)?;
        // Below 0.1 m the map would have millions of nodes.
        within("lambda", self.lambda, 0.1, 5.0)?;
        non_negative("map_noise_smooth", self.map_noise_smooth)?;
        non_negative("map_noise_white", self.map_noise_white)?;
        non_negative("map_position_error", self.map_position_error)?;
        non_negative("sensor.noise", self.sensor.noise)?;
        non_negative("sensor.bias", self.sensor.bias)?;
        non_negative("sensor.bias_drift", self.sensor.bias_drift)?;
        non_negative("sensor.soft_iron", self.sensor.soft_iron)?;
        let d = &self.drift;
        for (name, v) in [
            ("drift.yaw_random_walk_deg", d.yaw_random_walk_deg),
            ("drift.scale_random_walk", d.scale_random_walk),
            ("drift.vertical_random_walk", d.vertical_random_walk),
            ("drift.position_noise", d.position_noise),
            ("drift.attitude_noise_deg", d.attitude_noise_deg),
        ] {
            non_negative(name, v)?;
        }
        if let Some(e) = d.scale_error
            && !(e.is_finite() && e.abs() < 0.5)
        {
            return Err(Error::param(
                "drift.scale_error",
                format!("must be within ±0.5, got {e}"),
            ));
        }
        if let Some(r) = d.yaw_rate_deg_per_min
            && !r.is_finite()
        {
            return Err(Error::param(
                "drift.yaw_rate_deg_per_min",
                format!("must be a finite number, got {r}"),
            ));
        }
        Ok(())
    }
}

/// The survey: true body poses in `w` and body-frame magnetometer samples.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MappingRecording {
    /// Body poses in `w`.
    pub ground_truth: Trajectory,
    /// Body-frame magnetometer samples (µT).
    pub mag: Vec<MagSample>,
}

/// The query recording and its truth.
#[derive(Debug, Clone, PartialEq)]
pub struct QueryRecording {
    /// Body poses in the odometry frame `a`, with drift.
    pub odometry: Trajectory,
    /// Body-frame magnetometer samples (µT).
    pub mag: Vec<MagSample>,
    /// True body poses in `w`, at the odometry's timestamps.
    pub ground_truth: Trajectory,
    /// The true `T_wa` at the start of the recording (drift makes it
    /// change slowly afterwards; evaluation aligns each window instead).
    pub map_from_odom_at_start: GravityTransform,
}

/// A walk's size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct WalkSummary {
    /// Duration (s).
    pub duration: f64,
    /// Plan path length (m).
    pub path_length: f64,
    /// 3-D path length of the sensor (m), head motion included.
    pub sensor_path_length: f64,
    /// Pose count.
    pub poses: usize,
    /// Magnetometer sample count.
    pub samples: usize,
}

/// One storey in the metadata.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FloorInfo {
    /// Storey index, from 0.
    pub index: usize,
    /// Floor level (m).
    pub z: f64,
    /// Whether the map has nodes on this storey.
    pub mapped: bool,
    /// Whether the query walks on it.
    pub queried: bool,
}

/// The map's geometry in the metadata.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MapInfo {
    /// Node count.
    pub nodes: usize,
    /// Lattice step λ (m).
    pub lambda: f64,
    /// Lattice origin (m): node `(i, j, k)` is at
    /// `origin + λ·(i, j, k + ½·((i + j) mod 2))`.
    pub lattice_origin: [f64; 3],
    /// Heights above the ground covered (m).
    pub height_band: [f64; 2],
    /// Distance kept to walls (m).
    pub inset: f64,
    /// Node bounding box, smallest corner (m).
    pub bounds_min: [f64; 3],
    /// Node bounding box, largest corner (m).
    pub bounds_max: [f64; 3],
    /// Zones mapped.
    pub zones: Vec<u32>,
    /// Map noise: smooth part σ (µT per axis).
    pub noise_smooth: f64,
    /// Map noise: white part σ (µT per axis).
    pub noise_white: f64,
    /// Registration error σ (m per axis).
    pub position_error: f64,
}

/// The field model in the metadata.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FieldInfo {
    /// Earth's field (µT).
    pub earth: [f64; 3],
    /// Sources within this distance of a cell are summed exactly, farther
    /// ones through the cell's far-field expansion (m).
    pub near_radius: f64,
    /// RMS error of the fast evaluation against the exact sum over all
    /// sources (µT), measured at 64 map nodes.
    pub evaluation_error_rms: f64,
    /// Largest error at those nodes (µT).
    pub evaluation_error_max: f64,
    /// Sources of each kind (bars count their pieces).
    pub sources: BTreeMap<&'static str, usize>,
    /// Median anomaly |B − B_earth| at the map nodes (µT).
    pub anomaly_median: f64,
    /// 90th percentile of the anomaly at the map nodes (µT).
    pub anomaly_p90: f64,
}

/// The sensor noise as drawn, in the metadata.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SensorInfo {
    /// The model.
    pub params: SensorParams,
    /// The query's initial bias (µT, body frame).
    pub query_bias: [f64; 3],
}

/// Everything `scene.json` says.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metadata {
    /// Scene name.
    pub scene: &'static str,
    /// Seed.
    pub seed: u64,
    /// Mode.
    pub mode: Mode,
    /// maght version that wrote it.
    pub version: &'static str,
    /// The options.
    pub options: SimOptions,
    /// The true `T_wa` of the odometry frame at the start.
    pub map_from_odom_at_start: GravityTransform,
    /// The odometry drift drawn and its measured RPE.
    pub drift: DriftRealisation,
    /// The query walk.
    pub query: WalkSummary,
    /// The survey walk.
    pub mapping: WalkSummary,
    /// The map.
    pub map: MapInfo,
    /// Storeys.
    pub floors: Vec<FloorInfo>,
    /// Zones the query walks.
    pub query_zones: Vec<u32>,
    /// The field model.
    pub field: FieldInfo,
    /// Magnetometer noise.
    pub sensor: SensorInfo,
    /// Objects moved or removed after the survey (`changed` mode).
    pub changes: Vec<Change>,
}

/// A simulated map and recordings.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// The map (frame `w`).
    pub map: MagneticMap,
    /// The survey (empty when not simulated).
    pub mapping: MappingRecording,
    /// The query recording.
    pub query: QueryRecording,
    /// What `scene.json` holds.
    pub metadata: Metadata,
}

impl Simulation {
    /// The query as a recording down-sampled at `lambda` (body frame =
    /// magnetometer frame, as simulated), named "simulated query" in errors.
    pub fn query_recording(&self, lambda: f64) -> Result<crate::recording::Recording> {
        crate::recording::Recording::new(
            &self.query.odometry,
            &self.query.mag,
            &nalgebra::UnitQuaternion::identity(),
            lambda,
            Path::new("simulated query"),
        )
    }

    /// Writes `dir/map.csv`, `dir/odo.tum`, `dir/mag.csv`, `dir/gt.tum`,
    /// `dir/scene.json` and, with a survey, `dir/mapping/gt.tum` and
    /// `dir/mapping/mag.csv` (each atomically), creating folders as needed.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let mapping = (!self.mapping.mag.is_empty())
            .then_some((&self.mapping.ground_truth, self.mapping.mag.as_slice()));
        write_dataset(
            dir,
            &Dataset {
                map: &self.map,
                odometry: &self.query.odometry,
                mag: &self.query.mag,
                ground_truth: &self.query.ground_truth,
                mapping,
            },
        )?;
        crate::io::write_json(&dir.join("scene.json"), &self.metadata)
    }
}

/// A smooth random vector field `Σ a_k cos(k_k·p + φ_k)` over 24 random
/// plane waves with wavelengths in `wavelengths` (σ per axis as given): the
/// smooth part of the map error, and the map's registration error.
struct SmoothField {
    waves: Vec<(Vector3<f64>, f64, Vector3<f64>)>,
}

impl SmoothField {
    fn new(rng: &mut ChaCha8Rng, sigma: f64, wavelengths: (f64, f64)) -> Self {
        let k = 24;
        let waves = (0..k)
            .map(|_| {
                let dir = normal3(rng, 1.0).normalize();
                let wavelength = uniform(rng, wavelengths.0, wavelengths.1);
                // Each wave of amplitude a adds a²/2 of variance per axis.
                let amp = normal3(rng, sigma * (2.0 / k as f64).sqrt());
                (
                    dir * (2.0 * PI / wavelength),
                    uniform(rng, 0.0, 2.0 * PI),
                    amp,
                )
            })
            .collect();
        Self { waves }
    }

    fn at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.waves
            .iter()
            .map(|(k, phase, a)| a * (k.dot(p) + phase).cos())
            .sum()
    }
}

fn summary(walk: &Walk, poses: &Trajectory, samples: usize) -> WalkSummary {
    WalkSummary {
        duration: walk.duration(),
        path_length: walk.length(),
        sensor_path_length: poses
            .poses
            .windows(2)
            .map(|w| (w[1].position - w[0].position).norm())
            .sum(),
        poses: poses.poses.len(),
        samples,
    }
}

/// A map and what it was made of.
struct SurveyedMap {
    /// The map, errors included.
    map: MagneticMap,
    /// The places whose field each node holds (displaced by the
    /// registration error).
    places: Vec<Vector3<f64>>,
    /// The true field at those places.
    fields: Vec<Vector3<f64>>,
}

/// The map of the `mapped` zones with its errors (module documentation).
fn make_map(scene: &Scene, mapped: &[u32], options: &SimOptions) -> Result<SurveyedMap> {
    let nodes = scene.map_nodes(mapped, options.lambda);
    if nodes.is_empty() {
        return Err(Error::Internal(
            "the scene's mapped zones hold no map node".into(),
        ));
    }
    // A map is built from a survey whose poses are off by some centimetres
    // (the paper's ground truth: within 10 cm), so it holds the field of
    // slightly displaced places: an error that grows with the field's
    // gradient, large next to columns and small in open space.
    let mut noise_rng = rng(options.seed, Stream::MapNoise);
    let smooth = SmoothField::new(&mut noise_rng, options.map_noise_smooth, (3.0, 12.0));
    let shift = SmoothField::new(&mut noise_rng, options.map_position_error, (5.0, 20.0));
    let places: Vec<Vector3<f64>> = nodes.iter().map(|p| p + shift.at(p)).collect();
    let fields = scene.field.field_at_many(&places);
    let map_fields: Vec<Vector3<f64>> = nodes
        .iter()
        .zip(&fields)
        .map(|(p, b)| b + smooth.at(p) + normal3(&mut noise_rng, options.map_noise_white))
        .collect();
    Ok(SurveyedMap {
        map: MagneticMap {
            meta: crate::map::MapMeta::lattice(options.lambda).with("builder", "sim"),
            ..MagneticMap::new(nodes, map_fields)
        },
        places,
        fields,
    })
}

/// Poses at the odometry rate and magnetometer samples of `field` along
/// `walk`, with the sensor noise of `stream`; also the initial bias drawn.
fn record(
    walk: &Walk,
    field: &SourceField,
    options: &SimOptions,
    stream: Stream,
) -> (Trajectory, Vec<MagSample>, Vector3<f64>) {
    let poses = Trajectory::new(walk.sample(options.odometry_rate));
    let t_end = poses.span().map_or(0.0, |s| s.1);
    let mut r = rng(options.seed, stream);
    let sensor = Magnetometer::draw(&options.sensor, &mut r);
    let sampled: Vec<StampedPose> = walk
        .sample(options.rate)
        .into_iter()
        .filter(|p| p.t <= t_end)
        .collect();
    let mag = sensor.record(&sampled, field, options.rate, &mut r);
    (poses, mag, sensor.initial_bias())
}

/// The field's description for the metadata: the fast evaluation's error
/// measured against the exact sum at (up to) 64 of the `points`, and
/// statistics of the anomaly of `fields` (the field at `points`).
fn field_info(scene: &Scene, points: &[Vector3<f64>], fields: &[Vector3<f64>]) -> FieldInfo {
    let stride = (points.len() / 64).max(1);
    let errors: Vec<f64> = (0..points.len())
        .step_by(stride)
        .take(64)
        .map(|i| (scene.field.field_at_exact(&points[i]) - fields[i]).norm())
        .collect();
    let earth = Vector3::from(scene::EARTH_FIELD);
    let anomalies: Vec<f64> = fields.iter().map(|b| (b - earth).norm()).collect();
    FieldInfo {
        earth: scene::EARTH_FIELD,
        near_radius: scene.field.near_radius,
        evaluation_error_rms: (errors.iter().map(|e| e * e).sum::<f64>()
            / errors.len().max(1) as f64)
            .sqrt(),
        evaluation_error_max: errors.iter().fold(0.0, |a, &b| a.max(b)),
        sources: scene.inventory.clone(),
        anomaly_median: percentile(&anomalies, 0.5).unwrap_or(0.0),
        anomaly_p90: percentile(&anomalies, 0.9).unwrap_or(0.0),
    }
}

/// Simulates a map, a survey and a query recording (see the module
/// documentation).
pub fn simulate(options: &SimOptions) -> Result<Simulation> {
    options.validate()?;
    let scene = Scene::build(options.scene, options.seed);
    let zones = scene.zones(options.mode).clone();
    let (query_field, changes) = match options.mode {
        Mode::Changed => scene.changed_field(),
        Mode::Normal | Mode::Unmapped => (scene.field.clone(), Vec::new()),
    };
    let SurveyedMap {
        map,
        places,
        fields,
    } = make_map(&scene, &zones.mapped, options)?;

    let (mapping, mapping_summary) = if options.mapping {
        let walk = scene.survey_walk(options.mode)?;
        let (ground_truth, mag, _) = record(&walk, &scene.field, options, Stream::MappingSensor);
        let summary = summary(&walk, &ground_truth, mag.len());
        (MappingRecording { ground_truth, mag }, summary)
    } else {
        (MappingRecording::default(), WalkSummary::default())
    };

    let duration = options.duration.unwrap_or(options.scene.default_duration());
    let walk = scene.query_walk(options.mode, duration)?;
    let (ground_truth, mag, query_bias) = record(&walk, &query_field, options, Stream::QuerySensor);
    let (odometry, map_from_odom, drift) =
        odometry::odometry(&ground_truth, &options.drift, options.seed);
    let query_summary = summary(&walk, &ground_truth, mag.len());

    let building = &scene.building;
    let on_floor = |zones: &[u32], f: usize| {
        building.areas.iter().any(|a| {
            a.floor == f && zones.contains(&a.zone) && matches!(a.ground, building::Ground::Flat(_))
        })
    };
    let floors = (0..building.floors.len())
        .map(|index| FloorInfo {
            index,
            z: building.floors[index],
            mapped: on_floor(&zones.mapped, index),
            queried: on_floor(&zones.queried, index),
        })
        .collect();
    let (lo, hi) = map.bounds().unwrap_or_default();
    let metadata = Metadata {
        scene: options.scene.name(),
        seed: options.seed,
        mode: options.mode,
        version: env!("CARGO_PKG_VERSION"),
        options: *options,
        map_from_odom_at_start: map_from_odom,
        drift,
        query: query_summary,
        mapping: mapping_summary,
        map: MapInfo {
            nodes: map.len(),
            lambda: options.lambda,
            lattice_origin: [0.0; 3],
            height_band: {
                let (lo, hi) = scene.map_band(options.lambda);
                [lo, hi]
            },
            inset: scene::MAP_INSET,
            bounds_min: lo.into(),
            bounds_max: hi.into(),
            zones: zones.mapped.clone(),
            noise_smooth: options.map_noise_smooth,
            noise_white: options.map_noise_white,
            position_error: options.map_position_error,
        },
        floors,
        query_zones: zones.queried.clone(),
        field: field_info(&scene, &places, &fields),
        sensor: SensorInfo {
            params: options.sensor,
            query_bias: query_bias.into(),
        },
        changes,
    };
    Ok(Simulation {
        map,
        mapping,
        query: QueryRecording {
            odometry,
            mag,
            ground_truth,
            map_from_odom_at_start: map_from_odom,
        },
        metadata,
    })
}
