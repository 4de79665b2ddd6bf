//! [`OnlineSession`]: the online-adaptive loop of the ForestTrav AOL method as one value a
//! robot process owns.
//!
//! A driver pushes what it receives (lidar sweeps, robot poses, the operator's collision
//! flags) in whatever order its callbacks fire; the session orders them by timestamp in a
//! short reorder window and runs the front end (local map, collision-map state log, a snapshot
//! every second, a graph cycle every δt) on the calling thread. Each graph cycle's training
//! cubes go to the background learner, which trains time-budgeted and publishes models;
//! mapping never waits for it. At any time the session answers with the traversability of the
//! local map around a pose, the costmap around a pose, the newest model and the reports of
//! every cycle so far. With a checkpoint directory it saves the graph and the resume state
//! (collision-map log, local map, clocks: [`crate::resume`]) after every cycle and every
//! published model, each atomically, so a killed process leaves the last complete ones on disk
//! and [`OnlineSession::resume`] continues from them.
//!
//! # Example
//! ```no_run
//! use trav_pipeline::{LidarReturn, LidarSweep, OnlineSession, SessionConfig};
//! use voxmap::na::{Isometry3, Point3};
//!
//! let mut session = OnlineSession::new(SessionConfig::default(), None)?;
//! // In the driver's callbacks:
//! session.push_pose(0.0, Isometry3::identity())?;
//! session.push_collision(0.0, false)?;
//! let origin = Point3::new(0.0, 0.0, 0.8);
//! let sweep = LidarSweep {
//!     points: vec![LidarReturn::new(0.05, origin, Point3::new(4.0, 0.0, 0.1), 12.0)],
//! };
//! session.push_sweep(&sweep)?;
//! // In the planner's loop:
//! if let Some(costmap) = session.costmap_around(&Point3::new(0.0, 0.0, 0.3))? {
//!     println!("{} x {} cells", costmap.cols(), costmap.rows());
//! }
//! // At the end of the mission:
//! session.finish()?;
//! let summary = session.shutdown()?;
//! println!("{} training cycles", summary.training_cycles.len());
//! # Ok::<(), anyhow::Error>(())
//! ```

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use colmap::ColMapConfig;
use costmap::{Costmap, CostmapBuilder, CostmapConfig, TeVoxel};
use nalgebra::{Isometry3, Point3};
use ograph::{OGraph, OGraphConfig};
use serde::Serialize;
use trav_net::burn::tensor::Device;
use trav_net::{
    CycleMode, CycleReport, Ensemble, InitSource, OnlineConfig, OnlineLearner, OnlineSample,
    Strategy, TravModel, default_cpu_device,
};
use voxmap::{FeatureSet, Ray, VoxMapConfig, VoxelMap};

use crate::data::{feature_names, from_graph_sample, score};
use crate::estimator::Estimator;
use crate::frontend::{
    FrontEnd, FrontEndConfig, GraphCycle, LabelQuality, Prequential, StageTimes, Truth,
};
use crate::resume::{self, ResumeState};
use crate::source::{Event, Source};

/// Everything an [`OnlineSession`] needs. `Default` is every crate's measured `Default`, a
/// randomly initialised network (`bm0-ca1`) and no checkpoint. The binary's `run` starts from
/// the built-in base model instead, which measured better on every world tried: set
/// `online.strategy` to `bm1-ca1` ([`trav_net::Strategy::default`]) and pass
/// [`crate::base::builtin`] to [`OnlineSession::new`].
#[derive(Clone, Debug)]
pub struct SessionConfig {
    /// The robot-centric local map.
    pub map: VoxMapConfig,
    /// The collision map, with the robot's boxes (base_link).
    pub colmap: ColMapConfig,
    /// The graph; its `cycle_period_s` is the cycle period δt (data time).
    pub graph: OGraphConfig,
    /// The background learner; its `cycle_period_s` is the training budget of one cycle (wall
    /// seconds). Its network's `in_features` is set from `features`.
    pub online: OnlineConfig,
    /// The costmap of [`OnlineSession::costmap_around`].
    pub costmap: CostmapConfig,
    /// The network's input features.
    pub features: FeatureSet,
    /// Decision threshold on p(TR) of the online validation scores.
    pub threshold: f32,
    /// Inputs are held this long (data time, seconds, behind the newest timestamp) and
    /// released in time order, so a driver may push sweeps, poses and flags in any order
    /// within it. Inputs older than what was already released are dropped and counted
    /// ([`SessionStats::late`]).
    pub reorder_window_s: f64,
    /// Where the graph (`graph.og`) and the resume state (`resume-CYCLE.state`,
    /// [`crate::resume`]) are saved after every graph cycle and the newest model (`model/`)
    /// after every published model, each atomically; `None` keeps them in memory only.
    pub checkpoint_dir: Option<PathBuf>,
    /// The graph's memory budget ([`ograph::OGraph::set_memory_budget`]): beyond it, the voxel
    /// tiles the updates left alone longest go to a spill file; `None`: all in memory.
    pub graph_memory_budget: Option<ograph::MemoryBudget>,
    /// Where the learner trains and publishes its models (any burn device; the CPU by
    /// default).
    pub device: Device,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            map: VoxMapConfig::default(),
            colmap: ColMapConfig::default(),
            graph: OGraphConfig::default(),
            online: OnlineConfig {
                strategy: Strategy {
                    init: InitSource::Random,
                    mode: CycleMode::Continue,
                },
                ..OnlineConfig::default()
            },
            costmap: CostmapConfig::default(),
            features: FeatureSet::default(),
            threshold: 0.5,
            reorder_window_s: 0.25,
            checkpoint_dir: None,
            graph_memory_budget: None,
            device: default_cpu_device(),
        }
    }
}

