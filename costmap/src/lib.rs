#![doc = include_str!("../README.md")]

mod build;
mod config;
mod costmap;
mod error;
mod export;
mod input;
mod planner;
mod rigid;
mod world;

pub use build::CostmapBuilder;
pub use config::{
    ColumnMean, CostmapConfig, DEFAULT_COLUMN_LOWEST, DEFAULT_VIRTUAL_EXTRA_COST,
    DEFAULT_VIRTUAL_MAX_DISTANCE_M, ExportConfig, InflationConfig, MAX_CELLS, PgmMode, SlopeConfig,
};
pub use costmap::{
    Cell, CellState, Costmap, NAV2_FREE, NAV2_INSCRIBED, NAV2_LETHAL, NAV2_MAX_SCALED,
    NAV2_UNKNOWN, cell_cost, nav2_value, occupancy_value,
};
pub use error::{CostmapError, PngError, Result};
pub use export::{
    COLOR_INSCRIBED, COLOR_LETHAL, COLOR_OBSERVED_CHEAP, COLOR_OBSERVED_COSTLY, COLOR_ROBOT,
    COLOR_ROBOT_OUTLINE, COLOR_UNKNOWN, COLOR_VIRTUAL_CHEAP, COLOR_VIRTUAL_COSTLY, CostmapFiles,
    FILE_STEM, MAP_SERVER_MARGIN, PGM_OCCUPIED, PGM_UNKNOWN, RAW_UNKNOWN,
};
pub use input::{TePoint, TeVoxel, parse_te_cloud_csv, read_te_cloud_csv, voxels_from_points};
pub use planner::{GridPath, NEIGHBOURS, Plan, PlannerConfig, plan_on_grid, reachable_cells};
pub use rigid::{RigidWorldConfig, rigid_world_probs};
pub use voxmap;
pub use voxmap::na;
pub use world::{GridPlanConfig, NavGrid};
