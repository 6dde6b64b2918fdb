//! The simulated buildings: geometry, magnetic sources, and where the survey
//! and the query walk.
//!
//! # Scenes
//!
//! - `corridor`: like the paper's *corridor* dataset, a 3-storey building
//!   (3.5 m storeys) whose mapped volume is its corridors and two dog-leg
//!   staircases: a 36 × 18 m ring of 2.4 m wide corridors with a cross
//!   corridor on each floor, ≈ 11 800 map nodes at λ = 0.5 (the paper's
//!   map: ≈ 11 000 nodes, 1 400 m³). Default query: 900 s, ≈ 1 km (the
//!   paper's test sequence), taking the stairs between floors.
//! - `atrium`: like the paper's *atrium*, a 40 × 30 m open hall (1 200 m²)
//!   with a 9 m ceiling and twelve 0.6 m columns over a car park, mapped by
//!   a lawnmower survey along x (lanes 1.25 m apart); the query crosses the
//!   lanes at 30–90°. A wing north of the hall (a corridor and four rooms)
//!   is the unmapped area. ≈ 13 900 map nodes. Default query: 210 s,
//!   ≈ 240 m (the paper's).
//! - `offices`: two floors of 20 offices (3.8 × 5 m, with desks, cabinets,
//!   radiators) on a 2 m central corridor, joined by a staircase; the query
//!   goes in and out of the offices. ≈ 9 600 map nodes. Default query:
//!   420 s.
//!
//! # Zones and modes
//!
//! Every walkable area belongs to a zone. A mode chooses the zones the map
//! covers (and the survey walks) and the zones the query walks:
//! `normal` maps and walks everything (the atrium's wing excepted);
//! `unmapped` maps one part and walks another, as the paper's "map of floor
//! 2, query on floor 3" experiment (section V-C-5): `corridor` maps floor
//! index 1 and walks floor index 2, `offices` maps floor 0 and walks floor
//! 1, `atrium` maps the hall and walks the wing; `changed` is `normal` with
//! about 40 % of the movable objects (furniture, appliances) moved or
//! removed after the survey.
//!
//! # Magnetic sources and magnitudes
//!
//! Earth's field is (19, 2, −44) µT (48 µT, inclination 66°: western
//! Europe). Steel is magnetised partly by induction along Earth's field
//! and mostly by remanence of random direction (rebar is handled with
//! lifting magnets and welded; its remanence is 10⁴–10⁵ A/m):
//!
//! - slab rebar: two meshes per slab (3 and 20 cm below the floor surface)
//!   of dipoles on a 1 m grid, each standing for the 1 m² of mesh around it,
//!   random moments of σ = 40 A·m² per axis (1 m² of a 12 mm mesh at 15 cm
//!   is 1.5 dm³ of steel: 40 A·m² is 2.7·10⁴ A/m); 50 A·m² for the heavier
//!   slab over the atrium's car park. Only the random part is modelled: a
//!   uniformly magnetised infinite sheet has no field outside it;
//! - reinforced concrete columns (0.4 m, 8 bars of 25 mm: 39 cm² of steel,
//!   so 80 A·m is 2·10⁴ A/m): vertical bars per storey in 3 pieces of
//!   independent magnetisation, σ = 80 A·m per axis plus 15 A·m induced
//!   along the axis: 10–20 µT at 1 m, tens of µT closer;
//! - beams at the ceilings, between columns and across the corridors
//!   (σ 50 A·m), and under the atrium's floor;
//! - corridor ceiling services: a cable tray (σ 8 A·m) and a ventilation
//!   duct (σ 15 A·m) 2.9 m up, in sections;
//! - door frames (σ 2 A·m), radiators (σ 6 A·m), lift guide rails (σ 20 A·m),
//!   façade mullions (σ 5 A·m);
//! - objects as point dipoles: floor boxes and fire extinguishers (σ 3–5
//!   A·m²), desks (4), printers (10), cabinets and lockers (15–25), vending
//!   machines (50), a lift cabin (80), cars in the car park (120).
//!
//! At the query's sensor height (≈ 1.65 m) this gives anomalies (|B − B_E|)
//! of median ≈ 10 µT and per-axis σ ≈ 6–7 µT in the corridors, tens of µT
//! next to columns, and weaker ones in the atrium (median ≈ 7 µT, σ ≈ 4
//! µT), where the nearest steel is the floor 1.6 m below. The paper's map
//! prior (σ²_SE = 200 µT², l = 1.3 m) describes variations of ≈ 10 µT.
//! These magnitudes were tuned, with the noise of [`crate::sim`], so that
//! MagHT with the paper's parameters behaves as on the paper's data
//! (corridor: recall ≈ 0.9, precision ≈ 1, median errors ≈ 0.15 m and
//! 1.2°; atrium: ≈ 0.9 / 0.93, 0.21 m, 1.6°; unmapped corridor floor:
//! ≈ 1 % false positives). With 0.6 of them, the corridor was too easy
//! (recall and precision 0.99) while 13 % of the unmapped floor's windows
//! and 20 % of the atrium's got a wrong cluster: the fields of different
//! places were too alike.

use super::building::{Area, AreaKind, Building, Ground, Obstacle, Rect};
use super::field::{DEFAULT_NEAR_RADIUS, Dipole, LineSegment, SourceField};
use super::random::{Stream, normal3, rng, uniform};
use super::walk::{self, Walk, WalkStyle};
use crate::error::{Error, Result};
use nalgebra::Vector3;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::str::FromStr;

/// Earth's field in `w` (µT): a mid-latitude field, 21 µT horizontal and
/// 44 µT downwards.
pub const EARTH_FIELD: [f64; 3] = [19.0, 2.0, -44.0];

/// The heights above each floor (m) that the map covers: from about a
/// hand-held sensor's height to above a helmet's.
pub const MAP_BAND: (f64, f64) = (0.75, 2.0);

/// Map nodes keep this distance (m) to the walls of their area.
pub const MAP_INSET: f64 = 0.15;

/// Remanent moment σ per axis (A·m²) of the 1 m² of one slab mesh that a
/// slab dipole stands for.
const SLAB_SIGMA: f64 = 40.0;
/// The same for the thinner slab of a stair flight, per dipole every 0.5 m.
const STAIR_SIGMA: f64 = 12.0;
/// Remanent moment per length σ per axis (A·m) of a column's bars.
const COLUMN_SIGMA: f64 = 80.0;
/// Induced moment per length (A·m) of a column's bars along its axis, per
/// unit of Earth's field projected on it.
const COLUMN_INDUCED: f64 = 15.0;
/// Remanent moment per length σ per axis (A·m) of a beam's bars.
const BEAM_SIGMA: f64 = 50.0;
/// Induced moment per length (A·m) of a beam's bars along its axis.
const BEAM_INDUCED: f64 = 10.0;

/// The simulated buildings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    /// Corridors and staircases of a 3-storey building (the paper's *corridor*).
    Corridor,
    /// A 1 200 m² open hall with columns (the paper's *atrium*).
    Atrium,
    /// Two floors of offices along a corridor.
    Offices,
}

impl SceneKind {
    /// All scenes.
    pub const ALL: [SceneKind; 3] = [SceneKind::Corridor, SceneKind::Atrium, SceneKind::Offices];

    /// The scene's name, as on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            SceneKind::Corridor => "corridor",
            SceneKind::Atrium => "atrium",
            SceneKind::Offices => "offices",
        }
    }

    /// The default query duration (s).
    pub fn default_duration(&self) -> f64 {
        match self {
            SceneKind::Corridor => 900.0,
            SceneKind::Atrium => 210.0,
            SceneKind::Offices => 420.0,
        }
    }
}

