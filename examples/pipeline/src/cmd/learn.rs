//! `train` and `eval`: the network offline.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use trav_net::{Ensemble, Sample, StandardScaler, TrainConfig, Trainer, TravNetConfig};
use voxmap::FeatureSet;

use super::{DeviceArg, open_device};
use trav_pipeline::data::{
    CUBE_VOXELS, PREDICT_TILE_VOXELS, feature_names, feature_set_of, model_context,
    read_labelled_csv, read_labelled_csvs, score, score_with_log_loss, tile, tile_with_context,
};

/// Offline training's batch, cubes (`train`, `base-model`): measured against the paper's 64 on
/// a 1-minute map (95 cubes: held-out MCC 0.03 → 0.51) and on the base model's six worlds
/// (651 cubes: 0.26 → 0.48 on an untuned world, 0.80 → 0.77 on the default one),
/// docs/measurements.md §14.
pub const OFFLINE_BATCH_SIZE: usize = 8;
/// Offline training's early-stop patience, epochs (the paper: 2), measured with
/// [`OFFLINE_BATCH_SIZE`].
pub const OFFLINE_PATIENCE: usize = 6;

/// `train` warns below this many optimiser steps an epoch.
const FEW_STEPS_PER_EPOCH: usize = 8;

/// Training cubes need this many voxels (as the online graph's training cubes: ≥ 100).
const MIN_TRAIN_CUBE_VOXELS: usize = 100;

/// `train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Labelled voxel CSVs (docs/reference/voxel-csv.md), or directories of them.
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// Maximum epochs, at least 1 (early stop on the training loss).
    #[arg(long, default_value_t = 150)]
    epochs: usize,
    /// Fraction of the training cubes held out for validation (0 = none, up to 0.9): the
    /// summary gives the model's MCC and F1 on them (seeded split, whole cubes).
    #[arg(long, default_value_t = 0.0)]
    validation: f64,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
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
    /// Cubes per mini-batch (the paper: 64, which leaves a map of a few hundred cubes
    /// under-trained; docs/measurements.md §14).
    #[arg(long, default_value_t = OFFLINE_BATCH_SIZE)]
    batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = TrainConfig::default().lr)]
    lr: f64,
    /// Early stop when the epoch's training loss has not improved for this many epochs
    /// (the paper: 2).
    #[arg(long, default_value_t = OFFLINE_PATIENCE)]
    patience: usize,
    /// Seed of the weights' initialisation, the shuffling and the augmentation.
    #[arg(long, default_value_t = TrainConfig::default().seed)]
    seed: u64,
    /// Voxel size of the CSVs, metres.
    #[arg(long, default_value_t = 0.1)]
    resolution: f64,
    /// Where the network trains: `cpu`, or `wgpu` / `cuda` in a build with that feature.
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
    /// Output model directory.
    #[arg(long)]
    out: PathBuf,
}

/// What [`train_model`] did (printed by `train` as JSON).
#[derive(Clone, Debug, Serialize)]
pub struct TrainSummary {
    /// CSV files read.
    pub files: usize,
    /// Training cubes (without the validation cubes).
    pub cubes: usize,
    /// Voxels in the cubes.
    pub voxels: usize,
    /// Labelled voxels in the cubes.
    pub labelled: usize,
    /// Epochs trained.
    pub epochs: usize,
    /// Optimiser steps taken (one per mini-batch: `ceil(cubes / batch_size)` an epoch).
    pub steps: usize,
    /// Whether early stopping ended training before `--epochs`.
    pub early_stopped: bool,
    /// Training loss of the last epoch.
    pub final_loss: f64,
    /// Training time, seconds.
    pub seconds: f64,
    /// The device that trained (`cpu (flex)`, `wgpu (ADAPTER)`).
    pub device: String,
    /// Scores on the validation cubes (`--validation` > 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validation: Option<ValidationScores>,
}

/// A model's scores on held-out training cubes.
#[derive(Clone, Debug, Serialize)]
pub struct ValidationScores {
    /// Cubes held out.
    pub cubes: usize,
    /// MCC.
    pub mcc: f64,
    /// F1 of the TR class (label 1, the positive class).
    pub f1_tr: f64,
    /// Labelled voxels scored.
    pub n: u64,
}

