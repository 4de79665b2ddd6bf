#![doc = include_str!("../README.md")]

mod config;
mod error;
mod log;
mod map;
mod obb;
mod region;

pub use config::{ColMapConfig, RobotBox};
pub use error::{ColMapError, Result};
pub use log::{PushOutcome, RobotState, StateLog};
pub use map::{CollisionCell, CollisionMap, Label, logistic, logit};
pub use obb::{CONTACT_TOLERANCE_M, OrientedBox};
pub use region::{KeyRange, TimeWindow};

/// The voxel key type of the maps (re-exported from `voxmap`).
pub use voxmap::VoxelKey;
/// The math crate of this API (re-exported from `voxmap`).
pub use voxmap::na;
