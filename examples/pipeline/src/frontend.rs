//! The mapping and self-labelling front end of the online loop (docs/ARCHITECTURE.md): sweeps into the
//! robot-centric local map, pose samples and flags into the collision-map state log, a
//! snapshot of the local map every second, and every cycle period a map batch folded into
//! the OGraph. The same code maps the training data and the held-out test scene.

use std::collections::HashMap;
use std::time::Instant;

use anyhow::{Context, Result};
use colmap::Label;
use colmap::{ColMapConfig, StateLog};
use forest_sim::VoxelSource;
use nalgebra::{Isometry3, Point3};
use ograph::{OGraph, OGraphConfig, SnapshotBuffer, UpdateReport, VoxelFilter};
use serde::{Deserialize, Serialize};
use trav_net::ConfusionMatrix;
use voxmap::{VoxMapConfig, VoxelKey, VoxelMap};

use crate::memory::{GraphSize, ProcessMemory};
use crate::recording::RobotBoxes;
use crate::source::{Event, Source};

/// Seconds a cycle boundary may come early (pose times are rounded to 1 µs).
const TIME_EPSILON_S: f64 = 1e-6;

/// Wall time spent in each stage, seconds.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageTimes {
    /// Reading or simulating the input.
    pub input_s: f64,
    /// Ray integration into the local map (set_center included).
    pub integrate_s: f64,
    /// Pushing states into the collision-map log.
    pub colmap_s: f64,
    /// Local-map snapshots.
    pub snapshot_s: f64,
    /// Map batches and graph updates.
    pub graph_s: f64,
    /// Rays integrated.
    pub rays: usize,
    /// Sweeps integrated.
    pub sweeps: usize,
}

/// One graph cycle: what the update did.
#[derive(Clone, Debug, Serialize)]
pub struct GraphCycle {
    /// Cycle number (from 0).
    pub cycle: u64,
    /// Data time at the end of the cycle, seconds since the start of the stream.
    pub t_s: f64,
    /// Nodes in the graph.
    pub nodes: usize,
    /// Nodes created by this update.
    pub new_nodes: usize,
    /// Voxels stored in the graph.
    pub voxels: usize,
    /// Voxels in the batch.
    pub batch_voxels: usize,
    /// Wall time of batch + update, seconds (eviction to the memory budget included).
    pub update_s: f64,
    /// The graph's size after the cycle: nodes, voxels, bytes in memory and evicted, bytes
    /// per node and per square metre.
    pub graph: GraphSize,
    /// Tiles of voxel columns the update read back from the spill file (memory budget).
    pub reloaded_tiles: usize,
    /// Tiles evicted to the spill file after the update (memory budget).
    pub evicted_tiles: usize,
    /// The process's resident set size at the end of the graph update, bytes (Linux
    /// `VmRSS`; `None` elsewhere).
    pub rss_bytes: Option<u64>,
    /// The process's peak resident set size so far, bytes (Linux `VmHWM`; `None` elsewhere).
    pub peak_rss_bytes: Option<u64>,
    /// The graph's self-supervised labels against ground truth, when the data has it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label_quality: Option<LabelQuality>,
    /// Online validation without ground truth ("test, then train"): the newest published
    /// model scored on the self-supervised labels of this cycle's new nodes, which it has not
    /// been trained on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub prequential: Option<Prequential>,
}

/// A model scored on data it has not seen yet: the new nodes of a graph cycle.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Prequential {
    /// The training cycle that published the model.
    pub model_cycle: usize,
    /// New cubes scored.
    pub cubes: usize,
    /// Labelled voxels scored.
    pub n: u64,
    /// MCC against the self-supervised labels.
    pub mcc: f64,
    /// F1 against the self-supervised labels.
    pub f1: f64,
}

/// Self-supervised labels of a graph compared with ground truth (the simulator's, or a
/// recording's `labels.csv`): how good is the supervision the learner gets?
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LabelQuality {
    /// Labelled TR, truth TR.
    pub tr_tr: usize,
    /// Labelled TR, truth NTR.
    pub tr_ntr: usize,
    /// Labelled NTR, truth TR.
    pub ntr_tr: usize,
    /// Labelled NTR, truth NTR.
    pub ntr_ntr: usize,
    /// Labelled TR, no truth (free space by the ground truth: lidar noise or pose drift).
    pub tr_none: usize,
    /// Labelled NTR, no truth (free space by the ground truth: lidar noise or pose drift).
    pub ntr_none: usize,
    /// Labelled TR without returns (free space the robot drove through); not counted above.
    pub tr_free: usize,
    /// Labelled NTR without returns (free space in a collision box); not counted above.
    pub ntr_free: usize,
    /// Matthews correlation of the labels with the truth (over voxels that have both).
    pub mcc: f64,
    /// Of the NTR labels, those from object-level growth (`graph.ntr_growth_m`).
    pub grown_ntr: usize,
    /// The labelled voxels with returns and a truth, by source (`tr`: labelled TR); empty
    /// when the truth has no sources (a recording's `labels.csv`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub by_source: Vec<SourceErrors>,
}

