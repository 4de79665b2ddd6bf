//! One module per command of the command line (docs/reference/cli.md).

pub mod bag;
pub mod base_model;
pub mod bench_conv;
pub mod bench_nav;
pub mod bench_unet;
pub mod config;
pub mod costmap;
pub mod learn;
pub mod map;
#[cfg(feature = "ros2-node")]
pub mod node;
pub mod out_bag;
pub mod predict;
pub mod run;
pub mod simulate;
pub mod strategies;

use std::path::Path;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use trav_net::burn::tensor::Device;
use trav_net::{ComputeDevice, CycleMode, Ensemble, InitSource, Strategy, TravModel};
use trav_pipeline::data::feature_names;
use voxmap::FeatureSet;

use crate::config::RunConfig;

/// Checks that the input `path` of `flag` is an existing directory (a `what`), with an error
/// that says which of the two it is not.
pub fn check_input_dir(path: &Path, flag: &str, what: &str) -> Result<()> {
    if path.is_dir() {
        Ok(())
    } else if path.exists() {
        bail!("{flag} {}: is a file, not a {what}", path.display())
    } else {
        bail!("{flag} {}: {what} does not exist", path.display())
    }
}

/// Checks that the output directory `path` of `flag` is a directory or can become one.
pub fn check_output_dir(path: &Path, flag: &str) -> Result<()> {
    if path.exists() && !path.is_dir() {
        bail!(
            "{flag} {}: is a file; expected an output directory",
            path.display()
        );
    }
    Ok(())
}

/// `--device`: where the network trains and predicts (`run`, `train`, `eval`, `bench conv`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
pub enum DeviceArg {
    /// The CPU: burn's `flex` backend with trav-net's fast convolution.
    #[default]
    Cpu,
    /// burn's wgpu backend on the default adapter (Vulkan, Metal, DX12); build with
    /// `--features wgpu`.
    Wgpu,
    /// burn's CUDA backend on GPU 0; build with `--features cuda` (needs the CUDA toolkit).
    Cuda,
}

impl DeviceArg {
    fn compute(self) -> ComputeDevice {
        match self {
            Self::Cpu => ComputeDevice::Cpu,
            Self::Wgpu => ComputeDevice::Wgpu,
            Self::Cuda => ComputeDevice::Cuda,
        }
    }

    /// Whether this `trav-pipeline` is built with the device's backend (its cargo feature).
    fn is_built(self) -> bool {
        match self {
            Self::Cpu => true,
            Self::Wgpu => cfg!(feature = "wgpu"),
            Self::Cuda => cfg!(feature = "cuda"),
        }
    }
}

/// The burn device of `--device` and its description for reports (`cpu (flex)`,
/// `wgpu (ADAPTER)`).
///
/// # Errors
/// A device this build lacks (naming the flag and the cargo feature to build with) or one the
/// machine lacks (wgpu without an adapter).
pub fn open_device(arg: DeviceArg) -> Result<(Device, String)> {
    let kind = arg.compute();
    if !arg.is_built() {
        bail!(
            "--device {kind}: this trav-pipeline is built without the {kind} backend; build it \
             with the `{kind}` feature (`cargo build --release -p trav-pipeline --features {kind}`)"
        );
    }
    let device = kind.device().with_context(|| format!("--device {kind}"))?;
    let description = kind.describe(&device);
    Ok((device, description))
}

/// What `run` and `node` start their online learner from.
pub struct LearnerStart {
    /// The configuration's `features`.
    pub set: FeatureSet,
    /// Their names, in column order.
    pub names: Vec<String>,
    /// The base model (strategies bm1-*): the first member of `--base-model`'s ensemble (the
    /// learner starts its K members from one base model).
    pub base: Option<TravModel>,
}

/// Settles the learner's start in `config`: the strategy (`strategy`, else bm1-ca1 with a base
/// model and bm0-ca1 without) and the network's input width (`features`), and loads the base
/// model from `base_model` for those features.
///
/// # Errors
/// A bm1 strategy without a base model, bad `features`, or a base model that cannot be
/// loaded for them (the error names `--base-model` and the configuration's features).
pub fn learner_start(
    config: &mut RunConfig,
    strategy: Option<Strategy>,
    base_model: Option<&Path>,
    device: &Device,
) -> Result<LearnerStart> {
    let strategy = strategy.unwrap_or(if base_model.is_some() {
        Strategy::default()
    } else {
        Strategy {
            init: InitSource::Random,
            mode: CycleMode::Continue,
        }
    });
    if strategy.init == InitSource::Base && base_model.is_none() {
        bail!("--strategy {strategy}: needs --base-model DIR");
    }
    config.online.strategy = strategy;
    let set = FeatureSet::parse(&config.features)
        .with_context(|| format!("features `{}`", config.features))?;
    let names = feature_names(&set);
    config.online.net = config.online_net().with_in_features(set.len());
    let base = match (base_model, strategy.init) {
        (Some(dir), InitSource::Base) => Ensemble::load_for_features(dir, device, &names)
            .with_context(|| {
                format!(
                    "--base-model {} (the features named by `features` in --config, now `{}`, \
                     must be the model's feature set)",
                    dir.display(),
                    config.features
                )
            })?
            .members
            .into_iter()
            .next(),
        _ => None,
    };
    Ok(LearnerStart { set, names, base })
}

/// Creates the output directory `out` (of `--out`) and returns the progress printer: a line
/// to stderr, nothing with `--quiet`.
///
/// # Errors
/// The directory cannot be created.
pub fn open_output(out: &Path, quiet: bool) -> Result<impl Fn(&str) + Clone + Send + 'static> {
    std::fs::create_dir_all(out)
        .with_context(|| format!("{}: cannot create the output directory", out.display()))?;
    Ok(move |m: &str| {
        if !quiet {
            eprintln!("{m}");
        }
    })
}
