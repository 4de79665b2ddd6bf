#![doc = include_str!("../README.md")]

mod checkpoint;
mod data;
mod device;
mod error;
mod fast;
#[cfg(feature = "flex")]
mod fast_autodiff;
mod layers;
mod metrics;
mod model;
mod online;
mod replay;
mod sparse;
mod train;
mod unet;

pub use burn;
pub use checkpoint::{CHECKPOINT_VERSION, ENSEMBLE_CHECKPOINT_VERSION, recover_interrupted_save};
pub use data::{AugmentConfig, Batch, CovarianceColumns, Sample, StandardScaler, augment};
pub use device::ComputeDevice;
pub use error::{Result, TravNetError};
pub use fast::{Parallelism, fast_conv_backward, fast_conv_forward};
#[cfg(feature = "flex")]
pub use fast_autodiff::{fast_submanifold_conv, try_fast_submanifold_conv};
pub use layers::{
    DeviceKernelMap, InverseConv3d, RowIndexing, StridedConv3d, SubmConv3d, concat_skip,
    inverse_conv, sparse_batch_norm, strided_conv, submanifold_conv,
};
pub use metrics::{ConfusionMatrix, Scores, kfold_indices};
pub use model::{Ensemble, EnsemblePrediction, ModelMetadata, TravModel};
pub use online::{
    CycleMode, CycleReport, EstimatorHandle, InitSource, ModelSelection, OnlineConfig,
    OnlineLearner, OnlineSample, SelectionCheck, Strategy,
};
pub use sparse::{
    Coord, CoordSet, KernelMap, OffsetPairs, STRIDED_KERNEL_VOLUME, SUBM_CENTER,
    SUBM_KERNEL_VOLUME, dense_coords, plane_coords, strided_offsets, subm_offsets,
};
pub use train::{
    EpochProgress, FitReport, FoldReport, TrainConfig, TrainableWeights, Trainer, cross_validate,
    masked_bce_loss, train_offline,
};
pub use unet::{ConvBnRelu, DownBlock, SparseLevels, TravNetConfig, TravUNet, UpBlock};

/// The default CPU device of the crate's default backend (`flex`, else `ndarray`).
pub fn default_cpu_device() -> burn::tensor::Device {
    #[cfg(feature = "flex")]
    {
        burn::tensor::Device::flex()
    }
    // burn 0.22 deprecates NdArray in favour of Flex; it stays selectable by feature.
    #[cfg(all(not(feature = "flex"), feature = "ndarray"))]
    #[allow(deprecated)]
    {
        burn::tensor::Device::ndarray()
    }
    #[cfg(all(not(feature = "flex"), not(feature = "ndarray")))]
    {
        burn::tensor::Device::default()
    }
}
