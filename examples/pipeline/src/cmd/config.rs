//! `config`: the default configuration of `run`, `simulate`, `base-model` and
//! `bench strategies` (`RunConfig`), or of `costmap` (`CostmapConfig`), as commented TOML.
//!
//! The text is generated from the structs: the keys, their nesting and their default values come
//! from serialising the defaults, the "paper: X" notes from serialising the crates' `paper()`
//! presets the same way, and only the descriptions (what a key is, its unit) are written here,
//! in [`run_docs`] and [`costmap_docs`], keyed by the key's dotted path. Keys whose default is
//! `None` are absent from a serialised config; [`examples`] gives each one an example value,
//! printed commented out. The tests below fail when a key has no description, a description
//! names no key, an optional key has no example, or the printed text does not parse back to the
//! defaults; docs/reference/config.md is this command's output and a test keeps it so.

use std::collections::BTreeMap;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use colmap::ColMapConfig;
use costmap::{CostmapConfig, InflationConfig, SlopeConfig};
use forest_sim::WorldFamily;
use ograph::OGraphConfig;
use serde::Serialize;
use trav_net::OnlineConfig;
use trav_pipeline::recording::RobotBoxes;
use voxmap::FeatureSet;

use crate::config::{RunConfig, SceneArg};

/// `config`.
#[derive(Args, Debug)]
pub struct ConfigArgs {
    /// Which configuration: `run` (the `--config` of `run`, `simulate`, `base-model` and
    /// `bench strategies`) or `costmap` (the `--config` of `costmap`).
    #[arg(value_enum, default_value_t = Which::Run)]
    pub which: Which,
}

/// Which configuration `config` prints.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Which {
    /// `RunConfig`: `run`, `simulate`, `base-model`, `bench strategies`.
    Run,
    /// `costmap::CostmapConfig`: `costmap`.
    Costmap,
}

/// Runs `config`: the commented default configuration on stdout.
pub fn cmd_config(a: &ConfigArgs) -> Result<()> {
    print!("{}", render(a.which)?);
    Ok(())
}

/// Descriptions keyed by the key's path relative to a group's prefix.
type Docs = &'static [(&'static str, &'static str)];

/// Widest comment line, characters.
const WIDTH: usize = 96;

const RUN_HEADER: &str = "The default configuration of `trav-pipeline run`, `simulate`, `base-model` and \
`bench strategies` (`trav-pipeline config` prints it). A `--config FILE.toml` holds any subset: \
it is laid over these defaults key by key, so a table it gives keeps the default of every key \
it omits. Keys shown commented out are optional and unset by default; the line is an example. \
\"paper: X\" marks a default that differs from the paper's value X (the crates' `paper()` \
presets).";

const COSTMAP_HEADER: &str = "The default configuration of `trav-pipeline costmap` (a \
`costmap::CostmapConfig`; `trav-pipeline config costmap` prints it). The same keys make the \
`[costmap]` table of the `run` configuration. Keys shown commented out are optional and unset \
by default; the lines are an example. \"paper: X\" marks a default that differs from the \
paper's value X (`CostmapConfig::paper()`).";

const RUN_TOP: Docs = &[
    (
        "sim",
        "The simulated training run (ignored by `run --recording`).",
    ),
    (
        "test",
        "The held-out synthetic test scenes: other seeds, mapped once up front without pose \
         drift; their ground truth is used for scoring only (ignored with `--test-recording` or \
         `--test-csv`).",
    ),
    ("map", "The robot-centric local voxel map (crate voxmap)."),
    (
        "colmap",
        "The collision map: self-supervised TR / NTR labels from the robot's free and \
         collision states (crate colmap).",
    ),
    (
        "graph",
        "The online data graph, its snapshots and training cubes (crate ograph); its \
         `cycle_period_s` is the cycle period δt.",
    ),
    (
        "online",
        "The online learner (crate trav-net); its `cycle_period_s` is the training budget of one \
         cycle.",
    ),
    (
        "net",
        "Overrides of the online network's shape, each optional; each wins over the same key \
         of `[online.net]`.",
    ),
    (
        "costmap",
        "The costmap written at the end of the run (crate costmap; the keys of \
         `trav-pipeline config costmap`).",
    ),
    (
        "features",
        "Network input features: a feature-set name (`ohm_ratio`, `ohm`, \
         `occ_int_hm_mr`) or a comma-separated list of feature columns. A base model trained on \
         other features needs them here.",
    ),
    (
        "threshold",
        "Decision threshold on p(TR) of the MCC and F1 scores, probability.",
    ),
    (
        "te_cloud_half_extent_m",
        "Half extent of the square around the final robot pose whose voxels are predicted \
         into `te_cloud.ply`, metres.",
    ),
    (
        "nav",
        "Point-to-point navigation after training, learned vs geometric costmap (simulator \
         runs only; skipped for `--recording`).",
    ),
    (
        "bag",
        "What `run --bag`, `map --bag` and `bag info` read from a ROS 2 bag (MCAP; \
         docs/reference/bags.md); ignored without `--bag`.",
    ),
    (
        "memory",
        "How much memory the graph may hold: beyond its budget the voxel tiles the updates \
         left alone longest are written to a spill file and read back when needed, bit for \
         bit (the graph file is the same).",
    ),
    (
        "node",
        "The live ROS 2 node of `trav-pipeline node` (DDS; docs/reference/node.md): node \
         name, domain, topics, frames, QoS and rates; ignored by the other commands.",
    ),
];

const SIM: Docs = &[
    (
        "size",
        "Scene size [x, y], metres (unset: the scene preset's, 30 × 30 m).",
    ),
    (
        "lidar_columns",
        "Lidar columns per sweep, count (the VLP-16 fires 1800).",
    ),
    (
        "drift",
        "Pose-estimate drift of the training run, on / off (the online SLAM is not perfect).",
    ),
    (
        "world",
        "The simulator's world family: `default` (today's worlds), `varied` (every sensor, \
         terrain, vegetation and operator knob drawn from broad ranges) or `untuned` (disjoint \
         ranges nothing in the project was tuned on); see forest-sim's README.",
    ),
    (
        "world_seed",
        "Seed of the world's draw: one robot (lidar mount, calibration, noise, operator) and one \
         kind of terrain and vegetation, shared by the training and the held-out scenes.",
    ),
];

const TEST: Docs = &[
    (
        "scene",
        "Scene preset of the held-out scenes: `dense`, `sparse` or `indust` (unset: the \
         training scene's).",
    ),
    (
        "seed_offset",
        "Added to the training seed for the first held-out scene when `--test-seed` is not \
         given.",
    ),
    (
        "scenes",
        "Held-out scenes (seeds seed, seed + 1, …), count; scored together, one confusion \
         matrix.",
    ),
    (
        "minutes",
        "Operator-guided driving mapped on each held-out scene, simulated minutes.",
    ),
    (
        "size",
        "Scene size [x, y], metres (smaller than the training scene keeps the run short).",
    ),
    ("lidar_columns", "Lidar columns per sweep, count."),
    (
        "world",
        "World family of the held-out scenes: `default`, `varied` or `untuned` (unset: the \
         training run's).",
    ),
    (
        "world_seed",
        "World seed of the held-out scenes (unset: the training run's).",
    ),
];

const MAP: Docs = &[
    ("resolution", "Edge length of a voxel, metres."),
    (
        "max_range",
        "Rays longer than this are truncated and count as free space only, metres.",
    ),
    (
        "layers",
        "Layers stored per voxel (occupancy is always stored).",
    ),
    (
        "occupancy",
        "Occupancy sensor model (OctoMap / OHM log-odds).",
    ),
    ("ndt", "NDT-OM / NDT-TM parameters."),
    (
        "local_half_extents",
        "Half extents [x, y, z] of the robot-centric local map, metres (voxels farther from the \
         robot are released).",
    ),
    (
        "threads",
        "Threads of the map's ray integration, count; 0 = rayon's global pool (`--threads`). \
         The result is bit-identical for any value.",
    ),
];

