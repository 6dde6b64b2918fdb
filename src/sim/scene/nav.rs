//! The navigation graph of a building: ground points joined by walkable
//! straight (or, on stairs, polyline) connections, and the routes the
//! survey and the query take through it.

use crate::sim::building::{Building, Rect};
use crate::sim::random::uniform;
use nalgebra::Vector3;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// A node of the navigation graph: a ground point in walkable space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct NavNode {
    pub(super) position: Vector3<f64>,
    pub(super) zone: u32,
}

/// An edge: a straight (or, for stairs, polyline) walkable connection.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct NavEdge {
    pub(super) a: usize,
    pub(super) b: usize,
    pub(super) via: Vec<Vector3<f64>>,
    pub(super) zone: u32,
}

/// Where people can walk, as a graph of ground points.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct NavGraph {
    pub(super) nodes: Vec<NavNode>,
    pub(super) edges: Vec<NavEdge>,
}

impl NavGraph {
    pub(super) fn node(&mut self, x: f64, y: f64, z: f64, zone: u32) -> usize {
        self.nodes.push(NavNode {
            position: Vector3::new(x, y, z),
            zone,
        });
        self.nodes.len() - 1
    }

    pub(super) fn edge(&mut self, a: usize, b: usize, zone: u32, via: Vec<Vector3<f64>>) {
        self.edges.push(NavEdge { a, b, via, zone });
    }

    pub(super) fn edge_allowed(&self, e: &NavEdge, zones: &[u32]) -> bool {
        zones.contains(&e.zone)
            && zones.contains(&self.nodes[e.a].zone)
            && zones.contains(&self.nodes[e.b].zone)
    }

    /// Allowed edges at `n`, as `(edge, other end)`, in insertion order.
    pub(super) fn neighbours(&self, n: usize, zones: &[u32]) -> Vec<(usize, usize)> {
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
    pub(super) fn points(&self, e: usize, from: usize) -> Vec<Vector3<f64>> {
        let edge = &self.edges[e];
        let mut pts = vec![self.nodes[edge.a].position];
        pts.extend(edge.via.iter().copied());
        pts.push(self.nodes[edge.b].position);
        if from != edge.a {
            pts.reverse();
        }
        pts
    }

    pub(super) fn nodes_in(&self, zones: &[u32]) -> Vec<usize> {
        (0..self.nodes.len())
            .filter(|&n| {
                zones.contains(&self.nodes[n].zone) && !self.neighbours(n, zones).is_empty()
            })
            .collect()
    }

    /// A random walk on the graph from a random node, without turning back
    /// except at dead ends, at least `length` metres long.
    pub(super) fn random_route(
        &self,
        zones: &[u32],
        length: f64,
        rng: &mut ChaCha8Rng,
    ) -> Vec<Vector3<f64>> {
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
    pub(super) fn cover_route(&self, zones: &[u32]) -> Vec<Vector3<f64>> {
        let Some(&start) = self.nodes_in(zones).first() else {
            return Vec::new();
        };
        let mut used = vec![false; self.edges.len()];
        let mut seen = vec![false; self.nodes.len()];
        let mut route = vec![self.nodes[start].position];
        self.cover_from(start, zones, &mut used, &mut seen, &mut route);
        route
    }

    pub(super) fn cover_from(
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

/// Random straight legs through an open hall, each 6–25 m long, at 30–90°
/// to the x axis (the survey lanes), keeping 1 m from columns and walls.
pub(super) fn open_hall_route(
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
