//! Building a costmap: support surface, virtual cells, cost, the optional extras.

use nalgebra::{Matrix3, Point3, Vector3};

use crate::config::{ColumnMean, CostmapConfig, InflationConfig, SlopeConfig};
use crate::costmap::{CellState, Costmap, NAV2_INSCRIBED, NAV2_MAX_SCALED, cell_cost, nav2_value};
use crate::error::{CostmapError, Result};
use crate::input::{TePoint, TeVoxel, voxels_from_points};

/// Tolerance (in cells) when snapping metric window bounds to the voxel grid, so that a bound
/// such as −5.0 / 0.1 = −50.000000000000007 still snaps to −50.
const SNAP_EPS: f64 = 1e-9;

/// Marks a voxel outside the window (or unobserved) in the binning pass.
const NO_CELL: u32 = u32::MAX;

/// `floor(v)` tolerant of rounding just below an integer.
fn snap_floor(v: f64) -> i64 {
    (v + SNAP_EPS).floor() as i64
}

/// Builds costmaps with one configuration, keeping its scratch buffers between calls.
///
/// The one way to build a costmap: [`CostmapBuilder::new`] validates the configuration once,
/// then [`build`](CostmapBuilder::build) (voxels) or
/// [`build_from_points`](CostmapBuilder::build_from_points) (a point cloud) makes one costmap per
/// call, reusing the buffers of the previous call (an online loop builds one per sweep without
/// allocating scratch space again). A single costmap is
/// `CostmapBuilder::new(config)?.build(&voxels, &robot)?`.
///
/// # Examples
/// ```
/// use costmap::{CostmapBuilder, CostmapConfig, TeVoxel, voxmap::{VoxelKey, na::Point3}};
/// let mut builder = CostmapBuilder::new(CostmapConfig::default())?;
/// let ground: Vec<TeVoxel> = (-50..50)
///     .flat_map(|x| (-50..50).map(move |y| TeVoxel::new(VoxelKey::new(x, y, -3), 0.9)))
///     .collect();
/// let map = builder.build(&ground, &Point3::origin())?;
/// assert_eq!((map.cols(), map.rows()), (100, 100));
/// assert!(map.costs().iter().all(|c| c.is_finite()));
/// // The next robot position reuses the buffers.
/// let next = builder.build(&ground, &Point3::new(0.5, 0.0, 0.0))?;
/// assert_eq!(next.origin_key(), (-45, -50));
/// # Ok::<(), costmap::CostmapError>(())
/// ```
#[derive(Clone, Debug)]
pub struct CostmapBuilder {
    config: CostmapConfig,
    cell_of: Vec<u32>,
    starts: Vec<u32>,
    cursor: Vec<u32>,
    entries: Vec<(i32, f32)>,
    sat_count: Vec<u32>,
    sat_prob: Vec<f64>,
    sat_height: Vec<f64>,
    pending: Vec<(usize, f32, f32)>,
    /// One column's per-level mean p(TR), for `column_lowest`.
    levels: Vec<f64>,
    /// Cells close enough to an observed cell to become virtual (empty: every cell).
    reachable: Vec<bool>,
}

/// Window placement of one build, in voxel keys.
struct Window {
    x0: i64,
    y0: i64,
    z0: i64,
    cols: usize,
    rows: usize,
    levels: usize,
    /// Highest key z whose voxel centre is at most `z_max` above the robot.
    support_max_z: i64,
}

