//! Configuration of the costmap: every constant of the paper's §III-F and the planner extras.

use nalgebra::Vector3;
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

/// How the map_server image encodes cells (`mode` in the YAML).
///
/// Which mode for what:
///
/// | mode | image | map_server's `OccupancyGrid` | use it for |
/// | --- | --- | --- | --- |
/// | [`Trinary`](PgmMode::Trinary) | `costmap.pgm` | lethal 100, traversable 0, unknown −1 | planners that only know free / occupied / unknown (the cost is lost) |
/// | [`Scale`](PgmMode::Scale) | `costmap_scale.png` (grey + alpha) | lethal 100, traversable 1–99 growing with the cost, unknown −1 | the cost gradient for Nav2's costmap_2d static layer, in an image people can look at |
/// | [`Raw`](PgmMode::Raw) | `costmap.pgm` | the same values as scale, stored as the pixel itself | the cost gradient with the simplest decoding (the image looks black) |
///
/// In scale and raw mode the static layer needs `trinary_costmap: false` (else it reads every
/// traversable cell as free) and `track_unknown_space: true` (else unknown cells become free);
/// it then turns a value `v` into the Nav2 cost `⌊v · 254 / 100⌋`, 100 into 254 (lethal).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PgmMode {
    /// map_server's default mode: lethal and inscribed cells black (0), unknown grey (205 with
    /// the default thresholds), traversable cells white to light grey (255 for the cheapest cell
    /// down to a grey whose occupancy is half of `free_thresh`: 243 with the defaults; darker =
    /// costlier), so that map_server reads them free with a margin.
    #[default]
    Trinary,
    /// map_server `scale` mode: the occupancy value [`occupancy_value`](crate::occupancy_value)
    /// of each cell (1–99 for traversable cells, growing with the cost, 100 lethal and
    /// inscribed) encoded as the grey whose map_server decoding gives that value, unknown cells
    /// fully transparent. map_server reads unknown only from the alpha channel in this mode and
    /// a PGM has none, so the image is an RGBA PNG, `costmap_scale.png`, as Nav2's map_saver
    /// writes it.
    ///
    /// map_server's decoding, with `occ = (255 − grey) / 255` (`negate: 0`): `occ >
    /// occupied_thresh` → 100, `occ < free_thresh` → 0, otherwise, for an opaque pixel, the
    /// ratio `r = (occ − free_thresh) / (occupied_thresh − free_thresh)` becomes
    /// `rint(100 · r)` in ROS 2 (nav2_map_server), which reads back exactly the value written,
    /// and `trunc(99 · r)` in ROS 1 (map_server), which reads the value or one less. A
    /// transparent pixel is unknown (−1); the greys of unknown cells lie between the
    /// thresholds, as ROS 1 checks the thresholds before the alpha.
    Scale,
    /// map_server `raw` mode: the pixel is the occupancy value itself
    /// ([`occupancy_value`](crate::occupancy_value): `round(nav2 · 100 / 254)` clamped to 1–99
    /// for traversable cells, 100 for lethal and inscribed), 255 for unknown (map_server reads
    /// values above 100 as −1). The thresholds are not used.
    Raw,
}

impl PgmMode {
    /// The name map_server expects in the YAML's `mode` key.
    pub fn as_str(&self) -> &'static str {
        match self {
            PgmMode::Trinary => "trinary",
            PgmMode::Scale => "scale",
            PgmMode::Raw => "raw",
        }
    }
}

