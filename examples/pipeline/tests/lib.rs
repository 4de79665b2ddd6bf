//! Integration tests of trav-pipeline, in one test binary (`cargo test -p trav-pipeline --test
//! lib`; a module's tests alone with a filter, e.g. `--test lib cli::`). One binary links the
//! library and burn once instead of once per file, which is most of these tests' build time.
#![allow(clippy::unwrap_used, missing_docs)]

mod common;

mod bags;
mod cli;
mod crash;
mod fuzz;
mod newcomer;
#[cfg(feature = "ros2-node")]
mod node;
mod recording;
mod session;
