//! Integration tests of `ograph`.
#![allow(clippy::unwrap_used)]

mod common;
mod nodes;
mod persist;
mod samples;
mod stitching;
mod update;