const LAYERS: Docs = &[
    (
        "ndt",
        "NDT-OM: sample mean, count and covariance, and the NDT-aware miss update, on / off.",
    ),
    (
        "ndt_tm",
        "NDT-TM hit / miss counts (permeability), on / off.",
    ),
    (
        "intensity",
        "Intensity running mean and variance, on / off.",
    ),
    (
        "secondary",
        "Secondary-return count and range statistics, on / off.",
    ),
];

const OCCUPANCY: Docs = &[
    (
        "hit_probability",
        "Probability of a hit (the end voxel of a ray), probability in (0.5, 1).",
    ),
    (
        "miss_probability",
        "Probability of a miss (a voxel a ray passes through), probability in (0, 0.5).",
    ),
    (
        "min_log_odds",
        "Lower clamp of a voxel's occupancy, log-odds.",
    ),
    (
        "max_log_odds",
        "Upper clamp of a voxel's occupancy, log-odds.",
    ),
];

const NDT: Docs = &[
    ("sensor_noise", "Range noise σ of the sensor, metres."),
    (
        "sample_threshold",
        "Samples a voxel needs before its Gaussian is used (NDT miss update, NDT-TM), count.",
    ),
    (
        "adaptation_rate",
        "NDT adaptation rate, in (0, 1]; the miss update and the NDT-TM tests use η = rate / 2.",
    ),
    (
        "reinitialise_probability",
        "A voxel's distribution is re-initialised when its occupancy falls below this \
         probability …",
    ),
    (
        "reinitialise_sample_count",
        "… and it holds at least this many samples, count.",
    ),
    (
        "initial_sqrt_fraction",
        "Initial covariance square root as a fraction of the resolution (S = f · resolution · \
         I).",
    ),
    (
        "initial_intensity_variance",
        "Initial intensity variance of a voxel, (intensity units)².",
    ),
];

const COLMAP: Docs = &[
    (
        "sample_rate_hz",
        "Rate at which robot states are sampled into the log, Hz (at most one state per \
         period).",
    ),
    (
        "sample_jitter_tolerance",
        "A state this fraction of a sampling period early still counts as on time, fraction in \
         [0, 1).",
    ),
    (
        "min_free_motion_m",
        "A free state is stored only after the robot moved this far since the last stored one \
         (or after `min_free_interval_s`), metres.",
    ),
    (
        "min_free_interval_s",
        "A free state is stored only this long after the last stored one (or after \
         `min_free_motion_m`), seconds.",
    ),
    (
        "free_holdoff_after_collision_s",
        "No free state is stored within this time after a collision state, seconds.",
    ),
    (
        "robot_box",
        "The box a free state marks traversable (the robot's body), base_link (x forward, y \
         left, z up). A recording's own boxes replace it.",
    ),
    (
        "collision_box",
        "The box a collision state marks non-traversable (ahead of the front plate), base_link. \
         A recording's own boxes replace it.",
    ),
    (
        "collision_ground_clearance_m",
        "A collision state leaves the bottom of its box this high above the box's minimum z \
         unlabelled, metres (0 = the whole box): the ground in front of a bumped obstacle is not \
         labelled NTR with it.",
    ),
    (
        "u_free",
        "Inverse sensor model: p(TR) of a voxel in the robot box of a free state, probability.",
    ),
    (
        "u_collision",
        "Inverse sensor model: p(TR) of a voxel in the collision box of a collision state, \
         probability.",
    ),
    (
        "prior",
        "Prior p(TR) of every voxel before any state touched it, probability.",
    ),
    (
        "tr_threshold",
        "A voxel is labelled TR when its p(TR) is strictly above this, probability.",
    ),
    (
        "ntr_threshold",
        "A voxel is labelled NTR when its p(TR) is strictly below this, probability.",
    ),
    (
        "resolution",
        "Voxel edge length, metres (must equal `map.resolution`).",
    ),
];

const ROBOT_BOX: Docs = &[
    ("min", "Minimum corner [x, y, z], metres, base_link."),
    ("max", "Maximum corner [x, y, z], metres, base_link."),
];

const GRAPH: Docs = &[
    (
        "resolution",
        "Voxel edge length, metres (must equal `map.resolution` and `colmap.resolution`).",
    ),
    (
        "node_distance_m",
        "d_node: a new node when the robot is at least this far from every node, metres.",
    ),
    (
        "radius_m",
        "r_max: radius of a node's submap cylinder before padding, metres.",
    ),
    (
        "z_min_m",
        "z_min: bottom of a node's cylinder relative to the node, before padding, metres.",
    ),
    (
        "z_max_m",
        "z_max: top of a node's cylinder relative to the node, before padding, metres.",
    ),
    (
        "padding_m",
        "Padding added to the radius and to both ends of the cylinder, metres.",
    ),
    (
        "snapshot_interval_s",
        "Interval between snapshots of the local map, seconds (data time).",
    ),
    (
        "snapshot_margin_m",
        "A snapshot takes the padded node cylinder around the robot grown by this much (radius \
         and both ends), metres.",
    ),
    (
        "voxel_filter",
        "Which local-map voxels enter snapshots: `all_measured`, `with_returns` or `occupied`.",
    ),
    (
        "robot_reach_m",
        "Voxels failing `voxel_filter` are still buffered within this horizontal distance of a \
         snapshot's centre (so the voxels the robot box touches keep their features), metres.",
    ),
    (
        "sample_filter",
        "Which voxels of a node's region enter its training cube: `all_measured`, \
         `with_returns` or `occupied` (unset: all of them, the free space inside the robot boxes \
         included; a file cannot unset it).",
    ),
    (
        "ntr_growth_m",
        "Object-level NTR labels: an unlabelled voxel with returns connected to an NTR voxel \
         through voxels with returns, within this distance of it and not below it, takes the NTR \
         label in training cubes, metres (0 = off).",
    ),
    (
        "ntr_growth_max_permeability",
        "Object-level growth enters only voxels of at most this NDT-TM permeability (misses / \
         (hits + misses)), fraction in [0, 1]; 1 = no limit.",
    ),
    (
        "collision_ntr_max_permeability",
        "A collision's NTR label trains only on voxels of at most this NDT-TM permeability; \
         more permeable voxels in the robot's box at a contact train as unlabelled and seed no \
         growth, fraction in [0, 1]; 1 = every NTR label (the paper).",
    ),
    ("cube_voxels", "Edge of a training cube, voxels (even)."),
    (
        "min_cube_voxels",
        "A cube is a training sample only with at least this many voxels, count.",
    ),
    (
        "min_labelled_voxels",
        "A cube is a training sample only with at least this many labelled voxels, count.",
    ),
    (
        "min_cubes_per_cycle",
        "A training cycle needs at least this many cubes, count.",
    ),
    (
        "cycle_period_s",
        "δt: the cycle period the graph is updated and training cycles start at, seconds (data \
         time).",
    ),
];

