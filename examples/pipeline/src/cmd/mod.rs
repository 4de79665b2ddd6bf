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
    /// learner starts its K members from one base model), or the built-in one.
    pub base: Option<TravModel>,
    /// Where the base model came from: `--base-model`'s directory or
    /// [`trav_pipeline::base::NAME`]; `None` for a random start.
    pub base_source: Option<String>,
    /// Why the default start is random although no strategy asked for it (the built-in base
    /// model does not fit the configuration), for a note on stderr.
    pub fallback: Option<String>,
}

/// Whether a learner of `config` can start from the built-in base model
/// ([`trav_pipeline::base::fits`]); `Err` says why not (bad `features` included).
pub fn builtin_fits(config: &RunConfig) -> std::result::Result<(), String> {
    let set = FeatureSet::parse(&config.features).map_err(|e| e.to_string())?;
    let net = config.online_net().with_in_features(set.len());
    trav_pipeline::base::fits(&feature_names(&set), &net, config.map.resolution)
}

/// Settles the learner's start in `config`: the strategy and the network's input width
/// (`features`), and loads the base model for those features.
///
/// The strategy is `strategy`, else bm1-ca1. A bm1 strategy starts from `base_model`, else
/// from the built-in base model ([`trav_pipeline::base`]); when neither `strategy` nor
/// `base_model` is given and the built-in model does not fit the configuration (other
/// features, network shape or voxel size), the start is bm0-ca1 and `fallback` says why.
///
/// # Errors
/// Bad `features`; an explicit bm1 strategy the built-in model does not fit; a base model
/// that cannot be loaded for the features (the error names `--base-model` and the
/// configuration's features).
pub fn learner_start(
    config: &mut RunConfig,
    strategy: Option<Strategy>,
    base_model: Option<&Path>,
    device: &Device,
) -> Result<LearnerStart> {
    let set = FeatureSet::parse(&config.features)
        .with_context(|| format!("features `{}`", config.features))?;
    let names = feature_names(&set);
    config.online.net = config.online_net().with_in_features(set.len());
    let random = Strategy {
        init: InitSource::Random,
        mode: CycleMode::Continue,
    };
    let fits = builtin_fits(config);
    let mut fallback = None;
    let strategy = match (strategy, base_model) {
        (Some(s), _) => s,
        (None, Some(_)) => Strategy::default(),
        (None, None) => match &fits {
            Ok(()) => Strategy::default(),
            Err(why) => {
                fallback = Some(format!(
                    "the built-in base model does not fit this configuration ({why}): \
                     starting from a random model (bm0-ca1); --base-model DIR gives another"
                ));
                random
            }
        },
    };
    config.online.strategy = strategy;
    let (base, base_source) = match (base_model, strategy.init) {
        (_, InitSource::Random) => (None, None),
        (Some(dir), InitSource::Base) => {
            let model = Ensemble::load_for_features(dir, device, &names)
                .with_context(|| {
                    format!(
                        "--base-model {} (the features named by `features` in --config, now \
                         `{}`, must be the model's feature set)",
                        dir.display(),
                        config.features
                    )
                })?
                .members
                .into_iter()
                .next();
            (model, Some(dir.display().to_string()))
        }
        (None, InitSource::Base) => {
            if let Err(why) = fits {
                bail!(
                    "--strategy {strategy}: the built-in base model does not fit this \
                     configuration ({why}); give one with --base-model DIR"
                );
            }
            (
                Some(trav_pipeline::base::builtin(device)?),
                Some(trav_pipeline::base::NAME.to_string()),
            )
        }
    };
    Ok(LearnerStart {
        set,
        names,
        base,
        base_source,
        fallback,
    })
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
