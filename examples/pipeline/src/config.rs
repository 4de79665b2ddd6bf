//! The pipeline's configuration: every parameter of `run` and `simulate`, with the crates'
//! measured defaults and the embedded default run's scenes. `--config FILE.toml` overrides any
//! of them (missing keys keep their defaults); `trav-pipeline config` prints every key with its
//! default and unit (docs/reference/config.md).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::ValueEnum;
use colmap::ColMapConfig;
use costmap::CostmapConfig;
use forest_sim::{DriftConfig, ScenePreset, SimConfig, WorldFamily};
use nalgebra::Vector2;
use ograph::OGraphConfig;
use serde::{Deserialize, Serialize};
use trav_net::OnlineConfig;
use voxmap::{FeatureSet, VoxMapConfig};

use trav_pipeline::frontend::FrontEndConfig;
use trav_pipeline::recording::RobotBoxes;
use trav_pipeline::ros::{BagConfig, NodeConfig};
use trav_pipeline::session::SessionConfig;

use crate::nav::NavConfig;

/// A scene preset on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneArg {
    /// Dense forest.
    Dense,
    /// Sparse forest.
    Sparse,
    /// Industrial yard.
    Indust,
}

impl SceneArg {
    /// The simulator's preset.
    pub fn preset(self) -> ScenePreset {
        match self {
            Self::Dense => ScenePreset::Dense,
            Self::Sparse => ScenePreset::Sparse,
            Self::Indust => ScenePreset::Indust,
        }
    }
}

/// The simulated data (training run and test scene).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimSetup {
    /// Scene size `[x, y]`, metres; `None` keeps the preset's (30 × 30 m).
    pub size: Option<Vector2<f64>>,
    /// Lidar columns per sweep (the VLP-16 fires 1800).
    pub lidar_columns: usize,
    /// Pose-estimate drift of the training run (the online SLAM is not perfect).
    pub drift: bool,
    /// The simulator's world family (`default`: today's worlds; `varied`: every sensor,
    /// terrain, vegetation and operator knob drawn from broad ranges; `untuned`: disjoint
    /// ranges nothing in the project was tuned on; see forest-sim's README).
    pub world: WorldFamily,
    /// Seed of the world's draw: one robot (lidar mount, calibration, noise, operator) and one
    /// kind of terrain and vegetation, shared by the training and the held-out scenes, whose
    /// layouts come from their own seeds.
    pub world_seed: u64,
}

impl Default for SimSetup {
    fn default() -> Self {
        Self {
            size: None,
            lidar_columns: 1800,
            drift: true,
            world: WorldFamily::Default,
            world_seed: 0,
        }
    }
}

/// The held-out synthetic test scene: another seed, mapped once up front; its ground truth is
/// used for scoring only.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TestSetup {
    /// Scene preset; `None` = the training scene's.
    pub scene: Option<SceneArg>,
    /// Added to the training seed when `--test-seed` is not given.
    pub seed_offset: u64,
    /// Held-out scenes (seeds `seed`, `seed + 1`, …), scored together; `report.json` adds each
    /// one's final scores. More scenes make the MCC less dependent on one scene's objects.
    pub scenes: usize,
    /// Minutes of operator-guided driving mapped on the test scene.
    pub minutes: f64,
    /// Scene size `[x, y]`, metres (a smaller scene than the training one keeps the default run short).
    pub size: Option<Vector2<f64>>,
    /// Lidar columns per sweep.
    pub lidar_columns: usize,
    /// World family of the held-out scenes; `None` = the training run's (with its world seed).
    pub world: Option<WorldFamily>,
    /// World seed of the held-out scenes; `None` = the training run's.
    pub world_seed: Option<u64>,
}

impl Default for TestSetup {
    fn default() -> Self {
        Self {
            scene: None,
            seed_offset: 1000,
            scenes: 1,
            minutes: 1.0,
            size: Some(Vector2::new(20.0, 20.0)),
            lidar_columns: 1800,
            world: None,
            world_seed: None,
        }
    }
}

/// Overrides of the online network's shape, applied over `[online.net]` (either may be given
/// alone).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetSetup {
    /// Base width C.
    pub base_width: Option<usize>,
    /// Levels.
    pub levels: Option<usize>,
    /// Submanifold convolutions per level.
    pub convs_per_level: Option<usize>,
}