const ONLINE: Docs = &[
    ("n_adapt", "Maximum epochs per training cycle, count."),
    (
        "cycle_period_s",
        "Time budget of one training cycle, wall seconds (at most the cycle period \
         `graph.cycle_period_s`).",
    ),
    (
        "min_samples",
        "Training cubes needed before a cycle runs, count.",
    ),
    (
        "strategy",
        "BM × CA strategy; `run` always takes `--strategy`'s (default bm1-ca1, from \
         `--base-model` or the built-in base model, or bm0-ca1 where that does not fit the \
         configuration), `bench strategies` runs all four.",
    ),
    (
        "ensemble_size",
        "Models trained side by side (K), count; their mean and variance are published.",
    ),
    (
        "net",
        "Network of randomly initialised models (`[net]` overrides its shape).",
    ),
    ("train", "Optimiser, loss and augmentation settings."),
    (
        "lr_warmup_steps",
        "A random model (bm0-*) trains at `train.lr` until it has taken this many optimiser \
         steps, then its continuing cycles fine-tune at `train.fine_tune_lr`, count (0 = every \
         continuing cycle fine-tunes).",
    ),
    (
        "refit_base_scaler",
        "A base model (bm1-*) starts from its own weights with its input scaler refitted on \
         the new world's samples of the cycle, on / off.",
    ),
    (
        "base_anchor",
        "L2-SP strength of a base model's (bm1-*) fine-tuning: every step adds base_anchor / 2 \
         times the summed squared distance of the trainable weights from the base model's to \
         the loss, per squared weight unit (0 = plain fine-tuning).",
    ),
    (
        "base_distill",
        "Distillation strength of a base model's (bm1-*) fine-tuning: every step adds \
         base_distill times the mean cross-entropy between the network's p(TR) and the base \
         model's on the batch's unlabelled voxels, so what the robot's labels do not reach keeps \
         the base's judgement (0 = off).",
    ),
    (
        "base_trainable",
        "Which weights a base model's (bm1-*) fine-tuning updates: `all`, `decoder` (the up \
         blocks and the head; the base's encoder stays as pre-trained) or `head` (the logit \
         head only).",
    ),
    (
        "selection",
        "Which cycles' models are published: `latest` (every cycle's, as the paper) or \
         `prequential` (a cycle's model is held back and published only when its class-balanced \
         log-loss on the next cycle's new samples, unseen by both, is no worse than the \
         published model's).",
    ),
    (
        "selection_margin",
        "With `selection = \"prequential\"`: how much higher a held-back model's log-loss may be \
         than the published model's and still replace it, nats per voxel (0 = never worse).",
    ),
    (
        "replay_capacity",
        "Training cubes kept for replay, count (0 = every one): a full set keeps a uniform \
         random sample of every cube sent (reservoir sampling), so memory stays bounded on a \
         mission of any length; every new or changed cube is trained on once, kept or not.",
    ),
    (
        "replay_budget_mb",
        "Heap bytes the kept replay cubes may hold, MB (0 = no bound): over it, uniformly drawn \
         cubes leave and the capacity shrinks to what fits (cubes fill in as ground is driven \
         over again), so the set stays a uniform sample.",
    ),
];

const STRATEGY: Docs = &[
    (
        "init",
        "Initial weights: `random` (bm0) or `base` (bm1, the base model).",
    ),
    (
        "mode",
        "Between cycles: `restart` (ca0, re-initialise) or `continue` (ca1, the previous \
         cycle's weights and Adam state).",
    ),
];

const TRAV_NET: Docs = &[
    (
        "in_features",
        "Input features per voxel, count (the run sets it from `features`).",
    ),
    (
        "base_width",
        "Base width C, channels: the encoder levels have C, 2C, 4C, 8C channels.",
    ),
    (
        "levels",
        "Levels of the U-Net, count (strides 1, 2, 2, 2 for 4 levels).",
    ),
    (
        "convs_per_level",
        "Submanifold 3×3×3 convolutions (each + BatchNorm + ReLU) per level, count.",
    ),
    ("bn_epsilon", "BatchNorm epsilon."),
    (
        "bn_momentum",
        "BatchNorm running-statistics momentum, fraction.",
    ),
    ("seed", "Seed of the weight initialisation."),
    (
        "fast_cpu_conv",
        "Use the fast CPU convolution (custom autodiff op) on f32 tensors, on / off.",
    ),
];

const TRAIN: Docs = &[
    (
        "lr",
        "Adam learning rate of the first (or a restarted) cycle and of offline training.",
    ),
    (
        "fine_tune_lr",
        "Learning rate of fine-tune cycles (continuing from earlier weights).",
    ),
    (
        "weight_decay",
        "Weight decay (L2 penalty added to the gradient, as PyTorch's Adam).",
    ),
    ("batch_size", "Cubes per mini-batch, count."),
    (
        "max_batch_voxels",
        "Voxels per mini-batch, at most (0 = no bound): a batch stops taking cubes before one \
         would exceed it (at least one cube), so a training step's memory stays bounded as \
         cubes fill in, count.",
    ),
    ("epochs", "Maximum epochs of offline training, count."),
    (
        "patience",
        "Early stop when the epoch's training loss has not improved for this many epochs, \
         count.",
    ),
    (
        "weight_ntr",
        "Class weight of NTR voxels (label 0) in the loss.",
    ),
    (
        "weight_tr",
        "Class weight of TR voxels (label 1) in the loss.",
    ),
    (
        "min_ntr_share",
        "Lower bound of the NTR class's share of the loss, fraction in [0, 1) (0 = off: the \
         fixed class weights); the NTR weight rises until the labels give NTR this share.",
    ),
    ("augment", "Augmentation of the training cubes."),
    ("seed", "Seed of shuffling and augmentation."),
    (
        "threshold",
        "Decision threshold on p(TR) of the training metrics, probability.",
    ),
    (
        "ema_decay",
        "Exponential moving average of the weights: decay per optimiser step in (0, 1), the \
         averaged weights are published (0 = off, the raw weights).",
    ),
    (
        "swa_start_steps",
        "Stochastic weight averaging: the published weights are the mean of the raw weights \
         after every optimiser step from this step count on (unset: off; exclusive with \
         `ema_decay`).",
    ),
];

const AUGMENT: Docs = &[
    (
        "enabled",
        "Whether augmentation is applied at all, on / off.",
    ),
    ("drop_voxel_p", "Probability of dropping each voxel."),
    (
        "rotate_p",
        "Probability of rotating a cube about z by k · 90° (k uniform in 1..=3).",
    ),
    ("mirror_x_p", "Probability of mirroring x."),
    ("mirror_y_p", "Probability of mirroring y."),
    ("shift_p", "Probability of shifting x and y."),
    ("shift_min", "Minimum shift magnitude, voxels."),
    ("shift_max", "Maximum shift magnitude, voxels."),
    (
        "turn_covariance",
        "Rotations and mirrors turn the covariance features with the cube's coordinates (not in \
         the paper), on / off.",
    ),
];

const NET_SETUP: Docs = &[
    (
        "base_width",
        "Base width C of the online network, channels (unset: `online.net.base_width`).",
    ),
    (
        "levels",
        "Levels of the online network, count (unset: `online.net.levels`).",
    ),
    (
        "convs_per_level",
        "Submanifold convolutions per level of the online network, count (unset: \
         `online.net.convs_per_level`).",
    ),
];

const MEMORY: Docs = &[
    (
        "graph_budget_mb",
        "The graph's memory budget, MB (10^6 bytes): with more in memory, tiles of 16 × 16 \
         voxel columns are evicted, those written longest ago first, down to three quarters of \
         it; 0 = no budget. At least 1 when set. The default run's graph takes about 79 kB per \
         square metre covered (19.4 MB after 8 minutes), so the default keeps about 3200 m² \
         in memory.",
    ),
    (
        "spill_dir",
        "Directory of the spill file (`ograph-spill-PID-N.bin`; on Unix unlinked as soon as it \
         is open, so even a killed run leaves none; elsewhere removed at the end); empty = the \
         output directory (`--out`).",
    ),
];

