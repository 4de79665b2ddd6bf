//! The error type of the crate.

use std::path::PathBuf;

/// Everything that can go wrong in `trav-net`: bad inputs, bad checkpoints, I/O.
#[derive(Debug, thiserror::Error)]
pub enum TravNetError {
    /// A feature matrix does not have the width the model or the sample declares.
    #[error("feature width mismatch: expected {expected} features per voxel, got {actual}")]
    FeatureWidth {
        /// Width the model (or sample) expects.
        expected: usize,
        /// Width that was supplied.
        actual: usize,
    },
    /// A buffer's length does not match the number of voxels.
    #[error("length mismatch in {what}: expected {expected}, got {actual}")]
    Length {
        /// Which buffer.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        actual: usize,
    },
    /// An empty batch, map or sample set was given where data is required.
    #[error("empty input: {what}")]
    Empty {
        /// What was empty.
        what: &'static str,
    },
    /// A feature value is NaN or infinite.
    #[error("non-finite feature value at voxel {voxel}, feature {feature}")]
    NonFinite {
        /// Row (voxel) index.
        voxel: usize,
        /// Column (feature) index.
        feature: usize,
    },
    /// The same voxel coordinate appears twice in one sample or batch item.
    #[error("duplicate voxel coordinate {coord:?}")]
    DuplicateCoord {
        /// The coordinate `[batch, x, y, z]`.
        coord: [i32; 4],
    },
    /// A checkpoint's feature set differs from the data's feature set.
    #[error("feature set mismatch: checkpoint has {checkpoint:?}, data has {data:?}")]
    FeatureSetMismatch {
        /// Feature names stored in the checkpoint.
        checkpoint: Vec<String>,
        /// Feature names of the data.
        data: Vec<String>,
    },
    /// A checkpoint directory is missing files, is corrupt or has an unknown version.
    #[error("invalid checkpoint {path}: {reason}")]
    Checkpoint {
        /// The checkpoint directory or file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A file system operation failed.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The path involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A configuration field (or a function argument of the same kind, such as the fold count
    /// of [`kfold_indices`](crate::kfold_indices)) is out of its valid range.
    #[error("invalid trav-net config `{field}` = {value}: {reason}")]
    InvalidConfig {
        /// The field as named in its config struct, a dotted path for nested fields (`lr` of a
        /// [`TrainConfig`](crate::TrainConfig), `train.lr` of an
        /// [`OnlineConfig`](crate::OnlineConfig)), or the argument's name.
        field: &'static str,
        /// The offending value as written by `{:?}` (a string, so that every field type fits).
        value: String,
        /// What is wrong with it (the valid range).
        reason: String,
    },
    /// A kernel map given to the fast convolution has a row outside its input or output rows.
    #[error("kernel map offset {offset} has a row out of range (n_in {n_in}, n_out {n_out})")]
    InvalidKernelMap {
        /// The kernel offset whose pairs hold the bad row.
        offset: usize,
        /// Input rows of the map.
        n_in: usize,
        /// Output rows of the map.
        n_out: usize,
    },
    /// The weight average (EMA or SWA) and the network it follows have different structures.
    #[error("weight average and network differ: {unmatched} tensors without a counterpart")]
    WeightAverage {
        /// Tensors of either without a counterpart of the same size in the other.
        unmatched: usize,
    },
    /// The background learner thread has stopped or panicked.
    #[error("online learner stopped: {reason}")]
    LearnerStopped {
        /// Why.
        reason: String,
    },
    /// A compute device this build lacks, or one the machine does not have.
    #[error("device `{device}` unavailable: {reason}")]
    DeviceUnavailable {
        /// The device's name ([`ComputeDevice::name`](crate::ComputeDevice::name)).
        device: &'static str,
        /// Why, and what to do about it.
        reason: String,
    },
    /// A tensor read-back from the device failed.
    #[error("tensor read-back failed: {reason}")]
    Tensor {
        /// The backend's message.
        reason: String,
    },
}

impl TravNetError {
    /// An [`InvalidConfig`](Self::InvalidConfig) error: `value` is written with `{:?}`.
    pub(crate) fn invalid_config(
        field: &'static str,
        value: impl std::fmt::Debug,
        reason: impl Into<String>,
    ) -> Self {
        Self::InvalidConfig {
            field,
            value: format!("{value:?}"),
            reason: reason.into(),
        }
    }
}

/// `Ok(())` when `ok`, else [`TravNetError::InvalidConfig`] of `field` and `value`.
pub(crate) fn check(
    ok: bool,
    field: &'static str,
    value: impl std::fmt::Debug,
    reason: impl Into<String>,
) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(TravNetError::invalid_config(field, value, reason))
    }
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, TravNetError>;