impl CostmapBuilder {
    /// A builder for `config`, which it validates.
    ///
    /// # Errors
    /// [`CostmapError::InvalidConfig`] naming the first bad field (see
    /// [`CostmapConfig::validate`]).
    ///
    /// # Examples
    /// ```
    /// use costmap::{CostmapBuilder, CostmapConfig, CostmapError};
    /// let mut config = CostmapConfig::default();
    /// config.kernel_size = 4;
    /// let err = CostmapBuilder::new(config).unwrap_err();
    /// assert!(matches!(err, CostmapError::InvalidConfig { field: "kernel_size", .. }));
    /// ```
    pub fn new(config: CostmapConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            cell_of: Vec::new(),
            starts: Vec::new(),
            cursor: Vec::new(),
            entries: Vec::new(),
            sat_count: Vec::new(),
            sat_prob: Vec::new(),
            sat_height: Vec::new(),
            pending: Vec::new(),
            levels: Vec::new(),
            reachable: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &CostmapConfig {
        &self.config
    }

    /// Builds the costmap of a TE point cloud: every point goes into the voxel containing it at
    /// the config's resolution; points sharing a voxel are averaged.
    ///
    /// # Errors
    /// [`CostmapError::EmptyInput`] for no points, [`CostmapError::NonFinitePoint`], and the
    /// errors of [`CostmapBuilder::build`].
    pub fn build_from_points(
        &mut self,
        points: &[TePoint],
        robot: &Point3<f64>,
    ) -> Result<Costmap> {
        if points.is_empty() {
            return Err(CostmapError::EmptyInput);
        }
        let voxels = voxels_from_points(points, self.config.resolution)?;
        self.build(&voxels, robot)
    }

    /// Builds the costmap of `voxels` in the window around `robot`.
    ///
    /// 1. Support surface: per column, the lowest observed voxel in the window; if its centre is
    ///    at most `z_max` above the robot it is the support voxel, the cell is observed, its
    ///    height is the voxel centre's z and p̄ the mean p(TR) of the column's voxels chosen by
    ///    [`ColumnMean`] (entries with the same key are averaged first). A column whose lowest
    ///    voxel is above `z_max` (only overhanging branches) has no support.
    /// 2. Virtual cells: pass 1 gives every cell without support that has ≥ `N_adj` observed
    ///    cells in its K × K neighbourhood the mean p̄ and height of those cells; pass 2 repeats
    ///    the same with observed and virtual neighbours until nothing changes (each sweep reads
    ///    the previous sweep's state, so the result does not depend on the scan order). With
    ///    [`virtual_max_distance_m`](CostmapConfig::virtual_max_distance_m) set, both passes
    ///    only fill cells within that Chebyshev distance of an observed cell; the rest stay
    ///    unknown.
    /// 3. Cost [`cell_cost`] (+ `virtual_extra_cost` on traversable virtual cells), the slope
    ///    rule and inflation when configured, Nav2 values by [`nav2_value`].
    ///
    /// An empty window (no voxel inside) is a valid all-unknown costmap;
    /// [`Costmap::voxels_in_window`] tells it apart.
    ///
    /// # Errors
    /// [`CostmapError::EmptyInput`] for an empty slice, [`CostmapError::InvalidProbability`] for
    /// a non-finite p(TR) or one outside [0, 1] (any voxel, inside the window or not),
    /// [`CostmapError::NonFiniteRobot`].
    pub fn build(&mut self, voxels: &[TeVoxel], robot: &Point3<f64>) -> Result<Costmap> {
        if !(robot.x.is_finite() && robot.y.is_finite() && robot.z.is_finite()) {
            return Err(CostmapError::NonFiniteRobot {
                x: robot.x,
                y: robot.y,
                z: robot.z,
            });
        }
        if voxels.is_empty() {
            return Err(CostmapError::EmptyInput);
        }
        let window = self.window(robot);
        let cells = window.cols * window.rows;
        let mut map = Costmap {
            config: self.config.clone(),
            robot: *robot,
            origin_key: (window.x0 as i32, window.y0 as i32),
            z_levels: (window.z0 as i32, window.levels),
            voxels_in_window: 0,
            cols: window.cols,
            rows: window.rows,
            mean_prob: vec![f32::NAN; cells],
            height: vec![f32::NAN; cells],
            state: vec![CellState::Unknown; cells],
            cost: vec![f32::NAN; cells],
            nav2: Vec::new(),
            virtual_sweep: vec![0; cells],
        };
        self.bin(voxels, &window)?;
        map.voxels_in_window = self.entries.len();
        self.support_surface(&window, &mut map);
        self.virtual_cells(&mut map);
        self.costs(&mut map);
        Ok(map)
    }

    fn window(&self, robot: &Point3<f64>) -> Window {
        let c = &self.config;
        let r = c.resolution;
        let [cols, rows, levels] = c.window_cells();
        Window {
            x0: snap_floor((robot.x + c.window_min.x) / r),
            y0: snap_floor((robot.y + c.window_min.y) / r),
            z0: snap_floor((robot.z + c.window_min.z) / r),
            cols,
            rows,
            levels,
            // centre (k + 0.5)·r ≤ robot.z + z_max
            support_max_z: snap_floor((robot.z + c.z_max) / r - 0.5),
        }
    }

    /// Validates every voxel and bins the observed ones inside the window by column (a counting
    /// sort: no hashing), leaving `entries[starts[i]..starts[i + 1]]` = (key z, p) of cell i.
    fn bin(&mut self, voxels: &[TeVoxel], w: &Window) -> Result<()> {
        let cells = w.cols * w.rows;
        self.cell_of.clear();
        self.cell_of.reserve(voxels.len());
        self.starts.clear();
        self.starts.resize(cells + 1, 0);
        for (index, v) in voxels.iter().enumerate() {
            if !(v.prob.is_finite() && (0.0..=1.0).contains(&v.prob)) {
                return Err(CostmapError::InvalidProbability {
                    index,
                    prob: v.prob,
                });
            }
            let dx = i64::from(v.key.x) - w.x0;
            let dy = i64::from(v.key.y) - w.y0;
            let dz = i64::from(v.key.z) - w.z0;
            let inside = v.observed
                && (0..w.cols as i64).contains(&dx)
                && (0..w.rows as i64).contains(&dy)
                && (0..w.levels as i64).contains(&dz);
            if inside {
                let cell = dy as usize * w.cols + dx as usize;
                self.cell_of.push(cell as u32);
                self.starts[cell + 1] += 1;
            } else {
                self.cell_of.push(NO_CELL);
            }
        }
        for i in 0..cells {
            self.starts[i + 1] += self.starts[i];
        }
        self.cursor.clear();
        self.cursor.extend_from_slice(&self.starts[..cells]);
        self.entries.clear();
        self.entries.resize(self.starts[cells] as usize, (0, 0.0));
        for (v, &cell) in voxels.iter().zip(&self.cell_of) {
            if cell != NO_CELL {
                let slot = &mut self.cursor[cell as usize];
                self.entries[*slot as usize] = (v.key.z, v.prob);
                *slot += 1;
            }
        }
        Ok(())
    }

    fn support_surface(&mut self, w: &Window, map: &mut Costmap) {
        let r = self.config.resolution;
        let n = self.config.n_column;
        for cell in 0..w.cols * w.rows {
            let column =
                &mut self.entries[self.starts[cell] as usize..self.starts[cell + 1] as usize];
            if column.is_empty() {
                continue;
            }
            insertion_sort_by_z(column);
            let ground = column[0].0;
            if i64::from(ground) > w.support_max_z {
                continue;
            }
            let mut sum = 0.0f64;
            let mut voxels = 0usize;
            self.levels.clear();
            let mut i = 0;
            while i < column.len() && voxels < n {
                let z = column[i].0;
                if self.config.column_mean == ColumnMean::HeightSpan
                    && i64::from(z) - i64::from(ground) >= n as i64
                {
                    break;
                }
                let (mut group_sum, mut group_len) = (0.0f64, 0usize);
                while i < column.len() && column[i].0 == z {
                    group_sum += f64::from(column[i].1);
                    group_len += 1;
                    i += 1;
                }
                let level = group_sum / group_len as f64;
                sum += level;
                voxels += 1;
                if self.config.column_lowest > 0 {
                    self.levels.push(level);
                }
            }
            let k = self.config.column_lowest;
            if k > 0 && k < voxels {
                self.levels.sort_unstable_by(f64::total_cmp);
                sum = self.levels[..k].iter().sum();
                voxels = k;
            }
            map.state[cell] = CellState::Observed;
            map.mean_prob[cell] = (sum / voxels as f64) as f32;
            map.height[cell] = ((f64::from(ground) + 0.5) * r) as f32;
        }
    }

    /// Summed-area tables over the cells counted as neighbours.
    fn build_sat(&mut self, map: &Costmap, with_virtual: bool) {
        let (cols, rows) = (map.cols, map.rows);
        let stride = cols + 1;
        let len = stride * (rows + 1);
        self.sat_count.clear();
        self.sat_count.resize(len, 0);
        self.sat_prob.clear();
        self.sat_prob.resize(len, 0.0);
        self.sat_height.clear();
        self.sat_height.resize(len, 0.0);
        for row in 0..rows {
            let (mut c, mut p, mut h) = (0u32, 0.0f64, 0.0f64);
            for col in 0..cols {
                let i = row * cols + col;
                let counted = match map.state[i] {
                    CellState::Observed => true,
                    CellState::Virtual => with_virtual,
                    CellState::Unknown => false,
                };
                if counted {
                    c += 1;
                    p += f64::from(map.mean_prob[i]);
                    h += f64::from(map.height[i]);
                }
                let above = row * stride + col + 1;
                let here = (row + 1) * stride + col + 1;
                self.sat_count[here] = self.sat_count[above] + c;
                self.sat_prob[here] = self.sat_prob[above] + p;
                self.sat_height[here] = self.sat_height[above] + h;
            }
        }
    }

    /// One sweep of the mean kernel over the unknown cells; returns the number of cells filled.
    fn sweep(&mut self, map: &mut Costmap, with_virtual: bool, sweep: u16) -> usize {
        self.build_sat(map, with_virtual);
        let (cols, rows) = (map.cols, map.rows);
        let stride = cols + 1;
        let half = self.config.kernel_size / 2;
        let need = self.config.min_neighbours as u32;
        self.pending.clear();
        for row in 0..rows {
            let (r0, r1) = (row.saturating_sub(half), (row + half + 1).min(rows));
            for col in 0..cols {
                let i = row * cols + col;
                if map.state[i] != CellState::Unknown
                    || (!self.reachable.is_empty() && !self.reachable[i])
                {
                    continue;
                }
                let (c0, c1) = (col.saturating_sub(half), (col + half + 1).min(cols));
                let (a, b, c, d) = (
                    r0 * stride + c0,
                    r0 * stride + c1,
                    r1 * stride + c0,
                    r1 * stride + c1,
                );
                let count =
                    self.sat_count[d] + self.sat_count[a] - self.sat_count[b] - self.sat_count[c];
                if count >= need {
                    let p =
                        self.sat_prob[d] + self.sat_prob[a] - self.sat_prob[b] - self.sat_prob[c];
                    let h = self.sat_height[d] + self.sat_height[a]
                        - self.sat_height[b]
                        - self.sat_height[c];
                    let n = f64::from(count);
                    self.pending
                        .push((i, (p / n).clamp(0.0, 1.0) as f32, (h / n) as f32));
                }
            }
        }
        for &(i, p, h) in &self.pending {
            map.state[i] = CellState::Virtual;
            map.mean_prob[i] = p;
            map.height[i] = h;
            map.virtual_sweep[i] = sweep;
        }
        self.pending.len()
    }

    /// Marks the cells within `virtual_max_distance_m` (Chebyshev, whole cells) of an observed
    /// cell in `reachable`, with the observed-cell summed-area table; leaves it empty when every
    /// cell is within reach.
    fn mark_reachable(&mut self, map: &Costmap) {
        self.reachable.clear();
        let Some(distance) = self.config.virtual_max_distance_m else {
            return;
        };
        let (cols, rows) = (map.cols, map.rows);
        let reach = snap_floor(distance / self.config.resolution).max(0) as usize;
        if reach >= cols.max(rows) {
            return;
        }
        self.build_sat(map, false);
        let stride = cols + 1;
        self.reachable.resize(cols * rows, false);
        for row in 0..rows {
            let (r0, r1) = (row.saturating_sub(reach), (row + reach + 1).min(rows));
            for col in 0..cols {
                let (c0, c1) = (col.saturating_sub(reach), (col + reach + 1).min(cols));
                let count = self.sat_count[r1 * stride + c1] + self.sat_count[r0 * stride + c0]
                    - self.sat_count[r0 * stride + c1]
                    - self.sat_count[r1 * stride + c0];
                self.reachable[row * cols + col] = count > 0;
            }
        }
    }

    fn virtual_cells(&mut self, map: &mut Costmap) {
        if !map.state.contains(&CellState::Unknown) || !map.state.contains(&CellState::Observed) {
            return;
        }
        self.mark_reachable(map);
        self.sweep(map, false, 1);
        let mut sweep = 2u16;
        while self.sweep(map, true, sweep) > 0 {
            sweep = sweep.saturating_add(1);
        }
    }

    fn costs(&mut self, map: &mut Costmap) {
        let c = &self.config;
        for i in 0..map.state.len() {
            map.cost[i] = match map.state[i] {
                CellState::Unknown => f32::NAN,
                CellState::Observed => cell_cost(map.mean_prob[i], c),
                CellState::Virtual => cell_cost(map.mean_prob[i], c) + c.virtual_extra_cost,
            };
        }
        if let Some(slope) = &c.max_slope {
            apply_slope(map, slope);
        }
        let (lo, hi) = (c.min_cost(), c.max_cost());
        map.nav2 = map
            .cost
            .iter()
            .map(|&cost| nav2_value(cost, lo, hi))
            .collect();
        if let Some(inflation) = &c.inflation {
            apply_inflation(map, inflation, lo, hi);
        }
    }
}

/// Sorts a column's entries by z, then p (so that sums over duplicates do not depend on the input
/// order: the costmap is bitwise identical for any permutation of the voxels).
fn insertion_sort_by_z(column: &mut [(i32, f32)]) {
    let after = |a: &(i32, f32), b: &(i32, f32)| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)).is_gt();
    for i in 1..column.len() {
        let item = column[i];
        let mut j = i;
        while j > 0 && after(&column[j - 1], &item) {
            column[j] = column[j - 1];
            j -= 1;
        }
        column[j] = item;
    }
}