const NAV: Docs = &[
    (
        "enabled",
        "Navigate after `run` (simulator runs only), on / off.",
    ),
    (
        "goals",
        "Goals per cost source, count; with `return_to_start` and two or more, the last is the \
         start.",
    ),
    ("return_to_start", "The last goal is the start, on / off."),
    (
        "goal_distance_m",
        "Distance [min, max] of a sampled goal from the previous one (the start for the \
         first), metres; every goal is also at least min from the start and the other goals.",
    ),
    (
        "goal_tolerance_m",
        "A goal counts as reached when the true base_link is this close (x, y), metres.",
    ),
    (
        "goal_clearance_m",
        "No object that stops the robot within this distance of a sampled goal, metres.",
    ),
    (
        "goal_edge_margin_m",
        "Sampled goals keep this distance from the scene's edge, metres.",
    ),
    (
        "goal_max_slope_deg",
        "Steepest ground at and around a sampled goal, degrees.",
    ),
    (
        "goal_attempts",
        "Random draws per goal before goal sampling gives up, count.",
    ),
    (
        "seed",
        "Seed of the goal sampling (`run` adds its `--seed`).",
    ),
    (
        "warmup_s",
        "The robot stands mapping this long before the first goal, simulated seconds.",
    ),
    ("replan_period_s", "Replanning period, simulated seconds."),
    (
        "costmap_period_s",
        "A replan builds a fresh costmap into the grid when the last one is at least this old, \
         simulated seconds.",
    ),
    (
        "goal_timeout_s",
        "A goal fails with `timeout` after this long, simulated seconds.",
    ),
    (
        "stuck_window_s",
        "A goal fails with `stuck` when the robot drove less than `stuck_distance_m` in this \
         long, simulated seconds.",
    ),
    ("stuck_distance_m", "See `stuck_window_s`, metres."),
    (
        "progress_window_s",
        "A goal fails with `no_progress` when the robot's best distance from it did not shrink \
         by `progress_m` in this long, simulated seconds.",
    ),
    ("progress_m", "See `progress_window_s`, metres."),
    (
        "recovery_s",
        "Length of a recovery manoeuvre (backing off after a collision or without a path; \
         creeping forward when blocked), simulated seconds.",
    ),
    ("recovery_speed", "Speed of a recovery manoeuvre, m/s."),
    (
        "blocked_s",
        "The robot's motion refused this long without a front collision starts a recovery, \
         simulated seconds.",
    ),
    (
        "no_path_limit",
        "Replans in a row without a path towards the goal before it fails with `no_path`, \
         count.",
    ),
    (
        "unknown_cost",
        "Planner cost of unknown cells, cost units (`inf` makes them impassable).",
    ),
    (
        "escape_radius_m",
        "Inscribed cells within this distance of the robot stay passable at the highest cost, \
         so a robot close to an obstacle can leave, metres.",
    ),
    (
        "inflation",
        "Inflation around lethal cells for navigation, for both cost sources (replaces \
         `costmap.inflation`; a file cannot unset it).",
    ),
    (
        "geofence_margin_m",
        "The navigation grid covers the scene's bounds less this margin, metres.",
    ),
    (
        "bump_memory",
        "Cells within `bump_radius_m` of a point where the robot collided are impassable for \
         the rest of the run, on / off.",
    ),
    ("bump_radius_m", "See `bump_memory`, metres."),
    (
        "learned_band_factor",
        "The learned p(TR) of every voxel in a column with an occupied voxel in the baseline's \
         height band is multiplied by this, so the planner goes around such columns where a \
         detour is cheap; 1 turns it off, factor in (0, 1].",
    ),
    (
        "lidar_columns",
        "Lidar columns per sweep while navigating, count (a file cannot unset it to the run's).",
    ),
    ("drift", "Pose-estimate drift while navigating, on / off."),
    ("learned", "Run the learned cost source, on / off."),
    (
        "geometric",
        "Run the geometric (rigid-world) baseline, on / off.",
    ),
    ("baseline", "The geometric baseline's parameters."),
    (
        "vegetation_detour_ratio",
        "A goal is vegetation-blocked when the ground truth's shortest rigid-world route (every \
         object in the baseline's height band an obstacle) is missing or longer than this times \
         its shortest traversable route, ratio (the report counts vegetation-blocked and open \
         goals apart).",
    ),
];

const RIGID_WORLD: Docs = &[
    (
        "step_height_m",
        "Occupied voxels at most this high above the local ground are ground, metres.",
    ),
    (
        "clearance_height_m",
        "Occupied voxels higher than this above the local ground pass over the robot, metres.",
    ),
    (
        "ground_radius_cells",
        "Radius of the neighbourhood whose lowest voxel is a column's local ground, cells.",
    ),
];

const COSTMAP: Docs = &[
    (
        "window_min",
        "Minimum corner [x, y, z] of the window relative to the robot, metres (world axes).",
    ),
    (
        "window_max",
        "Maximum corner [x, y, z] of the window relative to the robot, metres (world axes).",
    ),
    ("resolution", "Cell side = voxel size, metres."),
    (
        "z_max",
        "z_max: highest support voxel centre relative to the robot, metres.",
    ),
    (
        "n_column",
        "N: voxels from the ground up averaged into a cell's mean p̄, count.",
    ),
    (
        "column_mean",
        "Which voxels of a column are the N: `first_n` (the first N with measurements at or \
         above the support voxel) or `height_span` (those among the N slots above it).",
    ),
    (
        "column_lowest",
        "k: p̄ is the mean of the k lowest p(TR) of those N (a log in grass decides its \
         cell); 0: the mean of all N (the paper), count.",
    ),
    (
        "kernel_size",
        "K: side of the virtual-cell mean kernel, cells (odd).",
    ),
    (
        "min_neighbours",
        "N_adj: known neighbours a virtual cell needs inside the kernel, count.",
    ),
    (
        "virtual_max_distance_m",
        "How far from the nearest observed cell a virtual cell may be (along both x and y), \
         metres; `inf` = no limit (the paper's flood fill), 0 = no virtual cells.",
    ),
    (
        "lethal_threshold",
        "λ: cells with p̄ ≤ λ are lethal, probability.",
    ),
    (
        "cost_scale",
        "a in the cost c = a · exp(−b · p̄²) + o, cost units.",
    ),
    ("cost_decay", "b in the cost c = a · exp(−b · p̄²) + o."),
    (
        "cost_offset",
        "o in the cost c = a · exp(−b · p̄²) + o, cost units (> 0).",
    ),
    (
        "virtual_extra_cost",
        "Extra cost added to every traversable virtual cell, so that the planner prefers \
         observed ground, cost units.",
    ),
    (
        "inflation",
        "Nav2-style inflation around lethal cells (unset: off).",
    ),
    (
        "max_slope",
        "Slope of the support surface as a lethal rule (unset: off).",
    ),
    ("export", "Options of the image and map_server exports."),
];

const INFLATION: Docs = &[
    (
        "inflation_radius",
        "Radius up to which costs are inflated around lethal cells, metres (Nav2 default 0.55).",
    ),
    (
        "cost_scaling_factor",
        "Exponential decay rate of the inflated cost, 1/m (Nav2 default 10).",
    ),
    (
        "inscribed_radius",
        "The robot's inscribed radius: cells this close to a lethal cell are inscribed \
         (impassable), metres.",
    ),
];

const SLOPE: Docs = &[
    ("max_slope_deg", "Steepest traversable slope, degrees."),
    (
        "kernel_size",
        "Side of the square neighbourhood of the plane fit, cells (odd, ≥ 3).",
    ),
];

