//! `map` and `bench map`: a whole recording (or ROS 2 bag) into one map.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;
use voxmap::{FeatureName, FeatureSet, LayerConfig, VoxMapConfig, VoxelLabel, VoxelMap};

use trav_pipeline::recording::{Recording, TimeAlignment, read_labels};
use trav_pipeline::ros::BagConfig;
use trav_pipeline::source::{Event, Source};

/// `map`.
#[derive(Args, Debug)]
pub struct MapArgs {
    /// The recording directory (docs/reference/recording.md).
    #[arg(long, required_unless_present = "bag", conflicts_with = "bag")]
    recording: Option<PathBuf>,
    /// A ROS 2 bag instead of a recording: a `.mcap` file or a rosbag2 directory
    /// (docs/reference/bags.md).
    #[arg(long)]
    bag: Option<PathBuf>,
    /// A `run` config whose `[bag]` section names the bag's topics, frames and fields.
    #[arg(long, requires = "bag")]
    config: Option<PathBuf>,
    /// Rays longer than this are truncated (free space only), metres.
    #[arg(long, default_value_t = 10.0)]
    max_range: f64,
    /// Voxel size, metres.
    #[arg(long, default_value_t = 0.1)]
    resolution: f64,
    /// Keep only voxels labelled in the recording's labels.csv and write the label columns.
    #[arg(long)]
    labels: bool,
    /// Output CSV file.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Layers {
    Occupancy,
    All,
}

/// `bench map`.
#[derive(Args, Debug)]
pub struct BenchMapArgs {
    /// The recording directory (docs/reference/recording.md).
    #[arg(long, required_unless_present = "bag", conflicts_with = "bag")]
    recording: Option<PathBuf>,
    /// A ROS 2 bag instead of a recording (docs/reference/bags.md).
    #[arg(long)]
    bag: Option<PathBuf>,
    /// A `run` config whose `[bag]` section names the bag's topics, frames and fields.
    #[arg(long, requires = "bag")]
    config: Option<PathBuf>,
    /// Rays longer than this are truncated, metres.
    #[arg(long, default_value_t = 10.0)]
    max_range: f64,
    /// Voxel size, metres.
    #[arg(long, default_value_t = 0.1)]
    resolution: f64,
    /// Which layers to integrate.
    #[arg(long, value_enum, default_value_t = Layers::All)]
    layers: Layers,
}

/// The whole-recording map configuration of `map`, `predict` and `bench map`.
pub fn map_config(
    max_range: f64,
    resolution: f64,
    layers: LayerConfig,
    threads: usize,
) -> Result<VoxMapConfig> {
    let cfg = VoxMapConfig {
        resolution,
        max_range,
        layers,
        threads,
        local_half_extents: None,
        ..VoxMapConfig::default()
    };
    cfg.validate().context("--max-range / --resolution")?;
    Ok(cfg)
}

/// Runs `map`.
pub fn cmd_map(a: &MapArgs) -> Result<()> {
    let summary = match (&a.recording, &a.bag) {
        (_, Some(bag)) => {
            if a.labels {
                bail!(
                    "--labels: a bag has no ground-truth labels (labels.csv is part of a recording)"
                );
            }
            let config = super::bag::bag_config(a.config.as_deref())?;
            map_bag_to_csv(bag, &config, &a.out, a.max_range, a.resolution)?
        }
        (Some(rec), None) => map_to_csv(rec, &a.out, a.max_range, a.resolution, a.labels)?,
        (None, None) => bail!("--recording or --bag is required"),
    };
    eprintln!(
        "{}: {} voxels from {} scans ({} bad points skipped)",
        a.out.display(),
        summary.voxels,
        summary.scans,
        summary.skipped
    );
    Ok(())
}

/// What [`map_to_csv`] wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MapSummary {
    /// Voxels written.
    pub voxels: usize,
    /// Scans integrated.
    pub scans: usize,
    /// Bad points skipped (non-finite, outside the trajectory).
    pub skipped: usize,
}

