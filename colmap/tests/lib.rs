//! Integration tests of `colmap`.
#![allow(clippy::unwrap_used)]

mod common;
mod intersection;
mod log_odds;
mod sampling;
mod validation;