/// Slope of the least-squares plane through the known heights around `(col, row)`, radians,
/// or `None` when the known cells are fewer than three or collinear.
pub(crate) fn local_slope(
    map: &Costmap,
    col: usize,
    row: usize,
    kernel_size: usize,
) -> Option<f64> {
    let half = (kernel_size / 2) as i64;
    let centre = f64::from(map.height[row * map.cols + col]);
    // Moment sums of (1, dx, dy) and their products with the relative height.
    let (mut n, mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut sh, mut sxh, mut syh) = (0.0f64, 0.0, 0.0);
    for dy in -half..=half {
        let y = row as i64 + dy;
        if y < 0 || y >= map.rows as i64 {
            continue;
        }
        for dx in -half..=half {
            let x = col as i64 + dx;
            if x < 0 || x >= map.cols as i64 {
                continue;
            }
            let i = y as usize * map.cols + x as usize;
            if map.state[i] == CellState::Unknown {
                continue;
            }
            let (fx, fy) = (dx as f64, dy as f64);
            let h = f64::from(map.height[i]) - centre;
            n += 1.0;
            sx += fx;
            sy += fy;
            sxx += fx * fx;
            sxy += fx * fy;
            syy += fy * fy;
            sh += h;
            sxh += fx * h;
            syh += fy * h;
        }
    }
    let m = Matrix3::new(n, sx, sy, sx, sxx, sxy, sy, sxy, syy);
    let rhs = Vector3::new(sh, sxh, syh);
    // Integer offsets: the moment matrix is exact and singular exactly when the cells are
    // collinear (determinant 0); any non-degenerate set has determinant ≥ 1.
    if m.determinant() < 0.5 {
        return None;
    }
    let sol = m.lu().solve(&rhs)?;
    let gradient = sol[1].hypot(sol[2]) / map.config.resolution;
    Some(gradient.atan())
}