/// How much memory the graph may hold (`[memory]`): a long mission's graph grows with the
/// area covered; beyond the budget, the voxel tiles the updates left alone longest are
/// written to a spill file and read back when needed (bit for bit: the graph file is the
/// same).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MemorySetup {
    /// The graph's memory budget, MB (10^6 bytes); 0: no budget, every voxel in memory.
    pub graph_budget_mb: f64,
    /// Directory of the spill file; empty: the output directory (`--out`).
    pub spill_dir: String,
}

impl Default for MemorySetup {
    fn default() -> Self {
        Self {
            graph_budget_mb: DEFAULT_GRAPH_BUDGET_MB,
            spill_dir: String::new(),
        }
    }
}

/// The default graph memory budget, MB: see [`MemorySetup`] and docs/reference/config.md.
pub const DEFAULT_GRAPH_BUDGET_MB: f64 = 256.0;

impl MemorySetup {
    /// Checks the values.
    ///
    /// # Errors
    /// A budget that is negative, not finite, or below 1 MB (other than 0), naming the key.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let b = self.graph_budget_mb;
        if !(b.is_finite() && (b == 0.0 || b >= 1.0)) {
            return Err(format!(
                "memory.graph_budget_mb = {b}: must be 0 (no budget) or at least 1 MB"
            ));
        }
        Ok(())
    }

    /// The graph's budget for a run writing to `out` (`None` with `graph_budget_mb = 0`).
    pub fn graph_budget(&self, out: &Path) -> Option<ograph::MemoryBudget> {
        (self.graph_budget_mb > 0.0).then(|| ograph::MemoryBudget {
            bytes: (self.graph_budget_mb * 1e6) as usize,
            spill_dir: if self.spill_dir.is_empty() {
                out.to_path_buf()
            } else {
                PathBuf::from(&self.spill_dir)
            },
        })
    }
}

/// Every parameter of `trav-pipeline run`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Simulated training data.
    pub sim: SimSetup,
    /// Held-out test scene.
    pub test: TestSetup,
    /// The robot-centric local map.
    pub map: VoxMapConfig,
    /// The collision map.
    pub colmap: ColMapConfig,
    /// The graph; its `cycle_period_s` is the cycle period δt.
    pub graph: OGraphConfig,
    /// The online learner; its `cycle_period_s` is the training budget of one cycle (wall
    /// seconds); its strategy is always `--strategy`'s (default bm1-ca1, from `--base-model`
    /// or the built-in base model, or bm0-ca1 where that does not fit the configuration).
    pub online: OnlineConfig,
    /// Shape overrides of `online.net`.
    pub net: NetSetup,
    /// The costmap written at the end.
    pub costmap: CostmapConfig,
    /// Network input features (a `voxmap` feature-set name or a comma-separated list).
    pub features: String,
    /// Decision threshold on p(TR) for MCC and F1.
    pub threshold: f32,
    /// Voxels around the final robot pose predicted into `te_cloud.ply` (half extent, metres).
    pub te_cloud_half_extent_m: f64,
    /// Point-to-point navigation after training, learned vs geometric costmap (simulator runs).
    pub nav: NavConfig,
    /// What `--bag` reads from a ROS 2 bag (docs/reference/bags.md).
    pub bag: BagConfig,
    /// The live ROS 2 node of `node` (docs/reference/node.md).
    pub node: NodeConfig,
    /// The graph's memory budget.
    pub memory: MemorySetup,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            sim: SimSetup::default(),
            test: TestSetup::default(),
            map: VoxMapConfig::default(),
            colmap: ColMapConfig::default(),
            graph: OGraphConfig::default(),
            online: SessionConfig::default().online,
            net: NetSetup::default(),
            costmap: CostmapConfig::default(),
            // `FeatureSet::default()`, by name (a config file may name another set).
            features: "ohm_ratio".into(),
            threshold: 0.5,
            te_cloud_half_extent_m: 10.0,
            nav: NavConfig::default(),
            bag: BagConfig::default(),
            node: NodeConfig::default(),
            memory: MemorySetup::default(),
        }
    }
}

