//! One module per command of the command line (docs/reference/cli.md).

pub mod bag;
pub mod base_model;
pub mod bench_conv;
pub mod bench_nav;
pub mod config;
pub mod costmap;
pub mod learn;
pub mod map;
#[cfg(feature = "ros2-node")]
pub mod node;
pub mod out_bag;
pub mod predict;
pub mod run;
pub mod simulate;
pub mod strategies;

use std::path::Path;

use anyhow::{Result, bail};

/// Checks that the input `path` of `flag` is an existing directory (a `what`), with an error
/// that says which of the two it is not.
pub fn check_input_dir(path: &Path, flag: &str, what: &str) -> Result<()> {
    if path.is_dir() {
        Ok(())
    } else if path.exists() {
        bail!("{flag} {}: is a file, not a {what}", path.display())
    } else {
        bail!("{flag} {}: {what} does not exist", path.display())
    }
}

/// Checks that the output directory `path` of `flag` is a directory or can become one.
pub fn check_output_dir(path: &Path, flag: &str) -> Result<()> {
    if path.exists() && !path.is_dir() {
        bail!(
            "{flag} {}: is a file; expected an output directory",
            path.display()
        );
    }
    Ok(())
}