const EXPORT: Docs = &[
    (
        "pgm_mode",
        "map_server image and the YAML's `mode`: `trinary` (costmap.pgm, free / lethal / \
         unknown, the cost is lost), `scale` (costmap_scale.png, grey + alpha: the cost gradient \
         for Nav2's static layer) or `raw` (costmap.pgm, the occupancy value as the pixel).",
    ),
    (
        "occupied_thresh",
        "map_server `occupied_thresh` written to the YAML: a pixel whose occupancy (255 − \
         grey) / 255 exceeds it is occupied, fraction.",
    ),
    (
        "free_thresh",
        "map_server `free_thresh` written to the YAML: a pixel whose occupancy is below it is \
         free, fraction.",
    ),
    (
        "png_pixels_per_cell",
        "Pixels per cell side in the coloured PNG, count.",
    ),
    (
        "robot_marker_radius",
        "Radius of the robot marker drawn in the PNG, metres.",
    ),
];

const BAG: Docs = &[
    (
        "points_topic",
        "The sensor_msgs/msg/PointCloud2 topic; empty: the bag's only PointCloud2 topic.",
    ),
    (
        "tf_topic",
        "The tf2_msgs/msg/TFMessage topic of time-stamped transforms.",
    ),
    (
        "tf_static_topic",
        "The tf2_msgs/msg/TFMessage topic of static (timeless) transforms.",
    ),
    (
        "odometry_topic",
        "A nav_msgs/msg/Odometry topic whose poses (header.frame_id → child_frame_id) join \
         the tf tree; empty: poses from the tf topics only.",
    ),
    (
        "collision_topic",
        "The std_msgs/msg/Bool collision-flag topic (true: in collision, held until the next \
         message); empty: no flags, every pose sample free.",
    ),
    (
        "fixed_frame",
        "The pipeline's world frame (odom or map); points are moved into it.",
    ),
    (
        "base_frame",
        "The robot's frame: the pose stream and the robot boxes are in it.",
    ),
    (
        "sensor_frame",
        "The lidar's frame; empty: the clouds' header.frame_id.",
    ),
    (
        "pose_rate_hz",
        "Pose samples of the base frame per second, Hz; 0: one at every stamp of the dynamic \
         transforms between the fixed and the base frame.",
    ),
    (
        "time_tolerance_s",
        "A transform's end pose is held this long beyond its first and last stamp, seconds; \
         points further out are skipped.",
    ),
    (
        "fields",
        "PointCloud2 field names; of each list the first name the cloud has is used.",
    ),
    (
        "robot",
        "The robot boxes in the base frame (bags carry none, except those trav-pipeline \
         wrote); unset: the bag's, else the defaults (colmap's robot_box, collision_box).",
    ),
    (
        "robot.robot_box",
        "The box a free state marks traversable, [min x, min y, min z, max x, max y, max z] in \
         metres.",
    ),
    (
        "robot.collision_box",
        "The box a collision state marks non-traversable, [min x, min y, min z, max x, max y, \
         max z] in metres.",
    ),
];

const NODE: Docs = &[
    ("node_name", "The node's name (in every status message)."),
    (
        "namespace",
        "The namespace relative topic names resolve in (`/`: none); absolute names (leading \
         `/`) are used as they are.",
    ),
    (
        "domain_id",
        "The DDS domain (ROS_DOMAIN_ID), 0–232; the environment variable ROS_DOMAIN_ID and \
         `--domain-id` override it.",
    ),
    (
        "points_topic",
        "The sensor_msgs/msg/PointCloud2 topic subscribed to (the lidar, any frame the tf \
         tree connects).",
    ),
    (
        "tf_topic",
        "The tf2_msgs/msg/TFMessage topic of time-stamped transforms; a base-frame pose is \
         pushed at each new stamp.",
    ),
    (
        "tf_static_topic",
        "The tf2_msgs/msg/TFMessage topic of static transforms (the lidar mount).",
    ),
    (
        "collision_topic",
        "The std_msgs/msg/Bool collision-flag topic (true: in collision), held from the \
         newest pose stamp at its arrival; empty: no flags, every pose free.",
    ),
    (
        "costmap_topic",
        "The nav_msgs/msg/OccupancyGrid costmap published (0–100 occupancy, -1 unknown, in \
         fixed_frame).",
    ),
    (
        "te_cloud_topic",
        "The sensor_msgs/msg/PointCloud2 TE cloud published (voxel centres x y z, prob = \
         p(TR), rgb); empty: not published.",
    ),
    (
        "status_topic",
        "The std_msgs/msg/String status published (one JSON object: counters, skipped \
         messages by topic, graph and training state, latency); empty: not published.",
    ),
    (
        "fixed_frame",
        "The pipeline's world frame (odom or map): points are moved into it, the outputs \
         are in it.",
    ),
    (
        "base_frame",
        "The robot's frame: the pose stream and the robot boxes are in it.",
    ),
    (
        "sensor_frame",
        "The lidar's frame; empty: each cloud's header.frame_id.",
    ),
    (
        "fields",
        "PointCloud2 field names; of each list the first name the cloud has is used.",
    ),
    (
        "time_tolerance_s",
        "A transform's end pose is held this long beyond its first and last stamp, seconds; \
         points further out are skipped and counted.",
    ),
    (
        "tf_wait_s",
        "A cloud waits at most this long for the tf data to reach its newest point, wall \
         seconds; then it is deskewed with what there is.",
    ),
    (
        "tf_history_s",
        "Transforms older than this behind the newest pose stamp are forgotten, seconds.",
    ),
    (
        "reorder_window_s",
        "The session's reorder window, data seconds: a cloud may arrive this much after the \
         poses that follow its newest point.",
    ),
    (
        "publish_rate_hz",
        "Costmap, TE cloud and status messages per second, Hz (wall clock).",
    ),
    (
        "te_half_extent_m",
        "Half extent of the square around the robot whose voxels form the TE cloud, metres.",
    ),
    (
        "qos",
        "The QoS of each topic: reliability (`reliable` / `best_effort`), durability \
         (`volatile` / `transient_local`), depth (keep-last).",
    ),
    (
        "robot",
        "The robot boxes in the base frame; unset: the defaults (colmap's robot_box, \
         collision_box).",
    ),
    (
        "robot.robot_box",
        "The box a free state marks traversable, [min x, min y, min z, max x, max y, max z] in \
         metres.",
    ),
    (
        "robot.collision_box",
        "The box a collision state marks non-traversable, [min x, min y, min z, max x, max y, \
         max z] in metres.",
    ),
];

const NODE_QOS: Docs = &[
    (
        "points",
        "The cloud subscription (best effort: matches the sensor-data QoS of lidar drivers \
         and reliable publishers alike).",
    ),
    ("tf", "The /tf subscription."),
    (
        "tf_static",
        "The /tf_static subscription (transient local: gets the latched mount transforms).",
    ),
    ("collision", "The collision-flag subscription."),
    (
        "costmap",
        "The costmap publication (reliable + transient local depth 1, as map_server's /map: \
         a late subscriber gets the newest costmap).",
    ),
    ("te_cloud", "The TE cloud publication."),
    ("status", "The status publication."),
];

const QOS: Docs = &[
    (
        "reliability",
        "`reliable` (resent until acknowledged) or `best_effort` (may drop; a best-effort \
         reader matches either writer).",
    ),
    (
        "durability",
        "`volatile` or `transient_local` (the writer keeps its last depth samples for readers \
         that join later).",
    ),
    ("depth", "History keep-last depth, samples."),
];

const BAG_FIELDS: Docs = &[
    (
        "x",
        "The x coordinate field (metres, in the cloud's frame).",
    ),
    ("y", "The y coordinate field."),
    ("z", "The z coordinate field."),
    ("intensity", "Intensity field candidates; none present: 0."),
    (
        "time",
        "Per-point time field candidates, relative to the header stamp: a float field is \
         seconds (Velodyne `time`), an integer one nanoseconds (Ouster `t`); none present: \
         every point at the stamp.",
    ),
    (
        "return_number",
        "Return-number field candidates (1 first, 2 second, other values unknown and skipped; \
         `ring` is a laser index, not a return); none present: every point a first return.",
    ),
];