/// One lidar return, world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LidarReturn {
    /// Time of the return, seconds (the same clock as the poses).
    pub time: f64,
    /// Sensor origin at the time of the return, world frame, metres.
    pub origin: Point3<f64>,
    /// The return's position, world frame, metres.
    pub position: Point3<f64>,
    /// Intensity (the driver's units).
    pub intensity: f32,
    /// Return number: 1 for the first (strongest) return, 2 for the second, …
    pub return_number: u8,
}

impl LidarReturn {
    /// A first return.
    pub fn new(time: f64, origin: Point3<f64>, position: Point3<f64>, intensity: f32) -> Self {
        Self {
            time,
            origin,
            position,
            intensity,
            return_number: 1,
        }
    }
}

/// One lidar sweep (a revolution, or whatever the driver publishes as one message).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LidarSweep {
    /// Its returns, world frame, each with its own time and sensor origin (a moving sensor is
    /// deskewed per point by the driver or by [`LidarSweep::from_sensor_frame`]).
    pub points: Vec<LidarReturn>,
}

impl LidarSweep {
    /// A sweep from points in the sensor frame: `(position, time, intensity, return number)`,
    /// each placed with `sensor_pose(time)` (the sensor in the world at that time, e.g. the
    /// robot pose interpolated and composed with the mount), so a spinning lidar on a moving
    /// robot is deskewed per point.
    pub fn from_sensor_frame(
        points: &[(Point3<f64>, f64, f32, u8)],
        sensor_pose: impl Fn(f64) -> Isometry3<f64>,
    ) -> Self {
        Self {
            points: points
                .iter()
                .map(|&(p, time, intensity, return_number)| {
                    let pose = sensor_pose(time);
                    LidarReturn {
                        time,
                        origin: Point3::from(pose.translation.vector),
                        position: pose * p,
                        intensity,
                        return_number,
                    }
                })
                .collect(),
        }
    }

    /// Time of the newest return (the sweep's timestamp), `None` when empty.
    pub fn time(&self) -> Option<f64> {
        self.points.iter().map(|p| p.time).reduce(f64::max)
    }

    /// The rays the local map integrates.
    ///
    /// # Errors
    /// A non-finite coordinate, time or intensity, naming the point.
    pub fn rays(&self) -> Result<Vec<Ray>> {
        self.points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let finite = p.time.is_finite()
                    && p.intensity.is_finite()
                    && p.origin
                        .iter()
                        .chain(p.position.iter())
                        .all(|v| v.is_finite());
                if !finite {
                    bail!("sweep point {i}: non-finite time, coordinate or intensity ({p:?})");
                }
                if p.return_number == 0 {
                    bail!("sweep point {i}: return number 0 (the first return is 1)");
                }
                Ok(Ray {
                    origin: p.origin,
                    end: p.position,
                    intensity: p.intensity,
                    return_number: p.return_number,
                })
            })
            .collect()
    }
}

/// One training cycle of the background learner, as the session reports it.
#[derive(Clone, Debug, Serialize)]
pub struct TrainingCycle {
    /// The learner's report (an `error` when the cycle failed).
    pub report: CycleReport,
    /// Data time (seconds since the start of the stream) of the newest graph cycle the
    /// learner had taken in.
    pub t_s: f64,
    /// Graph nodes at that graph cycle.
    pub nodes: usize,
    /// Whether the cycle published a model.
    pub published: bool,
}

/// A training cycle with the model it published, as [`OnlineSession::subscribe`] hands them out.
#[derive(Clone, Debug)]
pub struct TrainingEvent {
    /// The cycle.
    pub cycle: TrainingCycle,
    /// The published model (`None` when the cycle failed).
    pub model: Option<Arc<Ensemble>>,
}

