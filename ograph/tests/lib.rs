//! Integration tests of `ograph`.
#![allow(clippy::unwrap_used)]

#[cfg(feature = "persistence")]
mod budget;
mod common;
mod growth;
mod nodes;
#[cfg(feature = "persistence")]
mod persist;
mod samples;
mod stitching;
mod update;