/// How [`train_model`] trains: epochs, network shape, validation split, progress display.
#[derive(Clone, Debug)]
pub struct TrainSetup {
    /// Maximum epochs (≥ 1).
    pub epochs: usize,
    /// UNet base width.
    pub base_width: usize,
    /// UNet levels.
    pub levels: usize,
    /// Cubes per mini-batch (≥ 1).
    pub batch_size: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Early-stop patience, epochs.
    pub patience: usize,
    /// Seed of initialisation, shuffling and augmentation.
    pub seed: u64,
    /// Voxel size of the CSVs, metres.
    pub resolution: f64,
    /// Fraction of cubes held out for validation, in [0, 0.9].
    pub validation: f64,
    /// Show a progress bar (epoch, loss) on stderr.
    pub progress: bool,
    /// Where the network trains.
    pub device: DeviceArg,
}

/// Runs `train`.
pub fn cmd_train(a: &TrainArgs) -> Result<()> {
    let set =
        FeatureSet::parse(&a.features).with_context(|| format!("--features {}", a.features))?;
    let setup = TrainSetup {
        epochs: a.epochs,
        base_width: a.base_width,
        levels: a.levels,
        batch_size: a.batch_size,
        lr: a.lr,
        patience: a.patience,
        seed: a.seed,
        resolution: a.resolution,
        validation: a.validation,
        progress: !a.quiet,
        device: a.device,
    };
    let summary = train_model(&a.data, &set, &setup, &a.out)?;
    eprintln!(
        "{}: trained; {}",
        a.out.display(),
        serde_json::to_string(&summary)?
    );
    Ok(())
}

/// Trains a UNet of `setup`'s shape on the labelled voxel CSVs (files or directories of them)
/// `data` with the features `set`, up to `setup.epochs` epochs (early stop on the training
/// loss), and saves it to `out`.
///
/// # Errors
/// `epochs` 0 or a validation fraction outside [0, 0.9]; a device this build or machine lacks;
/// unreadable or malformed CSVs, no training cube, an invalid network shape, an unwritable
/// `out`.
pub fn train_model(
    data: &[PathBuf],
    set: &FeatureSet,
    setup: &TrainSetup,
    out: &Path,
) -> Result<TrainSummary> {
    if setup.epochs == 0 {
        bail!("--epochs 0: train at least one epoch");
    }
    let train = TrainConfig {
        epochs: setup.epochs,
        batch_size: setup.batch_size,
        lr: setup.lr,
        patience: setup.patience,
        seed: setup.seed,
        ..TrainConfig::default()
    };
    if setup.batch_size == 0 {
        bail!("--batch-size 0: a mini-batch holds at least one cube");
    }
    if !(setup.lr.is_finite() && setup.lr > 0.0) {
        bail!("--lr {}: must be finite and > 0", setup.lr);
    }
    train.validate()?;
    super::check_output_dir(out, "--out")?;
    let (device, device_name) = open_device(setup.device)?;
    if !(setup.validation.is_finite() && (0.0..=0.9).contains(&setup.validation)) {
        bail!(
            "--validation {}: must be a fraction in [0, 0.9]",
            setup.validation
        );
    }
    let files = read_labelled_csvs(data, set, setup.resolution)?;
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
        .with_base_width(setup.base_width)
        .with_levels(setup.levels)
        .with_seed(setup.seed);
    net.validate().context("--base-width / --levels")?;
    let (samples, held_out) = split_validation(samples, setup.validation, train.seed);
    if samples.is_empty() {
        bail!(
            "--validation {}: no training cube left of {}",
            setup.validation,
            held_out.len()
        );
    }
    let steps_per_epoch = samples.len().div_ceil(train.batch_size);
    if steps_per_epoch < FEW_STEPS_PER_EPOCH {
        eprintln!(
            "warning: {} training cubes at --batch-size {} make {steps_per_epoch} optimiser step(s) \
             an epoch, and early stopping (--patience {}) may end training after a few steps; \
             a smaller --batch-size trains more",
            samples.len(),
            train.batch_size,
            train.patience
        );
    }
    let lr = train.lr;
    let scaler = StandardScaler::fit(&samples, net.in_features)?;
    let mut trainer = Trainer::new(net.try_init(&device)?, net.clone(), scaler, train, &device)?;
    trainer.turn_covariance(trav_net::CovarianceColumns::find(&feature_names(set)));
    let refs: Vec<&Sample> = samples.iter().collect();
    let bar = if setup.progress {
        ProgressBar::new(setup.epochs as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] epoch {pos}/{len}  {msg}  (early stop on the training loss)",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(format!("{} cubes", samples.len()));
    let fit = trainer.fit_with_progress(&refs, &[], setup.epochs, lr, None, &mut |p| {
        bar.set_position(p.epoch as u64);
        bar.set_message(format!("loss {:.4}, {} steps", p.loss, p.steps));
    })?;
    bar.finish_and_clear();
    let model = trainer.model(feature_names(set), samples.len(), "offline")?;
    let validation = if held_out.is_empty() {
        None
    } else {
        let ensemble = Ensemble {
            members: vec![model.clone()],
        };
        let s = score(&ensemble, &held_out, 0.5)?;
        Some(ValidationScores {
            cubes: held_out.len(),
            mcc: s.mcc,
            f1_tr: s.f1,
            n: s.n,
        })
    };
    model.save(out)?;
    Ok(TrainSummary {
        files: files.len(),
        cubes: samples.len(),
        voxels: samples.iter().map(|s| s.len()).sum(),
        labelled: samples.iter().map(|s| s.labelled()).sum(),
        epochs: fit.epoch_losses.len(),
        steps: fit.steps,
        early_stopped: fit.early_stopped,
        final_loss: fit.epoch_losses.last().copied().unwrap_or(f64::NAN),
        seconds: fit.seconds,
        device: device_name,
        validation,
    })
}

/// Splits whole cubes: a seeded shuffle, the first `fraction` (rounded, at least one cube when
/// `fraction` > 0) held out.
fn split_validation(samples: Vec<Sample>, fraction: f64, seed: u64) -> (Vec<Sample>, Vec<Sample>) {
    use rand::SeedableRng;
    use rand::seq::SliceRandom;
    if fraction <= 0.0 || samples.is_empty() {
        return (samples, Vec::new());
    }
    let n = samples.len();
    let k = ((n as f64 * fraction).round() as usize).clamp(1, n);
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    let mut held = vec![false; n];
    for &i in &order[..k] {
        held[i] = true;
    }
    let (val, train): (Vec<_>, Vec<_>) = samples.into_iter().zip(held).partition(|(_, h)| *h);
    (
        train.into_iter().map(|(s, _)| s).collect(),
        val.into_iter().map(|(s, _)| s).collect(),
    )
}

/// `eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Model directory (a checkpoint written by `train` or `run`).
    #[arg(long)]
    model: PathBuf,
    /// Labelled voxel CSV (docs/reference/voxel-csv.md).
    #[arg(long)]
    data: PathBuf,
    /// Decision threshold on p(TR), in (0, 1): p(TR) ≥ threshold is TR.
    #[arg(long, default_value_t = 0.5)]
    threshold: f32,
    /// Voxel size of the CSV, metres.
    #[arg(long, default_value_t = 0.1)]
    resolution: f64,
    /// Where the network predicts: `cpu`, or `wgpu` / `cuda` in a build with that feature.
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
}