/// Options of the image and map_server exports.
///
/// The thresholds are written to the YAML and decide the greys of the trinary and scale
/// images; they must leave [`MAP_SERVER_MARGIN`](crate::MAP_SERVER_MARGIN) (two grey levels)
/// between both thresholds and every trinary grey and the lethal and unknown greys of the
/// scale image, and in scale mode `occupied_thresh − free_thresh` must give each value 1–99
/// its own grey (≳ 0.44), read within 0.45 of the value. [`ExportConfig::validate`] checks
/// this. The defaults (0.1 /
/// 0.9) suit all three modes; map_server's classic 0.196 / 0.65 put the unknown grey 205
/// (occupancy 0.196) on the free threshold, so with them the unknown grey becomes the one
/// halfway between the thresholds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExportConfig {
    /// map_server image encoding and the YAML's `mode` (see [`PgmMode`] for which to use).
    pub pgm_mode: PgmMode,
    /// map_server `occupied_thresh` written to the YAML (default 0.9): a pixel whose occupancy
    /// `(255 − grey) / 255` exceeds it is occupied. Lethal cells are black (occupancy 1); in
    /// scale mode the costliest traversable value 99 sits just below it.
    pub occupied_thresh: f64,
    /// map_server `free_thresh` written to the YAML (default 0.1): a pixel whose occupancy is
    /// below it is free. Trinary traversable cells have at most half of it, the unknown grey 205
    /// (occupancy 0.196) lies well above it; in scale mode the cheapest value 1 sits just above.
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
            occupied_thresh: 0.9,
            free_thresh: 0.1,
            png_pixels_per_cell: 4,
            robot_marker_radius: 0.25,
        }
    }
}

/// Default [`CostmapConfig::virtual_max_distance_m`], metres: how far from an observed cell
/// [`CostmapConfig::default`] estimates virtual cells ([`CostmapConfig::paper`] has no limit).
/// On navigation it changes nothing measurable (21 goals of the default run's model on the
/// dense scene: 14 reached, 58 collisions, with the bound and without), while the exported
/// map no longer shows unseen ground far from any measurement as free.
pub const DEFAULT_VIRTUAL_MAX_DISTANCE_M: f64 = 1.0;

/// Default [`CostmapConfig::virtual_extra_cost`]: 0, the paper's. An extra cost of 2 on the
/// same 21 goals reached 8 instead of 14 (the planner then prefers unknown cells and loses
/// its way in them), so it stays available but off.
pub const DEFAULT_VIRTUAL_EXTRA_COST: f32 = 0.0;

/// Default [`CostmapConfig::column_lowest`]: a cell's p̄ is the mean of the 3 lowest p(TR) of
/// its column's N voxels. With the default run's model, 63 goals of `trav-pipeline bench nav`
/// on 9 held-out scenes: 59 reached and 0.41 collisions a goal (19 on fallen logs), against 57
/// and 0.87 (34 on logs) with the paper's mean of all N (k = 2: 58 and 0.54; k = 5: 58 and
/// 0.60).
pub const DEFAULT_COLUMN_LOWEST: usize = 3;

/// (De)serialises `Option<f64>` so that a config file can say "no limit": `null` (JSON) or
/// `inf` (TOML, which has no null) read as `None`, and `None` is written as `inf` (which
/// serde_json writes as `null`).
mod unlimited_as_inf {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(value: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(value.unwrap_or(f64::INFINITY))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.filter(|v| *v != f64::INFINITY))
    }
}