/// Voxels of one source (the simulator's ground truth: the ground or an object kind) and one
/// true class, and how many of them a model predicts (or the self-supervision labels) TR.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct SourceErrors {
    /// `ground` or the object kind (`trunk`, `bush`, …).
    pub source: String,
    /// The true class, `TR` or `NTR`.
    pub truth: String,
    /// Voxels of this source and class.
    pub voxels: usize,
    /// Of which predicted (or labelled) TR.
    pub tr: usize,
}

impl SourceErrors {
    /// Tallies `(source, true label 1 TR / 0 NTR, predicted or labelled TR)` triples, sorted by source, then
    /// NTR before TR.
    pub fn tally<'a>(rows: impl IntoIterator<Item = (&'a str, u8, bool)>) -> Vec<Self> {
        let mut counts: std::collections::BTreeMap<(&str, u8), (usize, usize)> =
            std::collections::BTreeMap::new();
        for (source, label, tr) in rows {
            let c = counts.entry((source, label)).or_default();
            c.0 += 1;
            c.1 += usize::from(tr);
        }
        counts
            .into_iter()
            .map(|((source, label), (voxels, tr))| Self {
                source: source.to_string(),
                truth: if label == 1 { "TR" } else { "NTR" }.to_string(),
                voxels,
                tr,
            })
            .collect()
    }

    /// Voxels the model gets wrong.
    pub fn errors(&self) -> usize {
        if self.truth == "TR" {
            self.voxels - self.tr
        } else {
            self.tr
        }
    }
}

/// Ground truth per voxel key: label (1 TR, 0 NTR) and, from the simulator, its source.
pub type Truth = HashMap<VoxelKey, (u8, Option<VoxelSource>)>;

impl LabelQuality {
    /// Compares every labelled voxel of `graph` that has returns (its training label, object-level
    /// growth included) with `truth`, and counts the labelled ones without returns.
    ///
    /// # Errors
    /// Voxels the graph evicted to its spill file cannot be read back.
    pub fn of(graph: &OGraph, truth: &Truth) -> Result<Self> {
        let mut q = Self::default();
        let mut sourced = Vec::new();
        graph
            .for_each_voxel_unsorted(|key, v| {
                if !VoxelFilter::WithReturns.keeps(&v.voxel) {
                    match v.label {
                        Label::Traversable => q.tr_free += 1,
                        Label::NonTraversable => q.ntr_free += 1,
                        Label::Unlabelled => {}
                    }
                    return;
                }
                let label = graph.training_label_of(&key, v);
                let entry = truth.get(&key);
                let t = entry.map(|t| t.0);
                if let (Some((l, Some(source))), Label::Traversable | Label::NonTraversable) =
                    (entry, label)
                {
                    sourced.push((source.name(), *l, label == Label::Traversable));
                }
                match (label, t) {
                    (Label::Unlabelled, _) => {}
                    (Label::Traversable, Some(1)) => q.tr_tr += 1,
                    (Label::Traversable, Some(_)) => q.tr_ntr += 1,
                    (Label::Traversable, None) => q.tr_none += 1,
                    (Label::NonTraversable, Some(1)) => q.ntr_tr += 1,
                    (Label::NonTraversable, Some(_)) => q.ntr_ntr += 1,
                    (Label::NonTraversable, None) => q.ntr_none += 1,
                }
            })
            .context("label quality: reading the graph")?;
        q.mcc = ConfusionMatrix {
            tp: q.tr_tr as u64,
            tn: q.ntr_ntr as u64,
            fp: q.ntr_tr as u64,
            fn_: q.tr_ntr as u64,
        }
        .mcc();
        q.by_source = SourceErrors::tally(sourced);
        q.grown_ntr = graph.grown_ntr();
        Ok(q)
    }
}

/// The front end's parameters.
#[derive(Clone, Debug)]
pub struct FrontEndConfig {
    /// Local map.
    pub map: VoxMapConfig,
    /// Collision map, with the robot's boxes.
    pub colmap: ColMapConfig,
    /// Graph (its `cycle_period_s` is the cycle period δt).
    pub graph: OGraphConfig,
}

impl FrontEndConfig {
    /// The config with the data's robot boxes (a recording's or the simulator's, base_link).
    pub fn with_robot_boxes(mut self, boxes: RobotBoxes) -> Self {
        self.colmap.robot_box = boxes.robot_box;
        self.colmap.collision_box = boxes.collision_box;
        self
    }
}

