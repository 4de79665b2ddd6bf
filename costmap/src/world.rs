//! A world-fixed navigation grid: robot-centric costmaps accumulated over the operating area,
//! with contact memory, and planning on it.

use nalgebra::{Point2, Point3};
use serde::{Deserialize, Serialize};

use crate::config::MAX_CELLS;
use crate::costmap::{CellState, Costmap, NAV2_INSCRIBED};
use crate::error::{CostmapError, Result};
use crate::planner::{PlannerConfig, plan_on_grid, reachable_cells};

/// How [`NavGrid::plan`] treats unknown and blocked cells.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridPlanConfig {
    /// Cost of a cell no costmap has covered (`inf` makes unseen space impassable; a finite
    /// value plans optimistically into it).
    pub unknown_cost: f32,
    /// Inscribed-lethal and collision cells within this distance of the robot cost the
    /// highest finite cost instead of being impassable, so that a robot close to an obstacle
    /// can leave, metres.
    pub escape_radius_m: f64,
}

impl Default for GridPlanConfig {
    fn default() -> Self {
        Self {
            unknown_cost: 5.0,
            escape_radius_m: 0.6,
        }
    }
}

/// A world-fixed 2D grid over an operating area holding the newest cost of every cell any
/// costmap has covered (NaN = never seen), the inscribed flags, and the cells near collision
/// points. It outlives the robot-centric local map, so a planner remembers what the robot saw
/// behind it.
///
/// # Frames
/// World frame, metres; cell `(col, row)` spans `origin + [col, col + 1) · resolution` in x
/// (rows in y).
///
/// # Examples
/// ```
/// use costmap::{GridPlanConfig, NavGrid, na::{Point2, Point3}};
/// let mut grid = NavGrid::new(Point2::new(0.0, 0.0), Point2::new(4.0, 4.0), 0.1, 11.0).unwrap();
/// // A collision point at (2, 2): the cells within 0.5 m are impassable.
/// grid.add_bump(&Point2::new(2.0, 2.0), 0.5);
/// let config = GridPlanConfig { unknown_cost: 1.0, ..GridPlanConfig::default() };
/// let goal = Point2::new(3.5, 2.0);
/// let path = grid.plan(&Point3::new(0.5, 2.0, 0.0), &goal, &config).unwrap().unwrap();
/// assert!(path.iter().all(|p| (p.x - 2.0).hypot(p.y - 2.0) > 0.5));
/// ```
#[derive(Clone, Debug)]
pub struct NavGrid {
    /// World x, y of cell (0, 0)'s minimum corner, metres.
    origin: [f64; 2],
    resolution: f64,
    cols: usize,
    rows: usize,
    cost: Vec<f32>,
    inscribed: Vec<bool>,
    bumped: Vec<bool>,
    /// The collision points and their radii, as [`NavGrid::add_bump`] was given them.
    bumps: Vec<(Point2<f64>, f64)>,
    /// The highest finite cell cost (given to cells the robot must be able to leave).
    max_cost: f32,
}

impl NavGrid {
    /// An all-unknown grid over the rectangle `min`..`max` (world frame, metres), snapped
    /// outwards to the `resolution` grid; `max_cost` is the highest finite cell cost
    /// ([`crate::CostmapConfig::max_cost`] of the costmaps it takes in).
    ///
    /// # Errors
    /// [`CostmapError::InvalidConfig`] for a non-finite or empty area, a non-positive
    /// resolution or more than [`MAX_CELLS`] cells.
    pub fn new(min: Point2<f64>, max: Point2<f64>, resolution: f64, max_cost: f32) -> Result<Self> {
        let (x0, y0, x1, y1) = (min.x, min.y, max.x, max.y);
        let valid = resolution.is_finite()
            && resolution > 0.0
            && [x0, y0, x1, y1].iter().all(|v| v.is_finite())
            && x1 > x0
            && y1 > y0;
        if !valid {
            return Err(CostmapError::InvalidConfig {
                field: "nav_grid.area",
                value: format!("({x0:?}, {y0:?})..({x1:?}, {y1:?}) at resolution {resolution:?}"),
                reason: "need a finite area with min < max and a finite resolution > 0".into(),
            });
        }
        let origin = [
            (x0 / resolution).floor() * resolution,
            (y0 / resolution).floor() * resolution,
        ];
        let cols = ((x1 - origin[0]) / resolution).ceil() as usize;
        let rows = ((y1 - origin[1]) / resolution).ceil() as usize;
        let n = cols
            .checked_mul(rows)
            .filter(|&n| n <= MAX_CELLS)
            .ok_or_else(|| CostmapError::InvalidConfig {
                field: "nav_grid.area",
                value: format!("({x0:?}, {y0:?})..({x1:?}, {y1:?}) at resolution {resolution:?}"),
                reason: format!("{cols} x {rows} cells exceeds {MAX_CELLS} cells"),
            })?;
        Ok(Self {
            origin,
            resolution,
            cols,
            rows,
            cost: vec![f32::NAN; n],
            inscribed: vec![false; n],
            bumped: vec![false; n],
            bumps: Vec::new(),
            max_cost,
        })
    }

