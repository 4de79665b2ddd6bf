//! `bag info`: what a ROS 2 bag holds and what the pipeline reads from it
//! (docs/reference/bags.md).

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;

use trav_pipeline::ros::{Bag, BagConfig, BagSource};

use crate::config::RunConfig;

/// `bag info`.
#[derive(Args, Debug)]
pub struct BagInfoArgs {
    /// The bag: a `.mcap` file or a rosbag2 directory (metadata.yaml and .mcap files).
    bag: PathBuf,
    /// A `run` config (TOML) whose `[bag]` section names the topics, frames and fields
    /// (docs/reference/config.md).
    #[arg(long)]
    config: Option<PathBuf>,
}

/// Runs `bag info`: prints the description; exits 2 when the pipeline cannot run on the bag.
pub fn cmd_bag_info(a: &BagInfoArgs) -> Result<()> {
    let config = RunConfig::load(a.config.as_deref())?;
    let bag = Bag::open(&a.bag, &config.bag)?;
    print!("{}", bag.info());
    bag.plan()?;
    Ok(())
}

/// The `[bag]` section of the run config `path` (defaults without one).
pub fn bag_config(path: Option<&Path>) -> Result<BagConfig> {
    Ok(RunConfig::load(path)?.bag)
}

/// Opens a bag as the pipeline's source.
pub fn open_source(path: &Path, config: &BagConfig) -> Result<BagSource> {
    Ok(BagSource::open(path, config)?)
}