/// The map owns the voxel size: each consumer's `resolution` (`(name, metres)`) must be the
/// map's, or the labels, graph voxels and costmap cells would sit on another grid than the
/// map's voxels.
///
/// # Errors
/// The first consumer whose resolution differs, naming both.
pub fn check_resolutions(map: f64, consumers: &[(&str, f64)]) -> Result<()> {
    for &(name, r) in consumers {
        if (r - map).abs() > 1e-9 * map.abs().max(1.0) {
            anyhow::bail!(
                "{name} {r} m differs from map.resolution {map} m: the map owns the voxel size; \
                 give every section the map's resolution"
            );
        }
    }
    Ok(())
}

/// Everything a front end holds besides its graph, taken right after a graph cycle (when the
/// snapshot buffer is empty): with the graph saved at that cycle, a front end restored from it
/// ([`FrontEnd::restore`]) continues exactly as one that never stopped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrontEndState {
    /// The collision-map state log: every stored robot state and the sampler's memory.
    pub log: StateLog,
    /// The local map in voxmap's file format ([`VoxelMap::to_bytes`]).
    pub local_map: Vec<u8>,
    /// The newest pose sample.
    pub pose: Option<Isometry3<f64>>,
    /// Time of the stream's first event, seconds.
    pub start: Option<f64>,
    /// Start of the current graph cycle (the last cycle's end), seconds.
    pub cycle_start: Option<f64>,
    /// Time of the newest event handled, seconds.
    pub last_time: Option<f64>,
    /// The snapshot buffer's newest snapshot and last batch end ([`SnapshotBuffer::times`]).
    pub snapshot_times: (Option<f64>, Option<f64>),
}

/// The front end's state.
pub struct FrontEnd {
    /// The robot-centric local map.
    pub map: VoxelMap,
    /// The collision-map state log.
    pub log: StateLog,
    buffer: SnapshotBuffer,
    /// The graph.
    pub graph: OGraph,
    /// The newest pose sample.
    pub pose: Option<Isometry3<f64>>,
    start: Option<f64>,
    cycle_start: Option<f64>,
    last_time: Option<f64>,
    /// Stage timings.
    pub times: StageTimes,
}

impl FrontEnd {
    /// An empty front end. The robot and collision boxes are `config.colmap`'s.
    pub fn new(config: FrontEndConfig) -> Result<Self> {
        check_resolutions(
            config.map.resolution,
            &[
                ("colmap.resolution", config.colmap.resolution),
                ("graph.resolution", config.graph.resolution),
            ],
        )?;
        let colmap = ColMapConfig {
            resolution: config.map.resolution,
            ..config.colmap.clone()
        };
        let graph_config = OGraphConfig {
            resolution: config.map.resolution,
            ..config.graph.clone()
        };
        Ok(Self {
            map: VoxelMap::new(config.map.clone()).context("local map config")?,
            log: StateLog::new(colmap).context("collision map config")?,
            buffer: SnapshotBuffer::new(graph_config.clone()).context("graph config")?,
            graph: OGraph::new(graph_config).context("graph config")?,
            pose: None,
            start: None,
            cycle_start: None,
            last_time: None,
            times: StageTimes::default(),
        })
    }

    /// What the front end holds besides the graph ([`FrontEndState`]).
    ///
    /// # Errors
    /// The snapshot buffer is not empty (call it right after a graph cycle), or the local map
    /// cannot be encoded.
    pub fn state(&self) -> Result<FrontEndState> {
        if !self.buffer.is_empty() {
            anyhow::bail!(
                "front-end state: the snapshot buffer holds snapshots since the last cycle"
            );
        }
        Ok(FrontEndState {
            log: self.log.clone(),
            local_map: self.map.to_bytes().context("local map")?,
            pose: self.pose,
            start: self.start,
            cycle_start: self.cycle_start,
            last_time: self.last_time,
            snapshot_times: self.buffer.times(),
        })
    }

    /// Continues from `state` (as [`FrontEnd::state`] took it, with the graph of the same
    /// cycle already in place): the local map, the collision-map log, the newest pose and the
    /// cycle and snapshot clocks. `source` names the state's file in errors.
    ///
    /// # Errors
    /// A local map that does not decode, or a map or collision-map configuration other than
    /// this front end's (a resumed run must map as the interrupted one did); nothing changes then.
    pub fn restore(&mut self, state: FrontEndState, source: &std::path::Path) -> Result<()> {
        let map = VoxelMap::from_bytes(&state.local_map, source)
            .with_context(|| format!("{}: local map", source.display()))?;
        if map.config() != self.map.config() {
            anyhow::bail!(
                "{}: the saved local map's configuration differs from this run's `[map]` \
                 (resume with the interrupted run's configuration)",
                source.display()
            );
        }
        if state.log.config() != self.log.config() {
            anyhow::bail!(
                "{}: the saved collision-map log's configuration differs from this run's \
                 `[colmap]` or robot boxes (resume with the interrupted run's configuration and data)",
                source.display()
            );
        }
        let (last_snapshot, last_batch_end) = state.snapshot_times;
        let buffer =
            SnapshotBuffer::resume(self.graph.config().clone(), last_snapshot, last_batch_end)
                .with_context(|| format!("{}: snapshot times", source.display()))?;
        self.map = map;
        self.log = state.log;
        self.buffer = buffer;
        self.pose = state.pose;
        self.start = state.start;
        self.cycle_start = state.cycle_start;
        self.last_time = state.last_time;
        Ok(())
    }

