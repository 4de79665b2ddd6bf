//! Autonomous point-to-point navigation in the simulator (the paper's §V navigation
//! experiment, Table VII): the same robot, scene, start and goals, driven once with the
//! learned costmap and once with a purely geometric occupancy costmap (the rigid-world
//! baseline, the paper's NavStack), reporting success, time and distance per goal.
//!
//! # The two cost sources
//!
//! Both build a [`Costmap`] from the voxels with returns of the robot's own local map inside
//! the costmap window, through the same `costmap` pipeline (support surface, virtual cells,
//! cost `c(p̄)`, the same inflation) and the same A* planner; only p(TR) per voxel differs.
//!
//! - **Learned**: p(TR) of every voxel from the trained model ([`Estimator`]).
//! - **Geometric** (rigid world): a voxel column is an obstacle when it holds an *occupied*
//!   voxel (returns and log-odds > 0, p_occ > 0.5) higher than
//!   [`RigidWorldConfig::step_height_m`] above the local ground and at most
//!   [`RigidWorldConfig::clearance_height_m`] above it (the local ground is the lowest voxel with
//!   returns in the column's `(2r+1)²` neighbourhood, r = [`RigidWorldConfig::ground_radius_cells`],
//!   so the ground hidden under a stem still counts). Every voxel of an obstacle column gets
//!   p = 0 (lethal), every other voxel p = 1. Grass, bushes and saplings are obstacles to it
//!   exactly as trunks are: the rigid-world assumption.
//!
//! # The loop
//!
//! Each cost source starts a fresh simulator on the same scene at the scene's start (no pose
//! drift by default, so the goals, given in the world frame, stay where they are) with an
//! empty local map (the run's `VoxMapConfig`) that every sweep is integrated into while the
//! robot drives. The robot stands for [`NavConfig::warmup_s`] to map its surroundings, then
//! per goal, every [`NavConfig::replan_period_s`] of sim time (and whenever the path follower
//! reached its path's end or stopped):
//!
//! 1. the costmap of the window around the robot (the run's `CostmapConfig`, 10 × 10 m), when
//!    the last is [`NavConfig::costmap_period_s`] old;
//! 2. its known cells are copied into the [`NavGrid`], a world-fixed grid over the operating
//!    area (the scene less [`NavConfig::geofence_margin_m`]) holding the newest cost of every
//!    cell the robot has seen, so the planner remembers what left the robot-centric window;
//! 3. A* on the grid to the goal: unknown cells cost [`NavConfig::unknown_cost`] (optimistic
//!    planning into unseen space); cells near a collision point ([`NavConfig::bump_memory`])
//!    are impassable; inscribed or collision cells within [`NavConfig::escape_radius_m`] of
//!    the robot stay passable at the highest cost, so a robot close to an obstacle can leave.
//!    When the goal cannot be reached (enclosed by lethal cells, or unknown cells made
//!    impassable) the **sub-goal** is the reachable cell nearest the goal;
//! 4. the simulator's path follower drives the path.
//!
//! A robot-centric window alone (planning to the window cell nearest a far goal) was tried
//! first: its sub-goal jumped as the window moved and the robot turned back and forth, so the
//! window feeds the grid instead. After a collision (the follower stops) the robot backs off
//! for [`NavConfig::recovery_s`] and replans; when the simulator refuses its motion without one
//! (the body's side or rear against an obstacle while turning) it creeps forward, the next
//! time backs off. A goal ends with success when the true base_link is within
//! [`NavConfig::goal_tolerance_m`] of it, or fails with a [`Failure`]: `timeout`
//! ([`NavConfig::goal_timeout_s`] of sim time), `stuck` (less than
//! [`NavConfig::stuck_distance_m`] driven in the last [`NavConfig::stuck_window_s`]),
//! `no_progress` (not [`NavConfig::progress_m`] closer to the goal within the last
//! [`NavConfig::progress_window_s`]) or `no_path` ([`NavConfig::no_path_limit`] replans in a
//! row found no cell closer to the goal than the robot's own). The robot then goes on to the
//! next goal from where it is, keeping its map. The simulator's physics stops the robot at
//! every rigid (NTR) object and lets it push through pliable vegetation, so a planner that
//! refuses to enter grass and one that pushes through it take different routes.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use costmap::{
    Costmap, CostmapBuilder, CostmapConfig, GridPlanConfig, InflationConfig, NavGrid,
    RigidWorldConfig, TeVoxel, rigid_world_probs,
};
use forest_sim::{
    CollisionState, DriftConfig, Driver, PathStatus, Scene, SimConfig, Simulator, VelocityCommand,
};
use nalgebra::{Isometry3, Point2, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use voxmap::{VoxMapConfig, VoxelMap};

use trav_pipeline::Estimator;
use trav_pipeline::estimator::map_voxels;
use trav_pipeline::recording::RobotBoxes;

/// Autonomous navigation: goals, the loop's timing, failure detection and the baseline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NavConfig {
    /// Navigate after `run` (simulator runs only).
    pub enabled: bool,
    /// Goals per cost source; with [`return_to_start`](Self::return_to_start) and two or more,
    /// the last is the start (the closed loop start → w1 → w2 → start of the default).
    pub goals: usize,
    /// The last goal is the start.
    pub return_to_start: bool,
    /// Distance of a sampled goal from the previous one (the start for the first), metres
    /// `[min, max]`; every goal is also at least `min` from the start and the other goals.
    pub goal_distance_m: [f64; 2],
    /// A goal counts as reached when the true base_link is this close (x, y), metres.
    pub goal_tolerance_m: f64,
    /// No object that stops the robot within this distance of a sampled goal (a square of
    /// this half side, up to the robot's height), metres.
    pub goal_clearance_m: f64,
    /// Sampled goals keep this distance from the scene's edge, metres.
    pub goal_edge_margin_m: f64,
    /// Steepest ground at and around a sampled goal, degrees.
    pub goal_max_slope_deg: f64,
    /// Random draws per goal before goal sampling gives up.
    pub goal_attempts: usize,
    /// Seed of the goal sampling (`run` adds its `--seed`).
    pub seed: u64,
    /// Sim time the robot stands mapping before the first goal, seconds.
    pub warmup_s: f64,
    /// Replanning period, sim seconds.
    pub replan_period_s: f64,
    /// A replan builds a fresh costmap (p(TR) of the window's voxels) into the grid when the
    /// last one is at least this old, sim seconds (model inference is the expensive part;
    /// between them the robot plans on the grid as it is).
    pub costmap_period_s: f64,
    /// Sim time after which a goal fails with `timeout`, seconds.
    pub goal_timeout_s: f64,
    /// A goal fails with `stuck` when the robot drove less than
    /// [`stuck_distance_m`](Self::stuck_distance_m) in this much sim time, seconds.
    pub stuck_window_s: f64,
    /// See [`stuck_window_s`](Self::stuck_window_s), metres.
    pub stuck_distance_m: f64,
    /// A goal fails with `no_progress` when the robot's best distance from it did not shrink
    /// by [`progress_m`](Self::progress_m) in this much sim time (it drives, but in circles
    /// or away), seconds.
    pub progress_window_s: f64,
    /// See [`progress_window_s`](Self::progress_window_s), metres.
    pub progress_m: f64,
    /// Length of a recovery manoeuvre, sim seconds: backing off after a collision or when no
    /// path is found; creeping forward, then backing off, when the simulator refused the
    /// robot's motion for [`blocked_s`](Self::blocked_s) without a front collision (its side or
    /// rear against an obstacle while turning).
    pub recovery_s: f64,
    /// Speed of a recovery manoeuvre, m/s.
    pub recovery_speed: f64,
    /// See [`recovery_s`](Self::recovery_s), sim seconds.
    pub blocked_s: f64,
    /// Replans in a row without a path towards the goal before it fails with `no_path`.
    pub no_path_limit: usize,
    /// Cost of unknown cells for the planner; `inf` makes them impassable (then a far goal is
    /// approached through the reachable known cell nearest it).
    pub unknown_cost: f32,
    /// Inscribed cells within this distance of the robot stay passable (at the highest cost)
    /// so that a robot close to an obstacle can leave, metres.
    pub escape_radius_m: f64,
    /// Inflation around lethal cells for navigation (replaces the costmap config's; `None`
    /// keeps it). Both cost sources use the same.
    pub inflation: Option<InflationConfig>,
    /// The navigation grid covers the scene's bounds less this margin (the operating area, a
    /// geofence: the simulator's edge stops the robot, whose body reaches 0.8 m behind
    /// base_link), metres.
    pub geofence_margin_m: f64,
    /// Remember where the robot collided (the collision box's centre, as a bumper would
    /// report it): cells within [`bump_radius_m`](Self::bump_radius_m) of such a point are
    /// impassable for the rest of the run. Both cost sources get it.
    pub bump_memory: bool,
    /// See [`bump_memory`](Self::bump_memory), metres. 1 m: the obstacles a learned costmap
    /// misses are mostly dense bushes up to 0.9 m in radius, and a smaller disc sent the robot
    /// into the same bush again (measured over 45 goals with `ohm` models: 0.5 m reached 21,
    /// 1 m 31; see examples/pipeline/README.md).
    pub bump_radius_m: f64,
    /// Lidar columns per sweep while navigating (`None`: the run's).
    pub lidar_columns: Option<usize>,
    /// Pose-estimate drift while navigating (off by default: the goals are in the world frame
    /// and the comparison is about the costmaps, not the localisation).
    pub drift: bool,
    /// Run the learned cost source.
    pub learned: bool,
    /// Run the geometric baseline.
    pub geometric: bool,
    /// The geometric baseline's parameters.
    pub baseline: RigidWorldConfig,
}

