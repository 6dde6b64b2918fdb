//! The `lab` scene (see the [module documentation](super)): a 6 × 6 m
//! robot lab, mapped at one sensor height, with a second lab next door
//! that the map does not cover.
//!
//! It stands for the robot recordings the project is checked on and that
//! its own buildings are unlike: a small room, a sensor 0.3 m above a
//! reinforced floor, steel furniture along the walls, so that the field
//! varies steeply (per-axis σ ≈ 10 µT across the room, tens of µT near the
//! benches) and a 0.1 m lattice is needed to describe it.

use super::nav::NavGraph;
use super::sources::*;
use super::{Layout, Plan, QueryPlan, SurveyPlan, Zones};
use crate::sim::building::{AreaKind, Building, Rect};
use crate::sim::random::uniform;
use crate::sim::walk::WalkStyle;
use nalgebra::Vector3;
use rand::RngExt;

/// The robot's magnetometer height above the floor (m).
pub(super) const SENSOR_HEIGHT: f64 = 0.3;

/// The two labs: the mapped one (zone 0) and the one next door (zone 1).
const LABS: [Rect; 2] = [
    Rect {
        x0: 0.0,
        y0: 0.0,
        x1: 6.0,
        y1: 6.0,
    },
    Rect {
        x0: 7.5,
        y0: 0.0,
        x1: 13.5,
        y1: 6.0,
    },
];

pub(super) fn build(s: &mut Sources) -> Layout {
    let ceiling = 3.2;
    let mut b = Building::empty(1, ceiling);
    // The robot's sensor is low: areas hold it from 0.1 m up.
    b.sensor_band = (0.1, 2.4);
    let mut g = NavGraph::default();
    for (zone, lab) in LABS.iter().enumerate() {
        let zone = zone as u32;
        let ai = area(&mut b, AreaKind::Hall, *lab, 0.0, 0, zone);
        // A grid of waypoints 1.25 m apart, for walks in the lab next door
        // (the mapped lab's query crosses it in straight legs).
        let (nx, ny) = (4, 4);
        let mut ids = vec![vec![0usize; ny]; nx];
        for (i, col) in ids.iter_mut().enumerate() {
            for (j, id) in col.iter_mut().enumerate() {
                *id = g.node(
                    lab.x0 + 1.125 + 1.25 * i as f64,
                    lab.y0 + 1.125 + 1.25 * j as f64,
                    0.0,
                    zone,
                );
            }
        }
        for i in 0..nx {
            for j in 0..ny {
                if i + 1 < nx {
                    g.edge(ids[i][j], ids[i + 1][j], zone, Vec::new());
                }
                if j + 1 < ny {
                    g.edge(ids[i][j], ids[i][j + 1], zone, Vec::new());
                }
            }
        }
        furnish(s, *lab, ai);
    }
    // The floor slab right under the sensor: a finer, lighter mesh than an
    // office slab's (the robot's sensor is 0.33–0.5 m above the bars, so
    // each dipole stands for 0.25 m² of mesh), and the ceiling's.
    let footprint = Rect::new(-1.0, -1.0, 14.5, 7.0);
    s.slab(0.0, footprint, &[], 0.5, SLAB_SIGMA / 20.0);
    s.slab(ceiling, footprint, &[], 1.0, SLAB_SIGMA);
    let mut placed = Vec::new();
    for (from, to) in [
        ((-0.4, -0.4), (14.0, -0.4)),
        ((-0.4, 6.4), (14.0, 6.4)),
        ((-0.4, -0.4), (-0.4, 6.4)),
        ((6.75, -0.4), (6.75, 6.4)),
        ((13.9, -0.4), (13.9, 6.4)),
    ] {
        column_line(
            s,
            &mut b,
            &mut placed,
            (from, to),
            6.0,
            (-3.0, ceiling),
            COLUMN_SIGMA / 2.0,
        );
    }
    // Cable ducts in the floor across each lab.
    for lab in LABS {
        for k in 1..3 {
            let y = lab.y0 + 2.0 * k as f64;
            s.bar(
                "floor duct",
                Vector3::new(lab.x0, y, -0.02),
                Vector3::new(lab.x1, y, -0.02),
                6,
                3.0,
                2.0,
            );
        }
    }
    // The survey: a lawnmower over the mapped lab, lanes 0.4 m apart (a
    // robot's coverage run: ≈ 70 m of path over 36 m²).
    let lab = LABS[0];
    let mut route = Vec::new();
    // Lanes end 0.6 m from the walls, where the robot turns.
    let lanes = ((lab.y1 - lab.y0 - 1.2) / 0.4).round() as usize;
    for l in 0..=lanes {
        let y = lab.y0 + 0.6 + 0.4 * l as f64;
        let (a, c) = if l % 2 == 0 {
            (lab.x0 + 0.6, lab.x1 - 0.6)
        } else {
            (lab.x1 - 0.6, lab.x0 + 0.6)
        };
        route.push(Vector3::new(a, y, 0.0));
        route.push(Vector3::new(c, y, 0.0));
    }
    let (normal, unmapped) = (Zones::new(&[0], &[0]), Zones::new(&[0], &[1]));
    let query = QueryPlan::OpenHall {
        zone: 0,
        // Leg ends 0.8 m from the walls: a reversal there loops 0.4 m aside.
        region: lab.expand(-0.8),
        legs: (1.5, 5.0),
        clearance: 0.3,
    };
    Layout {
        building: b,
        plan: Plan {
            graph: g,
            survey: SurveyPlan::Route(route),
            query,
            normal,
            unmapped,
            band: (SENSOR_HEIGHT, SENSOR_HEIGHT),
            survey_style: WalkStyle::robot_survey(SENSOR_HEIGHT),
            query_style: WalkStyle::robot_query(SENSOR_HEIGHT),
        },
    }
}

/// Steel furniture against the walls of `lab` (just outside the robot's
/// free floor, so it never drives through it): benches, shelves, cabinets,
/// a robot arm's base, a tool trolley. Movable, so the `changed` mode moves
/// some of it, as shelves moved between two recording sessions.
fn furnish(s: &mut Sources, lab: Rect, area: usize) {
    for (kind, n, sigma, induced, height) in [
        ("bench", 3, 10.0, 5.0, 0.8),
        ("shelf", 3, 20.0, 10.0, 0.9),
        ("cabinet", 2, 15.0, 8.0, 0.6),
        ("arm base", 1, 12.0, 6.0, 0.2),
        ("trolley", 1, 6.0, 3.0, 0.5),
    ] {
        for _ in 0..n {
            let side = (s.rng.random_range(0..4u32), uniform(&mut s.rng, 0.2, 0.5));
            let (x, y) = match side {
                (0, d) => (uniform(&mut s.rng, lab.x0 + 0.5, lab.x1 - 0.5), lab.y0 - d),
                (1, d) => (uniform(&mut s.rng, lab.x0 + 0.5, lab.x1 - 0.5), lab.y1 + d),
                (2, d) => (lab.x0 - d, uniform(&mut s.rng, lab.y0 + 0.5, lab.y1 - 0.5)),
                (_, d) => (lab.x1 + d, uniform(&mut s.rng, lab.y0 + 0.5, lab.y1 - 0.5)),
            };
            s.movable(kind, Vector3::new(x, y, height), sigma, induced, area);
        }
    }
}