/// The costmap's description groups under `prefix` (`""` for `config costmap`).
fn costmap_docs(prefix: &str) -> Vec<(String, Docs)> {
    let join = |sub: &str| {
        if prefix.is_empty() {
            sub.to_string()
        } else if sub.is_empty() {
            prefix.to_string()
        } else {
            format!("{prefix}.{sub}")
        }
    };
    vec![
        (join(""), COSTMAP),
        (join("inflation"), INFLATION),
        (join("max_slope"), SLOPE),
        (join("export"), EXPORT),
    ]
}

/// The run's description groups: (prefix, descriptions relative to it).
fn run_docs() -> Vec<(String, Docs)> {
    let mut groups: Vec<(String, Docs)> = [
        ("", RUN_TOP),
        ("sim", SIM),
        ("test", TEST),
        ("map", MAP),
        ("map.layers", LAYERS),
        ("map.occupancy", OCCUPANCY),
        ("map.ndt", NDT),
        ("colmap", COLMAP),
        ("colmap.robot_box", ROBOT_BOX),
        ("colmap.collision_box", ROBOT_BOX),
        ("graph", GRAPH),
        ("online", ONLINE),
        ("online.strategy", STRATEGY),
        ("online.net", TRAV_NET),
        ("online.train", TRAIN),
        ("online.train.augment", AUGMENT),
        ("net", NET_SETUP),
    ]
    .into_iter()
    .map(|(p, d)| (p.to_string(), d))
    .collect();
    groups.extend(costmap_docs("costmap"));
    groups.extend(
        [
            ("nav", NAV),
            ("nav.inflation", INFLATION),
            ("nav.baseline", RIGID_WORLD),
            ("bag", BAG),
            ("bag.fields", BAG_FIELDS),
            ("memory", MEMORY),
            ("node", NODE),
            ("node.fields", BAG_FIELDS),
            ("node.qos", NODE_QOS),
            ("node.qos.points", QOS),
            ("node.qos.tf", QOS),
            ("node.qos.tf_static", QOS),
            ("node.qos.collision", QOS),
            ("node.qos.costmap", QOS),
            ("node.qos.te_cloud", QOS),
            ("node.qos.status", QOS),
        ]
        .into_iter()
        .map(|(p, d)| (p.to_string(), d)),
    );
    groups
}

/// Every description by its full dotted path, in the order written (the print order).
fn descriptions(which: Which) -> Vec<(String, &'static str)> {
    let groups = match which {
        Which::Run => run_docs(),
        Which::Costmap => costmap_docs(""),
    };
    groups
        .into_iter()
        .flat_map(|(prefix, docs)| {
            docs.iter().map(move |(key, text)| {
                let path = if prefix.is_empty() {
                    (*key).to_string()
                } else {
                    format!("{prefix}.{key}")
                };
                (path, *text)
            })
        })
        .collect()
}

fn value(v: impl Serialize) -> Result<toml::Value> {
    toml::Value::try_from(v).context("serialising an example value")
}

/// An example value of every key whose default is `None` (absent from the serialised default).
fn examples(which: Which) -> Result<Vec<(String, toml::Value)>> {
    let costmap = |prefix: &str| -> Result<Vec<(String, toml::Value)>> {
        let p = |k: &str| {
            if prefix.is_empty() {
                k.to_string()
            } else {
                format!("{prefix}.{k}")
            }
        };
        Ok(vec![
            (p("inflation"), value(InflationConfig::default())?),
            (p("max_slope"), value(SlopeConfig::default())?),
        ])
    };
    Ok(match which {
        Which::Costmap => costmap("")?,
        Which::Run => {
            let mut v = vec![
                ("sim.size".to_string(), value([30.0, 30.0])?),
                ("test.scene".to_string(), value(SceneArg::Sparse)?),
                ("test.world".to_string(), value(WorldFamily::Untuned)?),
                ("test.world_seed".to_string(), value(1_u64)?),
                ("online.train.swa_start_steps".to_string(), value(100_u64)?),
                ("net.base_width".to_string(), value(4_u64)?),
                ("net.levels".to_string(), value(2_u64)?),
                ("net.convs_per_level".to_string(), value(1_u64)?),
                ("bag.robot".to_string(), value(RobotBoxes::default())?),
                ("node.robot".to_string(), value(RobotBoxes::default())?),
            ];
            v.extend(costmap("costmap")?);
            v
        }
    })
}

/// The run configuration with the paper's values: each crate's `paper()` preset. The strategy
/// stays the run's (`run` takes `--strategy`'s; the paper compares all four), and so does the
/// network, whose `paper()` has none of its own.
fn paper_run() -> RunConfig {
    let default = RunConfig::default();
    let paper_features = FeatureSet::paper();
    let features = ["ohm_ratio", "ohm", "occ_int_hm_mr"]
        .into_iter()
        .find(|name| FeatureSet::parse(name).ok().as_ref() == Some(&paper_features))
        .map(str::to_string)
        .unwrap_or_else(|| paper_features.column_names().join(","));
    RunConfig {
        colmap: ColMapConfig::paper(),
        graph: OGraphConfig::paper(),
        online: OnlineConfig {
            strategy: default.online.strategy,
            net: default.online.net.clone(),
            ..OnlineConfig::paper()
        },
        costmap: CostmapConfig::paper(),
        features,
        ..default
    }
}

/// The serialised default, the serialised paper preset and the header of `which`.
fn tables(which: Which) -> Result<(toml::Table, toml::Table, &'static str)> {
    Ok(match which {
        Which::Run => (
            toml::Table::try_from(RunConfig::default()).context("serialising RunConfig")?,
            toml::Table::try_from(paper_run()).context("serialising the paper's RunConfig")?,
            RUN_HEADER,
        ),
        Which::Costmap => (
            toml::Table::try_from(CostmapConfig::default()).context("serialising CostmapConfig")?,
            toml::Table::try_from(CostmapConfig::paper())
                .context("serialising the paper's CostmapConfig")?,
            COSTMAP_HEADER,
        ),
    })
}

/// The commented default configuration of `which`.
pub fn render(which: Which) -> Result<String> {
    let (default, paper, header) = tables(which)?;
    let docs = descriptions(which);
    let order: BTreeMap<&str, (usize, &str)> = docs
        .iter()
        .enumerate()
        .map(|(i, (path, text))| (path.as_str(), (i, *text)))
        .collect();
    let examples = examples(which)?;
    let r = Renderer {
        order,
        paper,
        examples,
    };
    let mut out = Vec::new();
    comment(&mut out, "", header);
    out.push(String::new());
    r.table(&mut out, "", &default, false);
    let mut text = out.join("\n");
    text.push('\n');
    Ok(text)
}

struct Renderer<'a> {
    /// Print position and description of every documented path.
    order: BTreeMap<&'a str, (usize, &'a str)>,
    paper: toml::Table,
    examples: Vec<(String, toml::Value)>,
}

fn join_path(parent: &str, key: &str) -> String {
    if parent.is_empty() {
        key.to_string()
    } else {
        format!("{parent}.{key}")
    }
}

/// The value at a dotted path of `table`.
fn lookup<'t>(table: &'t toml::Table, path: &str) -> Option<&'t toml::Value> {
    let mut parts = path.split('.');
    let mut value = table.get(parts.next()?)?;
    for part in parts {
        value = value.as_table()?.get(part)?;
    }
    Some(value)
}