    /// Columns and rows.
    pub fn shape(&self) -> (usize, usize) {
        (self.cols, self.rows)
    }

    /// Cell size, metres.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// `(col, row)` of the cell holding the world point `p` (x, y), if inside.
    pub fn cell_at(&self, p: &Point2<f64>) -> Option<(usize, usize)> {
        let c = ((p.x - self.origin[0]) / self.resolution).floor();
        let r = ((p.y - self.origin[1]) / self.resolution).floor();
        (c >= 0.0 && r >= 0.0 && (c as usize) < self.cols && (r as usize) < self.rows)
            .then_some((c as usize, r as usize))
    }

    /// World x, y of a cell's centre, metres.
    pub fn cell_center(&self, col: usize, row: usize) -> Point2<f64> {
        Point2::new(
            self.origin[0] + (col as f64 + 0.5) * self.resolution,
            self.origin[1] + (row as f64 + 0.5) * self.resolution,
        )
    }

    /// The cost of the cell holding the world point `p` (NaN unknown), if inside.
    pub fn cost_at(&self, p: &Point2<f64>) -> Option<f32> {
        self.cell_at(p).map(|(c, r)| self.cost[r * self.cols + c])
    }

    /// Whether the cell holding the world point `p` is near a collision point.
    pub fn bumped_at(&self, p: &Point2<f64>) -> bool {
        self.cell_at(p)
            .is_some_and(|(c, r)| self.bumped[r * self.cols + c])
    }

    /// Copies every known cell of `local` (observed or virtual) into the grid: the newest
    /// costmap wins.
    pub fn update(&mut self, local: &Costmap) {
        let nav2 = local.nav2_costs();
        for (i, (&cost, state)) in local.costs().iter().zip(local.states()).enumerate() {
            if *state == CellState::Unknown {
                continue;
            }
            let p = local.cell_center(i % local.cols(), i / local.cols());
            if let Some((c, r)) = self.cell_at(&p) {
                let j = r * self.cols + c;
                self.cost[j] = cost;
                self.inscribed[j] = nav2[i] == NAV2_INSCRIBED;
            }
        }
    }

    /// Makes the cells whose centre lies within `radius` of world `p` impassable (a collision
    /// point: the robot was stopped there).
    pub fn add_bump(&mut self, p: &Point2<f64>, radius: f64) {
        if !(p.x.is_finite() && p.y.is_finite() && radius.is_finite() && radius >= 0.0) {
            return;
        }
        let r = self.resolution;
        let span = |v: f64, o: f64, n: usize| {
            let lo = ((v - radius - o) / r).floor().max(0.0) as usize;
            let hi = (((v + radius - o) / r).ceil().max(0.0) as usize).min(n);
            lo..hi
        };
        for row in span(p.y, self.origin[1], self.rows) {
            for col in span(p.x, self.origin[0], self.cols) {
                if (self.cell_center(col, row) - p).norm() <= radius {
                    self.bumped[row * self.cols + col] = true;
                }
            }
        }
        self.bumps.push((*p, radius));
    }

