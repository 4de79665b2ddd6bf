//! Integration tests of `voxmap` against independent references.
#![allow(clippy::unwrap_used, missing_docs)]

#[path = "fixtures/sweep.rs"]
mod sweep;

mod integrate;
mod io;
mod walk;
