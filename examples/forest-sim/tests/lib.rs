//! Integration tests of forest-sim.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::field_reassign_with_default
)]

mod common;
mod config_errors;
mod determinism;
mod driving;
mod extinction;
mod labels;
mod origin;
mod raycast;
mod variation;