    /// Whether `cell`, inside the escape radius, leads the robot at `robot` away from every
    /// collision point whose disc holds it: no nearer to that point than the robot is.
    fn leaves_bumps(&self, cell: &Point2<f64>, robot: &Point2<f64>) -> bool {
        self.bumps.iter().all(|(b, r)| {
            let d = (cell - b).norm();
            d > *r || d >= (robot - b).norm() - 1e-9
        })
    }

    /// The path (world frame, cell centres at the robot's z, the robot's cell left out) from
    /// `robot` to `goal`, or, when the goal cannot be reached, to the reachable cell nearest
    /// it; `None` when that is the robot's own cell or the robot is outside the grid. Unknown
    /// cells cost `config.unknown_cost`; inscribed-lethal cells within
    /// `config.escape_radius_m` of the robot cost the highest finite cost, and so do collision
    /// cells there that are no nearer to their collision point than the robot (the robot may
    /// leave a collision disc, not drive back into what stopped it); the others are
    /// impassable. Reachability and the path use the same moves ([`reachable_cells`],
    /// [`plan_on_grid`] without corner cutting).
    ///
    /// # Errors
    /// [`CostmapError::InvalidConfig`] for a negative or NaN `unknown_cost`.
    pub fn plan(
        &self,
        robot: &Point3<f64>,
        goal: &Point2<f64>,
        config: &GridPlanConfig,
    ) -> Result<Option<Vec<Point3<f64>>>> {
        if config.unknown_cost.is_nan() || config.unknown_cost < 0.0 {
            return Err(CostmapError::InvalidConfig {
                field: "unknown_cost",
                value: format!("{:?}", config.unknown_cost),
                reason: "must be ≥ 0 (inf: impassable)".into(),
            });
        }
        let robot_xy = robot.xy();
        let Some(start) = self.cell_at(&robot_xy) else {
            return Ok(None);
        };
        let may_escape = |i: usize| {
            let centre = self.cell_center(i % self.cols, i / self.cols);
            (centre - robot_xy).norm() <= config.escape_radius_m
                && (!self.bumped[i] || self.leaves_bumps(&centre, &robot_xy))
        };
        let grid: Vec<f32> = (0..self.cost.len())
            .map(|i| {
                let c = self.cost[i];
                let blocked = self.bumped[i] || (c.is_infinite() && self.inscribed[i]);
                if blocked && may_escape(i) {
                    self.max_cost.max(if c.is_finite() { c } else { 0.0 })
                } else if self.bumped[i] {
                    f32::INFINITY
                } else if c.is_nan() {
                    config.unknown_cost
                } else {
                    c
                }
            })
            .collect();
        let planner = PlannerConfig {
            unknown_cost: None,
            allow_corner_cutting: false,
        };
        let seen = reachable_cells(&grid, self.cols, self.rows, start, &planner)?;
        let target = match self.cell_at(goal) {
            Some((c, r)) if seen[r * self.cols + c] => (c, r),
            _ => {
                let mut best: Option<(f64, usize)> = None;
                for (i, _) in seen.iter().enumerate().filter(|(_, s)| **s) {
                    let d = (self.cell_center(i % self.cols, i / self.cols) - goal).norm();
                    if best.is_none_or(|(bd, _)| d < bd) {
                        best = Some((d, i));
                    }
                }
                let Some((_, i)) = best else {
                    return Ok(None);
                };
                (i % self.cols, i / self.cols)
            }
        };
        if target == start {
            return Ok(None);
        }
        let path = plan_on_grid(
            &grid,
            self.cols,
            self.rows,
            self.resolution,
            start,
            target,
            &planner,
        )?;
        Ok(path.map(|p| {
            p.cells
                .iter()
                .skip(1)
                .map(|&(c, r)| {
                    let p = self.cell_center(c, r);
                    Point3::new(p.x, p.y, robot.z)
                })
                .collect()
        }))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn nav_grid_plans_around_lethal_cells_to_the_nearest_reachable_cell() {
        let mut grid =
            NavGrid::new(Point2::new(0.0, 0.0), Point2::new(2.0, 2.0), 0.1, 11.0).unwrap();
        assert_eq!((grid.cols, grid.rows), (20, 20));
        grid.cost.iter_mut().for_each(|c| *c = 1.0);
        // A lethal ring (0.25 m <= d <= 0.4 m) around the goal: it cannot be reached.
        let goal = Point2::new(1.45, 1.45);
        for r in 0..20 {
            for c in 0..20 {
                let p = grid.cell_center(c, r);
                let d = (p.x - goal.x).hypot(p.y - goal.y);
                if (0.25..=0.4).contains(&d) {
                    grid.cost[r * 20 + c] = f32::INFINITY;
                }
            }
        }
        grid.add_bump(&Point2::new(0.85, 0.55), 0.2);
        let config = GridPlanConfig::default();
        let robot = Point3::new(0.25, 0.25, 0.3);
        let path = grid.plan(&robot, &goal, &config).unwrap().unwrap();
        // Brute force: the passable cells outside the ring and the bump, nearest the goal.
        let mut best = f64::INFINITY;
        for r in 0..20 {
            for c in 0..20 {
                let p = grid.cell_center(c, r);
                let d = (p.x - goal.x).hypot(p.y - goal.y);
                if d > 0.4 && !grid.bumped[r * 20 + c] {
                    best = best.min(d);
                }
            }
        }
        let end = path.last().unwrap();
        assert!(((end.x - goal.x).hypot(end.y - goal.y) - best).abs() < 1e-9);
        for p in &path {
            assert!(grid.cost_at(&p.xy()).unwrap().is_finite());
            assert!((p.x - 0.85).hypot(p.y - 0.55) > 0.2 - 1e-9, "{p:?}");
        }
        // Consecutive cells are neighbours.
        for w in path.windows(2) {
            assert!((w[0].x - w[1].x).abs() < 0.11 && (w[0].y - w[1].y).abs() < 0.11);
        }
        // Unknown cells are impassable without an unknown cost: walled in, no path.
        grid.cost.iter_mut().for_each(|c| *c = f32::NAN);
        let closed = GridPlanConfig {
            unknown_cost: f32::INFINITY,
            ..GridPlanConfig::default()
        };
        assert!(grid.plan(&robot, &goal, &closed).unwrap().is_none());
        assert!(grid.plan(&robot, &goal, &config).unwrap().is_some());
        assert!(NavGrid::new(Point2::new(0.0, 0.0), Point2::new(-1.0, 2.0), 0.1, 11.0).is_err());
        let nan = GridPlanConfig {
            unknown_cost: f32::NAN,
            ..GridPlanConfig::default()
        };
        assert!(grid.plan(&robot, &goal, &nan).is_err());
    }

    /// A robot that backed off 0.45 m from a collision point is still inside its 1 m disc:
    /// it may drive out of the disc, never back towards the point, even when the goal lies
    /// straight past it and crossing the disc would cost no more than going around (the
    /// highest cost is 1 here, the escape radius covers the whole disc).
    #[test]
    fn a_robot_inside_a_collision_disc_leaves_it_and_does_not_drive_back_in() {
        let mut grid =
            NavGrid::new(Point2::new(0.0, 0.0), Point2::new(6.0, 4.0), 0.1, 1.0).unwrap();
        grid.cost.iter_mut().for_each(|c| *c = 1.0);
        let bump = Point2::new(3.0, 2.0);
        grid.add_bump(&bump, 1.0);
        let robot = Point3::new(2.3, 2.05, 0.0);
        let goal = Point2::new(5.55, 2.05);
        let config = GridPlanConfig {
            escape_radius_m: 2.5,
            ..GridPlanConfig::default()
        };
        let path = grid.plan(&robot, &goal, &config).unwrap().unwrap();
        assert!(
            (path.last().unwrap().xy() - goal).norm() < 0.1,
            "reaches the goal"
        );
        // Inside the disc, no step is nearer the point than the robot (without the rule the
        // shortest path runs straight through it, 0.05 m from the point).
        let d0 = (robot.xy() - bump).norm();
        for p in &path {
            let d = (p.xy() - bump).norm();
            assert!(
                d > 1.0 || d >= d0 - 1e-9,
                "{p:?} at {d} from the point, robot at {d0}"
            );
        }
        // Around the disc, not through it: longer than the straight line.
        let length: f64 = path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        assert!(length > (goal - robot.xy()).norm() + 0.5, "{length}");
    }
}