impl Default for NavConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            goals: 3,
            return_to_start: true,
            goal_distance_m: [7.0, 12.0],
            goal_tolerance_m: 0.5,
            goal_clearance_m: 0.8,
            goal_edge_margin_m: 2.0,
            goal_max_slope_deg: 15.0,
            goal_attempts: 2000,
            seed: 7,
            warmup_s: 1.0,
            replan_period_s: 1.0,
            costmap_period_s: 2.0,
            goal_timeout_s: 60.0,
            stuck_window_s: 10.0,
            stuck_distance_m: 0.3,
            progress_window_s: 30.0,
            progress_m: 0.5,
            recovery_s: 1.5,
            recovery_speed: 0.3,
            blocked_s: 0.5,
            no_path_limit: 3,
            unknown_cost: 5.0,
            escape_radius_m: 0.6,
            inflation: Some(InflationConfig {
                inflation_radius: 1.2,
                cost_scaling_factor: 3.0,
                inscribed_radius: 0.5,
            }),
            geofence_margin_m: 0.9,
            bump_memory: true,
            bump_radius_m: 1.0,
            lidar_columns: Some(600),
            drift: false,
            learned: true,
            geometric: true,
            baseline: RigidWorldConfig::default(),
        }
    }
}

fn check(ok: bool, field: &str, value: impl std::fmt::Debug, reason: &str) -> Result<()> {
    if ok {
        Ok(())
    } else {
        bail!("nav.{field} = {value:?}: {reason}")
    }
}

impl NavConfig {
    /// How the navigation grid plans (unknown cells, escape radius).
    pub fn grid_plan(&self) -> GridPlanConfig {
        GridPlanConfig {
            unknown_cost: self.unknown_cost,
            escape_radius_m: self.escape_radius_m,
        }
    }

