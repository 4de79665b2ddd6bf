//! `simulate`: operator-guided data collection in a synthetic scene, written as a recording.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::config::{RunConfig, SceneArg};

/// `simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Scene preset.
    #[arg(long, value_enum)]
    scene: SceneArg,
    /// Seed of the scene and the run.
    #[arg(long)]
    seed: u64,
    /// Simulated minutes.
    #[arg(long)]
    minutes: f64,
    /// Simulator world family: default, varied or untuned (default: `[sim] world`).
    #[arg(long, value_parser = super::run::parse_world)]
    world: Option<forest_sim::WorldFamily>,
    /// Seed of the world's draw (default: `[sim] world_seed`).
    #[arg(long)]
    world_seed: Option<u64>,
    /// A `run` config (TOML); its `[sim]` section sets the scene size and lidar columns, so
    /// `run --recording` on the output follows the same path as `run --config` in process.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output recording directory.
    #[arg(long)]
    out: PathBuf,
}

/// Runs `simulate`.
pub fn cmd_simulate(a: &SimulateArgs) -> Result<()> {
    if !(a.minutes.is_finite() && a.minutes > 0.0) {
        bail!("--minutes {}: must be a positive number", a.minutes);
    }
    let mut config = RunConfig::load(a.config.as_deref())?;
    if let Some(w) = a.world {
        config.sim.world = w;
    }
    if let Some(s) = a.world_seed {
        config.sim.world_seed = s;
    }
    let sim = config.training_sim(a.scene, a.seed, a.minutes);
    let summary = trav_pipeline::recording::write_simulation(&sim, &a.out)
        .with_context(|| a.out.display().to_string())?;
    eprintln!(
        "{}: {} sweeps, {} points, {} pose samples, {} collision events, {:.1} m driven, {} labelled voxels",
        a.out.display(),
        summary.sweeps,
        summary.points,
        summary.pose_samples,
        summary.collision_events,
        summary.distance_m,
        summary.labelled_voxels
    );
    Ok(())
}
