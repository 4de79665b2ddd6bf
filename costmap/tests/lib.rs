//! Integration tests of the costmap crate (one binary, one module per topic).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod cases {
    mod common;
    mod cost;
    mod export;
    mod input;
    mod planner;
    mod support;
    mod virtual_cells;
}
