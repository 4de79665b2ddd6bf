//! Configuration of the costmap: every constant of the paper's §III-F and the planner extras.

use serde::{Deserialize, Serialize};

use crate::error::{CostmapError, Result};

/// Largest number of cells a window may have (a guard against a mistyped resolution that
/// would otherwise allocate gigabytes).
pub const MAX_CELLS: usize = 1 << 26;

/// Which voxels of a column enter the cell's mean traversability p̄.
///
/// The paper: "the mean of the TE of all the N voxels above and including the ground voxel".
/// A TE map holds only voxels with measurements, so a column is sparse: the voxels above the
/// support voxel need not be adjacent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ColumnMean {
    /// The first N voxels with measurements at or above the support voxel (the support voxel
    /// included), counted upwards within the column and the window, however far apart they
    /// are. A column with fewer than N such voxels averages the ones it has.
    #[default]
    FirstN,
    /// The voxels with measurements among the N voxel slots `support.z ..= support.z + N − 1`
    /// (a fixed height span of N · resolution above the ground); empty slots do not count.
    HeightSpan,
}

/// Nav2-style inflation around lethal cells (an extra beyond the paper).
///
/// Nav2's `InflationLayer` semantics: a cell at distance `d` (metres, between cell centres)
/// from the nearest lethal cell gets Nav2 cost 253 (inscribed) when `d ≤ inscribed_radius`,
/// and `252 · exp(−cost_scaling_factor · (d − inscribed_radius))` when
/// `inscribed_radius < d ≤ inflation_radius`; the cell keeps the larger of that and its own
/// cost. Unknown cells are not inflated. Inscribed cells are impassable (`+inf`) in the
/// float grid, as Nav2's planners treat 253.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InflationConfig {
    /// Radius (m) up to which costs are inflated around lethal cells (Nav2 default 0.55).
    pub inflation_radius: f64,
    /// Exponential decay rate (1/m) of the inflated cost (Nav2 default 10.0).
    pub cost_scaling_factor: f64,
    /// Robot's inscribed radius (m): cells this close to a lethal cell are inscribed (253).
    pub inscribed_radius: f64,
}

impl Default for InflationConfig {
    fn default() -> Self {
        Self {
            inflation_radius: 0.55,
            cost_scaling_factor: 10.0,
            inscribed_radius: 0.3,
        }
    }
}

/// Slope of the support surface as a lethal rule (an extra beyond the paper).
///
/// At each known cell a plane `h = a + b·x + c·y` is fitted by least squares to the heights
/// of the known (observed or virtual) cells of the `kernel_size × kernel_size` neighbourhood;
/// the slope is `atan(√(b² + c²))`. A cell steeper than `max_slope_deg` is lethal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlopeConfig {
    /// Steepest traversable slope, degrees.
    pub max_slope_deg: f64,
    /// Side of the square neighbourhood of the plane fit, cells (odd, ≥ 3).
    pub kernel_size: usize,
}

impl Default for SlopeConfig {
    fn default() -> Self {
        Self {
            max_slope_deg: 30.0,
            kernel_size: 5,
        }
    }
}

/// How the PGM encodes cells for ROS map_server (`mode` in the YAML).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PgmMode {
    /// map_server's default mode: lethal and inscribed cells black (0), unknown 205, traversable
    /// cells light grey to white (206–254, darker = costlier) so that map_server reads them free.
    #[default]
    Trinary,
    /// map_server `raw` mode: the pixel is the occupancy value itself, `round(nav2 · 100 / 254)`
    /// clamped to 1–99 for traversable cells, 100 for lethal and inscribed, 255 unknown; Nav2's
    /// static layer (with `trinary_costmap: false`) turns it back into a cost `value · 254 / 100`.
    Raw,
}

impl PgmMode {
    /// The name map_server expects in the YAML's `mode` key.
    pub fn as_str(&self) -> &'static str {
        match self {
            PgmMode::Trinary => "trinary",
            PgmMode::Raw => "raw",
        }
    }
}

/// Options of the image and map_server exports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExportConfig {
    /// PGM encoding and the YAML's `mode`.
    pub pgm_mode: PgmMode,
    /// map_server `occupied_thresh` written to the YAML.
    pub occupied_thresh: f64,
    /// map_server `free_thresh` written to the YAML.
    pub free_thresh: f64,
    /// Pixels per cell side in the coloured PNG.
    pub png_pixels_per_cell: u32,
    /// Radius (m) of the robot marker drawn in the PNG.
    pub robot_marker_radius: f64,
}