/// Counters and stage timings of a session.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SessionStats {
    /// Wall time of the front end's stages.
    pub stages: StageTimes,
    /// Inputs handled (sweeps, poses, flags).
    pub events: usize,
    /// Inputs that came later than the reorder window allows, dropped.
    pub late: usize,
    /// Inputs skipped on resume (at or before the resumed graph's newest pose).
    pub skipped: usize,
    /// Building training cubes and online validation, wall seconds.
    pub samples_s: f64,
    /// Saving the graph and the resume state, wall seconds.
    pub graph_save_s: f64,
    /// Size of the newest resume state saved ([`crate::resume`]), bytes (0 without a
    /// checkpoint directory).
    pub resume_state_bytes: u64,
    /// Saving published models, wall seconds.
    pub model_save_s: f64,
}

/// What a session leaves when it shuts down.
#[derive(Debug)]
pub struct SessionSummary {
    /// Every graph cycle.
    pub graph_cycles: Vec<GraphCycle>,
    /// Every training cycle, in the order they finished.
    pub training_cycles: Vec<TrainingCycle>,
    /// The newest model (the base model, or `None` when no cycle ran from a random start).
    pub model: Option<Arc<Ensemble>>,
    /// The graph.
    pub graph: OGraph,
    /// Counters and timings.
    pub stats: SessionStats,
}

/// An input waiting in the reorder window: ordered by time, then by arrival.
struct Pending {
    time: f64,
    seq: u64,
    input: Input,
}

enum Input {
    Pose {
        pose: Isometry3<f64>,
        collision: Option<bool>,
    },
    Collision(bool),
    Sweep(Vec<Ray>),
}

impl PartialEq for Pending {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Pending {
    /// Reversed, so that [`BinaryHeap`] pops the oldest first.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .time
            .total_cmp(&self.time)
            .then(other.seq.cmp(&self.seq))
    }
}

/// What the session submitted to the learner at one graph cycle.
struct Submission {
    t_s: f64,
    nodes: usize,
}

/// The online-adaptive loop: see the [module docs](self).
pub struct OnlineSession {
    config: SessionConfig,
    names: Vec<String>,
    front: FrontEnd,
    learner: Option<OnlineLearner>,
    builder: CostmapBuilder,
    pending: BinaryHeap<Pending>,
    seq: u64,
    newest: f64,
    released: f64,
    collision: bool,
    /// Inputs handled at exactly the time `released` (a resume state's skip count).
    released_count: u64,
    /// Inputs to skip on resume: those before the time, and the first `n` at it.
    skip: Option<(f64, u64)>,
    finished: bool,
    submitted_cycle: HashMap<u32, u64>,
    /// The `updated_cycle` of each node when its cube was last computed (with or without a
    /// sample): an unchanged node's cube is not computed again.
    examined_cycle: HashMap<u32, u64>,
    submissions: Vec<Submission>,
    consumed: usize,
    published: Option<usize>,
    graph_cycles: Vec<GraphCycle>,
    training_cycles: Vec<TrainingCycle>,
    subscribers: Vec<mpsc::Sender<TrainingEvent>>,
    truth: Option<Truth>,
    stats: SessionStats,
}

impl OnlineSession {
    /// A session starting from `base` (strategies `bm1-*`, which need it) or a random
    /// network (`bm0-*`, `base` ignored).
    ///
    /// # Errors
    /// An invalid config (naming the section), a base model whose features differ from
    /// `config.features`, or a checkpoint directory that cannot be created.
    pub fn new(mut config: SessionConfig, base: Option<TravModel>) -> Result<Self> {
        if !(config.reorder_window_s.is_finite() && config.reorder_window_s >= 0.0) {
            bail!(
                "reorder_window_s {}: must be a finite number ≥ 0",
                config.reorder_window_s
            );
        }
        if !(config.threshold.is_finite() && (0.0..=1.0).contains(&config.threshold)) {
            bail!("threshold {}: must be in [0, 1]", config.threshold);
        }
        crate::frontend::check_resolutions(
            config.map.resolution,
            &[("costmap.resolution", config.costmap.resolution)],
        )?;
        config.online.net = config
            .online
            .net
            .clone()
            .with_in_features(config.features.len());
        let names = feature_names(&config.features);
        let base = match config.online.strategy.init {
            InitSource::Base => Some(base.with_context(|| {
                format!("strategy {}: needs a base model", config.online.strategy)
            })?),
            InitSource::Random => None,
        };
        let mut costmap = config.costmap.clone();
        costmap.resolution = config.map.resolution;
        let builder = CostmapBuilder::new(costmap).context("costmap config")?;
        let mut front = FrontEnd::new(FrontEndConfig {
            map: config.map.clone(),
            colmap: config.colmap.clone(),
            graph: config.graph.clone(),
        })?;
        front
            .graph
            .set_memory_budget(config.graph_memory_budget.clone())
            .context("graph memory budget")?;
        if let Some(dir) = &config.checkpoint_dir {
            std::fs::create_dir_all(dir).with_context(|| {
                format!("{}: cannot create the checkpoint directory", dir.display())
            })?;
        }
        let learner =
            OnlineLearner::spawn(config.online.clone(), names.clone(), base, &config.device)
                .context("online learner")?;
        Ok(Self {
            config,
            names,
            front,
            learner: Some(learner),
            builder,
            pending: BinaryHeap::new(),
            seq: 0,
            newest: f64::NEG_INFINITY,
            released: f64::NEG_INFINITY,
            collision: false,
            released_count: 0,
            skip: None,
            finished: false,
            submitted_cycle: HashMap::new(),
            examined_cycle: HashMap::new(),
            submissions: Vec::new(),
            consumed: 0,
            published: None,
            graph_cycles: Vec::new(),
            training_cycles: Vec::new(),
            subscribers: Vec::new(),
            truth: None,
            stats: SessionStats::default(),
        })
    }