/// Maps the whole recording `dir` (every layer) and writes every voxel's features to the CSV
/// `out`; with `labels`, only the voxels of the recording's `labels.csv`, with their labels.
///
/// # Errors
/// An unreadable recording, `labels` without a `labels.csv`, an unwritable `out`.
pub fn map_to_csv(
    dir: &Path,
    out: &Path,
    max_range: f64,
    resolution: f64,
    labels: bool,
) -> Result<MapSummary> {
    let rec = Recording::open(dir)?;
    let mut map = VoxelMap::new(map_config(max_range, resolution, LayerConfig::all(), 0)?)?;
    let mut skipped = 0;
    let mut alignment = TimeAlignment::default();
    for i in 0..rec.scans.len() {
        let sweep = rec.sweep(i)?;
        alignment.add(i, &sweep);
        let s = map.integrate(&sweep.rays);
        skipped += s.skipped() + sweep.outside_trajectory;
    }
    alignment.check(&rec)?;
    let mut voxels = map.voxels();
    let set = FeatureSet::new(FeatureName::ALL.to_vec());
    let labels = if labels {
        let path = rec.dir.join("labels.csv");
        if !path.exists() {
            bail!(
                "{}: --labels given but the recording has no labels.csv",
                path.display()
            );
        }
        let gt = read_labels(&path, resolution)?;
        voxels.retain(|(k, _)| gt.contains_key(k));
        Some(
            voxels
                .iter()
                .map(|(k, _)| VoxelLabel {
                    label: gt[k],
                    prob: None,
                    observed: None,
                })
                .collect::<Vec<_>>(),
        )
    } else {
        None
    };
    voxmap::write_voxel_csv(out, resolution, &voxels, &set, labels.as_deref())?;
    Ok(MapSummary {
        voxels: voxels.len(),
        scans: rec.scans.len(),
        skipped,
    })
}

/// Maps every cloud of the bag `path` (every layer, rays deskewed into the fixed frame) and
/// writes every voxel's features to the CSV `out`.
///
/// # Errors
/// An unreadable or malformed bag, a bag lacking a topic or frame, an unwritable `out`.
pub fn map_bag_to_csv(
    path: &Path,
    config: &BagConfig,
    out: &Path,
    max_range: f64,
    resolution: f64,
) -> Result<MapSummary> {
    let mut source = super::bag::open_source(path, config)?;
    let mut map = VoxelMap::new(map_config(max_range, resolution, LayerConfig::all(), 0)?)?;
    let mut skipped = 0;
    while let Some(event) = source.next_event()? {
        if let Event::Sweep { rays, .. } = event {
            skipped += map.integrate(&rays).skipped();
        }
    }
    let stats = source.stats();
    let voxels = map.voxels();
    let set = FeatureSet::new(FeatureName::ALL.to_vec());
    voxmap::write_voxel_csv(out, resolution, &voxels, &set, None)?;
    Ok(MapSummary {
        voxels: voxels.len(),
        scans: stats.clouds,
        skipped: skipped + stats.non_finite + stats.outside_tf,
    })
}

/// Every sweep of a bag, read up front.
fn bag_sweeps(path: &Path, config: &BagConfig) -> Result<Vec<Vec<voxmap::Ray>>> {
    let mut source = super::bag::open_source(path, config)?;
    let mut sweeps = Vec::new();
    while let Some(event) = source.next_event()? {
        if let Event::Sweep { rays, .. } = event {
            sweeps.push(rays);
        }
    }
    Ok(sweeps)
}

#[derive(Serialize)]
struct BenchMapReport {
    rays: usize,
    seconds: f64,
    rays_per_s: f64,
    voxels: usize,
    bytes: usize,
    threads: usize,
    layers: &'static str,
    max_range: f64,
    resolution: f64,
}

/// Runs `bench map` on `threads` integration threads (the global `--threads`; 0 = all cores).
pub fn cmd_bench_map(a: &BenchMapArgs, threads: usize) -> Result<()> {
    let layers = match a.layers {
        Layers::Occupancy => LayerConfig::occupancy_only(),
        Layers::All => LayerConfig::all(),
    };
    let mut map = VoxelMap::new(map_config(a.max_range, a.resolution, layers, threads)?)?;
    // Read every sweep first: only the integration is timed.
    let sweeps: Vec<Vec<voxmap::Ray>> = match (&a.recording, &a.bag) {
        (_, Some(bag)) => bag_sweeps(bag, &super::bag::bag_config(a.config.as_deref())?)?,
        (Some(dir), None) => {
            let rec = Recording::open(dir)?;
            let sweeps = (0..rec.scans.len())
                .map(|i| rec.sweep(i))
                .collect::<Result<Vec<_>>>()?;
            let mut alignment = TimeAlignment::default();
            for (i, s) in sweeps.iter().enumerate() {
                alignment.add(i, s);
            }
            alignment.check(&rec)?;
            sweeps.into_iter().map(|s| s.rays).collect()
        }
        (None, None) => bail!("--recording or --bag is required"),
    };
    let rays: usize = sweeps.iter().map(Vec::len).sum();
    let t = Instant::now();
    for s in &sweeps {
        map.integrate(s);
    }
    let seconds = t.elapsed().as_secs_f64();
    let mem = map.memory();
    let report = BenchMapReport {
        rays,
        seconds,
        rays_per_s: rays as f64 / seconds,
        voxels: mem.voxels,
        bytes: mem.bytes,
        threads: map.threads(),
        layers: match a.layers {
            Layers::Occupancy => "occupancy",
            Layers::All => "all",
        },
        max_range: a.max_range,
        resolution: a.resolution,
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
