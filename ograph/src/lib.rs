#![doc = include_str!("../README.md")]

mod batch;
mod config;
mod error;
mod graph;
#[cfg(feature = "persistence")]
mod persist;
mod samples;
mod spill;

pub use batch::{BatchVoxel, MapBatch, SnapshotBuffer, SnapshotInfo};
pub use config::{OGraphConfig, VoxelFilter};
pub use error::{OGraphError, Result};
pub use graph::{EvictionReport, GraphMemory, GraphVoxel, Node, NodeId, OGraph, UpdateReport};
#[cfg(feature = "persistence")]
pub use persist::FORMAT_VERSION;
pub use samples::{TrainingSample, TrainingSet};
pub use spill::{MemoryBudget, TILE};

/// The collision-map label type (re-exported from `colmap`).
pub use colmap::Label;
/// The math crate of this API (re-exported from `voxmap`).
pub use voxmap::na;
/// The voxel types of the submaps (re-exported from `voxmap`).
pub use voxmap::{FeatureSet, Voxel, VoxelKey};
