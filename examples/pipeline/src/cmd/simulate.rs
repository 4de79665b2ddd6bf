//! `simulate`: operator-guided data collection in a synthetic scene, written as a recording
//! (or a ROS 2 bag).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::config::{RunConfig, SceneArg};

/// `simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Scene preset (as `run`).
    #[arg(long, value_enum, default_value_t = SceneArg::Dense)]
    scene: SceneArg,
    /// Seed of the scene and the run (as `run`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Simulated minutes (as `run`; about 0.3 GB of recording per minute with the default
    /// 1800-column lidar).
    #[arg(long, default_value_t = 8.0)]
    minutes: f64,
    /// Simulator world family: default, varied or untuned (default: `[sim] world`).
    #[arg(long, value_parser = super::run::parse_world)]
    world: Option<forest_sim::WorldFamily>,
    /// Seed of the world's draw (default: `[sim] world_seed`).
    #[arg(long)]
    world_seed: Option<u64>,
    /// A `run` config (TOML, docs/reference/config.md); its `[sim]` section sets the scene
    /// size and lidar columns, so `run --recording` on the output follows the same path as
    /// `run --config` in process.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Voxel size of the ground truth written to labels.csv, metres (default: `[map]
    /// resolution` of `--config`, 0.1, the voxel size `map`, `train` and `run` use).
    #[arg(long)]
    resolution: Option<f64>,
    /// Output recording directory: new or empty (see `--force`). With `--format mcap`: a
    /// `.mcap` file, or else a rosbag2 bag directory (new or empty).
    #[arg(long)]
    out: PathBuf,
    /// What to write: `recording` (the PLY recording, docs/reference/recording.md) or `mcap`
    /// (a ROS 2 bag without labels.csv, docs/reference/bags.md).
    #[arg(long, value_enum, default_value_t = OutputFormat::Recording)]
    format: OutputFormat,
    /// Replace `--out` if it already holds a recording (a directory with `recording.toml`);
    /// any other non-empty directory is never deleted.
    #[arg(long)]
    force: bool,
}

/// The output format of `simulate`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OutputFormat {
    /// The PLY recording.
    Recording,
    /// A ROS 2 bag (MCAP storage, CDR messages).
    Mcap,
}

/// Checks that `out` can take a new bag; with `force`, removes a previous bag there (a
/// `.mcap` file, or a directory with `metadata.yaml`).
fn prepare_bag_out(out: &Path, force: bool) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    let is_file = out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    if is_file {
        if !force {
            bail!(
                "--out {}: exists; pass --force to replace it",
                out.display()
            );
        }
        if !out.is_file() {
            bail!("--out {}: is not a file", out.display());
        }
        return std::fs::remove_file(out)
            .with_context(|| format!("--out {}: cannot remove the old bag", out.display()));
    }
    if !out.is_dir() {
        bail!("--out {}: is a file, not a directory", out.display());
    }
    let empty = std::fs::read_dir(out)
        .with_context(|| format!("--out {}: cannot list", out.display()))?
        .next()
        .is_none();
    if empty {
        return Ok(());
    }
    if force && out.join("metadata.yaml").is_file() {
        return std::fs::remove_dir_all(out)
            .with_context(|| format!("--out {}: cannot remove the old bag", out.display()));
    }
    bail!(
        "--out {}: not empty; a bag directory is written into a new or empty directory (--force \
         replaces a bag directory, one with metadata.yaml)",
        out.display()
    )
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
    let resolution = a.resolution.unwrap_or(config.map.resolution);
    if !(resolution.is_finite() && resolution > 0.0) {
        bail!("--resolution {resolution}: must be a positive number of metres");
    }
    let mut sim = config.training_sim(a.scene, a.seed, a.minutes);
    sim.label_resolution = resolution;
    let summary = match a.format {
        OutputFormat::Recording => {
            prepare_out(&a.out, a.force)?;
            trav_pipeline::recording::write_simulation(&sim, &a.out)
                .with_context(|| a.out.display().to_string())?
        }
        OutputFormat::Mcap => {
            prepare_bag_out(&a.out, a.force)?;
            trav_pipeline::ros::write_simulation_bag(&sim, &a.out)?
        }
    };
    let bytes = if a.out.is_file() {
        std::fs::metadata(&a.out).map_or(0, |m| m.len())
    } else {
        dir_bytes(&a.out)
    };
    eprintln!(
        "{}: {} sweeps, {} points, {} pose samples, {} collision events, {:.1} m driven, {} labelled voxels; {} written",
        a.out.display(),
        summary.sweeps,
        summary.points,
        summary.pose_samples,
        summary.collision_events,
        summary.distance_m,
        summary.labelled_voxels,
        human_bytes(bytes)
    );
    Ok(())
}

/// Checks that `out` can take a new recording; with `force`, removes a previous recording there.
fn prepare_out(out: &Path, force: bool) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        bail!("--out {}: is a file, not a directory", out.display());
    }
    let empty = std::fs::read_dir(out)
        .with_context(|| format!("--out {}: cannot list", out.display()))?
        .next()
        .is_none();
    if empty {
        return Ok(());
    }
    let is_recording = out.join("recording.toml").is_file();
    match (force, is_recording) {
        (false, true) => bail!(
            "--out {}: already holds a recording; pass --force to replace it, or choose another directory",
            out.display()
        ),
        (false, false) => bail!(
            "--out {}: not empty; a recording is written into a new or empty directory",
            out.display()
        ),
        (true, false) => bail!(
            "--out {}: not empty and not a recording (no recording.toml); --force only replaces a recording",
            out.display()
        ),
        (true, true) => std::fs::remove_dir_all(out)
            .with_context(|| format!("--out {}: cannot remove the old recording", out.display())),
    }
}

/// Bytes of the files under `dir` (0 for what cannot be read).
fn dir_bytes(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .filter_map(|e| e.ok())
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => dir_bytes(&e.path()),
            Ok(_) => e.metadata().map_or(0, |m| m.len()),
            Err(_) => 0,
        })
        .sum()
}

/// `1.23 GB`, `45.6 MB`, `789 kB`, `12 B` (decimal units).
pub fn human_bytes(bytes: u64) -> String {
    let b = bytes as f64;
    if b >= 1e9 {
        format!("{:.2} GB", b / 1e9)
    } else if b >= 1e6 {
        format!("{:.1} MB", b / 1e6)
    } else if b >= 1e3 {
        format!("{:.0} kB", b / 1e3)
    } else {
        format!("{bytes} B")
    }
}