    /// Resumes an interrupted session from its checkpoint directory `dir` (`graph.og`,
    /// `model/` and the resume state `resume-CYCLE.state`, as a session with
    /// `checkpoint_dir = dir` leaves them; [`OnlineSession::continue_checkpoint`]): the graph,
    /// the collision-map log, the local map, the newest pose and the cycle and snapshot clocks
    /// continue from the last graph cycle saved, the saved model (an ensemble's first member)
    /// is the base model (strategy `bm1-ca1` unless `config` asks for another `bm1-*`), and
    /// the inputs handled before that cycle's save are skipped: pushed the same stream, the
    /// front end ends as an uninterrupted one would.
    ///
    /// What is not restored: the reorder window (inputs after the save are pushed again by
    /// the driver), the report rows and timings of the cycles before the save
    /// ([`OnlineSession::graph_cycles`], [`OnlineSession::training_cycles`],
    /// [`OnlineSession::stats`] cover the resumed part), the learner's optimiser state
    /// (training continues from the saved weights; the first submission carries every cube
    /// of the graph, as every submission does) and the newest model's training cycle for the
    /// prequential scores (they resume with the first cycle the resumed learner publishes).
    /// The model is the newest saved one, which may be older than the graph.
    ///
    /// # Errors
    /// A missing or unreadable graph, model or resume state (naming the file), a model on
    /// other features, or a resume state of another map or collision-map configuration.
    pub fn resume(mut config: SessionConfig, dir: &Path) -> Result<Self> {
        let graph_path = dir.join("graph.og");
        if !graph_path.exists() {
            bail!("{}: no graph to resume", graph_path.display());
        }
        let graph = OGraph::load_within(&graph_path, config.graph_memory_budget.as_ref())
            .with_context(|| format!("resume {}", graph_path.display()))?;
        let model_dir = dir.join("model");
        // A model save killed between its renames leaves the previous model aside: put it back.
        trav_net::recover_interrupted_save(&model_dir)
            .with_context(|| format!("resume {}", model_dir.display()))?;
        let base = if model_dir.is_dir() {
            // An ensemble's members all continue from its first (the learner starts its K
            // members from one base model).
            Ensemble::load_for_features(
                &model_dir,
                &config.device,
                &feature_names(&config.features),
            )
            .with_context(|| format!("resume {}", model_dir.display()))?
            .members
            .into_iter()
            .next()
        } else {
            None
        };
        if base.is_some() && config.online.strategy.init == InitSource::Random {
            config.online.strategy = Strategy::default();
        }
        config
            .checkpoint_dir
            .get_or_insert_with(|| dir.to_path_buf());
        let mut session = Self::new(config, base)?;
        session.continue_checkpoint(dir, graph)?;
        Ok(session)
    }

    /// Continues `graph` (loaded from `dir/graph.og`) and, when `dir` holds the resume state
    /// of the graph's cycle ([`crate::resume`]), the front end and the input position saved
    /// with it; returns whether it found that state. Without it (a checkpoint of an older
    /// version), only the graph continues ([`OnlineSession::continue_graph`]): the
    /// collision-map log and the local map start empty and refill within one collision-box
    /// length of driving, while the graph keeps every label they gave. Call it before pushing
    /// any input.
    ///
    /// # Errors
    /// As [`OnlineSession::continue_graph`]; an unreadable or mismatching resume state.
    pub fn continue_checkpoint(&mut self, dir: &Path, graph: OGraph) -> Result<bool> {
        let path = resume::state_path(dir, graph.cycle());
        let state = if path.exists() {
            let state = ResumeState::load(&path)?;
            if state.graph_cycle != graph.cycle() {
                bail!(
                    "{}: the resume state is of graph cycle {}, the graph's is {}",
                    path.display(),
                    state.graph_cycle,
                    graph.cycle()
                );
            }
            Some(state)
        } else {
            None
        };
        self.continue_graph(graph)?;
        let Some(state) = state else {
            return Ok(false);
        };
        self.front.restore(state.front, &path)?;
        self.collision = state.collision;
        self.skip = Some((state.skip_time, state.skip_count));
        self.submitted_cycle = state.submitted.into_iter().collect();
        Ok(true)
    }