impl FromStr for SceneKind {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        SceneKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                Error::param(
                    "scene",
                    format!("'{s}' is unknown: expected corridor, atrium or offices"),
                )
            })
    }
}

/// What the query walk meets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The query walks the mapped area, in the field that was mapped.
    #[default]
    Normal,
    /// The query walks where the map has no nodes.
    Unmapped,
    /// Some movable objects were moved or removed after the survey.
    Changed,
}

/// A source that can be moved between the survey and the query.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MovableObject {
    /// What it is.
    pub kind: &'static str,
    /// Its index in the scene field's dipoles.
    pub dipole: usize,
    /// The area it stands next to (where it may be moved within).
    pub area: usize,
}

/// One object moved or removed in the `changed` mode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Change {
    /// What it is.
    pub kind: &'static str,
    /// Where it was during the survey (m, in `w`).
    pub from: [f64; 3],
    /// Where it is during the query; `None` when removed.
    pub to: Option<[f64; 3]>,
}

/// The zones a mode maps and walks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Zones {
    /// Zones whose areas carry map nodes (and that the survey walks).
    pub mapped: Vec<u32>,
    /// Zones the query walks.
    pub queried: Vec<u32>,
}

impl Zones {
    fn new(mapped: &[u32], queried: &[u32]) -> Self {
        Self {
            mapped: mapped.to_vec(),
            queried: queried.to_vec(),
        }
    }
}

/// A node of the navigation graph: a ground point in walkable space.
#[derive(Debug, Clone, Copy, PartialEq)]
struct NavNode {
    position: Vector3<f64>,
    zone: u32,
}

/// An edge: a straight (or, for stairs, polyline) walkable connection.
#[derive(Debug, Clone, PartialEq)]
struct NavEdge {
    a: usize,
    b: usize,
    via: Vec<Vector3<f64>>,
    zone: u32,
}

/// Where people can walk, as a graph of ground points.
#[derive(Debug, Clone, Default, PartialEq)]
struct NavGraph {
    nodes: Vec<NavNode>,
    edges: Vec<NavEdge>,
}

impl NavGraph {
    fn node(&mut self, x: f64, y: f64, z: f64, zone: u32) -> usize {
        self.nodes.push(NavNode {
            position: Vector3::new(x, y, z),
            zone,
        });
        self.nodes.len() - 1
    }

    fn edge(&mut self, a: usize, b: usize, zone: u32, via: Vec<Vector3<f64>>) {
        self.edges.push(NavEdge { a, b, via, zone });
    }

    fn edge_allowed(&self, e: &NavEdge, zones: &[u32]) -> bool {
        zones.contains(&e.zone)
            && zones.contains(&self.nodes[e.a].zone)
            && zones.contains(&self.nodes[e.b].zone)
    }

    /// Allowed edges at `n`, as `(edge, other end)`, in insertion order.
    fn neighbours(&self, n: usize, zones: &[u32]) -> Vec<(usize, usize)> {
        self.edges
            .iter()
            .enumerate()
            .filter(|(_, e)| self.edge_allowed(e, zones))
            .filter_map(|(i, e)| {
                if e.a == n {
                    Some((i, e.b))
                } else if e.b == n {
                    Some((i, e.a))
                } else {
                    None
                }
            })
            .collect()
    }

    /// The points of edge `e` walked from its end `from`, both ends included.
    fn points(&self, e: usize, from: usize) -> Vec<Vector3<f64>> {
        let edge = &self.edges[e];
        let mut pts = vec![self.nodes[edge.a].position];
        pts.extend(edge.via.iter().copied());
        pts.push(self.nodes[edge.b].position);
        if from != edge.a {
            pts.reverse();
        }
        pts
    }

    fn nodes_in(&self, zones: &[u32]) -> Vec<usize> {
        (0..self.nodes.len())
            .filter(|&n| {
                zones.contains(&self.nodes[n].zone) && !self.neighbours(n, zones).is_empty()
            })
            .collect()
    }

    /// A random walk on the graph from a random node, without turning back
    /// except at dead ends, at least `length` metres long.
    fn random_route(&self, zones: &[u32], length: f64, rng: &mut ChaCha8Rng) -> Vec<Vector3<f64>> {
        let starts = self.nodes_in(zones);
        if starts.is_empty() {
            return Vec::new();
        }
        let mut at = starts[rng.random_range(0..starts.len())];
        let mut came: Option<usize> = None;
        let mut route = vec![self.nodes[at].position];
        let mut total = 0.0;
        while total < length {
            let all = self.neighbours(at, zones);
            let forward: Vec<(usize, usize)> = all
                .iter()
                .copied()
                .filter(|&(e, _)| Some(e) != came)
                .collect();
            let options = if forward.is_empty() { all } else { forward };
            let (e, next) = options[rng.random_range(0..options.len())];
            for p in self.points(e, at).into_iter().skip(1) {
                total += (p - route[route.len() - 1]).norm();
                route.push(p);
            }
            came = Some(e);
            at = next;
        }
        route
    }

    /// A closed walk from the first node of `zones` that traverses every
    /// allowed edge exactly twice, once each way (depth-first: every edge
    /// is walked out and, after the subtree beyond it, back).
    fn cover_route(&self, zones: &[u32]) -> Vec<Vector3<f64>> {
        let Some(&start) = self.nodes_in(zones).first() else {
            return Vec::new();
        };
        let mut used = vec![false; self.edges.len()];
        let mut seen = vec![false; self.nodes.len()];
        let mut route = vec![self.nodes[start].position];
        self.cover_from(start, zones, &mut used, &mut seen, &mut route);
        route
    }

    fn cover_from(
        &self,
        n: usize,
        zones: &[u32],
        used: &mut [bool],
        seen: &mut [bool],
        route: &mut Vec<Vector3<f64>>,
    ) {
        seen[n] = true;
        for (e, m) in self.neighbours(n, zones) {
            if used[e] {
                continue;
            }
            used[e] = true;
            route.extend(self.points(e, n).into_iter().skip(1));
            if !seen[m] {
                self.cover_from(m, zones, used, seen, route);
            }
            route.extend(self.points(e, m).into_iter().skip(1));
        }
    }
}

/// How the survey covers the mapped zones.
#[derive(Debug, Clone, PartialEq)]
enum SurveyPlan {
    /// Walk every graph edge there and back.
    Graph,
    /// A fixed route (the atrium's lawnmower).
    Route(Vec<Vector3<f64>>),
}

/// How the query walks.
#[derive(Debug, Clone, Copy, PartialEq)]
enum QueryPlan {
    /// A random walk on the graph.
    Graph,
    /// Straight legs between random points of an open hall, crossing the
    /// survey lanes (along x) at 30–90°; the graph elsewhere.
    OpenHall {
        /// The hall's zone.
        zone: u32,
        /// Where the legs' ends may be.
        region: Rect,
    },
}

/// A simulated building with its magnetic field.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Which scene.
    pub kind: SceneKind,
    /// The seed it was built with.
    pub seed: u64,
    /// Geometry.
    pub building: Building,
    /// The field during the survey.
    pub field: SourceField,
    /// Sources that the `changed` mode may move.
    pub movable: Vec<MovableObject>,
    /// How many sources of each kind the field has.
    pub inventory: BTreeMap<&'static str, usize>,
    graph: NavGraph,
    survey: SurveyPlan,
    query: QueryPlan,
    normal: Zones,
    unmapped: Zones,
}

