//! `run --out-bag`: the run's results as a ROS 2 bag (docs/reference/bags.md).

use std::path::Path;

use anyhow::{Context, Result};
use costmap::Costmap;
use nalgebra::Isometry3;
use voxmap::VoxelKey;

use trav_pipeline::recording::RobotBoxes;
use trav_pipeline::ros::BagWriter;
use trav_pipeline::ros::msgs::{Header, definitions, write_occupancy_grid, write_path};
use trav_pipeline::ros::results::{occupancy_grid, te_cloud};
use trav_pipeline::source::{Event, Source};

/// A source that keeps the pose samples it passes on (for the path of `--out-bag`).
pub struct PoseTap<'a> {
    inner: &'a mut dyn Source,
    keep: bool,
    poses: Vec<(f64, Isometry3<f64>)>,
}

impl<'a> PoseTap<'a> {
    /// Wraps `inner`; keeps the poses only with `keep`.
    pub fn new(inner: &'a mut dyn Source, keep: bool) -> Self {
        Self {
            inner,
            keep,
            poses: Vec::new(),
        }
    }

    /// The pose samples seen (time, base_link in the world).
    pub fn poses(&self) -> &[(f64, Isometry3<f64>)] {
        &self.poses
    }
}

impl Source for PoseTap<'_> {
    fn next_event(&mut self) -> Result<Option<Event>> {
        let e = self.inner.next_event()?;
        if self.keep
            && let Some(Event::Pose { time, pose, .. }) = &e
        {
            self.poses.push((*time, *pose));
        }
        Ok(e)
    }

    fn span(&self) -> (f64, f64) {
        self.inner.span()
    }

    fn robot_boxes(&self) -> RobotBoxes {
        self.inner.robot_boxes()
    }
}

/// Writes `/costmap` (OccupancyGrid), `/te_cloud` (PointCloud2) and `/path` (Path of every
/// pose sample) at the time of the last pose sample, in `frame`, into the bag `path`.
///
/// # Errors
/// A write failure, naming the bag.
pub fn write_run_bag(
    path: &Path,
    frame: &str,
    poses: &[(f64, Isometry3<f64>)],
    te: &[(VoxelKey, f32)],
    resolution: f64,
    costmap: &Costmap,
) -> Result<()> {
    let ctx = || format!("--out-bag {}", path.display());
    let stamp = poses.last().map_or(0.0, |p| p.0);
    let mut bag = BagWriter::create(path).with_context(ctx)?;
    bag.add_topic("/costmap", definitions::occupancy_grid(), None)
        .with_context(ctx)?;
    bag.add_topic("/te_cloud", definitions::point_cloud2(), None)
        .with_context(ctx)?;
    bag.add_topic("/path", definitions::path(), None)
        .with_context(ctx)?;
    let grid = write_occupancy_grid(&occupancy_grid(costmap, frame, stamp)).with_context(ctx)?;
    bag.write("/costmap", stamp, &grid).with_context(ctx)?;
    bag.write("/te_cloud", stamp, &te_cloud(te, resolution, frame, stamp)?)
        .with_context(ctx)?;
    let header = Header {
        stamp,
        frame_id: frame.to_string(),
    };
    bag.write(
        "/path",
        stamp,
        &write_path(&header, poses).with_context(ctx)?,
    )
    .with_context(ctx)?;
    bag.finish().with_context(ctx)?;
    Ok(())
}
