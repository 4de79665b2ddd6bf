//! The navigation experiment's configuration (`[nav]`).

use anyhow::{Result, bail};
use costmap::{GridPlanConfig, InflationConfig, RigidWorldConfig};
use serde::{Deserialize, Serialize};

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
    /// The learned p(TR) of every voxel in a rigid-world obstacle column (the
    /// [`baseline`](Self::baseline)'s height band) is multiplied by this before the costmap is
    /// built: vegetation that stands in the band stays passable, but costs more than open
    /// ground, so the planner goes around it where a detour is cheap and misjudged objects
    /// (logs rated traversable) are met less often. A column becomes lethal where the factor
    /// takes its p̄ to the costmap's `lethal_threshold` λ or below, so a factor at or below λ
    /// (0.3) is the geometric baseline. 1 turns it off; in `(0, 1]`. Default 0.6: over the
    /// models of three training seeds on `bench nav` (63 goals on 9 held-out scenes each) it
    /// reached 186 of 189 goals with 0.24 collisions with rigid objects a goal, against 180
    /// and 0.38 at 1 and 170 and 0.17 at 0.4 (docs/measurements.md §17.1).
    pub learned_band_factor: f32,
    /// Lidar columns per sweep while navigating (`None`: the run's).
    pub lidar_columns: Option<usize>,
    /// Pose-estimate drift while navigating (off by default: the goals are in the world frame
    /// and the comparison is about the costmaps, not the localisation).
    pub drift: bool,
    /// Run the learned cost source.
    pub learned: bool,
    /// Run the geometric baseline.
    pub geometric: bool,
    /// The geometric baseline's parameters: `costmap`'s rigid world with a step height of
    /// 0.25 m instead of 0.15 m, its best on `bench nav` (with `inscribed_radius` 0.4 m: 40
    /// of 63 goals against 26 at 0.15 m / 0.5 m; docs/measurements.md §16.5).
    pub baseline: RigidWorldConfig,
    /// A goal is *vegetation-blocked* when the ground truth's shortest rigid-world route to it
    /// (every object in the baseline's height band an obstacle, vegetation included) is
    /// missing or longer than this times its shortest traversable route (only what stops the
    /// robot an obstacle); other reachable goals are *open* (the report counts them apart).
    pub vegetation_detour_ratio: f64,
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
                inscribed_radius: 0.4,
            }),
            geofence_margin_m: 0.9,
            bump_memory: true,
            bump_radius_m: 1.0,
            learned_band_factor: 0.6,
            lidar_columns: Some(600),
            drift: false,
            learned: true,
            geometric: true,
            baseline: RigidWorldConfig {
                step_height_m: 0.25,
                ..RigidWorldConfig::default()
            },
            vegetation_detour_ratio: 1.5,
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
        check(
            self.learned_band_factor > 0.0 && self.learned_band_factor <= 1.0,
            "learned_band_factor",
            self.learned_band_factor,
            "must be in (0, 1] (1: off)",
        )?;
        if let Some(n) = self.lidar_columns {
            check(n > 0, "lidar_columns", n, "must be >= 1")?;
        }
        check(
            self.vegetation_detour_ratio.is_finite() && self.vegetation_detour_ratio >= 1.0,
            "vegetation_detour_ratio",
            self.vegetation_detour_ratio,
            "must be a number >= 1",
        )?;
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