impl RunConfig {
    /// Reads a TOML config (missing keys keep the defaults), or the defaults without a file.
    pub fn load(path: Option<&Path>) -> Result<Self> {
        let Some(path) = path else {
            return Ok(Self::default());
        };
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        Self::from_toml(&text)
            .map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e.replace('\n', " ")))
    }

    /// Parses a TOML config laid over the defaults key by key: a table in the file (say
    /// `[graph]` with only `cycle_period_s`) keeps every other key of the run's default, not
    /// of that section type's `Default` (the run's defaults differ from the crates' in places).
    ///
    /// # Errors
    /// A message for malformed TOML, unknown keys or values of the wrong type.
    pub fn from_toml(text: &str) -> std::result::Result<Self, String> {
        let user: toml::Table = toml::from_str(text).map_err(|e| e.message().to_string())?;
        let mut merged =
            toml::Table::try_from(Self::default()).map_err(|e| format!("defaults: {e}"))?;
        merge(&mut merged, user.clone());
        follow_map_resolution(&mut merged, &user)?;
        let config: Self = toml::Value::Table(merged).try_into().map_err(
            |e: toml::de::Error| match first_bad_key(&user) {
                Some(key) => format!("`{key}`: {}", e.message()),
                None => e.message().to_string(),
            },
        )?;
        // Some sections (the network's, the learner's) ignore keys they do not know: every key
        // of the file must come back from the parsed configuration, or it was misspelt.
        let back = toml::Table::try_from(&config).map_err(|e| format!("{e}"))?;
        if let Some(key) = first_missing(&user, &back, "") {
            return Err(format!(
                "unknown key `{key}` (`trav-pipeline config` prints every key)"
            ));
        }
        config.memory.validate()?;
        Ok(config)
    }

    /// The online network config with the `[net]` overrides applied.
    pub fn online_net(&self) -> trav_net::TravNetConfig {
        let mut n = self.online.net.clone();
        if let Some(v) = self.net.base_width {
            n = n.with_base_width(v);
        }
        if let Some(v) = self.net.levels {
            n = n.with_levels(v);
        }
        if let Some(v) = self.net.convs_per_level {
            n = n.with_convs_per_level(v);
        }
        n
    }

    /// The front end's configuration.
    pub fn front_end(&self) -> FrontEndConfig {
        FrontEndConfig {
            map: self.map.clone(),
            colmap: self.colmap.clone(),
            graph: self.graph.clone(),
        }
    }

    /// The online session's configuration for data with the robot boxes `boxes` (base_link);
    /// the features must parse (checked by the caller).
    pub fn session(&self, boxes: RobotBoxes) -> Result<SessionConfig> {
        let features = FeatureSet::parse(&self.features)
            .with_context(|| format!("features `{}`", self.features))?;
        let front = self.front_end().with_robot_boxes(boxes);
        let mut online = self.online.clone();
        online.net = self.online_net();
        Ok(SessionConfig {
            map: front.map,
            colmap: front.colmap,
            graph: front.graph,
            online,
            costmap: self.costmap.clone(),
            features,
            threshold: self.threshold,
            reorder_window_s: 0.0,
            checkpoint_dir: None,
            graph_memory_budget: None,
            device: trav_net::default_cpu_device(),
        })
    }

    /// The simulated training run.
    pub fn training_sim(&self, scene: SceneArg, seed: u64, minutes: f64) -> SimConfig {
        let mut c = SimConfig::new(scene.preset(), seed, minutes);
        if let Some(s) = self.sim.size {
            c.scene.size = s;
        }
        c.lidar.columns = self.sim.lidar_columns;
        if !self.sim.drift {
            c.drift = DriftConfig::none();
        }
        c.with_world(self.sim.world, self.sim.world_seed)
    }

    /// The simulated test run (no drift, so the ground truth lines up with the map exactly).
    pub fn test_sim(&self, scene: SceneArg, seed: u64) -> SimConfig {
        let mut c = SimConfig::new(scene.preset(), seed, self.test.minutes);
        if let Some(s) = self.test.size {
            c.scene.size = s;
        }
        c.lidar.columns = self.test.lidar_columns;
        c.drift = DriftConfig::none();
        c.with_world(
            self.test.world.unwrap_or(self.sim.world),
            self.test.world_seed.unwrap_or(self.sim.world_seed),
        )
    }
}

/// The sections whose voxel size is the map's.
const RESOLUTION_FOLLOWERS: [&str; 3] = ["colmap", "graph", "costmap"];