    /// Checks every field; the error names the first bad one (`nav.field = value: reason`).
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let non_neg = |v: f64| v.is_finite() && v >= 0.0;
        let [d0, d1] = self.goal_distance_m;
        check(
            pos(d0) && d1.is_finite() && d1 >= d0,
            "goal_distance_m",
            self.goal_distance_m,
            "need 0 < min <= max, finite",
        )?;
        for (field, v) in [
            ("goal_tolerance_m", self.goal_tolerance_m),
            ("replan_period_s", self.replan_period_s),
            ("costmap_period_s", self.costmap_period_s),
            ("goal_timeout_s", self.goal_timeout_s),
            ("stuck_window_s", self.stuck_window_s),
            ("progress_window_s", self.progress_window_s),
            ("recovery_speed", self.recovery_speed),
            ("blocked_s", self.blocked_s),
            ("baseline.step_height_m", self.baseline.step_height_m),
        ] {
            check(pos(v), field, v, "must be a finite number > 0")?;
        }
        for (field, v) in [
            ("goal_clearance_m", self.goal_clearance_m),
            ("goal_edge_margin_m", self.goal_edge_margin_m),
            ("warmup_s", self.warmup_s),
            ("stuck_distance_m", self.stuck_distance_m),
            ("progress_m", self.progress_m),
            ("recovery_s", self.recovery_s),
            ("escape_radius_m", self.escape_radius_m),
            ("geofence_margin_m", self.geofence_margin_m),
            ("bump_radius_m", self.bump_radius_m),
        ] {
            check(non_neg(v), field, v, "must be a finite number >= 0")?;
        }
        check(
            self.goal_max_slope_deg.is_finite() && (0.0..90.0).contains(&self.goal_max_slope_deg),
            "goal_max_slope_deg",
            self.goal_max_slope_deg,
            "must be in [0, 90)",
        )?;
        check(
            self.goal_attempts > 0,
            "goal_attempts",
            self.goal_attempts,
            "must be >= 1",
        )?;
        check(
            self.no_path_limit > 0,
            "no_path_limit",
            self.no_path_limit,
            "must be >= 1",
        )?;
        check(
            self.unknown_cost >= 0.0,
            "unknown_cost",
            self.unknown_cost,
            "must be a number >= 0 (inf: impassable)",
        )?;
        if let Some(n) = self.lidar_columns {
            check(n > 0, "lidar_columns", n, "must be >= 1")?;
        }
        let b = &self.baseline;
        check(
            b.clearance_height_m.is_finite() && b.clearance_height_m > b.step_height_m,
            "baseline.clearance_height_m",
            b.clearance_height_m,
            "must exceed baseline.step_height_m",
        )?;
        if let Some(i) = &self.inflation {
            check(
                pos(i.inflation_radius)
                    && non_neg(i.inscribed_radius)
                    && i.inscribed_radius <= i.inflation_radius
                    && non_neg(i.cost_scaling_factor),
                "inflation",
                i,
                "need 0 <= inscribed_radius <= inflation_radius, inflation_radius > 0, cost_scaling_factor >= 0",
            )?;
        }
        Ok(())
    }
}

/// Where p(TR) comes from.
#[derive(Clone, Copy)]
pub enum CostSource<'a> {
    /// The trained model's p(TR) for every voxel, from the pipeline's estimator.
    Learned(&'a Estimator),
    /// The rigid-world occupancy baseline (see the module docs).
    Geometric,
}

impl CostSource<'_> {
    /// `learned` or `geometric`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Learned(_) => "learned",
            Self::Geometric => "geometric",
        }
    }
}

/// Everything but the cost source that defines a navigation experiment.
#[derive(Clone)]
pub struct NavSetup {
    /// Robot, lidar, path follower and seed of the simulated runs (`scene` is ignored; drift
    /// and lidar columns are overridden by the [`NavConfig`]).
    pub sim: SimConfig,
    /// The scene.
    pub scene: Arc<Scene>,
    /// The robot's local map.
    pub map: VoxMapConfig,
    /// The costmap (its inflation is replaced by [`NavConfig::inflation`] when that is set).
    pub costmap: CostmapConfig,
}

/// Why a goal failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Failure {
    /// Not reached within the per-goal timeout.
    Timeout,
    /// Not moving: less than `stuck_distance_m` driven within the stuck window.
    Stuck,
    /// Moving without getting closer: the best distance from the goal did not shrink within
    /// the progress window.
    NoProgress,
    /// Replans in a row found no way towards the goal.
    NoPath,
}

/// One goal of one cost source.
#[derive(Clone, Debug, Serialize)]
pub struct GoalRow {
    /// Goal number (from 0).
    pub goal: usize,
    /// Goal position (world x, y), metres.
    pub target: [f64; 2],
    /// Straight-line distance from where the robot started this goal, metres.
    pub straight_m: f64,
    /// Reached within the tolerance.
    pub success: bool,
    /// Sim time spent on this goal, seconds.
    pub time_s: f64,
    /// Distance driven (true), metres.
    pub distance_m: f64,
    /// Distance from the goal at the end, metres.
    pub final_distance_m: f64,
    /// Collisions (rising edges of the collision flag).
    pub collisions: usize,
    /// Steps with the collision flag set.
    pub collision_steps: usize,
    /// Replans.
    pub replans: usize,
    /// Recovery manoeuvres (backing off or creeping forward).
    pub recoveries: usize,
    /// Why it failed, if it did.
    pub failure: Option<Failure>,
    /// Wall time, seconds.
    pub wall_s: f64,
}

/// Totals of one cost source over its goals.
#[derive(Clone, Debug, Default, Serialize)]
pub struct NavTotals {
    /// Goals attempted.
    pub goals: usize,
    /// Goals reached.
    pub reached: usize,
    /// Sim time, seconds.
    pub time_s: f64,
    /// Distance driven, metres.
    pub distance_m: f64,
    /// Collisions.
    pub collisions: usize,
    /// Wall time (mapping, costmaps, planning and the simulator), seconds.
    pub wall_s: f64,
    /// Wall time of the p(TR) estimates (model inference or the geometric rule), seconds.
    pub estimate_s: f64,
}

/// The run of one cost source.
#[derive(Clone, Debug, Serialize)]
pub struct SourceRun {
    /// `learned` or `geometric`.
    pub source: String,
    /// Per goal.
    pub goals: Vec<GoalRow>,
    /// Totals.
    pub totals: NavTotals,
}

/// The navigation experiment: the same goals for every cost source.
#[derive(Clone, Debug, Serialize)]
pub struct NavReport {
    /// Robot start (world x, y), metres.
    pub start: [f64; 2],
    /// The goals, in order.
    pub goals: Vec<[f64; 2]>,
    /// One run per cost source.
    pub sources: Vec<SourceRun>,
    /// The configuration.
    pub config: NavConfig,
}

/// What `run` did about navigation, for `report.json` (`navigation`).
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum Navigation {
    /// The experiment ran.
    Done(Box<NavReport>),
    /// It did not, and why.
    Skipped {
        /// The reason (e.g. a recording has no simulator to drive).
        skipped: String,
    },
}

impl Failure {
    /// The name in `report.json`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Timeout => "timeout",
            Self::Stuck => "stuck",
            Self::NoProgress => "no_progress",
            Self::NoPath => "no_path",
        }
    }
}