impl Default for ExportConfig {
    fn default() -> Self {
        Self {
            pgm_mode: PgmMode::Trinary,
            occupied_thresh: 0.65,
            free_thresh: 0.196,
            png_pixels_per_cell: 4,
            robot_marker_radius: 0.25,
        }
    }
}

/// Every parameter of the costmap (DESIGN.md §4 costmap; paper §III-F).
///
/// # Frames
/// The window is given relative to the robot position (metres, world axes, gravity aligned);
/// it is snapped to the voxel grid: its minimum corner is the minimum corner of the voxel
/// containing `robot + window_min`, and it spans `round((max − min) / resolution)` voxels per
/// axis. `z_max` is relative to the robot's z and is compared with voxel centres.
///
/// # Examples
/// ```
/// let config = costmap::CostmapConfig::default();
/// assert_eq!(config.n_column, 10);
/// assert_eq!(config.window_min, [-5.0, -5.0, -1.0]);
/// assert!(config.inflation.is_none());
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CostmapConfig {
    /// Minimum corner of the window relative to the robot, metres `[x, y, z]`.
    pub window_min: [f64; 3],
    /// Maximum corner of the window relative to the robot, metres `[x, y, z]`.
    pub window_max: [f64; 3],
    /// Cell side = voxel size, metres.
    pub resolution: f64,
    /// Highest support voxel centre relative to the robot, metres (`z_max`).
    pub z_max: f64,
    /// Number of voxels from the ground up averaged into a cell's p̄ (`N`).
    pub n_column: usize,
    /// Which voxels of a column count as "the N voxels from the ground up".
    pub column_mean: ColumnMean,
    /// Side of the virtual-cell mean kernel (`K`, odd).
    pub kernel_size: usize,
    /// Neighbours a virtual cell needs inside the kernel (`N_adj`).
    pub min_neighbours: usize,
    /// Traversability threshold `λ`: cells with p̄ ≤ λ are lethal.
    pub lethal_threshold: f32,
    /// `a` in the cost `c = a · exp(−b · p̄²) + o`.
    pub cost_scale: f32,
    /// `b` in the cost `c = a · exp(−b · p̄²) + o`.
    pub cost_decay: f32,
    /// `o` in the cost `c = a · exp(−b · p̄²) + o`.
    pub cost_offset: f32,
    /// Extra cost added to traversable virtual cells (0 = the paper's behaviour).
    pub virtual_extra_cost: f32,
    /// Optional Nav2 inflation around lethal cells (off by default).
    pub inflation: Option<InflationConfig>,
    /// Optional slope lethal rule (off by default).
    pub max_slope: Option<SlopeConfig>,
    /// Export options.
    pub export: ExportConfig,
}

impl Default for CostmapConfig {
    fn default() -> Self {
        Self {
            window_min: [-5.0, -5.0, -1.0],
            window_max: [5.0, 5.0, 1.0],
            resolution: 0.1,
            z_max: 0.5,
            n_column: 10,
            column_mean: ColumnMean::FirstN,
            kernel_size: 5,
            min_neighbours: 5,
            lethal_threshold: 0.3,
            cost_scale: 10.0,
            cost_decay: 6.0,
            cost_offset: 1.0,
            virtual_extra_cost: 0.0,
            inflation: None,
            max_slope: None,
            export: ExportConfig::default(),
        }
    }
}

fn invalid(field: &'static str, reason: impl Into<String>) -> CostmapError {
    CostmapError::InvalidConfig {
        field,
        reason: reason.into(),
    }
}

fn check_kernel(field: &'static str, k: usize) -> Result<()> {
    if k.is_multiple_of(2) {
        return Err(invalid(field, format!("must be odd and ≥ 1, got {k}")));
    }
    Ok(())
}

impl CostmapConfig {
    /// Number of cells (columns along x, rows along y) and voxel levels along z of the window.
    pub fn window_cells(&self) -> [usize; 3] {
        let mut n = [0usize; 3];
        for (axis, n) in n.iter_mut().enumerate() {
            let span = (self.window_max[axis] - self.window_min[axis]) / self.resolution;
            *n = if span.is_finite() && span > 0.0 {
                span.round() as usize
            } else {
                0
            };
        }
        n
    }

    /// The lowest cost a traversable cell can have (`o`, reached as p̄ → ∞).
    pub fn min_cost(&self) -> f32 {
        self.cost_offset
    }

