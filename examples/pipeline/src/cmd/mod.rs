//! One module per command of DESIGN.md §7.

pub mod base_model;
pub mod bench_conv;
pub mod costmap;
pub mod learn;
pub mod map;
pub mod predict;
pub mod run;
pub mod simulate;
pub mod strategies;