    /// Continues `graph` (a saved session's) instead of an empty one, with this session's
    /// sample filter and label growth; inputs at or before its newest pose are skipped. Call it
    /// before pushing any input.
    ///
    /// # Errors
    /// Data was pushed already, or the growth settings are invalid.
    pub fn continue_graph(&mut self, mut graph: OGraph) -> Result<()> {
        if self.stats.events > 0 {
            bail!("continue_graph: the session has handled inputs already");
        }
        self.skip = graph.last_time().map(|t| (t, u64::MAX));
        graph.set_sample_filter(self.config.graph.sample_filter);
        // Growth is recomputed over the whole graph (every evicted tile read back) only where
        // this session's settings differ from the graph's.
        let (want, have) = (&self.config.graph, graph.config());
        if (want.ntr_growth_m, want.ntr_growth_max_permeability)
            != (have.ntr_growth_m, have.ntr_growth_max_permeability)
        {
            graph
                .set_ntr_growth(want.ntr_growth_m, want.ntr_growth_max_permeability)
                .context("graph.ntr_growth_m")?;
        }
        let want = self.config.graph.collision_ntr_max_permeability;
        if want != graph.config().collision_ntr_max_permeability {
            graph
                .set_collision_ntr_max_permeability(want)
                .context("graph.collision_ntr_max_permeability")?;
        }
        graph
            .set_memory_budget(self.config.graph_memory_budget.clone())
            .context("graph memory budget")?;
        self.front.graph = graph;
        Ok(())
    }

    /// Measures data time (the reports' `t_s`) from `t0` instead of the first input handled
    /// (for a resumed session: the original stream's start).
    pub fn set_stream_start(&mut self, t0: f64) {
        self.front.set_start(t0);
    }

    /// Ground truth of the data, when it has one (a simulator, a labelled recording): every
    /// graph cycle then reports how good its self-supervised labels are
    /// ([`GraphCycle::label_quality`]). Never seen by training.
    pub fn set_label_truth(&mut self, truth: Truth) {
        self.truth = Some(truth);
    }

    /// A receiver of every training cycle from now on, with the model it published.
    pub fn subscribe(&mut self) -> mpsc::Receiver<TrainingEvent> {
        let (tx, rx) = mpsc::channel();
        self.subscribers.push(tx);
        rx
    }

    /// A pose of base_link in the world at `time` (seconds).
    ///
    /// # Errors
    /// A non-finite time or pose; an error of the front end or the learner it triggers.
    pub fn push_pose(&mut self, time: f64, pose: Isometry3<f64>) -> Result<()> {
        self.push_input(
            time,
            Input::Pose {
                pose,
                collision: None,
            },
        )
    }

    /// A pose with the collision flag in force at it (sources that carry both in one message).
    ///
    /// # Errors
    /// As [`OnlineSession::push_pose`].
    pub fn push_pose_with_flag(
        &mut self,
        time: f64,
        pose: Isometry3<f64>,
        collision: bool,
    ) -> Result<()> {
        self.push_input(
            time,
            Input::Pose {
                pose,
                collision: Some(collision),
            },
        )
    }

    /// The operator's collision flag from `time` on (`true`: the robot is stuck against
    /// something it cannot push through). Poses take the newest flag at or before their time.
    ///
    /// # Errors
    /// A non-finite time; an error of the front end or the learner it triggers.
    pub fn push_collision(&mut self, time: f64, collision: bool) -> Result<()> {
        self.push_input(time, Input::Collision(collision))
    }

    /// A lidar sweep, timestamped by its newest return. An empty sweep is ignored.
    ///
    /// # Errors
    /// A non-finite point (naming it); an error of the front end or the learner it triggers.
    pub fn push_sweep(&mut self, sweep: &LidarSweep) -> Result<()> {
        let Some(time) = sweep.time() else {
            return Ok(());
        };
        let rays = sweep.rays()?;
        self.push_input(time, Input::Sweep(rays))
    }

    /// Pushes one event of a [`Source`] (the simulator or a recording).
    ///
    /// # Errors
    /// As the push methods.
    pub fn push_event(&mut self, event: Event) -> Result<()> {
        match event {
            Event::Pose {
                time,
                pose,
                collision,
            } => self.push_pose_with_flag(time, pose, collision),
            Event::Sweep { time, rays } => self.push_input(time, Input::Sweep(rays)),
        }
    }

