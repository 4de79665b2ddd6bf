//! `train` and `eval`: the network offline.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use trav_net::{Ensemble, TrainConfig, TravNetConfig, default_cpu_device, train_offline};
use voxmap::FeatureSet;

use trav_pipeline::data::{
    CUBE_VOXELS, feature_names, feature_set_of, read_labelled_csv, read_labelled_csvs, score, tile,
};

/// Training cubes need this many voxels (DESIGN.md §4 ograph: a cube needs ≥ 100 voxels).
const MIN_TRAIN_CUBE_VOXELS: usize = 100;

/// `train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Labelled voxel CSVs (DESIGN.md §6), or directories of them.
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// Maximum epochs (early stop on the training loss).
    #[arg(long, default_value_t = 150)]
    epochs: usize,
    /// Input features: a feature-set name (`ohm_ratio`, the default everywhere; `ohm`, the
    /// paper's; `occ_int_hm_mr`) or a comma-separated list.
    #[arg(long, default_value = "ohm_ratio")]
    features: String,
    /// Base width C of the UNet (16 offline, per the paper).
    #[arg(long, default_value_t = 16)]
    base_width: usize,
    /// UNet levels.
    #[arg(long, default_value_t = 4)]
    levels: usize,
    /// Voxel size of the CSVs, metres.
    #[arg(long, default_value_t = 0.1)]
    resolution: f64,
    /// Output model directory.
    #[arg(long)]
    out: PathBuf,
}

/// What [`train_model`] did (printed by `train` as JSON).
#[derive(Clone, Debug, Serialize)]
pub struct TrainSummary {
    /// CSV files read.
    pub files: usize,
    /// Training cubes.
    pub cubes: usize,
    /// Voxels in the cubes.
    pub voxels: usize,
    /// Labelled voxels in the cubes.
    pub labelled: usize,
    /// Epochs trained.
    pub epochs: usize,
    /// Training loss of the last epoch.
    pub final_loss: f64,
    /// Training time, seconds.
    pub seconds: f64,
}

/// Runs `train`.
pub fn cmd_train(a: &TrainArgs) -> Result<()> {
    let set =
        FeatureSet::parse(&a.features).with_context(|| format!("--features {}", a.features))?;
    let summary = train_model(
        &a.data,
        &set,
        a.epochs,
        a.base_width,
        a.levels,
        a.resolution,
        &a.out,
    )?;
    eprintln!(
        "{}: trained; {}",
        a.out.display(),
        serde_json::to_string(&summary)?
    );
    Ok(())
}

/// Trains a UNet of base width `base_width` and `levels` levels on the labelled voxel CSVs
/// (files or directories of them) `data` with the features `set`, up to `epochs` epochs
/// (early stop on the training loss), and saves it to `out`.
///
/// # Errors
/// Unreadable or malformed CSVs, no training cube, an invalid network shape, an unwritable
/// `out`.
pub fn train_model(
    data: &[PathBuf],
    set: &FeatureSet,
    epochs: usize,
    base_width: usize,
    levels: usize,
    resolution: f64,
    out: &Path,
) -> Result<TrainSummary> {
    let files = read_labelled_csvs(data, set, resolution)?;
    let mut samples = Vec::new();
    for (path, voxels) in &files {
        let s = tile(voxels, set, CUBE_VOXELS, MIN_TRAIN_CUBE_VOXELS, true);
        if s.is_empty() {
            eprintln!(
                "warning: {}: no cube of {CUBE_VOXELS} voxels holds {MIN_TRAIN_CUBE_VOXELS} voxels and a label",
                path.display()
            );
        }
        samples.extend(s);
    }
    if samples.is_empty() {
        bail!(
            "{}: no training cube (each needs {MIN_TRAIN_CUBE_VOXELS} voxels and a label)",
            data[0].display()
        );
    }
    let net = TravNetConfig::offline(set.len())
        .with_base_width(base_width)
        .with_levels(levels);
    net.validate().context("--base-width / --levels")?;
    let train = TrainConfig {
        epochs,
        ..TrainConfig::default()
    };
    let device = default_cpu_device();
    let (model, fit) = train_offline(&samples, feature_names(set), &net, &train, &device)?;
    model.save(out)?;
    Ok(TrainSummary {
        files: files.len(),
        cubes: samples.len(),
        voxels: samples.iter().map(|s| s.len()).sum(),
        labelled: samples.iter().map(|s| s.labelled()).sum(),
        epochs: fit.epoch_losses.len(),
        final_loss: fit.epoch_losses.last().copied().unwrap_or(f64::NAN),
        seconds: fit.seconds,
    })
}

/// `eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Model directory (a checkpoint written by `train` or `run`).
    #[arg(long)]
    model: PathBuf,
    /// Labelled voxel CSV (DESIGN.md §6).
    #[arg(long)]
    data: PathBuf,
    /// Decision threshold on p(TR).
    #[arg(long, default_value_t = 0.5)]
    threshold: f32,
    /// Voxel size of the CSV, metres.
    #[arg(long, default_value_t = 0.1)]
    resolution: f64,
}

#[derive(Serialize)]
struct EvalReport {
    mcc: f64,
    f1: f64,
    n: u64,
}

/// Runs `eval`.
pub fn cmd_eval(a: &EvalArgs) -> Result<()> {
    if !a.model.is_dir() {
        bail!("{}: model directory does not exist", a.model.display());
    }
    let device = default_cpu_device();
    let model = Ensemble::load(&a.model, &device)?;
    let names = model.members.first().map(|m| m.feature_names.clone());
    let set = feature_set_of(&names.unwrap_or_default(), &a.model)?;
    let voxels = read_labelled_csv(&a.data, &set, a.resolution)?;
    let samples = tile(&voxels, &set, CUBE_VOXELS, 0, true);
    let s = score(&model, &samples, a.threshold)?;
    println!(
        "{}",
        serde_json::to_string(&EvalReport {
            mcc: s.mcc,
            f1: s.f1,
            n: s.n
        })?
    );
    Ok(())
}