/// `eval`'s JSON line.
#[derive(Serialize)]
struct EvalReport {
    /// Matthews correlation coefficient.
    mcc: f64,
    /// F1 of the class named by `f1_class`.
    f1: f64,
    /// The class F1 is computed for: TR (label 1, the positive class).
    f1_class: &'static str,
    /// Labelled voxels scored.
    n: u64,
    /// Mean binary cross-entropy of p(TR) over them, nats per voxel.
    log_loss: f64,
    /// The decision threshold used.
    threshold: f32,
    /// Confusion matrix (positive = TR).
    confusion: trav_net::ConfusionMatrix,
    /// The device that predicted (`cpu (flex)`, `wgpu (ADAPTER)`).
    device: String,
}

/// Runs `eval`.
pub fn cmd_eval(a: &EvalArgs) -> Result<()> {
    if !(a.threshold.is_finite() && a.threshold > 0.0 && a.threshold < 1.0) {
        bail!(
            "--threshold {}: must lie strictly between 0 and 1 (p(TR) ≥ threshold is TR)",
            a.threshold
        );
    }
    super::check_input_dir(&a.model, "--model", "model directory")?;
    let (device, device_name) = open_device(a.device)?;
    let model = Ensemble::load(&a.model, &device)?;
    let names = model.members.first().map(|m| m.feature_names.clone());
    let set = feature_set_of(&names.unwrap_or_default(), &a.model)?;
    let voxels = read_labelled_csv(&a.data, &set, a.resolution)?;
    // Scored as the pipeline predicts a map: tiles with the network's context, no seams.
    let (context, stride) = model_context(&model);
    let samples: Vec<Sample> =
        tile_with_context(&voxels, &set, PREDICT_TILE_VOXELS, context, stride, true)
            .into_iter()
            .map(|t| t.sample)
            .collect();
    let (s, log_loss) = score_with_log_loss(&model, &samples, a.threshold)?;
    println!(
        "{}",
        serde_json::to_string(&EvalReport {
            mcc: s.mcc,
            f1: s.f1,
            f1_class: "TR",
            n: s.n,
            log_loss,
            threshold: a.threshold,
            confusion: s.confusion,
            device: device_name,
        })?
    );
    Ok(())
}