impl Navigation {
    /// A small HTML section: per cost source and goal, success, time, distance, collisions
    /// (the paper's Table VII), and the totals.
    pub fn html(&self) -> String {
        use std::fmt::Write;
        let mut h =
            String::from("<h3>Point-to-point navigation (learned vs geometric costmap)</h3>");
        let report = match self {
            Self::Skipped { skipped } => {
                let text = skipped
                    .replace('&', "&amp;")
                    .replace('<', "&lt;")
                    .replace('>', "&gt;");
                let _ = write!(h, "<p>Skipped: {text}</p>");
                return h;
            }
            Self::Done(r) => r,
        };
        let _ = write!(
            h,
            "<p>Start ({:.1}, {:.1}) m; goals: {}.</p>",
            report.start[0],
            report.start[1],
            report
                .goals
                .iter()
                .map(|g| format!("({:.1}, {:.1})", g[0], g[1]))
                .collect::<Vec<_>>()
                .join(", ")
        );
        h.push_str(
            "<table><tr><th>costmap</th><th>goal</th><th>straight (m)</th><th>success</th>\
             <th>time (s)</th><th>distance (m)</th><th>collisions</th><th>replans</th>\
             <th>failure</th></tr>",
        );
        for s in &report.sources {
            for g in &s.goals {
                let _ = write!(
                    h,
                    "<tr><td>{}</td><td>{}</td><td>{:.1}</td><td>{}</td><td>{:.1}</td><td>{:.1}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                    s.source,
                    g.goal,
                    g.straight_m,
                    if g.success { "yes" } else { "no" },
                    g.time_s,
                    g.distance_m,
                    g.collisions,
                    g.replans,
                    g.failure.map_or("", |f| f.as_str()),
                );
            }
            let t = &s.totals;
            let _ = write!(
                h,
                "<tr><th>{}</th><th>all</th><th></th><th>{}/{}</th><th>{:.1}</th><th>{:.1}</th><th>{}</th><th></th><th>{:.0} s wall</th></tr>",
                s.source, t.reached, t.goals, t.time_s, t.distance_m, t.collisions, t.wall_s
            );
        }
        h.push_str("</table>");
        h
    }
}

/// Samples `config.goals` goals on `scene`: each `goal_distance_m` from the previous one (the
/// start first) and at least the smaller distance from every earlier goal and the start, inside the scene by `goal_edge_margin_m`, on ground no steeper than
/// `goal_max_slope_deg` around it, with no object that stops the robot within
/// `goal_clearance_m` (up to `robot_height` metres above the ground); the last is the start
/// with `return_to_start`. Deterministic for a seed.
pub fn sample_goals(
    scene: &Scene,
    config: &NavConfig,
    robot_height: f64,
    seed: u64,
) -> Result<Vec<[f64; 2]>> {
    config.validate()?;
    let [sx, sy, _] = scene.start();
    let sampled = if config.return_to_start && config.goals >= 2 {
        config.goals - 1
    } else {
        config.goals
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut goals = Vec::with_capacity(config.goals);
    let mut prev = [sx, sy];
    let [d0, d1] = config.goal_distance_m;
    for i in 0..sampled {
        let mut found = None;
        for _ in 0..config.goal_attempts {
            let d = if d1 > d0 {
                rng.random_range(d0..d1)
            } else {
                d0
            };
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let g = [prev[0] + d * a.cos(), prev[1] + d * a.sin()];
            // Every leg of the loop is a real one: no goal near an earlier goal or the start.
            let spread = goals
                .iter()
                .chain(std::iter::once(&[sx, sy]))
                .all(|p: &[f64; 2]| (p[0] - g[0]).hypot(p[1] - g[1]) >= d0);
            if spread && goal_is_free(scene, config, robot_height, g) {
                found = Some(g);
                break;
            }
        }
        let Some(g) = found else {
            bail!(
                "nav: no free goal {i} at {:?} m from ({:.1}, {:.1}) after {} draws (scene too \
                 small or too cluttered for nav.goal_distance_m / goal_clearance_m / goal_edge_margin_m)",
                config.goal_distance_m,
                prev[0],
                prev[1],
                config.goal_attempts
            );
        };
        goals.push(g);
        prev = g;
    }
    if goals.len() < config.goals {
        goals.push([sx, sy]);
    }
    Ok(goals)
}

/// Whether `g` is a valid goal (see [`sample_goals`]).
fn goal_is_free(scene: &Scene, config: &NavConfig, robot_height: f64, g: [f64; 2]) -> bool {
    let [x0, y0, x1, y1] = scene.bounds();
    let m = config.goal_edge_margin_m;
    if !(g[0] >= x0 + m && g[0] <= x1 - m && g[1] >= y0 + m && g[1] <= y1 - m) {
        return false;
    }
    let terrain = scene.terrain();
    let max_slope = config.goal_max_slope_deg.to_radians();
    let c = config.goal_clearance_m;
    let probes = [[0.0, 0.0], [c, 0.0], [-c, 0.0], [0.0, c], [0.0, -c]];
    if probes
        .iter()
        .any(|p| terrain.slope(g[0] + p[0], g[1] + p[1]) > max_slope)
    {
        return false;
    }
    let ground = terrain.height(g[0], g[1]);
    let half = 0.5 * robot_height;
    let pose = Isometry3::translation(g[0], g[1], ground + half);
    scene
        .blockers_intersecting_box(&pose, &Vector3::new(c.max(1e-3), c.max(1e-3), half))
        .is_empty()
}

/// One navigating robot: simulator, local map, costmap builder.
struct Robot<'a> {
    sim: Simulator,
    map: VoxelMap,
    builder: CostmapBuilder,
    config: &'a NavConfig,
    source: CostSource<'a>,
    grid: NavGrid,
    /// Sim time of the newest costmap in the grid.
    costmap_time: Option<f64>,
    /// Centre of the collision box in base_link.
    bumper: Vector3<f64>,
    estimate_s: f64,
}

/// A replan's outcome.
enum Planned {
    /// A path (world frame, robot cell excluded).
    Path(Vec<Point3<f64>>),
    /// No cell towards the goal.
    None,
}

impl<'a> Robot<'a> {
    fn new(setup: &NavSetup, config: &'a NavConfig, source: CostSource<'a>) -> Result<Self> {
        let mut sim_config = setup.sim.clone();
        if !config.drift {
            sim_config.drift = DriftConfig::none();
        }
        if let Some(c) = config.lidar_columns {
            sim_config.lidar.columns = c;
        }
        let sim = Simulator::with_scene(sim_config, setup.scene.clone())
            .context("navigation simulator")?;
        let map = VoxelMap::new(setup.map.clone()).context("navigation local map")?;
        let mut costmap = setup.costmap.clone();
        costmap.resolution = setup.map.resolution;
        if let Some(i) = &config.inflation {
            costmap.inflation = Some(i.clone());
        }
        let builder = costmap.build().context("navigation costmap config")?;
        let m = config.geofence_margin_m;
        let [x0, y0, x1, y1] = setup.scene.bounds();
        let grid = NavGrid::new(
            Point2::new(x0 + m, y0 + m),
            Point2::new(x1 - m, y1 - m),
            setup.map.resolution,
            builder.config().max_cost(),
        )?;
        let bumper = RobotBoxes::of_simulation(&setup.sim.robot)
            .collision_box
            .center()
            .coords;
        Ok(Self {
            sim,
            map,
            builder,
            config,
            source,
            grid,
            costmap_time: None,
            bumper,
            estimate_s: 0.0,
        })
    }

