//! The crate's error type.

/// Everything that can go wrong while configuring or simulating (forest-sim writes no files:
/// recordings are the pipeline's codec, `trav_pipeline::recording`).
#[derive(Debug, thiserror::Error)]
pub enum ForestSimError {
    /// A configuration value is outside its valid range.
    #[error("invalid configuration: `{field}` = {value} ({reason})")]
    InvalidConfig {
        /// Dotted name of the offending field.
        field: &'static str,
        /// The value as given.
        value: f64,
        /// What the valid range is.
        reason: &'static str,
    },
    /// The requested object densities cannot be placed in the scene.
    #[error(
        "cannot place {requested} {kind} objects in the scene: only {placed} fit (density too high)"
    )]
    Placement {
        /// Object kind that did not fit.
        kind: &'static str,
        /// How many were requested.
        requested: usize,
        /// How many could be placed without overlap.
        placed: usize,
    },
    /// A path for the autonomous mode has no waypoint or a non-finite one.
    #[error("invalid path: {reason}")]
    InvalidPath {
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The start pose of the robot is blocked or outside the scene.
    #[error("robot start ({x:.2}, {y:.2}) is blocked or outside the scene")]
    BlockedStart {
        /// Start x, metres.
        x: f64,
        /// Start y, metres.
        y: f64,
    },
}

/// Result with [`ForestSimError`].
pub type Result<T> = std::result::Result<T, ForestSimError>;

/// Check `value` is finite and `> 0`.
pub(crate) fn check_positive(field: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ForestSimError::InvalidConfig {
            field,
            value,
            reason: "must be finite and > 0",
        })
    }
}

/// Check `value` is finite and `>= 0`.
pub(crate) fn check_non_negative(field: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ForestSimError::InvalidConfig {
            field,
            value,
            reason: "must be finite and >= 0",
        })
    }
}

/// Check `value` is in `[0, 1]`.
pub(crate) fn check_unit(field: &'static str, value: f64) -> Result<()> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(ForestSimError::InvalidConfig {
            field,
            value,
            reason: "must be in [0, 1]",
        })
    }
}

/// Check `lo <= hi` for a range given as `[lo, hi]`, both finite and `lo >= min`.
pub(crate) fn check_range(field: &'static str, range: [f64; 2], min: f64) -> Result<()> {
    if !(range[0].is_finite() && range[1].is_finite()) || range[0] < min {
        return Err(ForestSimError::InvalidConfig {
            field,
            value: range[0],
            reason: "range bounds must be finite and not below the minimum",
        });
    }
    if range[1] < range[0] {
        return Err(ForestSimError::InvalidConfig {
            field,
            value: range[1],
            reason: "range upper bound must be >= lower bound",
        });
    }
    Ok(())
}