    /// Measures data time from `t0` (the stream's first event) instead of the first event
    /// handled, for a resumed run.
    pub fn set_start(&mut self, t0: f64) {
        self.start = Some(t0);
    }

    /// The cycle period δt, seconds.
    pub fn cycle_period(&self) -> f64 {
        self.graph.config().cycle_period_s
    }

    /// Handles one event; returns the graph cycle it completed, if any.
    pub fn handle(&mut self, event: Event) -> Result<Option<GraphCycle>> {
        let time = event.time();
        let start = *self.start.get_or_insert(time);
        self.last_time = Some(time);
        match event {
            Event::Pose {
                time,
                pose,
                collision,
            } => {
                let t = Instant::now();
                self.log
                    .push(time, pose, collision)
                    .with_context(|| format!("pose sample at t = {:.3} s", time - start))?;
                self.pose = Some(pose);
                self.times.colmap_s += t.elapsed().as_secs_f64();
                let cycle_start = *self.cycle_start.get_or_insert(time);
                if time - cycle_start >= self.cycle_period() - TIME_EPSILON_S {
                    return self.cycle(time).map(Some);
                }
                Ok(None)
            }
            Event::Sweep { time, rays } => {
                let Some(pose) = self.pose else {
                    // No pose yet: the sweep cannot be placed in the local map's frame.
                    return Ok(None);
                };
                let robot = Point3::from(pose.translation.vector);
                let t = Instant::now();
                self.map.set_center(&robot);
                self.map.integrate(&rays);
                self.times.integrate_s += t.elapsed().as_secs_f64();
                self.times.rays += rays.len();
                self.times.sweeps += 1;
                let t = Instant::now();
                self.buffer
                    .capture(time, &self.map, &robot)
                    .with_context(|| format!("snapshot at t = {:.3} s", time - start))?;
                self.times.snapshot_s += t.elapsed().as_secs_f64();
                Ok(None)
            }
        }
    }

    /// Ends the stream: a last cycle over the data since the previous one (if any).
    pub fn finish(&mut self) -> Result<Option<GraphCycle>> {
        match (self.cycle_start, self.last_time) {
            (Some(c), Some(t)) if t > c + TIME_EPSILON_S && !self.buffer.snapshots().is_empty() => {
                self.cycle(t).map(Some)
            }
            _ => Ok(None),
        }
    }

    fn cycle(&mut self, until: f64) -> Result<GraphCycle> {
        let t = Instant::now();
        let start = self.start.unwrap_or(until);
        let batch = self
            .buffer
            .take_batch(&self.log, until)
            .with_context(|| format!("map batch at t = {:.3} s", until - start))?;
        let report: UpdateReport = self
            .graph
            .update(&batch)
            .with_context(|| format!("graph update at t = {:.3} s", until - start))?;
        self.cycle_start = Some(until);
        let eviction = self.graph.evict_to_budget().with_context(|| {
            format!(
                "graph memory budget at t = {:.3} s: evicting to the spill file",
                until - start
            )
        })?;
        let update_s = t.elapsed().as_secs_f64();
        self.times.graph_s += update_s;
        let process = ProcessMemory::now();
        Ok(GraphCycle {
            cycle: report.cycle,
            t_s: until - start,
            nodes: report.nodes,
            new_nodes: report.new_nodes,
            voxels: report.voxels,
            batch_voxels: report.batch_voxels,
            update_s,
            graph: GraphSize::of(&self.graph),
            reloaded_tiles: report.reloaded_tiles,
            evicted_tiles: eviction.evicted_tiles,
            rss_bytes: process.map(|m| m.rss_bytes),
            peak_rss_bytes: process.map(|m| m.peak_rss_bytes),
            label_quality: None,
            prequential: None,
        })
    }

    /// Runs a whole source through the front end (no learning), returning its graph cycles.
    pub fn run_to_end(&mut self, source: &mut dyn Source) -> Result<Vec<GraphCycle>> {
        let mut cycles = Vec::new();
        loop {
            let t = Instant::now();
            let Some(e) = source.next_event()? else { break };
            self.times.input_s += t.elapsed().as_secs_f64();
            cycles.extend(self.handle(e)?);
        }
        cycles.extend(self.finish()?);
        Ok(cycles)
    }
}