    fn truth_xy(&self) -> [f64; 2] {
        let t = &self.sim.pose().truth.translation;
        [t.x, t.y]
    }

    fn estimated(&self) -> Point3<f64> {
        Point3::from(self.sim.pose().estimated.translation.vector)
    }

    /// One simulator step, its sweep integrated; whether the collision flag is set (then the
    /// collision box's centre joins the collision points with `bump_memory`).
    fn step(&mut self) -> bool {
        let step = self.sim.step();
        let robot = Point3::from(step.pose.estimated.translation.vector);
        self.map.set_center(&robot);
        self.map
            .integrate(&trav_pipeline::source::sweep_rays(&step.sweep));
        let collided = step.pose.collision == CollisionState::Collision;
        if collided && self.config.bump_memory {
            let p = step.pose.estimated * Point3::from(self.bumper);
            self.grid.add_bump(&p.xy(), self.config.bump_radius_m);
        }
        collided
    }

    /// The costmap around the robot, or `None` while the window holds no voxel.
    fn costmap(&mut self) -> Result<Option<Costmap>> {
        let robot = self.estimated();
        let c = self.builder.config();
        let min = robot + Vector3::from(c.window_min);
        let max = robot + Vector3::from(c.window_max);
        let voxels = map_voxels(&self.map, &min, &max);
        if voxels.is_empty() {
            return Ok(None);
        }
        let t = Instant::now();
        let probs = match self.source {
            CostSource::Learned(estimator) => estimator.predict(&voxels)?,
            CostSource::Geometric => {
                rigid_world_probs(&voxels, self.map.resolution(), &self.config.baseline)
            }
        };
        self.estimate_s += t.elapsed().as_secs_f64();
        let te: Vec<TeVoxel> = voxels
            .iter()
            .zip(probs)
            .map(|((k, _), p)| TeVoxel::new(*k, p))
            .collect();
        Ok(Some(
            self.builder
                .build(&te, &robot)
                .context("navigation costmap")?,
        ))
    }

    /// Plans from the robot towards `goal` after folding a fresh costmap into the grid (see
    /// the module docs).
    fn plan(&mut self, goal: [f64; 2]) -> Result<Planned> {
        let now = self.sim.time();
        let due = self
            .costmap_time
            .is_none_or(|t| now - t >= self.config.costmap_period_s - 1e-6);
        if due && let Some(map) = self.costmap()? {
            self.grid.update(&map);
            self.costmap_time = Some(now);
        }
        let robot = self.estimated();
        Ok(
            match self
                .grid
                .plan(&robot, &Point2::from(goal), &self.config.grid_plan())?
            {
                Some(points) if !points.is_empty() => Planned::Path(points),
                _ => Planned::None,
            },
        )
    }
}

/// Drives one cost source through `goals` from the scene's start.
pub fn run_source(
    setup: &NavSetup,
    source: CostSource<'_>,
    goals: &[[f64; 2]],
    config: &NavConfig,
) -> Result<SourceRun> {
    config.validate()?;
    let wall = Instant::now();
    let mut robot = Robot::new(setup, config, source)?;
    let dt = robot.sim.config().lidar.sweep_period();
    robot.sim.set_driver(Driver::Stopped)?;
    let warmup = (config.warmup_s / dt).round().max(1.0) as usize;
    for _ in 0..warmup {
        robot.step();
    }
    let eps = 1e-6;
    let stuck_steps = (config.stuck_window_s / dt).round().max(1.0) as usize;
    let progress_steps = (config.progress_window_s / dt).round().max(1.0) as usize;
    let recovery_steps = (config.recovery_s / dt).round() as usize;
    let blocked_limit = (config.blocked_s / dt).round().max(1.0) as usize;
    let mut rows = Vec::with_capacity(goals.len());
    for (gi, &goal) in goals.iter().enumerate() {
        let goal_wall = Instant::now();
        let t0 = robot.sim.time();
        let d0 = robot.sim.distance_driven();
        let from = robot.truth_xy();
        let dist = |p: [f64; 2]| (p[0] - goal[0]).hypot(p[1] - goal[1]);
        let mut driven = vec![0.0];
        let mut best = vec![dist(from)];
        let (mut collisions, mut collision_steps, mut replans, mut recoveries) = (0, 0, 0, 0);
        let mut in_collision = false;
        let mut next_replan = t0;
        // Steps left of the recovery manoeuvre in progress.
        let mut recovering = 0usize;
        // Consecutive steps whose motion the simulator refused.
        let mut refused = 0usize;
        let mut no_path = 0usize;
        let mut failure = None;
        let mut success = false;
        loop {
            let now = robot.sim.time();
            let here = robot.truth_xy();
            if dist(here) <= config.goal_tolerance_m {
                success = true;
                break;
            }
            if now - t0 >= config.goal_timeout_s - eps {
                failure = Some(Failure::Timeout);
                break;
            }
            // `driven[k]`: distance driven after k steps; `best[k]`: the closest to the goal.
            let k = driven.len() - 1;
            if k >= stuck_steps && driven[k] - driven[k - stuck_steps] < config.stuck_distance_m {
                failure = Some(Failure::Stuck);
                break;
            }
            if k >= progress_steps && best[k - progress_steps] - best[k] < config.progress_m {
                failure = Some(Failure::NoProgress);
                break;
            }
            if recovering == 0 {
                let status = robot.sim.path_status();
                // A front collision (the follower stopped): back off. Motion refused without
                // one (the body's side or rear against an obstacle while turning): creep
                // forward first, back off the next time.
                let manoeuvre = match status {
                    PathStatus::Blocked => Some(-config.recovery_speed),
                    PathStatus::Following { .. } if refused >= blocked_limit => {
                        Some(if recoveries % 2 == 0 {
                            config.recovery_speed
                        } else {
                            -config.recovery_speed
                        })
                    }
                    _ => None,
                };
                match manoeuvre {
                    Some(linear) if recovery_steps > 0 => {
                        robot.sim.set_velocity(VelocityCommand {
                            linear,
                            angular: 0.0,
                        });
                        recovering = recovery_steps;
                        recoveries += 1;
                        refused = 0;
                    }
                    _ if !matches!(status, PathStatus::Following { .. }) => {
                        next_replan = next_replan.min(now);
                    }
                    _ => {}
                }
            }
            if recovering == 0 && now >= next_replan - eps {
                replans += 1;
                next_replan = now + config.replan_period_s;
                match robot.plan(goal)? {
                    Planned::Path(points) => {
                        no_path = 0;
                        robot.sim.follow_path(points)?;
                    }
                    Planned::None => {
                        no_path += 1;
                        if no_path >= config.no_path_limit {
                            failure = Some(Failure::NoPath);
                            break;
                        }
                        if recovery_steps > 0 {
                            robot.sim.set_velocity(VelocityCommand {
                                linear: -config.recovery_speed,
                                angular: 0.0,
                            });
                            recovering = recovery_steps;
                            recoveries += 1;
                        } else {
                            robot.sim.set_driver(Driver::Stopped)?;
                        }
                    }
                }
            }
            let collided = robot.step();
            if robot.sim.pose().block.is_some() {
                refused += 1;
            } else {
                refused = 0;
            }
            if recovering > 0 {
                recovering -= 1;
                if recovering == 0 {
                    robot.sim.set_driver(Driver::Stopped)?;
                    next_replan = robot.sim.time();
                    refused = 0;
                }
            }
            if collided {
                collision_steps += 1;
                if !in_collision {
                    collisions += 1;
                }
            }
            in_collision = collided;
            driven.push(robot.sim.distance_driven() - d0);
            let closest = best[best.len() - 1].min(dist(robot.truth_xy()));
            best.push(closest);
        }
        robot.sim.set_driver(Driver::Stopped)?;
        rows.push(GoalRow {
            goal: gi,
            target: goal,
            straight_m: dist(from),
            success,
            time_s: robot.sim.time() - t0,
            distance_m: robot.sim.distance_driven() - d0,
            final_distance_m: dist(robot.truth_xy()),
            collisions,
            collision_steps,
            replans,
            recoveries,
            failure,
            wall_s: goal_wall.elapsed().as_secs_f64(),
        });
    }
    let totals = NavTotals {
        goals: rows.len(),
        reached: rows.iter().filter(|r| r.success).count(),
        time_s: rows.iter().map(|r| r.time_s).sum(),
        distance_m: rows.iter().map(|r| r.distance_m).sum(),
        collisions: rows.iter().map(|r| r.collisions).sum(),
        wall_s: wall.elapsed().as_secs_f64(),
        estimate_s: robot.estimate_s,
    };
    Ok(SourceRun {
        source: source.name().to_string(),
        goals: rows,
        totals,
    })
}

