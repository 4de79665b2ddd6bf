//! `trav_pipeline`: the online-adaptive traversability pipeline as a library a robot stack
//! embeds.
//!
//! [`OnlineSession`] is the whole online loop of the ForestTrav AOL method in one value: feed it
//! lidar sweeps, robot poses and the operator's collision flags as a driver produces them; it
//! runs the robot-centric local map, the collision-map state log, the snapshots, the graph
//! cycles and the background learner (mapping never waits for training), and answers at any
//! time with the traversability of the local map and the costmap around a pose. The
//! [`Estimator`] (local map → features → p(TR) → TE voxels) is the one estimator step the
//! `trav-pipeline` binary, its navigation experiment and the tutorials use.
//!
//! The modules below are the building blocks the binary composes: [`source`] (event streams
//! from the simulator or a recording), [`recording`] (the recording format), [`ros`] (ROS 2
//! bags in and out: MCAP, CDR, PointCloud2, tf), [`frontend`] (the
//! mapping and self-labelling front end), [`data`] (tiling voxels into network samples),
//! [`base`] (the built-in base model a session starts from).

pub mod base;
pub mod data;
pub mod durable;
pub mod estimator;
pub mod frontend;
pub mod memory;
pub mod ply;
pub mod recording;
pub mod resume;
pub mod ros;
pub mod session;
pub mod source;

pub use estimator::Estimator;
pub use session::{
    LidarReturn, LidarSweep, OnlineSession, SessionConfig, SessionStats, SessionSummary,
    TrainingCycle, TrainingEvent,
};
