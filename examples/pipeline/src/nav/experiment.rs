//! The navigation experiment: goals, the robot's loop per cost source, the two sources.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use costmap::{Costmap, CostmapBuilder, CostmapConfig, NavGrid, TeVoxel, rigid_world_probs};
use forest_sim::{
    CollisionState, DriftConfig, Driver, PathStatus, Scene, SimConfig, Simulator, VelocityCommand,
};
use nalgebra::{Isometry3, Point2, Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use voxmap::{VoxMapConfig, VoxelKey, VoxelMap};

use trav_pipeline::Estimator;
use trav_pipeline::estimator::map_voxels;
use trav_pipeline::recording::RobotBoxes;

use super::report::{Belief, CollisionEvent};
use super::routes::{LegRoutes, RouteParams, TruthGrid};
use super::{Failure, GoalRow, NavConfig, NavReport, NavTotals, SourceRun};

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
    let start = scene.start().translation;
    let (sx, sy) = (start.x, start.y);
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
    let (min, max) = scene.bounds();
    let [x0, y0, x1, y1] = [min.x, min.y, max.x, max.y];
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

/// A collided step: where, what, and what the grid held there before it.
struct Contact {
    at: Point2<f64>,
    hit: &'static str,
    rigid: bool,
    belief: Belief,
    cost: Option<f32>,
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
        let builder = CostmapBuilder::new(costmap).context("navigation costmap config")?;
        let m = config.geofence_margin_m;
        let (min, max) = setup.scene.bounds();
        let margin = Vector2::new(m, m);
        let grid = NavGrid::new(
            min + margin,
            max - margin,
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

    /// One simulator step, its sweep integrated; the contact while the collision flag is set
    /// (then the collision box's centre joins the collision points with `bump_memory`).
    fn step(&mut self) -> Option<Contact> {
        let step = self.sim.step();
        let robot = Point3::from(step.pose.estimated.translation.vector);
        self.map.set_center(&robot);
        self.map
            .integrate(&trav_pipeline::source::sweep_rays(&step.sweep));
        if step.pose.collision != CollisionState::Collision {
            return None;
        }
        let at = (step.pose.estimated * Point3::from(self.bumper)).xy();
        // What stopped it (the simulator's ground truth): the first contact, or the slope.
        let (hit, rigid) = match step.pose.contacts.first() {
            Some(&id) => match self.sim.scene().objects().get(id) {
                Some(object) => (object.kind.name(), object.extinction.is_none()),
                None => ("object", true),
            },
            None => ("slope", false),
        };
        let (belief, cost) = if self.grid.bumped_at(&at) {
            (Belief::Bumped, None)
        } else {
            match self.grid.cost_at(&at) {
                Some(c) if c.is_finite() => (Belief::Traversable, Some(c)),
                Some(c) if c.is_infinite() => (Belief::Lethal, None),
                _ => (Belief::Unknown, None),
            }
        };
        if self.config.bump_memory {
            self.grid.add_bump(&at, self.config.bump_radius_m);
        }
        Some(Contact {
            at,
            hit,
            rigid,
            belief,
            cost,
        })
    }

    /// The costmap around the robot, or `None` while the window holds no voxel.
    fn costmap(&mut self) -> Result<Option<Costmap>> {
        let robot = self.estimated();
        let c = self.builder.config();
        let min = robot + c.window_min;
        let max = robot + c.window_max;
        let voxels = map_voxels(&self.map, &min, &max);
        if voxels.is_empty() {
            return Ok(None);
        }
        let t = Instant::now();
        let probs = match self.source {
            CostSource::Learned(estimator) => {
                let mut probs = estimator.predict(&voxels)?;
                scale_band_columns(
                    &mut probs,
                    &voxels,
                    self.map.resolution(),
                    &self.config.baseline,
                    self.config.learned_band_factor,
                );
                probs
            }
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

/// Multiplies the p(TR) of every voxel in a rigid-world obstacle column of `voxels` (keys at
/// `resolution`) by `factor` ([`NavConfig::learned_band_factor`]; 1 leaves them).
fn scale_band_columns(
    probs: &mut [f32],
    voxels: &[(VoxelKey, voxmap::Voxel)],
    resolution: f64,
    baseline: &costmap::RigidWorldConfig,
    factor: f32,
) {
    if factor >= 1.0 {
        return;
    }
    for (p, r) in probs
        .iter_mut()
        .zip(rigid_world_probs(voxels, resolution, baseline))
    {
        if r == 0.0 {
            *p *= factor;
        }
    }
}

/// What the robot is doing on its way to a goal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    /// Following the newest path, or about to plan one.
    Driving,
    /// A recovery manoeuvre at a fixed velocity (backing off, or creeping forward when the
    /// simulator refused a turn), `steps` simulator steps left.
    Recovering {
        /// Steps left.
        steps: usize,
    },
}

/// How a goal ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Outcome {
    /// Within the goal tolerance.
    Reached,
    /// Given up.
    Failed(Failure),
}

/// The step counts of the loop's time windows, from the config and the sweep period.
struct Windows {
    stuck: usize,
    progress: usize,
    recovery: usize,
    blocked: usize,
}

impl Windows {
    fn new(config: &NavConfig, dt: f64) -> Self {
        Self {
            stuck: (config.stuck_window_s / dt).round().max(1.0) as usize,
            progress: (config.progress_window_s / dt).round().max(1.0) as usize,
            recovery: (config.recovery_s / dt).round() as usize,
            blocked: (config.blocked_s / dt).round().max(1.0) as usize,
        }
    }
}

/// One goal being driven: the per-goal state machine (a [`Mode`] until an [`Outcome`]) and
/// its tallies.
struct GoalDrive {
    goal: [f64; 2],
    mode: Mode,
    t0: f64,
    d0: f64,
    from: [f64; 2],
    /// `driven[k]`: distance driven after k steps.
    driven: Vec<f64>,
    /// `best[k]`: the closest to the goal after k steps.
    best: Vec<f64>,
    collisions: usize,
    events: Vec<CollisionEvent>,
    collision_steps: usize,
    /// Steps whose motion the simulator refused.
    blocked_steps: usize,
    replans: usize,
    recoveries: usize,
    in_collision: bool,
    next_replan: f64,
    /// Consecutive steps whose motion the simulator refused.
    refused: usize,
    /// Consecutive replans that found no way.
    no_path: usize,
}

/// Slack on sim-time comparisons, seconds.
const EPS: f64 = 1e-6;

impl GoalDrive {
    fn new(robot: &Robot<'_>, goal: [f64; 2]) -> Self {
        let from = robot.truth_xy();
        let t0 = robot.sim.time();
        Self {
            goal,
            mode: Mode::Driving,
            t0,
            d0: robot.sim.distance_driven(),
            from,
            driven: vec![0.0],
            best: vec![distance(from, goal)],
            collisions: 0,
            events: Vec::new(),
            collision_steps: 0,
            blocked_steps: 0,
            replans: 0,
            recoveries: 0,
            in_collision: false,
            next_replan: t0,
            refused: 0,
            no_path: 0,
        }
    }

    /// The outcome, once the goal is reached or one of the failure rules fires.
    fn finished(&self, robot: &Robot<'_>, config: &NavConfig, w: &Windows) -> Option<Outcome> {
        if distance(robot.truth_xy(), self.goal) <= config.goal_tolerance_m {
            return Some(Outcome::Reached);
        }
        if robot.sim.time() - self.t0 >= config.goal_timeout_s - EPS {
            return Some(Outcome::Failed(Failure::Timeout));
        }
        let k = self.driven.len() - 1;
        if k >= w.stuck && self.driven[k] - self.driven[k - w.stuck] < config.stuck_distance_m {
            return Some(Outcome::Failed(Failure::Stuck));
        }
        if k >= w.progress && self.best[k - w.progress] - self.best[k] < config.progress_m {
            return Some(Outcome::Failed(Failure::NoProgress));
        }
        None
    }

    /// Starts a recovery manoeuvre at `linear` m/s (a stop when recoveries are off).
    fn recover(&mut self, robot: &mut Robot<'_>, linear: f64, w: &Windows) -> Result<()> {
        if w.recovery == 0 {
            robot.sim.set_driver(Driver::Stopped)?;
            return Ok(());
        }
        robot.sim.set_velocity(VelocityCommand {
            linear,
            angular: 0.0,
        });
        self.mode = Mode::Recovering { steps: w.recovery };
        self.recoveries += 1;
        self.refused = 0;
        Ok(())
    }

    /// While driving: react to the path follower (a collision or refused motion starts a
    /// recovery; a finished or stopped path replans now) and replan when due. `NoPath` when
    /// too many replans in a row found no way.
    fn drive(
        &mut self,
        robot: &mut Robot<'_>,
        config: &NavConfig,
        w: &Windows,
    ) -> Result<Option<Outcome>> {
        let now = robot.sim.time();
        let status = robot.sim.path_status();
        // A front collision (the follower stopped): back off. Motion refused without one (the
        // body's side or rear against an obstacle while turning): creep forward first, back
        // off the next time.
        let manoeuvre = match status {
            PathStatus::Blocked => Some(-config.recovery_speed),
            PathStatus::Following { .. } if self.refused >= w.blocked => {
                Some(if self.recoveries.is_multiple_of(2) {
                    config.recovery_speed
                } else {
                    -config.recovery_speed
                })
            }
            _ => None,
        };
        match manoeuvre {
            Some(linear) if w.recovery > 0 => {
                self.recover(robot, linear, w)?;
                return Ok(None);
            }
            _ if !matches!(status, PathStatus::Following { .. }) => {
                self.next_replan = self.next_replan.min(now);
            }
            _ => {}
        }
        if now >= self.next_replan - EPS {
            self.replans += 1;
            self.next_replan = now + config.replan_period_s;
            match robot.plan(self.goal)? {
                Planned::Path(points) => {
                    self.no_path = 0;
                    robot.sim.follow_path(points)?;
                }
                Planned::None => {
                    self.no_path += 1;
                    if self.no_path >= config.no_path_limit {
                        return Ok(Some(Outcome::Failed(Failure::NoPath)));
                    }
                    self.recover(robot, -config.recovery_speed, w)?;
                }
            }
        }
        Ok(None)
    }

    /// One simulator step and its bookkeeping; a recovery that ends stops the robot and
    /// replans at once.
    fn advance(&mut self, robot: &mut Robot<'_>) -> Result<()> {
        let contact = robot.step();
        if robot.sim.pose().block.is_some() {
            self.refused += 1;
            self.blocked_steps += 1;
        } else {
            self.refused = 0;
        }
        if let Mode::Recovering { steps } = self.mode {
            let left = steps - 1;
            self.mode = if left == 0 {
                robot.sim.set_driver(Driver::Stopped)?;
                self.next_replan = robot.sim.time();
                self.refused = 0;
                Mode::Driving
            } else {
                Mode::Recovering { steps: left }
            };
        }
        if let Some(c) = &contact {
            self.collision_steps += 1;
            if !self.in_collision {
                self.collisions += 1;
                self.events.push(CollisionEvent {
                    time_s: robot.sim.time() - self.t0,
                    at: [c.at.x, c.at.y],
                    hit: c.hit.to_string(),
                    rigid: c.rigid,
                    belief: c.belief,
                    cost: c.cost,
                });
            }
        }
        self.in_collision = contact.is_some();
        self.driven.push(robot.sim.distance_driven() - self.d0);
        let closest = self.best[self.best.len() - 1].min(distance(robot.truth_xy(), self.goal));
        self.best.push(closest);
        Ok(())
    }

    /// The goal's report row.
    fn row(&self, robot: &Robot<'_>, index: usize, outcome: Outcome, wall_s: f64) -> GoalRow {
        GoalRow {
            goal: index,
            target: self.goal,
            straight_m: distance(self.from, self.goal),
            kind: None,
            success: outcome == Outcome::Reached,
            time_s: robot.sim.time() - self.t0,
            distance_m: robot.sim.distance_driven() - self.d0,
            final_distance_m: distance(robot.truth_xy(), self.goal),
            collisions: self.collisions,
            rigid_collisions: self.events.iter().filter(|e| e.rigid).count(),
            collision_steps: self.collision_steps,
            blocked_s: self.blocked_steps as f64 * robot.sim.config().lidar.sweep_period(),
            replans: self.replans,
            recoveries: self.recoveries,
            failure: match outcome {
                Outcome::Reached => None,
                Outcome::Failed(f) => Some(f),
            },
            wall_s,
            collision_events: self.events.clone(),
        }
    }
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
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
        let _standing = robot.step();
    }
    let windows = Windows::new(config, dt);
    let mut rows = Vec::with_capacity(goals.len());
    for (index, &goal) in goals.iter().enumerate() {
        let goal_wall = Instant::now();
        let mut drive = GoalDrive::new(&robot, goal);
        let outcome = loop {
            if let Some(o) = drive.finished(&robot, config, &windows) {
                break o;
            }
            if drive.mode == Mode::Driving
                && let Some(o) = drive.drive(&mut robot, config, &windows)?
            {
                break o;
            }
            drive.advance(&mut robot)?;
        };
        robot.sim.set_driver(Driver::Stopped)?;
        rows.push(drive.row(&robot, index, outcome, goal_wall.elapsed().as_secs_f64()));
    }
    let totals = NavTotals {
        goals: rows.len(),
        reached: rows.iter().filter(|r| r.success).count(),
        time_s: rows.iter().map(|r| r.time_s).sum(),
        distance_m: rows.iter().map(|r| r.distance_m).sum(),
        collisions: rows.iter().map(|r| r.collisions).sum(),
        rigid_collisions: rows.iter().map(|r| r.rigid_collisions).sum(),
        wall_s: wall.elapsed().as_secs_f64(),
        estimate_s: robot.estimate_s,
        by_kind: Default::default(),
    };
    Ok(SourceRun {
        source: source.name().to_string(),
        goals: rows,
        totals,
    })
}

/// The ground truth's routes of each leg start → goals[0] → goals[1] … on the setup's scene
/// ([`TruthGrid`] at the map's resolution, the robot box's half width as radius, the
/// baseline's height band, [`NavConfig::vegetation_detour_ratio`]).
pub fn classify_legs(setup: &NavSetup, config: &NavConfig, goals: &[[f64; 2]]) -> Vec<LegRoutes> {
    let b = &setup.sim.robot.robot_box;
    let grid = TruthGrid::new(
        &setup.scene,
        RouteParams {
            resolution: setup.map.resolution,
            robot_radius_m: 0.5 * (b.max.y - b.min.y),
            band_m: [
                config.baseline.step_height_m,
                config.baseline.clearance_height_m,
            ],
            detour_ratio: config.vegetation_detour_ratio,
        },
    );
    let start = setup.scene.start().translation.vector;
    let mut from = Point2::new(start.x, start.y);
    goals
        .iter()
        .map(|g| {
            let to = Point2::new(g[0], g[1]);
            let legs = grid.classify(&from, &to);
            from = to;
            legs
        })
        .collect()
}

/// The navigation experiment: goals sampled with `seed` (see [`sample_goals`]) and classified
/// by the ground truth ([`classify_legs`]), then the learned source (when `learned` is given
/// and `config.learned`) and the geometric baseline (when `config.geometric`), each from the
/// scene's start through the same goals.
pub fn navigate(
    setup: &NavSetup,
    learned: Option<&Estimator>,
    config: &NavConfig,
    seed: u64,
    say: &dyn Fn(&str),
) -> Result<NavReport> {
    config.validate()?;
    let b = &setup.sim.robot.robot_box;
    let goals = sample_goals(&setup.scene, config, b.max.z - b.min.z, seed)?;
    let start = setup.scene.start().translation;
    let (sx, sy) = (start.x, start.y);
    let mut sources = Vec::new();
    let legs = classify_legs(setup, config, &goals);
    if goals.is_empty() {
        return Ok(NavReport {
            start: [sx, sy],
            goals,
            legs,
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
        let mut run = run_source(setup, source, &goals, config)?;
        for (row, leg) in run.goals.iter_mut().zip(&legs) {
            row.kind = Some(leg.kind);
        }
        run.totals.tally_kinds(&run.goals);
        say(&format!(
            "  {}: {}/{} goals, {:.0} s, {:.1} m, {} collisions ({} rigid) ({:.0} s wall)",
            run.source,
            run.totals.reached,
            run.totals.goals,
            run.totals.time_s,
            run.totals.distance_m,
            run.totals.collisions,
            run.totals.rigid_collisions,
            run.totals.wall_s
        ));
        sources.push(run);
    }
    Ok(NavReport {
        start: [sx, sy],
        goals,
        legs,
        sources,
        config: config.clone(),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_band_factor_scales_whole_obstacle_columns_only() {
        let occupied = |x, y, z| {
            let mut v = voxmap::Voxel::unobserved(Point3::origin());
            v.log_odds = 2.0;
            (VoxelKey::new(x, y, z), v)
        };
        // Flat ground of 7 × 7 columns at z = 0; a 0.6 m post on (3, 3) and a 0.1 m stone,
        // below the 0.25 m step, on (1, 1).
        let mut voxels: Vec<_> = (0..7)
            .flat_map(|x| (0..7).map(move |y| occupied(x, y, 0)))
            .collect();
        voxels.extend((1..=6).map(|z| occupied(3, 3, z)));
        voxels.push(occupied(1, 1, 1));
        let baseline = NavConfig::default().baseline;
        let mut probs = vec![0.9; voxels.len()];
        scale_band_columns(&mut probs, &voxels, 0.1, &baseline, 0.5);
        for ((k, _), p) in voxels.iter().zip(&probs) {
            let expected = if (k.x, k.y) == (3, 3) { 0.45 } else { 0.9 };
            assert!((p - expected).abs() < 1e-6, "{k:?}: {p}");
        }
        let mut unchanged = vec![0.9; voxels.len()];
        scale_band_columns(&mut unchanged, &voxels, 0.1, &baseline, 1.0);
        assert!(unchanged.iter().all(|&p| p == 0.9));
    }
}
