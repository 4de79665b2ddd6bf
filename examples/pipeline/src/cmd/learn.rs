//! `train`, `eval` and `bench conv`: the network offline.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use trav_net::{
    BenchCase, Ensemble, TrainConfig, TravNetConfig, default_cpu_device, train_offline,
};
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

#[derive(Serialize)]
struct TrainSummary {
    files: usize,
    cubes: usize,
    voxels: usize,
    labelled: usize,
    epochs: usize,
    final_loss: f64,
    seconds: f64,
}

/// Runs `train`.
pub fn cmd_train(a: &TrainArgs) -> Result<()> {
    let set =
        FeatureSet::parse(&a.features).with_context(|| format!("--features {}", a.features))?;
    let files = read_labelled_csvs(&a.data, &set, a.resolution)?;
    let mut samples = Vec::new();
    for (path, voxels) in &files {
        let s = tile(voxels, &set, CUBE_VOXELS, MIN_TRAIN_CUBE_VOXELS, true);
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
            a.data[0].display()
        );
    }
    let net = TravNetConfig::offline(set.len())
        .with_base_width(a.base_width)
        .with_levels(a.levels);
    net.validate().context("--base-width / --levels")?;
    let train = TrainConfig {
        epochs: a.epochs,
        ..TrainConfig::default()
    };
    let device = default_cpu_device();
    let (model, fit) = train_offline(&samples, feature_names(&set), &net, &train, &device)?;
    model.save(&a.out)?;
    let summary = TrainSummary {
        files: files.len(),
        cubes: samples.len(),
        voxels: samples.iter().map(|s| s.len()).sum(),
        labelled: samples.iter().map(|s| s.labelled()).sum(),
        epochs: fit.epoch_losses.len(),
        final_loss: fit.epoch_losses.last().copied().unwrap_or(f64::NAN),
        seconds: fit.seconds,
    };
    eprintln!(
        "{}: trained; {}",
        a.out.display(),
        serde_json::to_string(&summary)?
    );
    Ok(())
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

/// `bench conv`.
#[derive(Args, Debug)]
pub struct BenchConvArgs {
    /// Coordinates: `plane` (a 2.5D surface) or `dense` (a cube).
    #[arg(long, value_parser = parse_case)]
    case: BenchCase,
    /// Active sites.
    #[arg(long, default_value_t = 20000)]
    n: usize,
    /// Input channels.
    #[arg(long, default_value_t = 16)]
    cin: usize,
    /// Output channels.
    #[arg(long, default_value_t = 32)]
    cout: usize,
    /// Threads of the fast path (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

fn parse_case(s: &str) -> std::result::Result<BenchCase, String> {
    s.parse::<BenchCase>().map_err(|e| e.to_string())
}

/// Runs `bench conv`.
pub fn cmd_bench_conv(a: &BenchConvArgs) -> Result<()> {
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let report = trav_net::bench_conv(a.case, a.n, a.cin, a.cout, threads)?;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
