//! The compute devices the crate runs on, chosen by name.

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;

use crate::error::{Result, TravNetError};

/// A compute device by name: what a command line's `--device` picks.
///
/// Models, the trainer and the online learner take any burn [`Device`]; this names the ones the
/// crate builds and tests. [`ComputeDevice::Cpu`] is [`default_cpu_device`](crate::default_cpu_device)
/// (`flex` with the fast CPU convolution); [`ComputeDevice::Wgpu`] is burn's wgpu backend on the
/// default adapter (Vulkan, Metal, DX12; Mesa's lavapipe in CI), feature `wgpu`;
/// [`ComputeDevice::Cuda`] is burn's CUDA backend on GPU 0, feature `cuda`.
///
/// # Examples
/// ```
/// use trav_net::ComputeDevice;
/// let cpu: ComputeDevice = "cpu".parse().unwrap();
/// assert_eq!(cpu, ComputeDevice::Cpu);
/// assert!(cpu.is_built());
/// assert_eq!(ComputeDevice::Wgpu.to_string(), "wgpu");
/// assert_eq!(ComputeDevice::Wgpu.feature(), Some("wgpu"));
/// assert!("tpu".parse::<ComputeDevice>().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum ComputeDevice {
    /// The CPU (`flex`, else `ndarray`).
    #[default]
    Cpu,
    /// burn's wgpu backend on the default adapter (feature `wgpu`).
    Wgpu,
    /// burn's CUDA backend on GPU 0 (feature `cuda`).
    Cuda,
}

impl ComputeDevice {
    /// Every device by name, built or not.
    pub const ALL: [Self; 3] = [Self::Cpu, Self::Wgpu, Self::Cuda];

    /// The name: `cpu`, `wgpu` or `cuda`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cpu => "cpu",
            Self::Wgpu => "wgpu",
            Self::Cuda => "cuda",
        }
    }

    /// The cargo feature of `trav-net` that builds this device (`None` for the CPU, always
    /// built).
    pub fn feature(self) -> Option<&'static str> {
        match self {
            Self::Cpu => None,
            Self::Wgpu => Some("wgpu"),
            Self::Cuda => Some("cuda"),
        }
    }

    /// Whether this build has the device's backend.
    pub fn is_built(self) -> bool {
        match self {
            Self::Cpu => true,
            Self::Wgpu => cfg!(feature = "wgpu"),
            Self::Cuda => cfg!(feature = "cuda"),
        }
    }

    /// The burn device.
    ///
    /// For wgpu, the adapters are listed first, so a machine without a GPU driver gets this
    /// error instead of a panic at the first tensor (burn's wgpu device is lazy).
    ///
    /// # Errors
    /// [`TravNetError::DeviceUnavailable`] when this build lacks the backend (naming the
    /// feature to build with) or wgpu finds no adapter.
    pub fn device(self) -> Result<Device> {
        match self {
            Self::Cpu => Ok(crate::default_cpu_device()),
            Self::Wgpu => wgpu_device(),
            Self::Cuda => cuda_device(),
        }
    }
}

impl fmt::Display for ComputeDevice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ComputeDevice {
    type Err = TravNetError;

    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|d| d.name() == s)
            .ok_or_else(|| TravNetError::invalid_config("device", s, "must be cpu, wgpu or cuda"))
    }
}

#[cfg(feature = "wgpu")]
fn wgpu_device() -> Result<Device> {
    use burn::tensor::{DeviceKind, DeviceType};
    if Device::enumerate(DeviceType::Wgpu).into_vec().is_empty() {
        return Err(TravNetError::DeviceUnavailable {
            device: "wgpu",
            reason: "wgpu found no adapter (no Vulkan, Metal, DX12 or GL driver; on Debian \
                     `apt-get install mesa-vulkan-drivers` gives the lavapipe CPU driver)"
                .into(),
        });
    }
    Ok(Device::wgpu(DeviceKind::DefaultDevice))
}

#[cfg(not(feature = "wgpu"))]
fn wgpu_device() -> Result<Device> {
    Err(not_built(ComputeDevice::Wgpu))
}

#[cfg(feature = "cuda")]
fn cuda_device() -> Result<Device> {
    Ok(Device::cuda(0))
}

#[cfg(not(feature = "cuda"))]
fn cuda_device() -> Result<Device> {
    Err(not_built(ComputeDevice::Cuda))
}

#[cfg(not(all(feature = "wgpu", feature = "cuda")))]
fn not_built(device: ComputeDevice) -> TravNetError {
    TravNetError::DeviceUnavailable {
        device: device.name(),
        reason: format!(
            "this build has no {device} backend (build trav-net with `--features {}`)",
            device.feature().unwrap_or_default()
        ),
    }
}

impl ComputeDevice {
    /// A short description of `device` (this kind's burn device) for reports: the name and what
    /// runs it, `cpu (flex)` or, for a GPU backend, the adapter as the driver names it
    /// (`wgpu (llvmpipe (LLVM 15.0.6, 256 bits))`).
    ///
    /// # Examples
    /// ```
    /// use trav_net::ComputeDevice;
    /// let d = ComputeDevice::Cpu.device().unwrap();
    /// assert_eq!(ComputeDevice::Cpu.describe(&d), "cpu (flex)");
    /// ```
    pub fn describe(self, device: &Device) -> String {
        match self {
            Self::Cpu if cfg!(feature = "flex") => "cpu (flex)".into(),
            Self::Cpu => "cpu (ndarray)".into(),
            Self::Wgpu | Self::Cuda => match adapter_name(device) {
                Some(name) => format!("{self} ({name})"),
                None => self.name().into(),
            },
        }
    }
}

#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn adapter_name(device: &Device) -> Option<String> {
    device.identity().map(|id| id.name)
}

#[cfg(not(any(feature = "wgpu", feature = "cuda")))]
fn adapter_name(_device: &Device) -> Option<String> {
    None
}
