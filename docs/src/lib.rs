//! Tutorials of the forest-trav workspace, as rustdoc: every code block is compiled and run by
//! `cargo test`.
//!
//! Read them in order: each builds on the one before, from integrating one lidar sweep to
//! adapting a traversability model online.
//!
//! 1. [`t1_voxmap`]: integrate a sweep into a probabilistic multi-layer voxel map.
//! 2. [`t2_colmap`]: turn the robot's own states and collision flags into labels.
//! 3. [`t3_ograph`]: fuse both into self-labelled map batches and the graph of submaps.
//! 4. [`t4_trav_net`]: train the sparse UNet and predict p(TR).
//! 5. [`t5_costmap`]: turn per-voxel p(TR) into a planner-ready costmap and plan on it.
//! 6. [`t6_forest_sim`]: the synthetic forest, its lidar, robot and ground truth.
//! 7. [`t7_online`]: adapt a model online, everything composed.
//!
//! The `trav-pipeline` binary runs the same loop on recordings or the simulator; see
//! `examples/pipeline/README.md`.

pub mod t1_voxmap {
    #![doc = include_str!("../tutorials/1-voxmap.md")]
}
pub mod t2_colmap {
    #![doc = include_str!("../tutorials/2-colmap.md")]
}
pub mod t3_ograph {
    #![doc = include_str!("../tutorials/3-ograph.md")]
}
pub mod t4_trav_net {
    #![doc = include_str!("../tutorials/4-trav-net.md")]
}
pub mod t5_costmap {
    #![doc = include_str!("../tutorials/5-costmap.md")]
}
pub mod t6_forest_sim {
    #![doc = include_str!("../tutorials/6-forest-sim.md")]
}
pub mod t7_online {
    #![doc = include_str!("../tutorials/7-online.md")]
}
