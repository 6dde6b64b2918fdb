//! The `atrium` building (see the [module documentation](super)): an open
//! hall with columns over a car park, and an unmapped wing.

use super::nav::NavGraph;
use super::sources::*;
use super::{Layout, MAP_BAND, Plan, QueryPlan, SurveyPlan, Zones};
use crate::sim::building::{AreaKind, Building, Obstacle, Rect};
use crate::sim::random::uniform;
use crate::sim::walk::WalkStyle;
use nalgebra::Vector3;
use rand::RngExt;

pub(super) fn build(s: &mut Sources) -> Layout {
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
        legs: (6.0, 25.0),
        clearance: 1.0,
    };
    Layout {
        building: b,
        plan: Plan {
            graph: g,
            survey: SurveyPlan::Route(route),
            query,
            normal,
            unmapped,
            band: MAP_BAND,
            survey_style: WalkStyle::survey(),
            query_style: WalkStyle::query(),
        },
    }
}
