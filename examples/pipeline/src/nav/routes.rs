//! Ground-truth routes of a navigation leg, from the simulator's scene (no model, no map): the
//! shortest route of the rigid-world view (every object in the robot's body band an obstacle,
//! vegetation included, as the geometric baseline sees the world) and of the traversable view
//! (only what stops the robot: NTR objects and steep ground), both for a disc robot on an
//! 8-connected grid. A leg whose rigid-world route is missing or more than
//! [`RouteParams::detour_ratio`] times the traversable one is *vegetation-blocked*: only a
//! robot that knows it can push through vegetation takes the short way.

use forest_sim::{GROUND_FOOTPRINT_M, Scene};
use nalgebra::{Isometry3, Point2, Vector3};
use serde::{Deserialize, Serialize};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// How the ground truth classifies a leg.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalKind {
    /// The rigid-world route is missing or longer than the detour ratio allows.
    VegetationBlocked,
    /// Both views have a route of similar length.
    Open,
    /// Not even the traversable view has a route (the goal is enclosed by rigid objects).
    Unreachable,
}

impl GoalKind {
    /// The name in reports: `vegetation_blocked`, `open`, `unreachable`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::VegetationBlocked => "vegetation_blocked",
            Self::Open => "open",
            Self::Unreachable => "unreachable",
        }
    }
}

/// The two ground-truth routes of a leg and its kind.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LegRoutes {
    /// The classification.
    pub kind: GoalKind,
    /// Shortest rigid-world route, metres (`None`: none).
    pub rigid_m: Option<f64>,
    /// Shortest traversable route, metres (`None`: none).
    pub traversable_m: Option<f64>,
}

/// Parameters of the ground-truth routes.
#[derive(Clone, Debug, PartialEq)]
pub struct RouteParams {
    /// Grid cell, metres.
    pub resolution: f64,
    /// Radius of the disc robot: obstacles are inflated by it, metres.
    pub robot_radius_m: f64,
    /// Body band above the ground `[low, high]` whose objects are obstacles, metres (the
    /// geometric baseline's step and clearance heights).
    pub band_m: [f64; 2],
    /// A rigid-world route longer than this times the traversable one makes the leg
    /// vegetation-blocked.
    pub detour_ratio: f64,
}

/// The scene as two occupancy grids, inflated by the robot's radius.
pub struct TruthGrid {
    min: Point2<f64>,
    resolution: f64,
    nx: usize,
    ny: usize,
    /// Blocked in the rigid-world view (any object in the band, steep ground).
    rigid: Vec<bool>,
    /// Blocked in the traversable view (NTR objects in the band, steep ground).
    traversable: Vec<bool>,
    params: RouteParams,
}

