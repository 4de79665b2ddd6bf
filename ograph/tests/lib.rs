//! Integration tests of `ograph`.
#![allow(clippy::unwrap_used)]

mod common;
mod growth;
mod nodes;
#[cfg(feature = "persistence")]
mod persist;
mod samples;
mod stitching;
mod update;