/// The map owns the voxel size: a `[map] resolution` of the file becomes the resolution of
/// every section that does not give its own; one that gives another is an error naming both.
fn follow_map_resolution(
    merged: &mut toml::Table,
    user: &toml::Table,
) -> std::result::Result<(), String> {
    let Some(map) = user.get("map").and_then(|m| m.get("resolution")).cloned() else {
        return Ok(());
    };
    for section in RESOLUTION_FOLLOWERS {
        let given = user.get(section).and_then(|t| t.get("resolution"));
        match given {
            Some(v) if v.as_float() != map.as_float() => {
                return Err(format!(
                    "`{section}.resolution` = {v} differs from `map.resolution` = {map}: the map \
                     owns the voxel size (leave `{section}.resolution` out to follow it)"
                ));
            }
            Some(_) => {}
            None => {
                if let Some(toml::Value::Table(t)) = merged.get_mut(section) {
                    t.insert("resolution".into(), map.clone());
                }
            }
        }
    }
    Ok(())
}

/// The first key path of `user` that is absent from `back` (`section.key`).
fn first_missing(user: &toml::Table, back: &toml::Table, prefix: &str) -> Option<String> {
    for (key, value) in user {
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        match (back.get(key), value) {
            (None, _) => return Some(path),
            (Some(toml::Value::Table(b)), toml::Value::Table(u)) => {
                if let Some(p) = first_missing(u, b, &path) {
                    return Some(p);
                }
            }
            _ => {}
        }
    }
    None
}

