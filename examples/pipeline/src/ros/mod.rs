//! ROS 2 bags in pure Rust, no ROS install: read (`run --bag`, `map --bag`, `bag info`) and
//! write (`simulate --format mcap`, `run --out-bag`) rosbag2 bags with MCAP storage and CDR
//! messages (docs/reference/bags.md).
//!
//! - [`cdr`]: the CDR wire format (both endiannesses, alignment after the 4-byte header).
//! - [`msgs`]: the message types used (`tf2_msgs/TFMessage`, `nav_msgs/Odometry`,
//!   `std_msgs/Bool`, `nav_msgs/OccupancyGrid`, `nav_msgs/Path`) and their schema texts.
//! - [`pointcloud2`]: `sensor_msgs/PointCloud2` decoded from its fields.
//! - [`TfBuffer`]: the tf tree with interpolation and chain lookup.
//! - [`BagSource`]: a bag as the pipeline's [`Source`](crate::source::Source): per-point
//!   deskewed world-frame rays, base_link poses and collision flags, streamed.
//! - [`BagWriter`] and [`write_simulation_bag`]: bags out.
//! - [`deskew()`]: a decoded cloud to world-frame rays, each point at its own time.
//! - [`NodeCore`] and [`NodeConfig`]: the live node's logic (DDS messages in, session
//!   inputs and result messages out); `dds::Node` (feature `ros2-node`) runs it over DDS
//!   (docs/reference/node.md).
//! - [`results`]: the costmap as an `OccupancyGrid`, the TE cloud as a `PointCloud2`.
//!
//! # Frames
//! The pipeline's world frame is [`BagConfig::fixed_frame`] (`odom`); each point is moved
//! from its cloud's frame into it with the tf chain at the point's own time.
//!
//! # Errors
//! [`RosError`]; a bag's errors name the file, and the topic and message index where there
//! is one.

pub mod bag;
pub mod cdr;
#[cfg(feature = "ros2-node")]
pub mod dds;
pub mod deskew;
pub mod msgs;
pub mod node;
pub mod pointcloud2;
pub mod results;
pub mod tf;
pub mod writer;

use std::path::PathBuf;

pub use bag::{Bag, BagConfig, BagMessage, BagSource, TopicInfo};
pub use deskew::{DeskewedCloud, deskew};
pub use node::{NodeConfig, NodeCore, NodeStats, QosConfig};
pub use tf::TfBuffer;
pub use writer::{BagWriter, write_simulation_bag};

/// An error reading or writing ROS 2 data.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// Malformed CDR.
    #[error("CDR: {0}")]
    Cdr(String),
    /// A malformed or inconsistent `PointCloud2`.
    #[error("PointCloud2: {0}")]
    PointCloud(String),
    /// A value a message cannot carry, or that is not valid.
    #[error("{0}")]
    Invalid(String),
    /// A tf tree error.
    #[error("tf: {0}")]
    Tf(String),
    /// A lookup outside the stamps of a dynamic transform.
    #[error("tf: {parent} → {child} at {time:.6} s lies outside its stamps {first:.6}–{last:.6} s")]
    TimeOutOfRange {
        /// Parent frame.
        parent: String,
        /// Child frame.
        child: String,
        /// Time asked, seconds.
        time: f64,
        /// First stamp, seconds.
        first: f64,
        /// Last stamp, seconds.
        last: f64,
    },
    /// An error in one message of a bag.
    #[error("{}: topic {topic} message {index}: {source}", file.display())]
    Message {
        /// The `.mcap` file.
        file: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message on its topic, from 0.
        index: usize,
        /// What is wrong.
        source: Box<RosError>,
    },
    /// A bag-level error (the file or directory, missing topics or frames).
    #[error("{}: {message}", path.display())]
    Bag {
        /// The bag.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An MCAP container error.
    #[error("{}: MCAP: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The error.
        source: mcap::McapError,
    },
    /// An I/O error.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

/// A [`RosError`] result.
pub type Result<T> = std::result::Result<T, RosError>;
