//! Input: voxels or points with a traversability probability, and the TE cloud CSV reader.

use std::path::Path;

use nalgebra::Point3;
use voxmap::VoxelKey;

use crate::error::{CostmapError, Result};

/// One voxel of a traversability-estimate (TE) map: its key, p(TR) and whether it holds
/// measurements.
///
/// Voxels with `observed == false` carry no measurement (for example a prior); they are
/// validated but take no part in the support surface or the means.
///
/// # Frames
/// `key` is a world-frame voxel key at the costmap's resolution (`floor(p / resolution)`).
///
/// # Examples
/// ```
/// use costmap::{TeVoxel, voxmap::{VoxelKey, na::Point3}};
/// let a = TeVoxel::new(VoxelKey::new(3, -2, 0), 0.8);
/// let b = TeVoxel::from_point(&Point3::new(0.35, -0.15, 0.05), 0.8, 0.1);
/// assert_eq!(a, b);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeVoxel {
    /// The voxel's key.
    pub key: VoxelKey,
    /// Probability of being traversable, p(TR) ∈ [0, 1].
    pub prob: f32,
    /// Whether the voxel holds measurements.
    pub observed: bool,
}

impl TeVoxel {
    /// An observed voxel from its key.
    pub fn new(key: VoxelKey, prob: f32) -> Self {
        Self {
            key,
            prob,
            observed: true,
        }
    }

    /// An observed voxel containing the world point `p` at `resolution` metres.
    ///
    /// The coordinates are not checked (non-finite ones map to key 0, as in
    /// [`VoxelKey::from_point`]); [`voxels_from_points`] checks them.
    ///
    /// # Frames
    /// `p` in the world frame, metres.
    pub fn from_point(p: &Point3<f64>, prob: f32, resolution: f64) -> Self {
        Self::new(VoxelKey::from_point(p, resolution), prob)
    }
}

/// One point of a TE cloud: a position (usually a voxel centre) and its p(TR).
///
/// # Frames
/// World frame, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TePoint {
    /// Position, metres.
    pub position: Point3<f64>,
    /// Probability of being traversable, p(TR) ∈ [0, 1].
    pub prob: f32,
}

/// Converts points into observed voxels at `resolution` (points sharing a voxel stay separate
/// entries; the costmap averages entries of one key).
///
/// # Errors
/// [`CostmapError::NonFinitePoint`] for a NaN or infinite coordinate.
pub fn voxels_from_points(points: &[TePoint], resolution: f64) -> Result<Vec<TeVoxel>> {
    points
        .iter()
        .enumerate()
        .map(|(index, p)| {
            let q = &p.position;
            if !(q.x.is_finite() && q.y.is_finite() && q.z.is_finite()) {
                return Err(CostmapError::NonFinitePoint {
                    index,
                    x: q.x,
                    y: q.y,
                    z: q.z,
                });
            }
            Ok(TeVoxel::from_point(q, p.prob, resolution))
        })
        .collect()
}

/// Reads a TE cloud CSV: a header naming at least the columns `x`, `y`, `z` and `prob` (in any
/// order; other columns are ignored), then one point per line.
///
/// Blank lines are skipped; names are matched after trimming spaces.
///
/// # Errors
/// [`CostmapError::Io`] if the file cannot be read; [`CostmapError::Csv`] naming the line for a
/// missing header column, a missing field, a value that does not parse, a non-finite value, a
/// probability outside [0, 1], or a file without data rows.
pub fn read_te_cloud_csv(path: impl AsRef<Path>) -> Result<Vec<TePoint>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| CostmapError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_te_cloud_csv(&text, path)
}

/// Parses the text of a TE cloud CSV (see [`read_te_cloud_csv`]); `path` only names the source
/// in errors.
///
/// # Errors
/// As [`read_te_cloud_csv`], except I/O.
pub fn parse_te_cloud_csv(text: &str, path: &Path) -> Result<Vec<TePoint>> {
    let err = |line: usize, reason: String| CostmapError::Csv {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((header_line, header)) = lines.next() else {
        return Err(err(
            1,
            "empty file: expected a header with x,y,z,prob".into(),
        ));
    };
    let header = header.trim_start_matches('\u{feff}');
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut columns = [0usize; 4];
    for (slot, wanted) in columns.iter_mut().zip(["x", "y", "z", "prob"]) {
        *slot = names.iter().position(|n| *n == wanted).ok_or_else(|| {
            err(
                header_line,
                format!(
                    "header has no column `{wanted}` (found: {})",
                    names.join(",")
                ),
            )
        })?;
    }
    let needed = columns.iter().max().map_or(0, |m| m + 1);
    let mut points = Vec::new();
    for (line, row) in lines {
        let fields: Vec<&str> = row.split(',').map(str::trim).collect();
        if fields.len() < needed {
            return Err(err(
                line,
                format!("{} fields, expected at least {needed}", fields.len()),
            ));
        }
        let mut v = [0f64; 4];
        for (k, (value, &col)) in v.iter_mut().zip(columns.iter()).enumerate() {
            let name = ["x", "y", "z", "prob"][k];
            *value = fields[col].parse::<f64>().map_err(|_| {
                err(
                    line,
                    format!("`{name}` = {:?} is not a number", fields[col]),
                )
            })?;
            if !value.is_finite() {
                return Err(err(
                    line,
                    format!("`{name}` = {} is not finite", fields[col]),
                ));
            }
        }
        if !(0.0..=1.0).contains(&v[3]) {
            return Err(err(
                line,
                format!("`prob` = {} is outside [0, 1]", fields[columns[3]]),
            ));
        }
        points.push(TePoint {
            position: Point3::new(v[0], v[1], v[2]),
            prob: v[3] as f32,
        });
    }
    if points.is_empty() {
        return Err(err(header_line, "no data rows after the header".into()));
    }
    Ok(points)
}