    /// Runs a whole source through the session, then [`OnlineSession::finish`]. `each` is
    /// called after every event with its data time (seconds since the stream's start), for
    /// progress or pacing.
    ///
    /// # Errors
    /// A source error or any error of the push methods.
    pub fn run_source(
        &mut self,
        source: &mut dyn Source,
        mut each: impl FnMut(&Self, f64),
    ) -> Result<()> {
        let (t0, _) = source.span();
        loop {
            let t = Instant::now();
            let Some(event) = source.next_event()? else {
                break;
            };
            self.front.times.input_s += t.elapsed().as_secs_f64();
            let time = event.time();
            self.push_event(event)?;
            each(self, time - t0);
        }
        self.finish()
    }

    fn push_input(&mut self, time: f64, input: Input) -> Result<()> {
        if self.finished {
            bail!("the session is finished: no more inputs");
        }
        if !time.is_finite() {
            bail!("input time {time}: not finite");
        }
        if let Input::Pose { pose, .. } = &input {
            let ok = pose.translation.vector.iter().all(|v| v.is_finite())
                && pose.rotation.coords.iter().all(|v| v.is_finite());
            if !ok {
                bail!("pose at t = {time}: non-finite translation or rotation");
            }
        }
        if time < self.released {
            self.stats.late += 1;
            return Ok(());
        }
        self.seq += 1;
        self.pending.push(Pending {
            time,
            seq: self.seq,
            input,
        });
        self.newest = self.newest.max(time);
        self.release(self.newest - self.config.reorder_window_s)?;
        self.poll()
    }

    /// Hands every pending input at or before `until` to the front end, oldest first.
    fn release(&mut self, until: f64) -> Result<()> {
        while self.pending.peek().is_some_and(|p| p.time <= until) {
            let Some(p) = self.pending.pop() else { break };
            if p.time == self.released {
                self.released_count += 1;
            } else {
                self.released_count = 1;
            }
            self.released = p.time;
            self.stats.events += 1;
            if self
                .skip
                .is_some_and(|(t, n)| p.time < t || (p.time == t && self.released_count <= n))
            {
                self.stats.skipped += 1;
                match p.input {
                    Input::Collision(c)
                    | Input::Pose {
                        collision: Some(c), ..
                    } => self.collision = c,
                    _ => {}
                }
                continue;
            }
            let event = match p.input {
                Input::Collision(c) => {
                    self.collision = c;
                    continue;
                }
                Input::Pose { pose, collision } => {
                    if let Some(c) = collision {
                        self.collision = c;
                    }
                    Event::Pose {
                        time: p.time,
                        pose,
                        collision: self.collision,
                    }
                }
                Input::Sweep(rays) => Event::Sweep { time: p.time, rays },
            };
            if let Some(gc) = self.front.handle(event)? {
                self.graph_cycle(gc)?;
            }
        }
        Ok(())
    }

    /// A completed graph cycle: its training cubes to the learner, online validation of the
    /// newest model on its new nodes, label quality, the graph saved.
    ///
    /// Only the cubes of nodes created or changed since their cube was last computed are
    /// computed and sent: the learner keeps every cube it was sent and takes in only new or
    /// changed ones, so the others would change nothing, and the cost of a cycle follows
    /// what changed, not the size of the graph (whose old tiles may be on disk).
    fn graph_cycle(&mut self, mut gc: GraphCycle) -> Result<()> {
        let t = Instant::now();
        let n_features = self.config.features.len();
        let graph = &self.front.graph;
        let mut cubes = Vec::new();
        for node in graph.nodes() {
            if self.examined_cycle.get(&node.id) == Some(&node.updated_cycle) {
                continue;
            }
            self.examined_cycle.insert(node.id, node.updated_cycle);
            if let Some(s) = graph
                .sample(node.id, &self.config.features)
                .with_context(|| format!("training cube of graph node {}", node.id))?
            {
                cubes.push(s);
            }
        }
        let mut new_nodes = Vec::new();
        let batch: Vec<OnlineSample> = cubes
            .into_iter()
            .map(|s| {
                let changed = self.submitted_cycle.get(&s.node_id) != Some(&s.updated_cycle);
                let new = !self.submitted_cycle.contains_key(&s.node_id);
                self.submitted_cycle.insert(s.node_id, s.updated_cycle);
                let id = u64::from(s.node_id);
                let sample = from_graph_sample(s, n_features);
                if new {
                    new_nodes.push(sample.clone());
                }
                OnlineSample {
                    id,
                    sample,
                    changed,
                }
            })
            .collect();
        let learner = self.learner.as_ref().context("the learner has stopped")?;
        // Test, then train: the newest model on the new nodes' self-supervised labels.
        if let (Some(model), Some(model_cycle)) = (learner.latest(), self.published)
            && !new_nodes.is_empty()
        {
            let s = score(&model, &new_nodes, self.config.threshold)?;
            gc.prequential = Some(Prequential {
                model_cycle,
                cubes: new_nodes.len(),
                n: s.n,
                mcc: s.mcc,
                f1: s.f1,
            });
        }
        // Every cycle with cubes in the graph reaches the learner (a cycle of replay when none
        // changed), as when every cube was sent.
        if !self.submitted_cycle.is_empty() {
            learner.submit(batch).context("online learner")?;
            self.submissions.push(Submission {
                t_s: gc.t_s,
                nodes: gc.nodes,
            });
        }
        self.stats.samples_s += t.elapsed().as_secs_f64();
        gc.label_quality = self
            .truth
            .as_ref()
            .map(|t| LabelQuality::of(&self.front.graph, t))
            .transpose()?;
        if let Some(dir) = self.config.checkpoint_dir.clone() {
            let t = Instant::now();
            self.save_checkpoint(&dir)?;
            self.stats.graph_save_s += t.elapsed().as_secs_f64();
        }
        self.graph_cycles.push(gc);
        Ok(())
    }