impl Scene {
    /// Builds scene `kind`; the seed draws its magnetic sources.
    pub fn build(kind: SceneKind, seed: u64) -> Scene {
        let mut s = Sources::new(seed);
        let (building, graph, survey, query, normal, unmapped) = match kind {
            SceneKind::Corridor => corridor(&mut s),
            SceneKind::Atrium => atrium(&mut s),
            SceneKind::Offices => offices(&mut s),
        };
        let field = SourceField::new(
            Vector3::from(EARTH_FIELD),
            s.dipoles,
            s.lines,
            DEFAULT_NEAR_RADIUS,
        );
        Scene {
            kind,
            seed,
            building,
            field,
            movable: s.movable,
            inventory: s.counts,
            graph,
            survey,
            query,
            normal,
            unmapped,
        }
    }

    /// Builds the scene named `name` (`corridor`, `atrium` or `offices`).
    pub fn by_name(name: &str, seed: u64) -> Result<Scene> {
        Ok(Scene::build(name.parse()?, seed))
    }

    /// The zones `mode` maps and walks.
    pub fn zones(&self, mode: Mode) -> &Zones {
        match mode {
            Mode::Unmapped => &self.unmapped,
            Mode::Normal | Mode::Changed => &self.normal,
        }
    }

    /// The map nodes of `zones` on the BCO lattice of step `lambda` (origin
    /// (0, 0, 0)), over the heights [`MAP_BAND`] above the ground.
    pub fn map_nodes(&self, zones: &[u32], lambda: f64) -> Vec<Vector3<f64>> {
        self.building.map_nodes(zones, lambda, MAP_BAND, MAP_INSET)
    }

    /// The field after the `changed` mode's edits: about 40 % of the movable
    /// objects are moved 1.5–6 m along the area they stand in (rotated at
    /// random) or, one time in three, removed. Deterministic in the seed.
    pub fn changed_field(&self) -> (SourceField, Vec<Change>) {
        let mut r = rng(self.seed, Stream::Changes);
        let mut field = self.field.clone();
        let mut changes = Vec::new();
        for m in &self.movable {
            if !r.random_bool(0.4) {
                continue;
            }
            let old = field.dipoles[m.dipole];
            if r.random_bool(1.0 / 3.0) {
                // A removed object keeps its slot (indices stay valid) with
                // no moment.
                field.dipoles[m.dipole].moment = Vector3::zeros();
                changes.push(Change {
                    kind: m.kind,
                    from: old.position.into(),
                    to: None,
                });
                continue;
            }
            // Slide it along the wall it stands against (outside its area's
            // rectangle), or along the area's longer side when inside it,
            // staying within the area's extent.
            let rect = self.building.areas[m.area].rect;
            let (px, py) = (old.position.x, old.position.y);
            let along_x = if py < rect.y0 || py > rect.y1 {
                true
            } else if px < rect.x0 || px > rect.x1 {
                false
            } else {
                rect.x1 - rect.x0 >= rect.y1 - rect.y0
            };
            let d = uniform(&mut r, 1.5, 6.0) * if r.random_bool(0.5) { 1.0 } else { -1.0 };
            let mut p = old.position;
            if along_x {
                p.x = (p.x + d).clamp(rect.x0 + 0.3, rect.x1 - 0.3);
            } else {
                p.y = (p.y + d).clamp(rect.y0 + 0.3, rect.y1 - 0.3);
            }
            let yaw = uniform(&mut r, -PI, PI);
            let moment =
                crate::transform::GravityTransform::new(0.0, 0.0, 0.0, yaw).rotate(old.moment);
            field.dipoles[m.dipole] = Dipole {
                position: p,
                moment,
            };
            changes.push(Change {
                kind: m.kind,
                from: old.position.into(),
                to: Some(p.into()),
            });
        }
        (field, changes)
    }

    /// The survey walk of `mode`: every walkway of the mapped zones there
    /// and back, twice (or the atrium's lawnmower), weaving across corridors.
    /// Fails only on a scene bug (a route leaving walkable space).
    pub fn survey_walk(&self, mode: Mode) -> Result<Walk> {
        let zones = &self.zones(mode).mapped;
        let route = match &self.survey {
            // Two laps of every walkway there and back: one lap leaves the
            // GP map with 1.5–2.5 µT median error 0.2–0.4 m off the walk, and
            // the query walks there (`examples/gp_diagnose.rs`); the second
            // lap's weave falls elsewhere across the walkway.
            SurveyPlan::Graph => {
                let mut route = self.graph.cover_route(zones);
                let lap = route.clone();
                if lap.first() == lap.last() {
                    route.extend(lap.into_iter().skip(1));
                }
                route
            }
            SurveyPlan::Route(r) => r.clone(),
        };
        let mut style = WalkStyle::survey();
        if matches!(self.survey, SurveyPlan::Route(_)) {
            // A lawnmower's lanes already cover the hall evenly; weaving
            // would open gaps of up to twice its amplitude between them.
            style.weave = 0.0;
        }
        let mut r = rng(self.seed, Stream::MappingWalk);
        walk::plan(&self.building, &route, &style, &mut r, None)
    }

    /// The query walk of `mode`, `duration` seconds long: a random walk
    /// through the queried zones (in the atrium's hall, straight legs
    /// crossing the survey lanes at 30–90°), with stops, head motion and
    /// stairs. Fails only on a scene bug.
    pub fn query_walk(&self, mode: Mode, duration: f64) -> Result<Walk> {
        let zones = &self.zones(mode).queried;
        let mut r = rng(self.seed, Stream::QueryWalk);
        // Long enough for the duration at the fastest pace.
        let length = duration * 1.6 + 30.0;
        let route = match self.query {
            QueryPlan::OpenHall { zone, region } if zones.contains(&zone) => {
                open_hall_route(&self.building, region, length, &mut r)
            }
            _ => self.graph.random_route(zones, length, &mut r),
        };
        walk::plan(
            &self.building,
            &route,
            &WalkStyle::query(),
            &mut r,
            Some(duration),
        )
    }
}