/// Every parameter of the costmap (paper §III-F "Costmap Generation"; the extras beyond the
/// paper are marked as such).
///
/// Two starting points: [`CostmapConfig::paper`] is the paper's costmap exactly (virtual cells
/// flood-fill every gap, no extra cost on them), [`CostmapConfig::default`] is the same except
/// that virtual cells reach at most [`DEFAULT_VIRTUAL_MAX_DISTANCE_M`] from an observed cell,
/// so that the costmap does not present unseen ground far from any measurement as free
/// ([`CostmapConfig::virtual_extra_cost`] can also make virtual cells dearer; off by default),
/// and that a cell's p̄ is the mean of its column's [`DEFAULT_COLUMN_LOWEST`] least traversable
/// voxels ([`CostmapConfig::column_lowest`]), so that a low object the network rates NTR
/// decides its cell.
///
/// # Frames
/// The window is given relative to the robot position (metres, world axes, gravity aligned);
/// it is snapped to the voxel grid: its minimum corner is the minimum corner of the voxel
/// containing `robot + window_min`, and it spans `round((max − min) / resolution)` voxels per
/// axis. `z_max` is relative to the robot's z and is compared with voxel centres.
///
/// # Examples
/// ```
/// use costmap::CostmapConfig;
/// let paper = CostmapConfig::paper();
/// assert_eq!((paper.n_column, paper.kernel_size, paper.min_neighbours), (10, 5, 5));
/// assert_eq!(paper.virtual_max_distance_m, None);
/// assert_eq!(paper.virtual_extra_cost, 0.0);
/// assert_eq!(paper.column_lowest, 0);
/// let config = CostmapConfig::default();
/// assert_eq!(config.virtual_max_distance_m, Some(costmap::DEFAULT_VIRTUAL_MAX_DISTANCE_M));
/// assert_eq!(config.window_min, costmap::na::Vector3::new(-5.0, -5.0, -1.0));
/// assert!(config.inflation.is_none());
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CostmapConfig {
    /// Minimum corner of the window as an offset from the robot position, metres (world axes;
    /// written `[x, y, z]` in a config file).
    pub window_min: Vector3<f64>,
    /// Maximum corner of the window as an offset from the robot position, metres (world axes;
    /// written `[x, y, z]` in a config file).
    pub window_max: Vector3<f64>,
    /// Cell side = voxel size, metres.
    pub resolution: f64,
    /// Highest support voxel centre relative to the robot, metres (`z_max`).
    pub z_max: f64,
    /// Number of voxels from the ground up averaged into a cell's p̄ (`N`).
    pub n_column: usize,
    /// Which voxels of a column count as "the N voxels from the ground up".
    pub column_mean: ColumnMean,
    /// Where `k` > 0, a cell's p̄ is the mean of the `k` lowest p(TR) among those N voxels
    /// instead of all N (an extra beyond the paper; default [`DEFAULT_COLUMN_LOWEST`]; 0, the
    /// paper's and [`CostmapConfig::paper`]'s: the mean of all N).
    ///
    /// A fallen log or a low stump fills only a few voxels of its column, with ground and grass
    /// around them: the mean of all N can stay above λ over an object the network rates NTR,
    /// while a single voxel the network misjudges in a column of grass moves the mean of the
    /// `k` lowest only by `1/k` of its error. A column with `k` or fewer voxels averages them
    /// all.
    pub column_lowest: usize,
    /// Side of the virtual-cell mean kernel (`K`, odd).
    pub kernel_size: usize,
    /// Neighbours a virtual cell needs inside the kernel (`N_adj`).
    pub min_neighbours: usize,
    /// How far from the nearest observed cell a virtual cell may be, metres (an extra beyond
    /// the paper).
    ///
    /// `None`: the paper's behaviour, pass 2 flood-fills every unknown cell it can reach, so a
    /// window with a few observed cells becomes all virtual (traversable unless the
    /// neighbours are lethal). `Some(d)`: only cells within `⌊d / resolution⌋` cells of an
    /// observed cell along both x and y (Chebyshev distance between cells, the square shape of
    /// the K × K kernel: 1 m at 0.1 m reaches 10 cells along x and y, 1.41 m along a diagonal)
    /// can become virtual, in both passes; cells beyond stay
    /// [`Unknown`](crate::CellState::Unknown).
    /// `Some(0.0)` turns virtual cells off. Default [`DEFAULT_VIRTUAL_MAX_DISTANCE_M`].
    ///
    /// In a config file `null` (JSON) or `inf` (TOML) means `None`.
    #[serde(with = "unlimited_as_inf")]
    pub virtual_max_distance_m: Option<f64>,
    /// Traversability threshold `λ`: cells with p̄ ≤ λ are lethal.
    pub lethal_threshold: f32,
    /// `a` in the cost `c = a · exp(−b · p̄²) + o`.
    pub cost_scale: f32,
    /// `b` in the cost `c = a · exp(−b · p̄²) + o`.
    pub cost_decay: f32,
    /// `o` in the cost `c = a · exp(−b · p̄²) + o`.
    pub cost_offset: f32,
    /// Extra cost added to every traversable virtual cell, so that the planner prefers observed
    /// ground (the paper: virtual cells "induce an additional cost for the planner"; its cost
    /// function adds none, so [`CostmapConfig::paper`] has 0). It also widens the Nav2 scale:
    /// finite costs map from `[o, a + o + virtual_extra_cost]` onto 1–252. Default
    /// [`DEFAULT_VIRTUAL_EXTRA_COST`].
    pub virtual_extra_cost: f32,
    /// Optional Nav2 inflation around lethal cells (off by default).
    pub inflation: Option<InflationConfig>,
    /// Optional slope lethal rule (off by default).
    pub max_slope: Option<SlopeConfig>,
    /// Export options.
    pub export: ExportConfig,
}

