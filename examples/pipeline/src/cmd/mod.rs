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
use trav_net::ComputeDevice;
use trav_net::burn::tensor::Device;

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