    /// Saves the resume state of this graph cycle, then `graph.og`, then removes the resume
    /// states of other cycles (see [`crate::resume`]: the state matching the graph on disk
    /// exists at every moment).
    fn save_checkpoint(&mut self, dir: &Path) -> Result<()> {
        let graph_cycle = self.front.graph.cycle();
        let mut submitted: Vec<(u32, u64)> =
            self.submitted_cycle.iter().map(|(k, v)| (*k, *v)).collect();
        submitted.sort_unstable();
        let state = ResumeState {
            graph_cycle,
            front: self.front.state()?,
            collision: self.collision,
            skip_time: self.released,
            skip_count: self.released_count,
            submitted,
        };
        let bytes = state.to_bytes()?;
        self.stats.resume_state_bytes = bytes.len() as u64;
        let state_path = resume::state_path(dir, graph_cycle);
        crate::durable::write_atomic(&state_path, &bytes)?;
        let path = dir.join("graph.og");
        self.front
            .graph
            .save(&path)
            .with_context(|| format!("{}: cannot save the graph", path.display()))?;
        for (cycle, old) in resume::state_files(dir) {
            if cycle != graph_cycle {
                std::fs::remove_file(&old).with_context(|| {
                    format!("{}: cannot remove an older resume state", old.display())
                })?;
            }
        }
        remove_temporaries(dir);
        Ok(())
    }

    /// Takes in the learner's finished cycles: records them, saves every published model to
    /// the checkpoint directory and hands them to the subscribers. The push methods call it;
    /// call it yourself to get reports while no input arrives.
    ///
    /// # Errors
    /// A model that cannot be saved.
    pub fn poll(&mut self) -> Result<()> {
        let Some(learner) = &self.learner else {
            return Ok(());
        };
        for report in learner.poll() {
            self.consumed += report.merged_submissions;
            let last = self.submissions.get(self.consumed.saturating_sub(1));
            let (t_s, nodes) = last.map_or((0.0, 0), |s| (s.t_s, s.nodes));
            let model = match &report.error {
                None => learner.latest(),
                Some(_) => None,
            };
            if let Some(m) = &model {
                // With prequential selection a cycle's model may be held back: the published
                // one comes from an earlier cycle (or is still the base model).
                self.published = report.published_cycle.or(self.published);
                if let Some(dir) = &self.config.checkpoint_dir {
                    let t = Instant::now();
                    save_model(m, &dir.join("model"))?;
                    self.stats.model_save_s += t.elapsed().as_secs_f64();
                }
            }
            let cycle = TrainingCycle {
                report,
                t_s,
                nodes,
                published: model.is_some(),
            };
            self.training_cycles.push(cycle.clone());
            let event = TrainingEvent { cycle, model };
            self.subscribers.retain(|s| s.send(event.clone()).is_ok());
        }
        Ok(())
    }

    /// Ends the input: releases the reorder window, closes the last graph cycle, and waits
    /// (at most three training budgets per ensemble member plus two minutes) until the
    /// learner has taken in every submission, so nothing completed is lost. The session stays
    /// queryable; further inputs are refused.
    ///
    /// # Errors
    /// An error of the front end, the learner or a checkpoint write.
    pub fn finish(&mut self) -> Result<()> {
        if self.finished {
            return Ok(());
        }
        self.release(f64::INFINITY)?;
        self.finished = true;
        if let Some(gc) = self.front.finish()? {
            self.graph_cycle(gc)?;
        }
        self.poll()?;
        let distinct = self.submitted_cycle.len();
        if distinct >= self.config.online.min_samples.max(1)
            && self.consumed < self.submissions.len()
        {
            let online = &self.config.online;
            let limit = Instant::now()
                + Duration::from_secs_f64(
                    3.0 * online.cycle_period_s * online.ensemble_size as f64 + 120.0,
                );
            while self.consumed < self.submissions.len() && Instant::now() < limit {
                std::thread::sleep(Duration::from_millis(20));
                self.poll()?;
            }
        }
        Ok(())
    }