/// The navigation experiment: goals sampled with `seed` (see [`sample_goals`]), then the
/// learned source (when `learned` is given and `config.learned`) and the geometric baseline
/// (when `config.geometric`), each from the scene's start through the same goals.
pub fn navigate(
    setup: &NavSetup,
    learned: Option<&Estimator>,
    config: &NavConfig,
    seed: u64,
    say: &dyn Fn(&str),
) -> Result<NavReport> {
    config.validate()?;
    let b = &setup.sim.robot.robot_box;
    let goals = sample_goals(&setup.scene, config, b[5] - b[2], seed)?;
    let [sx, sy, _] = setup.scene.start();
    let mut sources = Vec::new();
    if goals.is_empty() {
        return Ok(NavReport {
            start: [sx, sy],
            goals,
            sources,
            config: config.clone(),
        });
    }
    let mut list = Vec::new();
    if let (Some(estimator), true) = (learned, config.learned) {
        list.push(CostSource::Learned(estimator));
    }
    if config.geometric {
        list.push(CostSource::Geometric);
    }
    for source in list {
        say(&format!(
            "navigating {} goals with the {} costmap",
            goals.len(),
            source.name()
        ));
        let run = run_source(setup, source, &goals, config)?;
        say(&format!(
            "  {}: {}/{} goals, {:.0} s, {:.1} m, {} collisions ({:.0} s wall)",
            run.source,
            run.totals.reached,
            run.totals.goals,
            run.totals.time_s,
            run.totals.distance_m,
            run.totals.collisions,
            run.totals.wall_s
        ));
        sources.push(run);
    }
    Ok(NavReport {
        start: [sx, sy],
        goals,
        sources,
        config: config.clone(),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use forest_sim::{Material, ObjectKind, ObjectShape, SceneObject, Terrain, Traversability};
    use trav_net::{Ensemble, TravModel, TravNetConfig, default_cpu_device};
    use voxmap::FeatureSet;

    /// A flat 20 × 20 m scene around the origin, the robot at the origin facing +x.
    fn scene(objects: Vec<SceneObject>) -> Arc<Scene> {
        let terrain =
            Terrain::flat([-10.0, -10.0, 10.0, 10.0], 0.0, 0.5, 30f64.to_radians()).unwrap();
        Arc::new(Scene::from_parts(terrain, objects, [0.0, 0.0, 0.0]).unwrap())
    }

    /// An opaque, rigid axis-aligned box standing on the ground.
    fn wall(min: [f64; 2], max: [f64; 2], height: f64) -> SceneObject {
        SceneObject {
            kind: ObjectKind::Wall,
            shape: ObjectShape::Box {
                pose: Isometry3::translation(
                    0.5 * (min[0] + max[0]),
                    0.5 * (min[1] + max[1]),
                    0.5 * height,
                ),
                half_extents: Vector3::new(
                    0.5 * (max[0] - min[0]),
                    0.5 * (max[1] - min[1]),
                    0.5 * height,
                ),
            },
            material: Material::Concrete,
            label: Traversability::NonTraversable,
            extinction: None,
        }
    }

    fn trunk(x: f64, y: f64, radius: f64) -> SceneObject {
        SceneObject {
            kind: ObjectKind::Trunk,
            shape: ObjectShape::upright_cylinder(Point3::new(x, y, 0.0), radius, 3.0),
            material: Material::Bark,
            label: Traversability::NonTraversable,
            extinction: None,
        }
    }

    fn setup(scene: Arc<Scene>) -> NavSetup {
        NavSetup {
            sim: SimConfig::default(),
            scene,
            map: VoxMapConfig::default(),
            costmap: CostmapConfig::default(),
        }
    }

    /// A cheap config: few lidar columns, short timeouts.
    fn quick() -> NavConfig {
        NavConfig {
            lidar_columns: Some(240),
            goal_timeout_s: 40.0,
            ..NavConfig::default()
        }
    }

    fn straight(a: [f64; 2], b: [f64; 2]) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    #[test]
    fn geometric_source_reaches_a_goal_in_the_open() {
        let s = setup(scene(vec![]));
        let goal = [4.0, 1.5];
        let run = run_source(&s, CostSource::Geometric, &[goal], &quick()).unwrap();
        let row = &run.goals[0];
        assert!(row.success, "{row:?}");
        assert_eq!(row.failure, None);
        assert!(row.final_distance_m <= 0.5 + 1e-9);
        // Nearly straight: at least the straight line less the tolerance, at most 30 % more.
        let d = straight([0.0, 0.0], goal);
        assert!((d - 0.5..=1.3 * d).contains(&row.distance_m), "{row:?}");
        // 0.5 m/s cruise: the drive takes at least distance / speed.
        assert!(row.time_s >= (d - 0.5) / 0.5, "{row:?}");
        assert_eq!(row.collisions, 0);
        assert_eq!(run.totals.reached, 1);
        assert!(run.totals.estimate_s > 0.0);
    }

    #[test]
    fn geometric_source_goes_around_a_wall() {
        // A 4 m wall, 2 m high, across the straight line; the simulator stops the robot at it,
        // so reaching the goal means driving around an end (≥ 2 · hypot(2.2, 2.4) ≈ 6.5 m).
        let s = setup(scene(vec![wall([2.0, -2.0], [2.3, 2.0], 2.0)]));
        let goal = [4.5, 0.0];
        let run = run_source(&s, CostSource::Geometric, &[goal], &quick()).unwrap();
        let row = &run.goals[0];
        assert!(row.success, "{row:?}");
        assert!(row.distance_m > 6.0, "{row:?}");
    }

    #[test]
    fn an_enclosed_goal_fails_with_a_reason() {
        // The goal sits inside a closed 2 m high box: unreachable by any route.
        let box_walls = vec![
            wall([3.0, -1.2], [5.0, -1.0], 2.0),
            wall([3.0, 1.0], [5.0, 1.2], 2.0),
            wall([3.0, -1.2], [3.2, 1.2], 2.0),
            wall([4.8, -1.2], [5.0, 1.2], 2.0),
        ];
        let s = setup(scene(box_walls));
        let config = NavConfig {
            goal_timeout_s: 30.0,
            ..quick()
        };
        let run = run_source(&s, CostSource::Geometric, &[[4.0, 0.0]], &config).unwrap();
        let row = &run.goals[0];
        assert!(!row.success, "{row:?}");
        assert!(row.failure.is_some(), "{row:?}");
        assert!(row.time_s <= 30.0 + 0.2, "{row:?}");
        assert!(row.final_distance_m > 0.9, "{row:?}");
        assert_eq!(run.totals.reached, 0);
    }

    #[test]
    fn goal_sampling_is_deterministic_and_keeps_clear_of_objects() {
        let mut objects = Vec::new();
        for i in -4..=4 {
            for j in -4..=4 {
                if (i, j) != (0, 0) {
                    objects.push(trunk(
                        2.0 * f64::from(i) + 0.3,
                        2.0 * f64::from(j) - 0.4,
                        0.2,
                    ));
                }
            }
        }
        let trunks: Vec<(f64, f64, f64)> = (-4..=4)
            .flat_map(|i| (-4..=4).map(move |j| (i, j)))
            .filter(|&ij| ij != (0, 0))
            .map(|(i, j)| (2.0 * f64::from(i) + 0.3, 2.0 * f64::from(j) - 0.4, 0.2))
            .collect();
        let sc = scene(objects);
        let config = NavConfig {
            goals: 5,
            goal_distance_m: [3.0, 6.0],
            goal_clearance_m: 0.5,
            goal_edge_margin_m: 1.0,
            ..NavConfig::default()
        };
        let a = sample_goals(&sc, &config, 1.3, 11).unwrap();
        assert_eq!(a, sample_goals(&sc, &config, 1.3, 11).unwrap());
        assert_ne!(a, sample_goals(&sc, &config, 1.3, 12).unwrap());
        assert_eq!(a.len(), 5);
        assert_eq!(a[4], [0.0, 0.0]);
        let mut prev = [0.0, 0.0];
        for g in &a[..4] {
            let d = straight(prev, *g);
            assert!((3.0 - 1e-9..=6.0 + 1e-9).contains(&d), "{d}");
            assert!(g.iter().all(|v| v.abs() <= 9.0 + 1e-9), "{g:?}");
            // The clearance square contains the disc of its half side: no trunk surface in it.
            for &(x, y, r) in &trunks {
                assert!(
                    (g[0] - x).hypot(g[1] - y) - r >= 0.5 - 1e-6,
                    "{g:?} near ({x}, {y})"
                );
            }
            prev = *g;
        }
        // Without the return to start every goal is sampled.
        let open = NavConfig {
            return_to_start: false,
            ..config.clone()
        };
        assert!(sample_goals(&sc, &open, 1.3, 11).unwrap()[4] != [0.0, 0.0]);
        // An impossible request fails with a message.
        let far = NavConfig {
            goal_distance_m: [40.0, 50.0],
            ..config
        };
        let e = sample_goals(&sc, &far, 1.3, 11).unwrap_err().to_string();
        assert!(e.contains("no free goal 0"), "{e}");
    }

    #[test]
    fn bad_configs_are_refused_with_the_field_name() {
        NavConfig::default().validate().unwrap();
        let cases: Vec<(NavConfig, &str)> = vec![
            (
                NavConfig {
                    goal_distance_m: [5.0, 2.0],
                    ..NavConfig::default()
                },
                "nav.goal_distance_m",
            ),
            (
                NavConfig {
                    replan_period_s: 0.0,
                    ..NavConfig::default()
                },
                "nav.replan_period_s",
            ),
            (
                NavConfig {
                    goal_tolerance_m: f64::NAN,
                    ..NavConfig::default()
                },
                "nav.goal_tolerance_m",
            ),
            (
                NavConfig {
                    unknown_cost: -1.0,
                    ..NavConfig::default()
                },
                "nav.unknown_cost",
            ),
            (
                NavConfig {
                    baseline: RigidWorldConfig {
                        clearance_height_m: 0.1,
                        ..RigidWorldConfig::default()
                    },
                    ..NavConfig::default()
                },
                "nav.baseline.clearance_height_m",
            ),
            (
                NavConfig {
                    no_path_limit: 0,
                    ..NavConfig::default()
                },
                "nav.no_path_limit",
            ),
        ];
        for (c, field) in cases {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.starts_with(field), "{e}");
        }
        assert!(toml::from_str::<NavConfig>("goals = 2\nbogus = 1\n").is_err());
        let c: NavConfig = toml::from_str("goals = 0\n[baseline]\nstep_height_m = 0.3\n").unwrap();
        assert_eq!(c.goals, 0);
        assert_eq!(c.baseline.step_height_m, 0.3);
        assert_eq!(c.replan_period_s, NavConfig::default().replan_period_s);
        let closed: NavConfig = toml::from_str("unknown_cost = inf\n").unwrap();
        assert!(closed.unknown_cost.is_infinite());
        closed.validate().unwrap();
    }

    #[test]
    fn html_table_has_a_row_per_goal_and_escapes_the_reason() {
        let row = |goal, success| GoalRow {
            goal,
            target: [1.0, 2.0],
            straight_m: 3.0,
            success,
            time_s: 4.0,
            distance_m: 5.0,
            final_distance_m: 0.1,
            collisions: 1,
            collision_steps: 2,
            replans: 3,
            recoveries: 0,
            failure: (!success).then_some(Failure::NoProgress),
            wall_s: 0.5,
        };
        let nav = Navigation::Done(Box::new(NavReport {
            start: [0.0, 0.0],
            goals: vec![[1.0, 2.0], [0.0, 0.0]],
            sources: vec![SourceRun {
                source: "geometric".into(),
                goals: vec![row(0, true), row(1, false)],
                totals: NavTotals::default(),
            }],
            config: NavConfig::default(),
        }));
        let h = nav.html();
        assert_eq!(h.matches("<tr><td>geometric</td>").count(), 2);
        assert!(h.contains("no_progress"));
        let v = serde_json::to_value(&nav).unwrap();
        assert_eq!(v["sources"][0]["goals"][1]["failure"], "no_progress");
        assert_eq!(v["goals"].as_array().unwrap().len(), 2);
        let skipped = Navigation::Skipped {
            skipped: "a <recording>".into(),
        };
        assert!(skipped.html().contains("a &lt;recording&gt;"));
        assert_eq!(
            serde_json::to_value(&skipped).unwrap()["skipped"],
            "a <recording>"
        );
    }

    #[test]
    fn learned_source_runs_the_same_loop() {
        let set = FeatureSet::ohm();
        let net = TravNetConfig::new()
            .with_in_features(set.len())
            .with_base_width(4)
            .with_levels(2);
        let model = Ensemble {
            members: vec![
                TravModel::untrained(
                    net,
                    trav_pipeline::data::feature_names(&set),
                    &default_cpu_device(),
                )
                .unwrap(),
            ],
        };
        let estimator = Estimator::new(std::sync::Arc::new(model), set).unwrap();
        let s = setup(scene(vec![]));
        let config = NavConfig {
            goal_timeout_s: 6.0,
            ..quick()
        };
        let run = run_source(&s, CostSource::Learned(&estimator), &[[2.0, 0.0]], &config).unwrap();
        assert_eq!(run.source, "learned");
        let row = &run.goals[0];
        assert!(row.replans >= 1, "{row:?}");
        assert!(row.time_s <= 6.0 + 0.2, "{row:?}");
        assert_eq!(row.success, row.failure.is_none());
        assert!(run.totals.estimate_s > 0.0);
    }
}

/// Measurement on the default run's scene (dense seed 0, 30 × 30 m) with a saved model, not a
/// unit test: `NAV_MODEL=out/model cargo test --release -p trav-pipeline --bin trav-pipeline
/// dense_scene -- --ignored --nocapture` (optional: `NAV_SEED` = the goals' seed, default 7 as
/// in the default run; `NAV_CONFIG` = a TOML file of [`NavConfig`] fields; `NAV_RUN_CONFIG` = a
/// `run --config` file, whose `[nav]` and `[costmap]` apply; without `NAV_MODEL` only the
/// geometric baseline runs).
#[cfg(test)]
mod measure {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::config::{RunConfig, SceneArg};
    use trav_net::Ensemble;
    use voxmap::FeatureSet;

    #[test]
    #[ignore = "a measurement on the default scene, minutes of wall time"]
    fn dense_scene() {
        let run = match std::env::var("NAV_RUN_CONFIG") {
            Ok(path) => RunConfig::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap(),
            Err(_) => RunConfig::default(),
        };
        let sim = run.training_sim(SceneArg::Dense, 0, 8.0);
        let scene = Arc::new(Scene::generate(&sim.scene).unwrap());
        let setup = NavSetup {
            sim,
            scene,
            map: run.map.clone(),
            costmap: run.costmap.clone(),
        };
        let config: NavConfig = match std::env::var("NAV_CONFIG") {
            Ok(path) => toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap(),
            Err(_) => run.nav.clone(),
        };
        let seed = std::env::var("NAV_SEED").map_or(config.seed, |v| v.parse().unwrap());
        let set = FeatureSet::parse(&run.features).unwrap();
        let estimator = std::env::var("NAV_MODEL").ok().map(|dir| {
            let m = trav_net::TravModel::load(&dir, &trav_net::default_cpu_device()).unwrap();
            Estimator::new(Arc::new(Ensemble { members: vec![m] }), set.clone()).unwrap()
        });
        let t = Instant::now();
        let report = navigate(&setup, estimator.as_ref(), &config, seed, &|m| {
            eprintln!("{m}")
        })
        .unwrap();
        for s in &report.sources {
            for g in &s.goals {
                eprintln!(
                    "{} goal {} {:?}: success {} {:.1} s {:.1} m (straight {:.1}) collisions {} replans {} {:?}",
                    s.source,
                    g.goal,
                    g.target,
                    g.success,
                    g.time_s,
                    g.distance_m,
                    g.straight_m,
                    g.collisions,
                    g.replans,
                    g.failure
                );
            }
            eprintln!("{} {:?}", s.source, s.totals);
        }
        eprintln!(
            "goals {:?}, wall {:.1} s",
            report.goals,
            t.elapsed().as_secs_f64()
        );
    }
}