/// Random straight legs through an open hall, each 6–25 m long, at 30–90°
/// to the x axis (the survey lanes), keeping 1 m from columns and walls.
fn open_hall_route(
    building: &Building,
    region: Rect,
    length: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<Vector3<f64>> {
    let free = |x: f64, y: f64| building.is_free(&Vector3::new(x, y, 1.6), 1.0);
    let clear = |a: &Vector3<f64>, b: &Vector3<f64>| {
        let n = ((b - a).norm() / 0.25).ceil() as usize;
        (0..=n).all(|i| {
            let p = a.lerp(b, i as f64 / n.max(1) as f64);
            free(p.x, p.y)
        })
    };
    let mut at = loop {
        let (x, y) = (
            uniform(rng, region.x0, region.x1),
            uniform(rng, region.y0, region.y1),
        );
        if free(x, y) {
            break Vector3::new(x, y, 0.0);
        }
    };
    let mut route = vec![at];
    let mut total = 0.0;
    let mut tries = 0;
    while total < length {
        tries += 1;
        // Crossing angles of 30–90° to the lanes; after many failed tries
        // (a corner), any direction.
        let a = if tries < 200 {
            let base = uniform(rng, 30f64.to_radians(), 150f64.to_radians());
            if rng.random_bool(0.5) { base } else { -base }
        } else {
            uniform(rng, -PI, PI)
        };
        let l = uniform(rng, 6.0, 25.0);
        let next = at + Vector3::new(a.cos(), a.sin(), 0.0) * l;
        if region.contains(next.x, next.y) && clear(&at, &next) {
            total += l;
            route.push(next);
            at = next;
            tries = 0;
        }
    }
    route
}

/// Accumulates magnetic sources.
struct Sources {
    rng: ChaCha8Rng,
    earth_dir: Vector3<f64>,
    dipoles: Vec<Dipole>,
    lines: Vec<LineSegment>,
    movable: Vec<MovableObject>,
    counts: BTreeMap<&'static str, usize>,
}

impl Sources {
    fn new(seed: u64) -> Self {
        Self {
            rng: rng(seed, Stream::Sources),
            earth_dir: Vector3::from(EARTH_FIELD).normalize(),
            dipoles: Vec::new(),
            lines: Vec::new(),
            movable: Vec::new(),
            counts: BTreeMap::new(),
        }
    }

    /// A compact object: remanent moment of σ `sigma` per axis plus
    /// `induced` A·m² along Earth's field. Returns its dipole index.
    fn object(&mut self, kind: &'static str, p: Vector3<f64>, sigma: f64, induced: f64) -> usize {
        let moment = normal3(&mut self.rng, sigma) + self.earth_dir * induced;
        self.dipoles.push(Dipole {
            position: p,
            moment,
        });
        *self.counts.entry(kind).or_insert(0) += 1;
        self.dipoles.len() - 1
    }

    /// A movable object standing in area `area`.
    fn movable(
        &mut self,
        kind: &'static str,
        p: Vector3<f64>,
        sigma: f64,
        induced: f64,
        area: usize,
    ) {
        let dipole = self.object(kind, p, sigma, induced);
        self.movable.push(MovableObject { kind, dipole, area });
    }

    /// A bar from `a` to `b` in `pieces` of independent remanent
    /// magnetisation (σ `sigma` A·m per axis) plus `induced` A·m along the
    /// bar's axis times the axis' share of Earth's field (an elongated soft
    /// steel body magnetises along its length).
    fn bar(
        &mut self,
        kind: &'static str,
        a: Vector3<f64>,
        b: Vector3<f64>,
        pieces: usize,
        sigma: f64,
        induced: f64,
    ) {
        let axis = (b - a).normalize();
        let along = axis * (induced * axis.dot(&self.earth_dir));
        for i in 0..pieces {
            let (u0, u1) = (i as f64 / pieces as f64, (i + 1) as f64 / pieces as f64);
            let m = normal3(&mut self.rng, sigma) + along;
            self.lines.push(LineSegment {
                start: a.lerp(&b, u0),
                end: a.lerp(&b, u1),
                moment_per_length: m,
            });
        }
        *self.counts.entry(kind).or_insert(0) += pieces;
    }

    /// The rebar of a slab whose top surface is at `z`: two meshes (3 cm and
    /// 20 cm below the surface) of dipoles every `spacing` m over
    /// `footprint`, except over `holes`, each of random moment σ `sigma`
    /// A·m² per axis.
    fn slab(&mut self, z: f64, footprint: Rect, holes: &[Rect], spacing: f64, sigma: f64) {
        for (depth, shift) in [(0.03, 0.0), (0.20, 0.5)] {
            let nx = ((footprint.x1 - footprint.x0) / spacing).floor() as usize;
            let ny = ((footprint.y1 - footprint.y0) / spacing).floor() as usize;
            for i in 0..nx {
                for j in 0..ny {
                    let x = footprint.x0 + (i as f64 + 0.25 + shift * 0.5) * spacing;
                    let y = footprint.y0 + (j as f64 + 0.25 + shift * 0.5) * spacing;
                    if holes.iter().any(|h| h.contains(x, y)) {
                        continue;
                    }
                    self.object("slab rebar", Vector3::new(x, y, z - depth), sigma, 0.0);
                }
            }
        }
    }

    /// A reinforced concrete column at `(x, y)` from `z0` to `z1`, one bar
    /// per storey of height `storey` in 3 pieces.
    fn column(&mut self, x: f64, y: f64, z0: f64, z1: f64, storey: f64, sigma: f64) {
        let storeys = ((z1 - z0) / storey).round().max(1.0) as usize;
        let h = (z1 - z0) / storeys as f64;
        for s in 0..storeys {
            let (a, b) = (z0 + s as f64 * h, z0 + (s + 1) as f64 * h);
            self.bar(
                "column",
                Vector3::new(x, y, a),
                Vector3::new(x, y, b),
                3,
                sigma,
                COLUMN_INDUCED,
            );
        }
    }

    /// The services in a corridor's ceiling void, 2.9 m above its floor: a
    /// cable tray and a ventilation duct of galvanised sheet steel along the
    /// corridor's length, 0.4 m either side of its centre line, in sections
    /// (3 m and 1.5 m) of independent magnetisation. About 1.3 m above a
    /// helmet, they are the nearest steel in most corridors.
    fn ceiling_services(&mut self, rect: Rect, floor_z: f64) {
        let along_x = rect.x1 - rect.x0 >= rect.y1 - rect.y0;
        let (cx, cy) = rect.centre();
        let z = floor_z + 2.9;
        for (offset, section, sigma, kind) in
            [(-0.4, 3.0, 8.0, "cable tray"), (0.4, 1.5, 15.0, "duct")]
        {
            let (a, b) = if along_x {
                (
                    Vector3::new(rect.x0, cy + offset, z),
                    Vector3::new(rect.x1, cy + offset, z),
                )
            } else {
                (
                    Vector3::new(cx + offset, rect.y0, z),
                    Vector3::new(cx + offset, rect.y1, z),
                )
            };
            let pieces = ((b - a).norm() / section).ceil().max(1.0) as usize;
            self.bar(kind, a, b, pieces, sigma, 5.0);
        }
    }

    /// A steel door frame across a wall: jambs at `a` and `b` (plan), 2.1 m
    /// high, and a lintel.
    fn door_frame(&mut self, a: (f64, f64), b: (f64, f64), floor_z: f64) {
        let p = |(x, y): (f64, f64), z: f64| Vector3::new(x, y, floor_z + z);
        self.bar("door frame", p(a, 0.0), p(a, 2.1), 1, 2.0, 2.0);
        self.bar("door frame", p(b, 0.0), p(b, 2.1), 1, 2.0, 2.0);
        self.bar("door frame", p(a, 2.1), p(b, 2.1), 1, 2.0, 2.0);
    }
}

/// Adds a flat area and returns its index.
fn area(b: &mut Building, kind: AreaKind, rect: Rect, z: f64, floor: usize, zone: u32) -> usize {
    b.areas.push(Area {
        kind,
        rect,
        ground: Ground::Flat(z),
        floor,
        zone,
    });
    b.areas.len() - 1
}

/// A dog-leg staircase in plan: flight A in lane `lane_a` (a y range) from
/// `x_start` to `x_mid`, a 1.5 m half-landing beyond `x_mid`, flight B back
/// in `lane_b`; the floor landing lies before `x_start`.
struct Staircase {
    x_start: f64,
    x_mid: f64,
    lane_a: (f64, f64),
    lane_b: (f64, f64),
}

impl Staircase {
    /// Adds the flights from storey `floor` (level `z`) to the next, `h`
    /// higher, to `b`, and returns the route from the floor landing up to
    /// the next storey's landing (same plan position, `h` higher).
    fn build(
        &self,
        b: &mut Building,
        floor: usize,
        zone: u32,
        z: f64,
        h: f64,
    ) -> Vec<Vector3<f64>> {
        let Staircase {
            x_start,
            x_mid,
            lane_a,
            lane_b,
        } = *self;
        let dir = (x_mid - x_start).signum();
        let x_end = x_mid + 1.5 * dir;
        let ramp = |from: f64, to: f64, z_from: f64, z_to: f64| Ground::Ramp {
            along_x: true,
            from,
            to,
            z_from,
            z_to,
        };
        b.areas.push(Area {
            kind: AreaKind::Stairs,
            rect: Rect::new(x_start, lane_a.0, x_mid, lane_a.1),
            ground: ramp(x_start, x_mid, z, z + h / 2.0),
            floor,
            zone,
        });
        let landing = Rect::new(x_mid, lane_a.0.min(lane_b.0), x_end, lane_a.1.max(lane_b.1));
        area(b, AreaKind::Landing, landing, z + h / 2.0, floor, zone);
        b.areas.push(Area {
            kind: AreaKind::Stairs,
            rect: Rect::new(x_start, lane_b.0, x_mid, lane_b.1),
            ground: ramp(x_mid, x_start, z + h / 2.0, z + h),
            floor,
            zone,
        });
        let ya = (lane_a.0 + lane_a.1) / 2.0;
        let yb = (lane_b.0 + lane_b.1) / 2.0;
        let xt = x_mid + 0.75 * dir;
        // The floor landing's centre line, in line with each lane, so that
        // the walker lines up with a flight before taking it and never cuts
        // the corner of the stair well between the lanes.
        let xl = x_start - 0.75 * dir;
        vec![
            Vector3::new(xl, ya, z),
            Vector3::new(x_start, ya, z),
            Vector3::new(x_mid, ya, z + h / 2.0),
            Vector3::new(xt, ya, z + h / 2.0),
            Vector3::new(xt, yb, z + h / 2.0),
            Vector3::new(x_mid, yb, z + h / 2.0),
            Vector3::new(x_start, yb, z + h),
            Vector3::new(xl, yb, z + h),
        ]
    }
}

/// Columns on the line `(from, to)` every `step` metres, skipping
/// those whose centre is in walkable space; a column whose 0.4 m footprint
/// reaches into walkable space becomes an obstacle.
fn column_line(
    s: &mut Sources,
    b: &mut Building,
    placed: &mut Vec<(f64, f64)>,
    (from, to): ((f64, f64), (f64, f64)),
    step: f64,
    z: (f64, f64),
    sigma: f64,
) {
    let len = (to.0 - from.0).hypot(to.1 - from.1);
    let n = (len / step).round().max(1.0) as usize;
    for i in 0..=n {
        let u = i as f64 / n as f64;
        let (x, y) = (from.0 + u * (to.0 - from.0), from.1 + u * (to.1 - from.1));
        if placed.iter().any(|&(px, py)| (px - x).hypot(py - y) < 1.0) {
            continue;
        }
        if b.areas.iter().any(|a| a.rect.contains(x, y)) {
            continue;
        }
        let foot = Rect::square(x, y, 0.4);
        if b.areas
            .iter()
            .any(|a| a.rect.distance(x, y) < 0.2 && a.rect.area() > 0.0)
        {
            b.obstacles.push(Obstacle {
                rect: foot,
                z0: z.0 - 1.0,
                z1: z.1 + 1.0,
            });
        }
        placed.push((x, y));
        s.column(x, y, z.0, z.1, 3.5, sigma);
    }
}

type SceneParts = (Building, NavGraph, SurveyPlan, QueryPlan, Zones, Zones);

/// Objects along the long walls of corridor `rect` (just outside it, in
/// niches and rooms, never in walkable space), at random positions `every`
/// metres on average.
fn wall_objects(
    s: &mut Sources,
    b: &Building,
    rect: Rect,
    area_index: usize,
    floor_z: f64,
    every: f64,
    kinds: &[(&'static str, f64, f64, f64, bool)],
) {
    let along_x = rect.x1 - rect.x0 >= rect.y1 - rect.y0;
    let (lo, hi) = if along_x {
        (rect.x0, rect.x1)
    } else {
        (rect.y0, rect.y1)
    };
    let count = ((hi - lo) / every).round() as usize;
    for _ in 0..count {
        let c = uniform(&mut s.rng, lo + 1.0, hi - 1.0);
        let side = s.rng.random_bool(0.5);
        let depth = uniform(&mut s.rng, 0.15, 0.6);
        let (x, y) = if along_x {
            (
                c,
                if side {
                    rect.y1 + depth
                } else {
                    rect.y0 - depth
                },
            )
        } else {
            (
                if side {
                    rect.x1 + depth
                } else {
                    rect.x0 - depth
                },
                c,
            )
        };
        let k = s.rng.random_range(0..kinds.len());
        let (kind, height, sigma, induced, movable) = kinds[k];
        if b.areas.iter().any(|a| a.rect.contains(x, y)) {
            continue;
        }
        let p = Vector3::new(x, y, floor_z + height);
        if movable {
            s.movable(kind, p, sigma, induced, area_index);
        } else {
            s.object(kind, p, sigma, induced);
        }
    }
}

/// Corridor objects: (kind, height above floor, σ A·m², induced A·m², movable).
const CORRIDOR_OBJECTS: &[(&str, f64, f64, f64, bool)] = &[
    ("fire extinguisher", 0.6, 3.0, 1.0, false),
    ("fire extinguisher", 0.6, 3.0, 1.0, false),
    ("electrical cabinet", 1.2, 20.0, 10.0, false),
    ("locker", 1.0, 20.0, 10.0, true),
    ("printer", 0.8, 10.0, 5.0, true),
    ("trolley", 0.5, 8.0, 4.0, true),
    ("waste bin", 0.3, 2.0, 1.0, true),
    ("vending machine", 0.9, 50.0, 30.0, true),
];

fn corridor(s: &mut Sources) -> SceneParts {
    let h = 3.5;
    let floors = 3;
    // The ring's centre line spans [0, lx] × [0, ly]; corridors are 2 hw
    // wide; the cross corridor runs along x = lx/2, the staircases open off
    // the west and east corridors at y = ly/2; columns stand in the walls,
    // `co` from the centre lines.
    let (lx, ly, hw) = (36.0, 18.0, 1.2);
    let (cx, cy, co) = (lx / 2.0, ly / 2.0, hw + 0.4);
    let mut b = Building::empty(floors, h);
    let mut g = NavGraph::default();
    let mut landings: Vec<[usize; 2]> = Vec::new();
    let corridor_rects = [
        Rect::new(-hw, -hw, lx + hw, hw),
        Rect::new(-hw, ly - hw, lx + hw, ly + hw),
        Rect::new(-hw, hw, hw, ly - hw),
        Rect::new(lx - hw, hw, lx + hw, ly - hw),
        Rect::new(cx - hw, hw, cx + hw, ly - hw),
    ];
    // Staircases: a 1.5 m floor landing, 3 m flights in two 1.3 m lanes.
    let (lane_a, lane_b) = ((cy - 1.4, cy - 0.1), (cy + 0.1, cy + 1.4));
    let (west_landing, east_landing) = (-hw - 1.5, lx + hw + 1.5);
    let mut corridor_areas = Vec::new();
    for f in 0..floors {
        let z = f as f64 * h;
        let zone = f as u32;
        for r in corridor_rects {
            corridor_areas.push((area(&mut b, AreaKind::Corridor, r, z, f, zone), r, z));
        }
        for x in [west_landing, east_landing] {
            let r = Rect::new(
                x,
                lane_a.0,
                x + (if x < 0.0 { 1.5 } else { -1.5 }),
                lane_b.1,
            );
            area(&mut b, AreaKind::Landing, r, z, f, zone);
        }
        let n = |g: &mut NavGraph, x, y| g.node(x, y, z, zone);
        let sw = n(&mut g, 0.0, 0.0);
        let s_mid = n(&mut g, cx, 0.0);
        let se = n(&mut g, lx, 0.0);
        let e_mid = n(&mut g, lx, cy);
        let ne = n(&mut g, lx, ly);
        let n_mid = n(&mut g, cx, ly);
        let nw = n(&mut g, 0.0, ly);
        let w_mid = n(&mut g, 0.0, cy);
        let lw = n(&mut g, -hw - 0.75, cy);
        let le = n(&mut g, lx + hw + 0.75, cy);
        for (a, c) in [
            (sw, s_mid),
            (s_mid, se),
            (se, e_mid),
            (e_mid, ne),
            (ne, n_mid),
            (n_mid, nw),
            (nw, w_mid),
            (w_mid, sw),
            (s_mid, n_mid),
            (w_mid, lw),
            (e_mid, le),
        ] {
            g.edge(a, c, zone, Vec::new());
        }
        landings.push([lw, le]);
    }
    for f in 0..floors - 1 {
        let z = f as f64 * h;
        let zone = 10 + f as u32;
        let west = Staircase {
            x_start: west_landing,
            x_mid: west_landing - 3.0,
            lane_a,
            lane_b,
        }
        .build(&mut b, f, zone, z, h);
        g.edge(landings[f][0], landings[f + 1][0], zone, west);
        let east = Staircase {
            x_start: east_landing,
            x_mid: east_landing + 3.0,
            lane_a,
            lane_b,
        }
        .build(&mut b, f, zone, z, h);
        g.edge(landings[f][1], landings[f + 1][1], zone, east);
    }

    // Structure. The building around the corridors (offices, not mapped)
    // spans the slabs' footprint.
    let footprint = Rect::new(-8.0, -7.5, lx + 8.0, ly + 7.5);
    let stairwells = [
        Rect::new(west_landing - 4.5, lane_a.0, west_landing, lane_b.1),
        Rect::new(east_landing, lane_a.0, east_landing + 4.5, lane_b.1),
    ];
    let top = floors as f64 * h;
    for level in 0..=floors {
        let z = level as f64 * h;
        let holes: &[Rect] = if level == 0 { &[] } else { &stairwells };
        s.slab(z, footprint, holes, 1.0, SLAB_SIGMA);
    }
    // Stair flights and half-landings are slabs too.
    for f in 0..floors - 1 {
        let z = f as f64 * h;
        for well in &stairwells {
            for i in 0..9 {
                for j in 0..6 {
                    let (x, y) = (
                        well.x0 + 0.25 + 0.5 * i as f64,
                        well.y0 + 0.25 + 0.5 * j as f64,
                    );
                    if let Some(g) = b.ground_near(x, y, z + h / 2.0) {
                        s.object("stair rebar", Vector3::new(x, y, g - 0.1), STAIR_SIGMA, 0.0);
                    }
                }
            }
        }
    }
    let mut placed = Vec::new();
    let lines: [((f64, f64), (f64, f64)); 10] = [
        ((-co, -co), (lx + co, -co)),
        ((-co, ly + co), (lx + co, ly + co)),
        ((-co, -co), (-co, ly + co)),
        ((lx + co, -co), (lx + co, ly + co)),
        ((co, co), (cx - co, co)),
        ((cx + co, co), (lx - co, co)),
        ((co, ly - co), (cx - co, ly - co)),
        ((cx + co, ly - co), (lx - co, ly - co)),
        ((co, co), (co, ly - co)),
        ((lx - co, co), (lx - co, ly - co)),
    ];
    for (from, to) in lines {
        column_line(
            s,
            &mut b,
            &mut placed,
            (from, to),
            6.0,
            (0.0, top),
            COLUMN_SIGMA,
        );
    }
    for (from, to) in [
        ((cx - co, co), (cx - co, ly - co)),
        ((cx + co, co), (cx + co, ly - co)),
    ] {
        column_line(
            s,
            &mut b,
            &mut placed,
            (from, to),
            6.0,
            (0.0, top),
            COLUMN_SIGMA,
        );
    }
    // Beams at the ceiling of every storey: along the column lines and
    // across the corridors between facing columns.
    for f in 0..floors {
        let zc = (f + 1) as f64 * h - 0.35;
        for (from, to) in lines {
            s.bar(
                "beam",
                Vector3::new(from.0, from.1, zc),
                Vector3::new(to.0, to.1, zc),
                ((to.0 - from.0).hypot(to.1 - from.1) / 3.0).ceil() as usize,
                BEAM_SIGMA,
                BEAM_INDUCED,
            );
        }
        for &(x, y) in &placed {
            // Across the south and north corridors (outer to inner line).
            for (ya, yb) in [(-co, co), (ly + co, ly - co)] {
                if (y - ya).abs() < 1e-9
                    && placed
                        .iter()
                        .any(|&(px, py)| (px - x).abs() < 1e-9 && (py - yb).abs() < 1e-9)
                {
                    s.bar(
                        "beam",
                        Vector3::new(x, ya, zc),
                        Vector3::new(x, yb, zc),
                        1,
                        BEAM_SIGMA,
                        BEAM_INDUCED,
                    );
                }
            }
        }
    }
    // Lift: four guide rails over the full height east of the cross
    // corridor, and its cabin parked at the ground floor.
    for (x, y) in [
        (cx + hw + 1.1, cy - 1.4),
        (cx + hw + 1.1, cy + 1.4),
        (cx + hw + 3.5, cy - 1.4),
        (cx + hw + 3.5, cy + 1.4),
    ] {
        s.bar(
            "lift rail",
            Vector3::new(x, y, -1.0),
            Vector3::new(x, y, top + 1.0),
            12,
            20.0,
            20.0,
        );
    }
    s.object(
        "lift cabin",
        Vector3::new(cx + hw + 2.3, cy, 1.2),
        80.0,
        40.0,
    );
    // Door frames to the (unmapped) rooms, and objects along the walls.
    for &(ai, r, z) in &corridor_areas {
        let along_x = r.x1 - r.x0 >= r.y1 - r.y0;
        let (lo, hi) = if along_x { (r.x0, r.x1) } else { (r.y0, r.y1) };
        let mut c = lo + uniform(&mut s.rng, 2.0, 6.0);
        while c < hi - 2.0 {
            let side = s.rng.random_bool(0.5);
            let (a, e) = if along_x {
                let y = if side { r.y1 + 0.1 } else { r.y0 - 0.1 };
                ((c, y), (c + 0.9, y))
            } else {
                let x = if side { r.x1 + 0.1 } else { r.x0 - 0.1 };
                ((x, c), (x, c + 0.9))
            };
            let walkable = |(x, y): (f64, f64)| b.areas.iter().any(|ar| ar.rect.contains(x, y));
            if !walkable(a) && !walkable(e) {
                s.door_frame(a, e, z);
            }
            c += uniform(&mut s.rng, 3.0, 8.0);
        }
        wall_objects(s, &b, r, ai, z, 7.0, CORRIDOR_OBJECTS);
        s.ceiling_services(r, z);
    }

    let all = [0, 1, 2, 10, 11];
    let (normal, unmapped) = (Zones::new(&all, &all), Zones::new(&[1], &[2]));
    (b, g, SurveyPlan::Graph, QueryPlan::Graph, normal, unmapped)
}

fn offices(s: &mut Sources) -> SceneParts {
    let h = 3.5;
    let floors = 2;
    let mut b = Building::empty(floors, h);
    let mut g = NavGraph::default();
    let mut landings = Vec::new();
    let rooms_per_side = 10;
    for f in 0..floors {
        let z = f as f64 * h;
        let zone = f as u32;
        let corridor = area(
            &mut b,
            AreaKind::Corridor,
            Rect::new(0.0, -1.0, 40.0, 1.0),
            z,
            f,
            zone,
        );
        area(
            &mut b,
            AreaKind::Landing,
            Rect::new(40.0, -1.4, 41.5, 1.4),
            z,
            f,
            zone,
        );
        let mut prev = g.node(0.9, 0.0, z, zone);
        for k in 0..rooms_per_side {
            let x0 = 4.0 * k as f64;
            let j = g.node(x0 + 2.0, 0.0, z, zone);
            g.edge(prev, j, zone, Vec::new());
            prev = j;
            for side in [-1.0, 1.0] {
                let room = Rect::new(x0 + 0.1, side * 1.2, x0 + 3.9, side * 6.2);
                let ri = area(&mut b, AreaKind::Room, room, z, f, zone);
                area(
                    &mut b,
                    AreaKind::Door,
                    Rect::new(x0 + 1.55, side * 1.0, x0 + 2.45, side * 1.2),
                    z,
                    f,
                    zone,
                );
                let r = g.node(x0 + 2.0, side * 3.4, z, zone);
                g.edge(j, r, zone, vec![Vector3::new(x0 + 2.0, side * 1.1, z)]);
                // A loop around the room between the cabinet and the desk,
                // so that walks (and the survey) cover the whole office.
                let corners = [(1.0, 2.6), (1.0, 4.5), (3.0, 4.5), (3.0, 2.6)]
                    .map(|(dx, dy)| g.node(x0 + dx, side * dy, z, zone));
                g.edge(r, corners[0], zone, Vec::new());
                for w in corners.windows(2) {
                    g.edge(w[0], w[1], zone, Vec::new());
                }
                g.edge(corners[3], r, zone, Vec::new());
                // Furniture: a desk along the window, a cabinet by the door
                // (both obstacles), a chair, a computer; a radiator under
                // the window; the door's steel frame.
                let desk = Rect::new(x0 + 0.6, side * 5.2, x0 + 3.4, side * 6.0);
                b.obstacles.push(Obstacle {
                    rect: desk,
                    z0: z,
                    z1: z + 0.75,
                });
                let cabinet = Rect::new(x0 + 0.2, side * 1.4, x0 + 0.7, side * 2.0);
                b.obstacles.push(Obstacle {
                    rect: cabinet,
                    z0: z,
                    z1: z + 1.3,
                });
                let (dx, dy) = desk.centre();
                let (cx, cy) = cabinet.centre();
                let along = [0.8, 1.0, 1.0].map(|w| uniform(&mut s.rng, -w, w));
                s.movable(
                    "desk",
                    Vector3::new(dx + along[0], dy, z + 0.7),
                    4.0,
                    2.0,
                    ri,
                );
                s.movable("cabinet", Vector3::new(cx, cy, z + 0.65), 15.0, 8.0, ri);
                s.movable(
                    "chair",
                    Vector3::new(dx + along[1], side * 4.7, z + 0.4),
                    1.0,
                    0.5,
                    ri,
                );
                s.movable(
                    "computer",
                    Vector3::new(dx + along[2], dy, z + 0.3),
                    1.5,
                    0.5,
                    ri,
                );
                s.bar(
                    "radiator",
                    Vector3::new(x0 + 1.2, side * 6.1, z + 0.5),
                    Vector3::new(x0 + 2.8, side * 6.1, z + 0.5),
                    2,
                    6.0,
                    3.0,
                );
                s.door_frame((x0 + 1.55, side * 1.1), (x0 + 2.45, side * 1.1), z);
            }
        }
        let east = g.node(40.75, 0.0, z, zone);
        g.edge(prev, east, zone, Vec::new());
        landings.push(east);
        wall_objects(
            s,
            &b,
            Rect::new(0.0, -1.0, 40.0, 1.0),
            corridor,
            z,
            10.0,
            CORRIDOR_OBJECTS,
        );
        s.ceiling_services(Rect::new(0.0, -1.0, 40.0, 1.0), z);
    }
    let stairs_route = Staircase {
        x_start: 41.5,
        x_mid: 44.5,
        lane_a: (-1.4, -0.1),
        lane_b: (0.1, 1.4),
    }
    .build(&mut b, 0, 10, 0.0, h);
    g.edge(landings[0], landings[1], 10, stairs_route);

    let footprint = Rect::new(-0.5, -7.0, 47.0, 7.0);
    let stairwell = [Rect::new(41.5, -1.4, 46.0, 1.4)];
    for level in 0..=floors {
        let holes: &[Rect] = if level == 0 { &[] } else { &stairwell };
        s.slab(level as f64 * h, footprint, holes, 1.0, SLAB_SIGMA);
    }
    for i in 0..9 {
        for j in 0..6 {
            let (x, y) = (41.75 + 0.5 * i as f64, -1.15 + 0.5 * j as f64);
            if let Some(gz) = b.ground_near(x, y, h / 2.0) {
                s.object(
                    "stair rebar",
                    Vector3::new(x, y, gz - 0.1),
                    STAIR_SIGMA,
                    0.0,
                );
            }
        }
    }
    // Façade columns every 8 m, and columns where room walls meet the
    // corridor walls every 8 m.
    let top = floors as f64 * h;
    let mut placed = Vec::new();
    for y in [-6.6, 6.6, -1.3, 1.3] {
        column_line(
            s,
            &mut b,
            &mut placed,
            ((0.0, y), (40.0, y)),
            8.0,
            (0.0, top),
            COLUMN_SIGMA,
        );
    }
    for f in 0..floors {
        let zc = (f + 1) as f64 * h - 0.35;
        for y in [-6.6, 6.6, -1.3, 1.3] {
            s.bar(
                "beam",
                Vector3::new(0.0, y, zc),
                Vector3::new(40.0, y, zc),
                14,
                BEAM_SIGMA,
                BEAM_INDUCED,
            );
        }
        for k in 0..=5 {
            let x = 8.0 * k as f64;
            s.bar(
                "beam",
                Vector3::new(x, -6.6, zc),
                Vector3::new(x, 6.6, zc),
                4,
                BEAM_SIGMA,
                BEAM_INDUCED,
            );
        }
    }
    let all = [0, 1, 10];
    let (normal, unmapped) = (Zones::new(&all, &all), Zones::new(&[0], &[1]));
    (b, g, SurveyPlan::Graph, QueryPlan::Graph, normal, unmapped)
}

fn atrium(s: &mut Sources) -> SceneParts {
    let ceiling = 9.0;
    let mut b = Building::empty(1, ceiling);
    let hall = Rect::new(0.0, 0.0, 40.0, 30.0);
    area(&mut b, AreaKind::Hall, hall, 0.0, 0, 0);
    area(
        &mut b,
        AreaKind::Door,
        Rect::new(19.5, 30.0, 20.5, 32.0),
        0.0,
        0,
        2,
    );
    let wing = area(
        &mut b,
        AreaKind::Corridor,
        Rect::new(0.0, 32.0, 40.0, 34.5),
        0.0,
        0,
        1,
    );
    let mut g = NavGraph::default();
    let mut prev = g.node(1.0, 33.25, 0.0, 1);
    for k in 0..4 {
        let x0 = 10.0 * k as f64;
        let room = Rect::new(x0 + 0.1, 34.7, x0 + 9.9, 40.0);
        let ri = area(&mut b, AreaKind::Room, room, 0.0, 0, 1);
        area(
            &mut b,
            AreaKind::Door,
            Rect::new(x0 + 4.55, 34.5, x0 + 5.45, 34.7),
            0.0,
            0,
            1,
        );
        let j = g.node(x0 + 5.0, 33.25, 0.0, 1);
        g.edge(prev, j, 1, Vec::new());
        prev = j;
        let r = g.node(x0 + 5.0, 37.3, 0.0, 1);
        g.edge(j, r, 1, vec![Vector3::new(x0 + 5.0, 34.6, 0.0)]);
        s.door_frame((x0 + 4.55, 34.6), (x0 + 5.45, 34.6), 0.0);
        s.bar(
            "radiator",
            Vector3::new(x0 + 3.0, 39.9, 0.5),
            Vector3::new(x0 + 7.0, 39.9, 0.5),
            3,
            6.0,
            3.0,
        );
        for _ in 0..3 {
            let p = Vector3::new(
                uniform(&mut s.rng, x0 + 0.5, x0 + 9.5),
                uniform(&mut s.rng, 38.5, 39.7),
                0.7,
            );
            s.movable("desk", p, 4.0, 2.0, ri);
        }
        s.movable("cabinet", Vector3::new(x0 + 9.5, 35.2, 0.65), 15.0, 8.0, ri);
    }
    let end = g.node(39.0, 33.25, 0.0, 1);
    g.edge(prev, end, 1, Vec::new());
    wall_objects(
        s,
        &b,
        Rect::new(0.0, 32.0, 40.0, 34.5),
        wing,
        0.0,
        8.0,
        CORRIDOR_OBJECTS,
    );
    s.ceiling_services(Rect::new(0.0, 32.0, 40.0, 34.5), 0.0);

    // Structure: the hall's floor slab over a basement car park, the wing's
    // ceiling slab, a roof slab 9 m up, columns (interior ones are
    // obstacles), beams at the roof.
    let footprint = Rect::new(-1.0, -1.0, 41.0, 41.0);
    s.slab(0.0, footprint, &[], 1.0, 1.25 * SLAB_SIGMA);
    s.slab(3.5, Rect::new(-1.0, 31.0, 41.0, 41.0), &[], 1.0, SLAB_SIGMA);
    s.slab(
        ceiling,
        Rect::new(-1.0, -1.0, 41.0, 31.0),
        &[],
        1.0,
        SLAB_SIGMA,
    );
    for &x in &[8.0, 16.0, 24.0, 32.0] {
        for &y in &[7.5, 15.0, 22.5] {
            b.obstacles.push(Obstacle {
                rect: Rect::square(x, y, 0.6),
                z0: -1.0,
                z1: ceiling + 1.0,
            });
            s.column(x, y, -3.5, ceiling, 3.1, 1.2 * COLUMN_SIGMA);
        }
    }
    let mut placed = Vec::new();
    for (from, to) in [
        ((0.0, -0.5), (40.0, -0.5)),
        ((0.0, 30.5), (40.0, 30.5)),
        ((-0.5, 0.0), (-0.5, 30.0)),
        ((40.5, 0.0), (40.5, 30.0)),
        ((0.0, 34.6), (40.0, 34.6)),
    ] {
        column_line(
            s,
            &mut b,
            &mut placed,
            (from, to),
            8.0,
            (-3.5, ceiling),
            COLUMN_SIGMA,
        );
    }
    for &y in &[7.5, 15.0, 22.5] {
        s.bar(
            "beam",
            Vector3::new(0.0, y, ceiling - 0.4),
            Vector3::new(40.0, y, ceiling - 0.4),
            12,
            BEAM_SIGMA,
            BEAM_INDUCED,
        );
    }
    for &x in &[8.0, 16.0, 24.0, 32.0] {
        s.bar(
            "beam",
            Vector3::new(x, 0.0, ceiling - 0.4),
            Vector3::new(x, 30.0, ceiling - 0.4),
            9,
            BEAM_SIGMA,
            BEAM_INDUCED,
        );
    }
    // The car park's ceiling under the hall: beams along the column grid
    // 0.45 m below the floor, steel floor boxes for power on a 6 m grid,
    // and the south façade's steel mullions every 1.5 m.
    for &y in &[0.0, 7.5, 15.0, 22.5, 30.0] {
        s.bar(
            "beam",
            Vector3::new(-0.5, y, -0.45),
            Vector3::new(40.5, y, -0.45),
            14,
            BEAM_SIGMA,
            BEAM_INDUCED,
        );
    }
    for k in 0..=5 {
        let x = 8.0 * k as f64;
        s.bar(
            "beam",
            Vector3::new(x, -0.5, -0.45),
            Vector3::new(x, 30.5, -0.45),
            10,
            BEAM_SIGMA,
            BEAM_INDUCED,
        );
    }
    for i in 0..7 {
        for j in 0..5 {
            let p = Vector3::new(2.0 + 6.0 * i as f64, 3.0 + 6.0 * j as f64, -0.05);
            s.object("floor box", p, 5.0, 2.0);
        }
    }
    for i in 0..27 {
        let x = 0.5 + 1.5 * i as f64;
        s.bar(
            "mullion",
            Vector3::new(x, -0.35, 0.0),
            Vector3::new(x, -0.35, ceiling),
            3,
            5.0,
            5.0,
        );
    }
    // Cars parked in the basement, 3 m below the hall floor.
    for _ in 0..14 {
        let p = Vector3::new(
            uniform(&mut s.rng, 2.0, 38.0),
            uniform(&mut s.rng, 2.0, 28.0),
            -2.8,
        );
        s.object("car", p, 120.0, 60.0);
    }
    // Furniture of the hall: benches and planters' steel along the walls,
    // kiosks, vending machines, a reception desk.
    for (kind, n, sigma, induced, height) in [
        ("bench", 8, 8.0, 4.0, 0.4),
        ("kiosk", 2, 30.0, 15.0, 1.0),
        ("vending machine", 2, 50.0, 30.0, 0.9),
        ("reception desk", 1, 15.0, 8.0, 0.8),
    ] {
        for _ in 0..n {
            // Against a wall, 0.3–0.8 m outside the hall's walkable rectangle.
            let side = s.rng.random_range(0..4);
            let d = uniform(&mut s.rng, 0.3, 0.8);
            let (x, y) = match side {
                0 => (uniform(&mut s.rng, 2.0, 38.0), -d),
                1 => (uniform(&mut s.rng, 2.0, 38.0), 30.0 + d),
                2 => (-d, uniform(&mut s.rng, 2.0, 28.0)),
                _ => (40.0 + d, uniform(&mut s.rng, 2.0, 28.0)),
            };
            if b.areas.iter().any(|a| a.rect.contains(x, y)) {
                continue;
            }
            s.movable(kind, Vector3::new(x, y, height), sigma, induced, 0);
        }
    }
    // Lanes 1.25 m apart, walked without the weave (no point of the hall
    // is more than about 0.65 m from the survey), except on the column rows
    // (y = 7.5, 15, 22.5), which the lanes 1.25 m either side cover
    // (extra lanes 0.75 m from the columns made the map worse: the field
    // there is too rough for the paper's 1.3 m length scale). At
    // 2.5 m the GP map's error reached 4–8 µT between the lanes, where the
    // query walks (`examples/gp_diagnose.rs`).
    let lanes: Vec<f64> = (1..24)
        .map(|l| 1.25 * l as f64)
        .filter(|y| ![7.5, 15.0, 22.5].contains(y))
        .collect();
    let mut route = Vec::new();
    for (l, &y) in lanes.iter().enumerate() {
        let (a, c) = if l % 2 == 0 {
            (1.25, 38.75)
        } else {
            (38.75, 1.25)
        };
        route.push(Vector3::new(a, y, 0.0));
        route.push(Vector3::new(c, y, 0.0));
    }
    let (normal, unmapped) = (Zones::new(&[0], &[0]), Zones::new(&[0], &[1]));
    let query = QueryPlan::OpenHall {
        zone: 0,
        region: Rect::new(1.5, 1.5, 38.5, 28.5),
    };
    (b, g, SurveyPlan::Route(route), query, normal, unmapped)
}
