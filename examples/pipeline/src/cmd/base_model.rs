//! `base-model`: a base model for `run --base-model` (strategies `bm1-*`), trained on the
//! ground-truth labels of simulated worlds of one family (`varied` by default).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use forest_sim::WorldFamily;
use serde::Serialize;
use voxmap::FeatureSet;

use crate::cmd::learn::{TrainSetup, TrainSummary, train_model};
use crate::cmd::map::map_to_csv;
use crate::config::{RunConfig, SceneArg};

/// Scene presets of the training worlds, in turn.
const PRESETS: [SceneArg; 3] = [SceneArg::Dense, SceneArg::Sparse, SceneArg::Indust];
/// Scene seed of world `i` is this plus `i + 1` (far from the default run's 0 and its held-out
/// 1000…).
const SCENE_SEED_BASE: u64 = 100;

/// `base-model`.
#[derive(Args, Debug)]
pub struct BaseModelArgs {
    /// Worlds to simulate: world `i` (from 0) is preset dense, sparse, indust in turn, scene
    /// seed 101 + i, world seed 1 + i.
    #[arg(long, default_value_t = 6)]
    worlds: usize,
    /// Minutes of operator-guided driving per world.
    #[arg(long, default_value_t = 2.0)]
    minutes: f64,
    /// World family of the training worlds (`varied`: every sensor, terrain, vegetation and
    /// operator knob drawn per world; never `untuned`, the family held out for evaluation).
    #[arg(long, default_value = "varied", value_parser = super::run::parse_world)]
    world: WorldFamily,
    /// Maximum training epochs (early stop on the training loss).
    #[arg(long, default_value_t = 30)]
    epochs: usize,
    /// Input features (the online learner's: `ohm_ratio` by default).
    #[arg(long, default_value = "ohm_ratio")]
    features: String,
    /// Base width C of the UNet (8: the online network's, so fine-tuning it costs what a
    /// random start costs).
    #[arg(long, default_value_t = 8)]
    base_width: usize,
    /// Cubes per mini-batch (as `train --batch-size`).
    #[arg(long, default_value_t = super::learn::OFFLINE_BATCH_SIZE)]
    batch_size: usize,
    /// Early-stop patience, epochs (as `train --patience`).
    #[arg(long, default_value_t = super::learn::OFFLINE_PATIENCE)]
    patience: usize,
    /// A `run` config (TOML) whose `[sim]` section sets the scene size and lidar columns
    /// (drift is always off: the labels must line up with the map).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Keep the recordings (`OUT/data/world_I/`) next to the labelled CSVs
    /// (`OUT/data/world_I.csv`, always kept).
    #[arg(long)]
    keep_recordings: bool,
    /// Output directory: the model in `OUT/model` (for `run --base-model OUT/model`), the
    /// labelled CSVs in `OUT/data`, `OUT/base_model.json` (the worlds and the training).
    #[arg(long)]
    out: PathBuf,
}

/// One simulated world of a base model.
#[derive(Clone, Debug, Serialize)]
struct World {
    scene: SceneArg,
    seed: u64,
    world: WorldFamily,
    world_seed: u64,
    minutes: f64,
    labelled_voxels: usize,
    csv: PathBuf,
}

#[derive(Serialize)]
struct Provenance<'a> {
    command: String,
    worlds: &'a [World],
    features: String,
    base_width: usize,
    /// The voxel size of the maps (m).
    resolution_m: f64,
    train: TrainSummary,
}

/// Runs `base-model`.
pub fn cmd_base_model(a: &BaseModelArgs) -> Result<()> {
    if a.worlds == 0 {
        bail!("--worlds 0: at least one world is needed");
    }
    if !(a.minutes.is_finite() && a.minutes > 0.0) {
        bail!("--minutes {}: must be a positive number", a.minutes);
    }
    if a.world == WorldFamily::Untuned {
        bail!(
            "--world untuned: that family is held out for evaluation; train on varied or default"
        );
    }
    let set =
        FeatureSet::parse(&a.features).with_context(|| format!("--features {}", a.features))?;
    super::check_output_dir(&a.out, "--out")?;
    let mut config = RunConfig::load(a.config.as_deref())?;
    config.sim.drift = false;
    config.sim.world = a.world;
    let data = a.out.join("data");
    std::fs::create_dir_all(&data).with_context(|| data.display().to_string())?;
    let mut worlds = Vec::with_capacity(a.worlds);
    // The labels' voxel size, the map's and the training cubes': the simulator's.
    let resolution = config
        .training_sim(PRESETS[0], SCENE_SEED_BASE, a.minutes)
        .label_resolution;
    for i in 0..a.worlds {
        let scene = PRESETS[i % PRESETS.len()];
        let seed = SCENE_SEED_BASE + i as u64 + 1;
        config.sim.world_seed = i as u64 + 1;
        let sim = config.training_sim(scene, seed, a.minutes);
        let dir = data.join(format!("world_{i}"));
        let csv = data.join(format!("world_{i}.csv"));
        let rec = trav_pipeline::recording::write_simulation(&sim, &dir)
            .with_context(|| dir.display().to_string())?;
        let mapped = map_to_csv(&dir, &csv, 10.0, resolution, true)
            .with_context(|| csv.display().to_string())?;
        if !a.keep_recordings {
            std::fs::remove_dir_all(&dir).with_context(|| dir.display().to_string())?;
        }
        eprintln!(
            "world {i}: {} seed {seed} ({} seed {}), {:.1} m driven, {} collision events, {} labelled voxels mapped",
            scene.preset().name(),
            a.world,
            config.sim.world_seed,
            rec.distance_m,
            rec.collision_events,
            mapped.voxels
        );
        worlds.push(World {
            scene,
            seed,
            world: a.world,
            world_seed: config.sim.world_seed,
            minutes: a.minutes,
            labelled_voxels: mapped.voxels,
            csv: PathBuf::from("data").join(format!("world_{i}.csv")),
        });
    }
    let csvs: Vec<PathBuf> = worlds.iter().map(|w| a.out.join(&w.csv)).collect();
    let model = a.out.join("model");
    let setup = TrainSetup {
        epochs: a.epochs,
        base_width: a.base_width,
        levels: 4,
        batch_size: a.batch_size,
        lr: trav_net::TrainConfig::default().lr,
        patience: a.patience,
        seed: trav_net::TrainConfig::default().seed,
        resolution,
        validation: 0.0,
        progress: true,
        device: super::DeviceArg::Cpu,
    };
    let train = train_model(&csvs, &set, &setup, &model)?;
    let provenance = Provenance {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        worlds: &worlds,
        features: a.features.clone(),
        base_width: a.base_width,
        resolution_m: resolution,
        train,
    };
    let path = a.out.join("base_model.json");
    std::fs::write(&path, serde_json::to_string_pretty(&provenance)?)
        .with_context(|| path.display().to_string())?;
    eprintln!(
        "{}: trained; {}",
        model.display(),
        serde_json::to_string(&provenance.train)?
    );
    Ok(())
}