impl Default for CostmapConfig {
    /// The paper's values, with virtual cells bounded to [`DEFAULT_VIRTUAL_MAX_DISTANCE_M`] of
    /// an observed cell (and [`DEFAULT_VIRTUAL_EXTRA_COST`] on them: 0, the paper's) and p̄ the
    /// mean of the [`DEFAULT_COLUMN_LOWEST`] lowest p(TR) of a column's N voxels.
    fn default() -> Self {
        Self {
            virtual_max_distance_m: Some(DEFAULT_VIRTUAL_MAX_DISTANCE_M),
            virtual_extra_cost: DEFAULT_VIRTUAL_EXTRA_COST,
            column_lowest: DEFAULT_COLUMN_LOWEST,
            ..Self::paper()
        }
    }
}

pub(crate) fn invalid(
    field: &'static str,
    value: impl std::fmt::Debug,
    reason: impl Into<String>,
) -> CostmapError {
    CostmapError::InvalidConfig {
        field,
        value: format!("{value:?}"),
        reason: reason.into(),
    }
}

fn check_kernel(field: &'static str, k: usize) -> Result<()> {
    if k.is_multiple_of(2) {
        return Err(invalid(field, k, "must be odd and ≥ 1"));
    }
    Ok(())
}

impl CostmapConfig {
    /// The paper's costmap (§III-F): N = 10, `z_max` = 0.5 m, a 5 × 5 kernel with N_adj = 5,
    /// the unlimited flood fill of pass 2, λ = 0.3, `c = 10 · exp(−6 · p̄²) + 1`, no extra cost
    /// on virtual cells, no inflation or slope rule; a 10 × 10 × 2 m window at 0.1 m (the paper
    /// gives no window) and the default exports.
    pub fn paper() -> Self {
        Self {
            window_min: Vector3::new(-5.0, -5.0, -1.0),
            window_max: Vector3::new(5.0, 5.0, 1.0),
            resolution: 0.1,
            z_max: 0.5,
            n_column: 10,
            column_mean: ColumnMean::FirstN,
            column_lowest: 0,
            kernel_size: 5,
            min_neighbours: 5,
            virtual_max_distance_m: None,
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
        let r = self.resolution;
        if !(r.is_finite() && r > 0.0) {
            return Err(invalid("resolution", r, "must be finite and > 0"));
        }
        for axis in 0..3 {
            let (lo, hi) = (self.window_min[axis], self.window_max[axis]);
            if !(lo.is_finite() && hi.is_finite() && hi > lo) {
                return Err(invalid(
                    "window_min/window_max",
                    [lo, hi],
                    format!("axis {axis}: need finite min < max"),
                ));
            }
        }
        let [cols, rows, levels] = self.window_cells();
        if cols == 0 || rows == 0 || levels == 0 {
            return Err(invalid(
                "window_min/window_max",
                [self.window_min.as_slice(), self.window_max.as_slice()],
                format!("window must span at least one voxel ({r} m) per axis"),
            ));
        }
        if cols.saturating_mul(rows) > MAX_CELLS || levels > MAX_CELLS {
            return Err(invalid(
                "resolution",
                r,
                format!("window of {cols} x {rows} x {levels} cells exceeds {MAX_CELLS} cells"),
            ));
        }
        if !self.z_max.is_finite() {
            return Err(invalid("z_max", self.z_max, "must be finite"));
        }
        if self.n_column == 0 {
            return Err(invalid("n_column", self.n_column, "must be ≥ 1"));
        }

        check_kernel("kernel_size", self.kernel_size)?;
        let kernel_cells = self.kernel_size * self.kernel_size;
        if self.min_neighbours == 0 || self.min_neighbours >= kernel_cells {
            return Err(invalid(
                "min_neighbours",
                self.min_neighbours,
                format!(
                    "must be in 1..{kernel_cells} (the kernel has {} neighbours)",
                    kernel_cells - 1
                ),
            ));
        }
        if let Some(d) = self.virtual_max_distance_m
            && !(d.is_finite() && d >= 0.0)
        {
            return Err(invalid(
                "virtual_max_distance_m",
                d,
                "must be finite and ≥ 0 (None, or inf in TOML, for the unlimited flood fill)",
            ));
        }
        if !(0.0..=1.0).contains(&self.lethal_threshold) {
            return Err(invalid(
                "lethal_threshold",
                self.lethal_threshold,
                "must be in [0, 1]",
            ));
        }
        for (field, v) in [
            ("cost_scale", self.cost_scale),
            ("cost_decay", self.cost_decay),
            ("virtual_extra_cost", self.virtual_extra_cost),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(field, v, "must be finite and ≥ 0"));
            }
        }
        if !(self.cost_offset.is_finite() && self.cost_offset > 0.0) {
            return Err(invalid(
                "cost_offset",
                self.cost_offset,
                "must be finite and > 0 (the planner's heuristic needs a positive minimum cost)",
            ));
        }
        if let Some(inf) = &self.inflation {
            if !(inf.inscribed_radius.is_finite() && inf.inscribed_radius >= 0.0) {
                return Err(invalid(
                    "inflation.inscribed_radius",
                    inf.inscribed_radius,
                    "must be finite and ≥ 0",
                ));
            }
            if !(inf.inflation_radius.is_finite() && inf.inflation_radius >= inf.inscribed_radius) {
                return Err(invalid(
                    "inflation.inflation_radius",
                    inf.inflation_radius,
                    format!(
                        "must be finite and ≥ inscribed_radius ({})",
                        inf.inscribed_radius
                    ),
                ));
            }
            if !(inf.cost_scaling_factor.is_finite() && inf.cost_scaling_factor >= 0.0) {
                return Err(invalid(
                    "inflation.cost_scaling_factor",
                    inf.cost_scaling_factor,
                    "must be finite and ≥ 0",
                ));
            }
        }
        if let Some(slope) = &self.max_slope {
            if !(slope.max_slope_deg.is_finite() && slope.max_slope_deg > 0.0) {
                return Err(invalid(
                    "max_slope.max_slope_deg",
                    slope.max_slope_deg,
                    "must be finite and > 0",
                ));
            }
            check_kernel("max_slope.kernel_size", slope.kernel_size)?;
            if slope.kernel_size < 3 {
                return Err(invalid(
                    "max_slope.kernel_size",
                    slope.kernel_size,
                    "must be ≥ 3",
                ));
            }
        }
        self.export.validate()
    }
}