fn apply_slope(map: &mut Costmap, slope: &SlopeConfig) {
    let max = slope.max_slope_deg.to_radians();
    let mut steep = Vec::new();
    for row in 0..map.rows {
        for col in 0..map.cols {
            let i = row * map.cols + col;
            if map.state[i] == CellState::Unknown || map.cost[i].is_infinite() {
                continue;
            }
            if local_slope(map, col, row, slope.kernel_size).is_some_and(|s| s > max) {
                steep.push(i);
            }
        }
    }
    for i in steep {
        map.cost[i] = f32::INFINITY;
    }
}

fn apply_inflation(map: &mut Costmap, inflation: &InflationConfig, lo: f32, hi: f32) {
    let (cols, rows) = (map.cols, map.rows);
    let r = map.config.resolution;
    let seeds: Vec<bool> = map.cost.iter().map(|&c| c == f32::INFINITY).collect();
    let lethal = |i: usize| seeds[i];
    let reach_cells = inflation.inflation_radius / r;
    let reach = (reach_cells + SNAP_EPS).floor() as i64;
    let reach2 = reach_cells * reach_cells + SNAP_EPS;
    let mut dist2 = vec![u64::MAX; cols * rows];
    for row in 0..rows {
        for col in 0..cols {
            let i = row * cols + col;
            if !lethal(i) {
                continue;
            }
            // A lethal cell whose in-window 4-neighbours are all lethal is never the nearest
            // lethal cell of a non-lethal cell (a step towards that cell is lethal and closer).
            let interior = (col == 0 || lethal(i - 1))
                && (col + 1 == cols || lethal(i + 1))
                && (row == 0 || lethal(i - cols))
                && (row + 1 == rows || lethal(i + cols));
            if interior {
                continue;
            }
            let (y0, y1) = (
                (row as i64 - reach).max(0),
                (row as i64 + reach).min(rows as i64 - 1),
            );
            let (x0, x1) = (
                (col as i64 - reach).max(0),
                (col as i64 + reach).min(cols as i64 - 1),
            );
            for y in y0..=y1 {
                let dy = y - row as i64;
                for x in x0..=x1 {
                    let dx = x - col as i64;
                    let d2 = dx * dx + dy * dy;
                    if d2 as f64 <= reach2 {
                        let j = y as usize * cols + x as usize;
                        dist2[j] = dist2[j].min(d2 as u64);
                    }
                }
            }
        }
    }
    for (i, &d2) in dist2.iter().enumerate() {
        if map.state[i] == CellState::Unknown || lethal(i) || d2 == u64::MAX {
            continue;
        }
        let d = (d2 as f64).sqrt() * r;
        if d <= inflation.inscribed_radius {
            map.cost[i] = f32::INFINITY;
            map.nav2[i] = NAV2_INSCRIBED;
        } else if d <= inflation.inflation_radius {
            let value = f64::from(NAV2_MAX_SCALED)
                * (-inflation.cost_scaling_factor * (d - inflation.inscribed_radius)).exp();
            // The float cost whose Nav2 value is `value` (inverse of `nav2_value`).
            let inflated = lo + ((value - 1.0) / f64::from(NAV2_MAX_SCALED - 1)) as f32 * (hi - lo);
            if inflated > map.cost[i] {
                map.cost[i] = inflated;
                map.nav2[i] = nav2_value(inflated, lo, hi);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn snap_floor_tolerates_rounding() {
        assert_eq!(snap_floor(-5.0 / 0.1), -50);
        assert_eq!(snap_floor(-50.000_000_000_007), -50);
        assert_eq!(snap_floor(-49.7), -50);
        assert_eq!(snap_floor(0.3 / 0.1), 3);
        assert_eq!(snap_floor(2.999), 2);
    }

    #[test]
    fn insertion_sort_matches_std_sort() {
        let mut v: Vec<(i32, f32)> = (0..50)
            .map(|i| ((i * 37) % 11 - 5, ((i * 13) % 7) as f32))
            .collect();
        let mut w = v.clone();
        insertion_sort_by_z(&mut v);
        w.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
        assert_eq!(v, w);
    }

    fn plane_map(gx: f64, gy: f64) -> Costmap {
        let config = CostmapConfig::default();
        let (cols, rows) = (9usize, 7usize);
        let mut height = Vec::new();
        for row in 0..rows {
            for col in 0..cols {
                height.push((gx * col as f64 * 0.1 + gy * row as f64 * 0.1 + 2.0) as f32);
            }
        }
        let mut state = vec![CellState::Observed; cols * rows];
        state[10] = CellState::Unknown;
        Costmap {
            config,
            robot: Point3::origin(),
            origin_key: (0, 0),
            z_levels: (0, 1),
            voxels_in_window: cols * rows,
            cols,
            rows,
            mean_prob: vec![0.9; cols * rows],
            height,
            state,
            cost: vec![1.0; cols * rows],
            nav2: vec![1; cols * rows],
            virtual_sweep: vec![0; cols * rows],
        }
    }

    #[test]
    fn local_slope_of_a_plane() {
        for (gx, gy) in [(0.3, 0.1), (0.0, 0.0), (-1.5, 0.7)] {
            let map = plane_map(gx, gy);
            let expected = f64::hypot(gx, gy).atan();
            for (col, row) in [(0, 0), (4, 3), (8, 6), (2, 1)] {
                let s = local_slope(&map, col, row, 5).unwrap();
                assert!(
                    (s - expected).abs() < 1e-5,
                    "({col}, {row}): {s} vs {expected}"
                );
            }
        }
    }

    #[test]
    fn local_slope_needs_non_collinear_cells() {
        let mut map = plane_map(0.2, 0.0);
        for (i, s) in map.state.iter_mut().enumerate() {
            if i / map.cols != 3 {
                *s = CellState::Unknown;
            }
        }
        assert!(local_slope(&map, 4, 3, 5).is_none());
    }
}