    /// Stops the learner (after its cycle in flight) and returns what the session holds.
    ///
    /// # Errors
    /// The learner thread panicked.
    pub fn shutdown(mut self) -> Result<SessionSummary> {
        self.poll()?;
        let model = self.latest_model();
        if let Some(l) = self.learner.take() {
            l.shutdown().context("online learner")?;
        }
        self.stats.stages = self.front.times.clone();
        Ok(SessionSummary {
            graph_cycles: self.graph_cycles,
            training_cycles: self.training_cycles,
            model,
            graph: self.front.graph,
            stats: self.stats,
        })
    }

    /// The newest published model (the base model before the first cycle; `None` from a
    /// random start until a cycle publishes).
    pub fn latest_model(&self) -> Option<Arc<Ensemble>> {
        self.learner.as_ref().and_then(OnlineLearner::latest)
    }

    /// The estimator of the newest model.
    pub fn estimator(&self) -> Option<Estimator> {
        let model = self.latest_model()?;
        Estimator::new(model, self.config.features.clone()).ok()
    }

    /// p(TR) of the local map's voxels with returns in the cube of half extent `half_extent`
    /// metres around `center` (world frame), from the newest model; `None` before any model.
    ///
    /// # Errors
    /// A failed prediction.
    pub fn traversability_around(
        &self,
        center: &Point3<f64>,
        half_extent: f64,
    ) -> Result<Option<Vec<TeVoxel>>> {
        self.estimator()
            .map(|e| e.te_around(&self.front.map, center, half_extent))
            .transpose()
    }

    /// The costmap (the config's window) around the robot position `robot` (world frame),
    /// from the newest model; `None` before any model or while the window holds no voxel
    /// with returns.
    ///
    /// # Errors
    /// A failed prediction or costmap build (e.g. a non-finite position).
    pub fn costmap_around(&mut self, robot: &Point3<f64>) -> Result<Option<Costmap>> {
        let Some(estimator) = self.estimator() else {
            return Ok(None);
        };
        let c = self.builder.config();
        let min = robot + c.window_min;
        let max = robot + c.window_max;
        let te = estimator.te_voxels(&self.front.map, &min, &max)?;
        if te.is_empty() {
            return Ok(None);
        }
        Ok(Some(self.builder.build(&te, robot).context("costmap")?))
    }

    /// The robot-centric local map.
    pub fn local_map(&self) -> &VoxelMap {
        &self.front.map
    }

    /// The graph of submaps.
    pub fn graph(&self) -> &OGraph {
        &self.front.graph
    }

    /// The newest pose handled (base_link in the world).
    pub fn pose(&self) -> Option<Isometry3<f64>> {
        self.front.pose
    }

    /// The configuration (with the network's input width set).
    pub fn config(&self) -> &SessionConfig {
        &self.config
    }

    /// The network's input feature names.
    pub fn feature_names(&self) -> &[String] {
        &self.names
    }

    /// Every graph cycle so far.
    pub fn graph_cycles(&self) -> &[GraphCycle] {
        &self.graph_cycles
    }

    /// Every training cycle so far, in the order they finished.
    pub fn training_cycles(&self) -> &[TrainingCycle] {
        &self.training_cycles
    }

    /// Graph cycles whose cubes the learner has not taken in yet.
    pub fn pending_submissions(&self) -> usize {
        self.submissions.len().saturating_sub(self.consumed)
    }

    /// Counters and timings so far.
    pub fn stats(&self) -> SessionStats {
        SessionStats {
            stages: self.front.times.clone(),
            ..self.stats.clone()
        }
    }
}

/// Saves every member of `model` to `dir` (atomically; an ensemble of one in the single-model
/// layout).
fn save_model(model: &Ensemble, dir: &Path) -> Result<()> {
    model
        .save(dir)
        .with_context(|| format!("{}: cannot save the model", dir.display()))
}

/// Removes what writes of an earlier, killed process left in the checkpoint directory `dir`:
/// `.NAME.tmp-PID` (the pipeline's and the costmap's atomic writes) and `graph.og.tmp-PID`
/// (ograph's). Every write of this process renamed its temporary file already, and one process
/// writes a checkpoint directory at a time, so none is in use. Best effort: a file that cannot
/// be removed stays (it is never read).
fn remove_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.filter_map(|e| e.ok()) {
        let name = e.file_name().to_string_lossy().into_owned();
        let ours =
            (name.starts_with('.') && name.contains(".tmp-")) || name.starts_with("graph.og.tmp-");
        if ours && e.path().is_file() {
            let _ = std::fs::remove_file(e.path());
        }
    }
}