impl ExportConfig {
    /// Checks the export options: the thresholds must satisfy `0 ≤ free_thresh <
    /// occupied_thresh ≤ 1` and classify every grey the chosen [`PgmMode`] writes with at least
    /// [`MAP_SERVER_MARGIN`](crate::MAP_SERVER_MARGIN) to spare.
    ///
    /// # Errors
    /// [`CostmapError::InvalidConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        let (free, occupied) = (self.free_thresh, self.occupied_thresh);
        if !(0.0..=1.0).contains(&free) {
            return Err(invalid("export.free_thresh", free, "must be in [0, 1]"));
        }
        if !((0.0..=1.0).contains(&occupied) && occupied > free) {
            return Err(invalid(
                "export.occupied_thresh",
                occupied,
                format!("must be in [0, 1] and > free_thresh ({free})"),
            ));
        }
        crate::export::check_thresholds(self)?;
        if self.png_pixels_per_cell == 0 {
            return Err(invalid(
                "export.png_pixels_per_cell",
                self.png_pixels_per_cell,
                "must be ≥ 1",
            ));
        }
        if !(self.robot_marker_radius.is_finite() && self.robot_marker_radius >= 0.0) {
            return Err(invalid(
                "export.robot_marker_radius",
                self.robot_marker_radius,
                "must be finite and ≥ 0",
            ));
        }
        Ok(())
    }
}