    /// The highest finite cost a cell can have: `a + o + virtual_extra_cost`.
    pub fn max_cost(&self) -> f32 {
        self.cost_scale + self.cost_offset + self.virtual_extra_cost
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`CostmapError::InvalidConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(invalid("resolution", "must be finite and > 0"));
        }
        for axis in 0..3 {
            let (lo, hi) = (self.window_min[axis], self.window_max[axis]);
            if !(lo.is_finite() && hi.is_finite() && hi > lo) {
                return Err(invalid(
                    "window_min/window_max",
                    format!("axis {axis}: need finite min < max, got [{lo}, {hi}]"),
                ));
            }
        }
        let [cols, rows, levels] = self.window_cells();
        if cols == 0 || rows == 0 || levels == 0 {
            return Err(invalid(
                "window_min/window_max",
                "window must span at least one voxel per axis",
            ));
        }
        if cols.saturating_mul(rows) > MAX_CELLS || levels > MAX_CELLS {
            return Err(invalid(
                "resolution",
                format!("window of {cols} x {rows} x {levels} cells exceeds {MAX_CELLS} cells"),
            ));
        }
        if !self.z_max.is_finite() {
            return Err(invalid("z_max", "must be finite"));
        }
        if self.n_column == 0 {
            return Err(invalid("n_column", "must be ≥ 1"));
        }
        check_kernel("kernel_size", self.kernel_size)?;
        if self.min_neighbours == 0 || self.min_neighbours >= self.kernel_size * self.kernel_size {
            return Err(invalid(
                "min_neighbours",
                format!(
                    "must be in 1..{} (kernel has {} neighbours)",
                    self.kernel_size * self.kernel_size,
                    self.kernel_size * self.kernel_size - 1
                ),
            ));
        }
        if !(0.0..=1.0).contains(&self.lethal_threshold) {
            return Err(invalid("lethal_threshold", "must be in [0, 1]"));
        }
        for (field, v) in [
            ("cost_scale", self.cost_scale),
            ("cost_decay", self.cost_decay),
            ("virtual_extra_cost", self.virtual_extra_cost),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(field, "must be finite and ≥ 0"));
            }
        }
        if !(self.cost_offset.is_finite() && self.cost_offset > 0.0) {
            return Err(invalid(
                "cost_offset",
                "must be finite and > 0 (the planner's heuristic needs a positive minimum cost)",
            ));
        }
        if let Some(inf) = &self.inflation {
            if !(inf.inscribed_radius.is_finite() && inf.inscribed_radius >= 0.0) {
                return Err(invalid(
                    "inflation.inscribed_radius",
                    "must be finite and ≥ 0",
                ));
            }
            if !(inf.inflation_radius.is_finite() && inf.inflation_radius >= inf.inscribed_radius) {
                return Err(invalid(
                    "inflation.inflation_radius",
                    "must be finite and ≥ inscribed_radius",
                ));
            }
            if !(inf.cost_scaling_factor.is_finite() && inf.cost_scaling_factor >= 0.0) {
                return Err(invalid(
                    "inflation.cost_scaling_factor",
                    "must be finite and ≥ 0",
                ));
            }
        }
        if let Some(slope) = &self.max_slope {
            if !(slope.max_slope_deg.is_finite() && slope.max_slope_deg > 0.0) {
                return Err(invalid("max_slope.max_slope_deg", "must be finite and > 0"));
            }
            check_kernel("max_slope.kernel_size", slope.kernel_size)?;
            if slope.kernel_size < 3 {
                return Err(invalid("max_slope.kernel_size", "must be ≥ 3"));
            }
        }
        let e = &self.export;
        if !(0.0..=1.0).contains(&e.free_thresh)
            || !(0.0..=1.0).contains(&e.occupied_thresh)
            || e.free_thresh >= e.occupied_thresh
        {
            return Err(invalid(
                "export.free_thresh/occupied_thresh",
                "need 0 ≤ free_thresh < occupied_thresh ≤ 1",
            ));
        }
        if e.png_pixels_per_cell == 0 {
            return Err(invalid("export.png_pixels_per_cell", "must be ≥ 1"));
        }
        if !(e.robot_marker_radius.is_finite() && e.robot_marker_radius >= 0.0) {
            return Err(invalid(
                "export.robot_marker_radius",
                "must be finite and ≥ 0",
            ));
        }
        Ok(())
    }
}