impl TruthGrid {
    /// Rasterises `scene`: a cell is occupied in a view when an object of that view intersects
    /// the cell's column over the body band above the ground at the cell centre, or when the
    /// ground there is steeper than the robot climbs (over the ground truth's 1 m footprint);
    /// then every cell within the robot radius of an occupied one is blocked.
    pub fn new(scene: &Scene, params: RouteParams) -> Self {
        let (min, max) = scene.bounds();
        let r = params.resolution.max(1e-3);
        let nx = (((max.x - min.x) / r).ceil() as usize).max(1);
        let ny = (((max.y - min.y) / r).ceil() as usize).max(1);
        let centre =
            |i: usize, j: usize| (min.x + (i as f64 + 0.5) * r, min.y + (j as f64 + 0.5) * r);
        let terrain = scene.terrain();
        let mut rigid = vec![false; nx * ny];
        let mut traversable = vec![false; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = centre(i, j);
                if terrain.is_steep_for(x, y, GROUND_FOOTPRINT_M) {
                    rigid[j * nx + i] = true;
                    traversable[j * nx + i] = true;
                }
            }
        }
        let [lo, hi] = params.band_m;
        let half = Vector3::new(0.5 * r, 0.5 * r, 0.5 * (hi - lo).max(1e-3));
        let cell_of = |v: f64, origin: f64, n: usize| {
            (((v - origin) / r).floor().max(0.0) as usize).min(n - 1)
        };
        for (id, object) in scene.objects().iter().enumerate() {
            let Some((bmin, bmax)) = scene.object_bounds(id) else {
                continue;
            };
            let blocks = object.blocks_robot();
            for j in cell_of(bmin.y, min.y, ny)..=cell_of(bmax.y, min.y, ny) {
                for i in cell_of(bmin.x, min.x, nx)..=cell_of(bmax.x, min.x, nx) {
                    let k = j * nx + i;
                    if traversable[k] || (rigid[k] && !blocks) {
                        continue;
                    }
                    let (x, y) = centre(i, j);
                    let z = terrain.height(x, y) + 0.5 * (lo + hi);
                    if scene.object_intersects_box(id, &Isometry3::translation(x, y, z), &half) {
                        rigid[k] = true;
                        traversable[k] |= blocks;
                    }
                }
            }
        }
        Self {
            min,
            resolution: r,
            nx,
            ny,
            rigid: inflate(&rigid, nx, ny, params.robot_radius_m / r),
            traversable: inflate(&traversable, nx, ny, params.robot_radius_m / r),
            params,
        }
    }

    /// The cell holding `p`, if inside the grid.
    fn cell(&self, p: &Point2<f64>) -> Option<usize> {
        let i = ((p.x - self.min.x) / self.resolution).floor();
        let j = ((p.y - self.min.y) / self.resolution).floor();
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.nx && (j as usize) < self.ny)
            .then(|| j as usize * self.nx + i as usize)
    }

    /// Whether `p` is blocked in the rigid-world (`rigid`) or the traversable view; points
    /// outside the grid are blocked (for the tests of the rasterisation).
    #[cfg(test)]
    pub fn is_blocked(&self, p: &Point2<f64>, rigid: bool) -> bool {
        let grid = if rigid {
            &self.rigid
        } else {
            &self.traversable
        };
        self.cell(p).is_none_or(|k| grid[k])
    }

    /// Length of the shortest route from `from` to `to` in one view (metres, 8-connected
    /// moves of one or √2 cells, no corner cutting past a blocked cell), or `None`. Cells
    /// within the robot radius of `from` count as free, so a robot standing next to an
    /// obstacle can leave.
    pub fn route_m(&self, from: &Point2<f64>, to: &Point2<f64>, rigid: bool) -> Option<f64> {
        let grid = if rigid {
            &self.rigid
        } else {
            &self.traversable
        };
        let (start, goal) = (self.cell(from)?, self.cell(to)?);
        if grid[goal] {
            return None;
        }
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        let escape = (self.params.robot_radius_m / self.resolution).ceil() as i64 + 1;
        let (si, sj) = ((start % self.nx) as i64, (start / self.nx) as i64);
        let free = |i: i64, j: i64| {
            i >= 0
                && j >= 0
                && i < nx
                && j < ny
                && (!grid[(j * nx + i) as usize]
                    || ((i - si).pow(2) + (j - sj).pow(2) <= escape * escape))
        };
        // Dijkstra in integer units: 1000 per straight step, 1414 per diagonal.
        let mut dist = vec![u64::MAX; self.nx * self.ny];
        let mut heap = BinaryHeap::new();
        dist[start] = 0;
        heap.push(Reverse((0u64, start)));
        while let Some(Reverse((d, k))) = heap.pop() {
            if k == goal {
                return Some(d as f64 / 1000.0 * self.resolution);
            }
            if d > dist[k] {
                continue;
            }
            let (i, j) = ((k % self.nx) as i64, (k / self.nx) as i64);
            for (di, dj) in [
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let (a, b) = (i + di, j + dj);
                if !free(a, b) {
                    continue;
                }
                let diagonal = di != 0 && dj != 0;
                if diagonal && !(free(i + di, j) && free(i, j + dj)) {
                    continue;
                }
                let n = (b * nx + a) as usize;
                let nd = d + if diagonal { 1414 } else { 1000 };
                if nd < dist[n] {
                    dist[n] = nd;
                    heap.push(Reverse((nd, n)));
                }
            }
        }
        None
    }

    /// Both routes of the leg `from` → `to` and its kind.
    pub fn classify(&self, from: &Point2<f64>, to: &Point2<f64>) -> LegRoutes {
        let rigid_m = self.route_m(from, to, true);
        let traversable_m = self.route_m(from, to, false);
        let kind = match (rigid_m, traversable_m) {
            (_, None) => GoalKind::Unreachable,
            (None, Some(_)) => GoalKind::VegetationBlocked,
            (Some(g), Some(t)) if g > self.params.detour_ratio * t => GoalKind::VegetationBlocked,
            _ => GoalKind::Open,
        };
        LegRoutes {
            kind,
            rigid_m,
            traversable_m,
        }
    }
}

/// Every cell within `radius` cells (centre to centre) of a set cell, set.
fn inflate(grid: &[bool], nx: usize, ny: usize, radius: f64) -> Vec<bool> {
    let r = radius.max(0.0);
    let ri = r.floor() as i64;
    let offsets: Vec<(i64, i64)> = (-ri..=ri)
        .flat_map(|dj| (-ri..=ri).map(move |di| (di, dj)))
        .filter(|&(di, dj)| ((di * di + dj * dj) as f64) <= r * r + 1e-9)
        .collect();
    let mut out = grid.to_vec();
    for j in 0..ny as i64 {
        for i in 0..nx as i64 {
            if !grid[(j * nx as i64 + i) as usize] {
                continue;
            }
            for &(di, dj) in &offsets {
                let (a, b) = (i + di, j + dj);
                if a >= 0 && b >= 0 && a < nx as i64 && b < ny as i64 {
                    out[(b * nx as i64 + a) as usize] = true;
                }
            }
        }
    }
    out
}