/// The first key of the file whose value alone makes the configuration fail to parse (for an
/// error that names it): each of the file's values is laid over the defaults on its own.
fn first_bad_key(user: &toml::Table) -> Option<String> {
    let defaults = toml::Table::try_from(RunConfig::default()).ok()?;
    let mut leaves = Vec::new();
    collect_leaves(user, "", &mut leaves);
    leaves.into_iter().find_map(|(path, value)| {
        let mut one = defaults.clone();
        let mut table = &mut one;
        let parts: Vec<&str> = path.split('.').collect();
        for part in &parts[..parts.len() - 1] {
            let entry = table
                .entry((*part).to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            table = entry.as_table_mut()?;
        }
        table.insert(parts[parts.len() - 1].to_string(), value);
        let ok = toml::Value::Table(one).try_into::<RunConfig>().is_ok();
        (!ok).then_some(path)
    })
}

fn collect_leaves(t: &toml::Table, prefix: &str, out: &mut Vec<(String, toml::Value)>) {
    for (key, value) in t {
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        match value {
            toml::Value::Table(inner) => collect_leaves(inner, &path, out),
            v => out.push((path, v.clone())),
        }
    }
}

/// Lays `over` onto `base`: tables merge key by key, every other value replaces.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use ograph::VoxelFilter;

    /// The built-in base model must be rebuilt (`examples/pipeline/base-model/README.md`)
    /// whenever the default features, online network or voxel size change: the default run
    /// would otherwise start from a random model.
    #[test]
    fn the_builtin_base_model_fits_the_default_configuration() {
        let config = RunConfig::default();
        assert_eq!(crate::cmd::builtin_fits(&config), Ok(()));
        let model = trav_pipeline::base::builtin(&trav_net::default_cpu_device()).unwrap();
        let set = FeatureSet::parse(&config.features).unwrap();
        assert_eq!(
            model.feature_names,
            trav_pipeline::data::feature_names(&set)
        );
        assert_eq!(trav_pipeline::base::feature_names(), model.feature_names);
        // A feature set, a network or a voxel size of its own: each refused, named.
        let mut other = config.clone();
        other.features = "ohm".into();
        assert!(
            crate::cmd::builtin_fits(&other)
                .unwrap_err()
                .contains("features")
        );
        let mut other = config.clone();
        other.net.levels = Some(3);
        assert!(
            crate::cmd::builtin_fits(&other)
                .unwrap_err()
                .contains("3 levels")
        );
        let mut other = config;
        other.map.resolution = 0.2;
        assert!(
            crate::cmd::builtin_fits(&other)
                .unwrap_err()
                .contains("0.2 m")
        );
    }

    #[test]
    fn defaults_round_trip_through_toml_and_partial_files_keep_defaults() {
        let c = RunConfig::default();
        let text = toml::to_string(&c).unwrap();
        let back: RunConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, c);
        let partial =
            RunConfig::from_toml("[sim]\nlidar_columns = 90\n[graph]\ncycle_period_s = 10.0\n")
                .unwrap();
        assert_eq!(partial.sim.lidar_columns, 90);
        assert_eq!(partial.graph.cycle_period_s, 10.0);
        assert_eq!(partial.map, VoxMapConfig::default());
        assert_eq!(partial.colmap.collision_ground_clearance_m, 0.15);
        assert_eq!(partial.graph.sample_filter, Some(VoxelFilter::WithReturns));
        assert_eq!(partial.online.strategy.to_string(), "bm0-ca1");
        // A nested section keeps the run's defaults of its other keys.
        let train = RunConfig::from_toml("[online.train]\nlr = 0.001\n").unwrap();
        assert_eq!(train.online.train.lr, 0.001);
        assert_eq!(train.online.train.batch_size, 16);
        assert!(RunConfig::from_toml("bogus = 1\n").is_err());
        assert!(RunConfig::from_toml("[graph]\nbogus = 1\n").is_err());
        assert!(RunConfig::from_toml("[graph]\ncycle_period_s = \"x\"\n").is_err());
        assert!(RunConfig::from_toml("[graph\n").is_err());
        // Sections whose structs accept unknown keys are checked too, and a wrong type names
        // its key.
        for bad in [
            "[online]\nbogus = 1\n",
            "[online.train]\nlearning_rate = 0.1\n",
            "[online.net]\nwidth = 3\n",
        ] {
            let e = RunConfig::from_toml(bad).unwrap_err();
            assert!(
                e.contains("unknown key") && e.contains("online."),
                "{bad}: {e}"
            );
        }
        let e = RunConfig::from_toml("[graph]\ncycle_period_s = \"x\"\n").unwrap_err();
        assert!(e.contains("`graph.cycle_period_s`"), "{e}");
        // The map owns the voxel size: the other sections follow it, or disagree with an error.
        let coarse = RunConfig::from_toml("[map]\nresolution = 0.2\n").unwrap();
        assert_eq!(
            (
                coarse.colmap.resolution,
                coarse.graph.resolution,
                coarse.costmap.resolution
            ),
            (0.2, 0.2, 0.2)
        );
        let e = RunConfig::from_toml("[map]\nresolution = 0.2\n[costmap]\nresolution = 0.1\n")
            .unwrap_err();
        assert!(
            e.contains("costmap.resolution") && e.contains("map.resolution"),
            "{e}"
        );
        // Optional keys (absent from the defaults) are known keys.
        let sized = RunConfig::from_toml("[sim]\nsize = [10.0, 10.0]\n").unwrap();
        assert_eq!(sized.sim.size, Some(Vector2::new(10.0, 10.0)));
        // A world family applies to the training run and, by default, to the held-out scenes
        // with the same world seed (one robot, one kind of world); the scenes keep their seeds.
        let today = RunConfig::default();
        let untuned = RunConfig::from_toml("[sim]\nworld = \"untuned\"\nworld_seed = 3\n").unwrap();
        let (a, b) = (
            untuned.training_sim(SceneArg::Dense, 0, 1.0),
            untuned.test_sim(SceneArg::Dense, 1000),
        );
        let plain = today.training_sim(SceneArg::Dense, 0, 1.0);
        assert_ne!(a.lidar.intensity, plain.lidar.intensity);
        assert_ne!(a.lidar.mount_xyz, plain.lidar.mount_xyz);
        assert_eq!(a.lidar.intensity, b.lidar.intensity);
        assert_eq!(a.lidar.mount_xyz, b.lidar.mount_xyz);
        assert_eq!(a.scene.seed, plain.scene.seed);
        assert_ne!(a.scene.seed, b.scene.seed);
        let other = RunConfig::from_toml("[sim]\nworld = \"untuned\"\nworld_seed = 4\n").unwrap();
        assert_ne!(
            other.training_sim(SceneArg::Dense, 0, 1.0).lidar.intensity,
            a.lidar.intensity
        );
        assert!(RunConfig::from_toml("[sim]\nworld = \"bogus\"\n").is_err());
        let net = RunConfig::from_toml("[net]\nbase_width = 4\nlevels = 2\n").unwrap();
        let n = net.online_net();
        assert_eq!((n.base_width, n.levels, n.convs_per_level), (4, 2, 2));
    }
}