/// Appends `text` as `# ` comment lines of at most [`WIDTH`] characters, each after `prefix`.
fn comment(out: &mut Vec<String>, prefix: &str, text: &str) {
    let mut line = String::new();
    for word in text.split_whitespace() {
        if !line.is_empty()
            && prefix.len() + 2 + line.chars().count() + 1 + word.chars().count() > WIDTH
        {
            out.push(format!("{prefix}# {line}"));
            line.clear();
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    if !line.is_empty() {
        out.push(format!("{prefix}# {line}"));
    }
}

/// A float as TOML: the shortest text that reads back to the same value, through `f32` when the
/// value is one (serde writes `f32` fields as `f64`, 0.45 as 0.44999998807907104).
fn float(v: f64) -> String {
    if v.is_nan() {
        return "nan".into();
    }
    if v.is_infinite() {
        return if v > 0.0 { "inf".into() } else { "-inf".into() };
    }
    let narrow = v as f32;
    if f64::from(narrow) == v {
        format!("{narrow:?}")
    } else {
        format!("{v:?}")
    }
}

/// A value as inline TOML.
fn inline(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(f) => float(*f),
        toml::Value::Array(items) => {
            let items: Vec<String> = items.iter().map(inline).collect();
            format!("[{}]", items.join(", "))
        }
        toml::Value::Table(t) => {
            let items: Vec<String> = t
                .iter()
                .map(|(k, v)| format!("{k} = {}", inline(v)))
                .collect();
            format!("{{ {} }}", items.join(", "))
        }
        other => other.to_string(),
    }
}

impl Renderer<'_> {
    /// Appends the keys of the table at `path` (`""`: the root): its plain keys, then its
    /// sub-tables, each in the order of the descriptions; `commented` prints every line as a
    /// comment (an optional table's example).
    fn table(&self, out: &mut Vec<String>, path: &str, table: &toml::Table, commented: bool) {
        // (key, value, whether it is an optional key's example)
        let mut entries: Vec<(&str, &toml::Value, bool)> =
            table.iter().map(|(k, v)| (k.as_str(), v, false)).collect();
        if !commented {
            for (example_path, v) in &self.examples {
                let (parent, key) = example_path.rsplit_once('.').unwrap_or(("", example_path));
                if parent == path && !table.contains_key(key) {
                    entries.push((key, v, true));
                }
            }
        }
        let rank = |key: &str| {
            self.order
                .get(join_path(path, key).as_str())
                .map_or(usize::MAX, |(i, _)| *i)
        };
        entries.sort_by_key(|(key, v, _)| (v.is_table(), rank(key), key.to_string()));
        let prefix = if commented { "# " } else { "" };
        for (key, v, optional) in entries {
            let full = join_path(path, key);
            let mut text = self
                .order
                .get(full.as_str())
                .map_or("(undocumented)", |(_, t)| *t)
                .to_string();
            let paper = lookup(&self.paper, &full);
            if !v.is_table() {
                let default = if optional || commented { None } else { Some(v) };
                if paper != default {
                    let shown = paper.map_or_else(|| "unset".to_string(), inline);
                    text.push_str(&format!(" (paper: {shown})"));
                }
            }
            if optional {
                text.push_str(" Optional, unset by default; the line below is an example.");
            }
            let line_prefix = if commented || optional { "# " } else { "" };
            match v {
                toml::Value::Table(sub) => {
                    out.push(String::new());
                    if optional {
                        text = text.replace("the line below is", "the table below is");
                    }
                    comment(out, prefix, &text);
                    out.push(format!("{line_prefix}[{full}]"));
                    self.table(out, &full, sub, commented || optional);
                }
                _ => {
                    comment(out, prefix, &text);
                    out.push(format!("{line_prefix}{key} = {}", inline(v)));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use std::collections::BTreeSet;
    use std::path::PathBuf;

    use super::*;

    /// Every dotted path of a TOML table, tables included.
    fn toml_paths(table: &toml::Table, parent: &str, out: &mut BTreeSet<String>) {
        for (key, v) in table {
            let path = join_path(parent, key);
            if let toml::Value::Table(sub) = v {
                toml_paths(sub, &path, out);
            }
            out.insert(path);
        }
    }

    /// Every dotted path of a JSON object whose value is `null` (a `None` field, which TOML
    /// leaves out).
    fn json_null_paths(v: &serde_json::Value, parent: &str, out: &mut BTreeSet<String>) {
        if let serde_json::Value::Object(map) = v {
            for (key, v) in map {
                let path = join_path(parent, key);
                if v.is_null() {
                    out.insert(path);
                } else {
                    json_null_paths(v, &path, out);
                }
            }
        }
    }

    fn json(which: Which) -> serde_json::Value {
        match which {
            Which::Run => serde_json::to_value(RunConfig::default()).unwrap(),
            Which::Costmap => serde_json::to_value(CostmapConfig::default()).unwrap(),
        }
    }

    fn check_descriptions(which: Which) {
        let (default, _, _) = tables(which).unwrap();
        let mut present = BTreeSet::new();
        toml_paths(&default, "", &mut present);
        // `None` fields: null in JSON and absent from TOML (a value JSON cannot hold, such as
        // an infinite float, is null there but present in TOML).
        let mut optional = BTreeSet::new();
        json_null_paths(&json(which), "", &mut optional);
        optional.retain(|p| !present.contains(p));
        let examples = examples(which).unwrap();
        let example_keys: BTreeSet<String> = examples.iter().map(|(k, _)| k.clone()).collect();
        // The keys inside an optional table's example (`costmap.inflation.inflation_radius`).
        let mut example_inner = BTreeSet::new();
        for (key, v) in &examples {
            if let toml::Value::Table(t) = v {
                toml_paths(t, key, &mut example_inner);
            }
        }
        let docs = descriptions(which);
        let mut documented = BTreeSet::new();
        for (path, text) in &docs {
            assert!(
                !text.trim().is_empty(),
                "{which:?}: `{path}` has an empty description"
            );
            assert!(
                documented.insert(path.clone()),
                "{which:?}: `{path}` is described twice"
            );
        }
        for path in present.iter().chain(&optional).chain(&example_inner) {
            assert!(
                documented.contains(path),
                "{which:?}: `{path}` has no description: add one to the tables of \
                 examples/pipeline/src/cmd/config.rs"
            );
        }
        assert_eq!(
            optional, example_keys,
            "{which:?}: the optional keys (`None` by default, left: from the structs) and the \
             keys with an example (right: `examples`) differ"
        );
        for path in &documented {
            assert!(
                present.contains(path) || optional.contains(path) || example_inner.contains(path),
                "{which:?}: `{path}` is described but is no key of the configuration (stale)"
            );
        }
    }

    #[test]
    fn config_every_key_has_a_description_and_every_description_a_key() {
        check_descriptions(Which::Run);
        check_descriptions(Which::Costmap);
        // The check sees a missing and a stale description.
        let mut present = BTreeSet::new();
        toml_paths(&tables(Which::Run).unwrap().0, "", &mut present);
        assert!(present.contains("online.train.augment.shift_max"));
        assert!(!present.contains("online.train.swa_start_steps"));
        let mut optional = BTreeSet::new();
        json_null_paths(&json(Which::Run), "", &mut optional);
        assert!(optional.contains("online.train.swa_start_steps"));
        assert!(optional.contains("costmap.inflation"));
    }

    /// The printed text with every optional example line uncommented: `# key = value` and
    /// `# [table]` lines, and inside a commented table its `# # description` lines become
    /// plain comments.
    fn uncomment(text: &str) -> String {
        text.lines()
            .map(|line| match line.strip_prefix("# ") {
                Some(rest)
                    if rest.starts_with('[')
                        || rest.starts_with("# ")
                        || rest.split_once(" = ").is_some_and(|(k, _)| {
                            k.chars()
                                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
                        }) =>
                {
                    rest
                }
                _ => line,
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn config_text_parses_back_to_the_defaults_and_its_examples_parse() {
        let text = render(Which::Run).unwrap();
        assert_eq!(RunConfig::from_toml(&text).unwrap(), RunConfig::default());
        // Complete: it reads back without the merge with the defaults too.
        assert_eq!(
            toml::from_str::<RunConfig>(&text).unwrap(),
            RunConfig::default()
        );
        assert!(text.contains("\n[online.train]\n"), "{text}");
        assert!(text.contains("# size = [30.0, 30.0]\n"), "{text}");
        // f32 fields print as written in the source.
        assert!(text.contains("\nmiss_probability = 0.45\n"), "{text}");
        // The paper's values, from the presets.
        assert!(
            text.contains("(paper: 0.0)\ncollision_ground_clearance_m = 0.15\n"),
            "{text}"
        );
        assert!(text.contains("(paper: \"ohm\")"), "{text}");
        assert!(
            text.contains("(paper: unset)\nsample_filter = \"with_returns\"\n"),
            "{text}"
        );
        assert!(!text.contains("(undocumented)"), "{text}");
        for line in text.lines() {
            assert!(line.chars().count() <= WIDTH, "too long: {line}");
        }

        let open = uncomment(&text);
        let table: toml::Table = toml::from_str(&open).unwrap();
        for (path, v) in examples(Which::Run).unwrap() {
            assert_eq!(lookup(&table, &path), Some(&v), "example {path}");
        }
        let c = RunConfig::from_toml(&open).unwrap();
        assert_eq!(c.sim.size, Some(nalgebra::Vector2::new(30.0, 30.0)));
        assert_eq!(c.test.scene, Some(SceneArg::Sparse));
        assert_eq!(c.costmap.inflation, Some(InflationConfig::default()));
        assert_eq!(c.online.train.swa_start_steps, Some(100));
    }

    #[test]
    fn config_costmap_text_parses_back_to_the_defaults_and_its_examples_parse() {
        let text = render(Which::Costmap).unwrap();
        assert_eq!(
            toml::from_str::<CostmapConfig>(&text).unwrap(),
            CostmapConfig::default()
        );
        assert!(!text.contains("(undocumented)"), "{text}");
        assert!(text.contains("# [max_slope]\n"), "{text}");
        let open = uncomment(&text);
        let c: CostmapConfig = toml::from_str(&open).unwrap();
        assert_eq!(c.inflation, Some(InflationConfig::default()));
        assert_eq!(c.max_slope, Some(SlopeConfig::default()));
        // The run's [costmap] table is the same text.
        let run = render(Which::Run).unwrap();
        assert!(run.contains("\n# [costmap.max_slope]\n"), "{run}");
    }

    fn repo_file(rel: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(rel)
    }

    /// docs/reference/config.md: the intro and the two outputs.
    fn reference_doc() -> String {
        let run = render(Which::Run).unwrap();
        let costmap = render(Which::Costmap).unwrap();
        format!(
            "{DOC_INTRO}\n## `trav-pipeline config`\n\n```toml\n{run}```\n\n\
             ## `trav-pipeline config costmap`\n\n```toml\n{costmap}```\n"
        )
    }

    const DOC_INTRO: &str = "# Configuration reference

<!-- Generated by `trav-pipeline config` and `trav-pipeline config costmap`; do not edit.
     Regenerate: UPDATE_CONFIG_DOC=1 cargo test -p trav-pipeline --bin trav-pipeline config -->

`trav-pipeline run`, `simulate`, `base-model` and `bench strategies` take `--config FILE.toml`
with the keys of the first listing below; `costmap --config FILE.toml` takes the keys of the
second (the same keys as the `[costmap]` table of the first). Each listing is the complete
default configuration: every key with its default, what it is, its unit and, where the paper's
value differs, `paper: X`. `trav-pipeline config` and `trav-pipeline config costmap` print the
same text.

A file holds any subset of the keys and is laid over the defaults key by key: a key it gives
replaces the default, and a table it gives keeps the default of every key it omits, so
`[online.train]` with only `lr = 0.001` keeps the run's batch of 16 cubes (the run's defaults
differ from the crates' in places). A value of the wrong type is an error naming its key, and
so is an unknown key, in every section (`unknown key online.train.learning_rate`).

- Keys shown commented out are optional and unset by default; the commented line is an
  example. A file can set an optional key but cannot unset one whose default is set (such as
  `graph.sample_filter`, `test.size`, `nav.inflation`); `costmap.virtual_max_distance_m = inf`
  means no limit.
- The network's shape can be given in `[online.net]` or in `[net]`, which wins where both give
  a key.
- `[sim]` is the simulated training run, ignored by `run --recording`; `[test]` holds the
  synthetic held-out scenes, ignored with `--test-recording` or `--test-csv`; `[nav]` runs in
  the simulator only.

Commented example files: [docs/examples/](../examples/) (`tiny.toml`, a small fast run;
`untuned-world.toml`, the held-out world family; `recording.toml`, the keys that matter when
replaying a real robot's recording).
";

    #[test]
    fn config_reference_doc_is_the_commands_output() {
        let path = repo_file("docs/reference/config.md");
        let expected = reference_doc();
        if std::env::var_os("UPDATE_CONFIG_DOC").is_some_and(|v| v == "1") {
            std::fs::write(&path, &expected).unwrap();
            return;
        }
        let actual = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            actual == expected,
            "{} is not the output of `trav-pipeline config` / `config costmap`; regenerate it \
             with `UPDATE_CONFIG_DOC=1 cargo test -p trav-pipeline --bin trav-pipeline config`",
            path.display()
        );
    }

    /// What the intro and the `net` descriptions say: `[online.net]` keeps the defaults of the
    /// fields it omits, as every table does, and `[net]` wins over it.
    #[test]
    fn config_online_net_is_merged_key_by_key_and_net_overrides_it() {
        let c = RunConfig::from_toml("[online.net]\nbase_width = 4\n").unwrap();
        let mut expected = RunConfig::default().online.net;
        expected.base_width = 4;
        assert_eq!(c.online.net, expected);
        let c = RunConfig::from_toml("[online.net]\nlevels = 3\n[net]\nlevels = 2\n").unwrap();
        assert_eq!(c.online_net().levels, 2);
    }

    #[test]
    fn config_example_files_parse() {
        let read = |name: &str| {
            let path = repo_file(&format!("docs/examples/{name}"));
            let text = std::fs::read_to_string(&path).unwrap();
            RunConfig::from_toml(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        };
        let tiny = read("tiny.toml");
        assert_eq!(tiny.sim.size, Some(nalgebra::Vector2::new(12.0, 12.0)));
        assert_eq!(tiny.sim.lidar_columns, 240);
        assert_eq!(tiny.test.minutes, 0.3);
        assert_eq!(tiny.graph.cycle_period_s, 10.0);
        assert_eq!(tiny.online.cycle_period_s, 3.0);
        let net = tiny.online_net();
        assert_eq!((net.base_width, net.levels), (4, 2));
        let untuned = read("untuned-world.toml");
        assert_eq!(untuned.sim.world, WorldFamily::Untuned);
        assert_eq!(untuned.test.scenes, 5);
        // The recording example lists defaults, and only the sections a recording uses.
        assert_eq!(read("recording.toml"), RunConfig::default());
        let text = std::fs::read_to_string(repo_file("docs/examples/recording.toml")).unwrap();
        let table: toml::Table = toml::from_str(&text).unwrap();
        for used in ["map", "colmap", "graph", "online", "costmap"] {
            assert!(table.contains_key(used), "recording.toml has no [{used}]");
        }
        for ignored in ["sim", "test", "nav"] {
            assert!(
                !table.contains_key(ignored),
                "recording.toml sets [{ignored}]"
            );
        }
    }
}
