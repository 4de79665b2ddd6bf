//! The online self-labelled map batch: buffered local-map snapshots, stitched newest-wins,
//! fused with the collision map.

use colmap::{CollisionMap, KeyRange, Label, StateLog, TimeWindow};
use nalgebra::Point3;
use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};
use voxmap::{Voxel, VoxelKey, VoxelMap};

use crate::config::OGraphConfig;
use crate::error::{OGraphError, Result};

/// Snapshot times within this of the interval count as due, seconds (`0.1·i` is not exact).
const TIME_EPSILON_S: f64 = 1e-9;

/// Largest difference between two resolutions that still counts as equal, metres.
pub(crate) const RESOLUTION_TOLERANCE: f64 = 1e-12;

/// One voxel of a map batch: its newest distribution (if the lidar saw it in the window) and
/// its collision belief.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BatchVoxel {
    /// The newest local-map voxel of the window; `None` if the lidar never saw it (only the
    /// robot box touched it).
    pub voxel: Option<Voxel>,
    /// `p(TR)` from the collision map (its prior where no state touched the voxel).
    pub collision_probability: f32,
    /// The collision map's label.
    pub label: Label,
}

/// The "online, self-labelled map batch" of one cycle: voxels sorted by key, and the robot
/// positions of the window in time order (for node allocation).
///
/// # Frames
/// World frame, metres; times in seconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapBatch {
    resolution: f64,
    t_end: f64,
    voxels: Vec<(VoxelKey, BatchVoxel)>,
    poses: Vec<(f64, Point3<f64>)>,
}

impl MapBatch {
    /// A batch from its parts (for stacks that build batches themselves).
    ///
    /// # Errors
    /// [`OGraphError::UnsortedBatch`] if keys are not strictly increasing;
    /// [`OGraphError::NonFinite`] for a non-finite time or position;
    /// [`OGraphError::OutOfOrder`] if pose times decrease or pass `t_end`;
    /// [`OGraphError::InvalidConfig`] for a non-positive resolution.
    pub fn new(
        resolution: f64,
        t_end: f64,
        voxels: Vec<(VoxelKey, BatchVoxel)>,
        poses: Vec<(f64, Point3<f64>)>,
    ) -> Result<Self> {
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(OGraphError::invalid_config(
                "resolution",
                resolution,
                "the batch resolution must be finite and > 0",
            ));
        }
        if !t_end.is_finite() {
            return Err(OGraphError::NonFinite {
                what: "batch end",
                time: t_end,
            });
        }
        if let Some(i) = voxels.windows(2).position(|w| w[0].0 >= w[1].0) {
            return Err(OGraphError::UnsortedBatch { index: i + 1 });
        }
        let mut last = f64::NEG_INFINITY;
        for &(t, p) in &poses {
            if !(t.is_finite() && p.iter().all(|v| v.is_finite())) {
                return Err(OGraphError::NonFinite {
                    what: "pose",
                    time: t,
                });
            }
            if t < last {
                return Err(OGraphError::OutOfOrder {
                    what: "pose",
                    time: t,
                    last,
                });
            }
            last = t;
        }
        if last > t_end {
            return Err(OGraphError::OutOfOrder {
                what: "batch end",
                time: t_end,
                last,
            });
        }
        Ok(Self {
            resolution,
            t_end,
            voxels,
            poses,
        })
    }

    /// Voxel edge length, metres.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// The end of the batch's window, seconds.
    pub fn t_end(&self) -> f64 {
        self.t_end
    }

    /// The voxels, strictly sorted by key.
    pub fn voxels(&self) -> &[(VoxelKey, BatchVoxel)] {
        &self.voxels
    }

    /// The robot positions of the window, in time order.
    pub fn poses(&self) -> &[(f64, Point3<f64>)] {
        &self.poses
    }

    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.voxels.len()
    }

    /// Whether the batch holds no voxel.
    pub fn is_empty(&self) -> bool {
        self.voxels.is_empty()
    }

    /// The batch voxel of `key`, if any (binary search).
    pub fn get(&self, key: &VoxelKey) -> Option<&BatchVoxel> {
        self.voxels
            .binary_search_by(|(k, _)| k.cmp(key))
            .ok()
            .map(|i| &self.voxels[i].1)
    }
}

/// Where and when a snapshot was taken.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SnapshotInfo {
    /// Snapshot time, seconds.
    pub time: f64,
    /// Robot position the snapshot cylinder is centred on, world frame.
    pub center: Point3<f64>,
    /// Voxels it brought in (after the filter).
    pub voxels: usize,
}

/// Buffers snapshots of the robot-centric local map between graph updates, stitched
/// newest-wins as they arrive, and turns them into a [`MapBatch`].
///
/// Stitching on arrival keeps the buffer at the size of the area covered, not of the number of
/// snapshots; a later snapshot always replaces a voxel's earlier distribution. If a cycle is
/// late the buffer simply keeps growing until [`take_batch`](Self::take_batch): nothing is dropped.
///
/// # Examples
/// ```
/// use ograph::{OGraphConfig, SnapshotBuffer};
/// use voxmap::{Voxel, VoxelKey, na::Point3};
///
/// let mut buffer = SnapshotBuffer::new(OGraphConfig::default())?;
/// let key = VoxelKey::new(0, 0, 0);
/// let mut v = Voxel::unobserved(key.center(0.1));
/// v.observed = true;
/// v.sample_count = 3;
/// buffer.push_snapshot(0.0, Point3::origin(), vec![(key, v)])?;
/// v.sample_count = 7; // the same voxel, one second later
/// buffer.push_snapshot(1.0, Point3::origin(), vec![(key, v)])?;
/// assert_eq!(buffer.voxel(&key).unwrap().sample_count, 7); // newest wins
/// # Ok::<(), ograph::OGraphError>(())
/// ```
#[derive(Clone, Debug)]
pub struct SnapshotBuffer {
    config: OGraphConfig,
    stitched: FxHashMap<VoxelKey, Voxel>,
    /// Voxels that failed the filter, near the robot: used only if the robot box touches them.
    filtered_near_robot: FxHashMap<VoxelKey, Voxel>,
    snapshots: Vec<SnapshotInfo>,
    last_snapshot: Option<f64>,
    last_batch_end: Option<f64>,
}

impl SnapshotBuffer {
    /// An empty buffer for a graph of `config`.
    ///
    /// # Errors
    /// As [`OGraphConfig::validate`].
    pub fn new(config: OGraphConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            stitched: FxHashMap::default(),
            filtered_near_robot: FxHashMap::default(),
            snapshots: Vec::new(),
            last_snapshot: None,
            last_batch_end: None,
        })
    }

    /// An empty buffer that continues one emptied by [`take_batch`](Self::take_batch): with
    /// its newest snapshot time and batch end ([`times`](Self::times)), the next snapshot is
    /// due when it would have been and nothing older is accepted, so a session resumed right
    /// after a graph cycle snapshots as one that never stopped.
    ///
    /// # Errors
    /// As [`OGraphConfig::validate`]; [`OGraphError::NonFinite`] for a non-finite time.
    pub fn resume(
        config: OGraphConfig,
        last_snapshot: Option<f64>,
        last_batch_end: Option<f64>,
    ) -> Result<Self> {
        let mut buffer = Self::new(config)?;
        for t in [last_snapshot, last_batch_end].into_iter().flatten() {
            if !t.is_finite() {
                return Err(OGraphError::NonFinite {
                    what: "resumed snapshot buffer",
                    time: t,
                });
            }
        }
        buffer.last_snapshot = last_snapshot;
        buffer.last_batch_end = last_batch_end;
        Ok(buffer)
    }

    /// The newest snapshot's time and the last batch end: `(last_snapshot, last_batch_end)`.
    pub fn times(&self) -> (Option<f64>, Option<f64>) {
        (self.last_snapshot, self.last_batch_end)
    }

    /// Whether a snapshot is due at `time` (none yet, or `snapshot_interval_s` since the last).
    pub fn is_due(&self, time: f64) -> bool {
        self.last_snapshot
            .is_none_or(|last| time - last >= self.config.snapshot_interval_s - TIME_EPSILON_S)
    }

    /// Takes a snapshot of `map` around `robot` if one is due: the voxels of the snapshot
    /// cylinder ([`OGraphConfig::snapshot_cylinder_m`]) that pass the voxel filter.
    /// Returns whether a snapshot was taken.
    ///
    /// # Errors
    /// [`OGraphError::ResolutionMismatch`] if the map's resolution differs; otherwise as
    /// [`push_snapshot`](Self::push_snapshot).
    ///
    /// # Frames
    /// `robot`: `base_link` origin in the world frame, metres.
    pub fn capture(&mut self, time: f64, map: &VoxelMap, robot: &Point3<f64>) -> Result<bool> {
        if (map.resolution() - self.config.resolution).abs() > RESOLUTION_TOLERANCE {
            return Err(OGraphError::ResolutionMismatch {
                what: "local map",
                expected: self.config.resolution,
                found: map.resolution(),
            });
        }
        if !self.is_due(time) {
            return Ok(false);
        }
        self.check_snapshot(time, robot)?;
        let (r, lo, hi) = self.config.snapshot_cylinder_m();
        let voxels = map.voxels_in_cylinder(robot, r, lo, hi);
        self.push_snapshot(time, *robot, voxels)?;
        Ok(true)
    }

    /// The newest of the last snapshot time and the last batch end.
    fn newest_time(&self) -> Option<f64> {
        match (self.last_snapshot, self.last_batch_end) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }

    fn check_snapshot(&self, time: f64, center: &Point3<f64>) -> Result<()> {
        if !(time.is_finite() && center.iter().all(|v| v.is_finite())) {
            return Err(OGraphError::NonFinite {
                what: "snapshot",
                time,
            });
        }
        if let Some(last) = self.newest_time()
            && time < last
        {
            return Err(OGraphError::OutOfOrder {
                what: "snapshot",
                time,
                last,
            });
        }
        Ok(())
    }

    /// Adds a snapshot taken at `time` around `center`: each voxel that passes the filter
    /// replaces the buffered one (newest wins). Returns the number of voxels taken in.
    /// Voxels failing the filter within `robot_reach_m` of `center` are kept aside, for the
    /// robot box to find.
    ///
    /// `voxels` may come from any map of the graph's resolution; only voxels whose centre
    /// lies in the snapshot cylinder around `center` are fused with the collision map.
    ///
    /// # Errors
    /// [`OGraphError::NonFinite`] for a non-finite time or centre; [`OGraphError::OutOfOrder`]
    /// if `time` is older than the last snapshot or batch end. On error nothing changes.
    pub fn push_snapshot(
        &mut self,
        time: f64,
        center: Point3<f64>,
        voxels: impl IntoIterator<Item = (VoxelKey, Voxel)>,
    ) -> Result<usize> {
        self.check_snapshot(time, &center)?;
        let filter = self.config.voxel_filter;
        let reach2 = self.config.robot_reach_m * self.config.robot_reach_m;
        let res = self.config.resolution;
        let mut n = 0;
        for (key, voxel) in voxels {
            if filter.keeps(&voxel) {
                self.stitched.insert(key, voxel);
                self.filtered_near_robot.remove(&key);
                n += 1;
            } else {
                let c = key.center(res);
                let (dx, dy) = (c.x - center.x, c.y - center.y);
                if dx * dx + dy * dy <= reach2 {
                    self.filtered_near_robot.insert(key, voxel);
                }
            }
        }
        self.snapshots.push(SnapshotInfo {
            time,
            center,
            voxels: n,
        });
        self.last_snapshot = Some(time);
        Ok(n)
    }

    /// The snapshots buffered since the last batch.
    pub fn snapshots(&self) -> &[SnapshotInfo] {
        &self.snapshots
    }

    /// The stitched (newest) voxel of `key`, if buffered.
    pub fn voxel(&self, key: &VoxelKey) -> Option<&Voxel> {
        self.stitched.get(key)
    }

    /// Number of distinct voxels buffered.
    pub fn len(&self) -> usize {
        self.stitched.len()
    }

    /// Whether nothing is buffered.
    pub fn is_empty(&self) -> bool {
        self.stitched.is_empty() && self.filtered_near_robot.is_empty() && self.snapshots.is_empty()
    }

    /// Approximate bytes held by the buffer.
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + (self.stitched.capacity() + self.filtered_near_robot.capacity())
                * (std::mem::size_of::<VoxelKey>() + std::mem::size_of::<Voxel>() + 1)
            + self.snapshots.capacity() * std::mem::size_of::<SnapshotInfo>()
    }

    /// The end of the last batch taken, seconds.
    pub fn last_batch_end(&self) -> Option<f64> {
        self.last_batch_end
    }

    /// Whether the voxel centre `c` lies in the snapshot cylinder of any buffered snapshot.
    fn in_snapshot_region(&self, c: &Point3<f64>) -> bool {
        let (r, lo, hi) = self.config.snapshot_cylinder_m();
        self.snapshots.iter().any(|s| {
            let (dx, dy) = (c.x - s.center.x, c.y - s.center.y);
            dx * dx + dy * dy <= r * r && c.z >= s.center.z + lo && c.z <= s.center.z + hi
        })
    }

    /// The key range bounding every snapshot cylinder, if there is a snapshot.
    pub fn region(&self) -> Option<KeyRange> {
        let (r, lo, hi) = self.config.snapshot_cylinder_m();
        let res = self.config.resolution;
        self.snapshots
            .iter()
            .map(|s| {
                let min = Point3::new(s.center.x - r, s.center.y - r, s.center.z + lo);
                let max = Point3::new(s.center.x + r, s.center.y + r, s.center.z + hi);
                KeyRange::new(
                    VoxelKey::from_point(&min, res),
                    VoxelKey::from_point(&max, res),
                )
            })
            .reduce(|a, b| {
                KeyRange::new(
                    VoxelKey::new(
                        a.min.x.min(b.min.x),
                        a.min.y.min(b.min.y),
                        a.min.z.min(b.min.z),
                    ),
                    VoxelKey::new(
                        a.max.x.max(b.max.x),
                        a.max.y.max(b.max.y),
                        a.max.z.max(b.max.z),
                    ),
                )
            })
    }

    /// Ends the window at `until`: fuses the buffered snapshots with the collision map of
    /// `log` and returns the map batch; the buffer starts the next window empty.
    ///
    /// The collision map is built, as in the paper, from every state up to `until`
    /// ([`TimeWindow::until`]), restricted to the snapshot region: a voxel's belief is the
    /// posterior of all experience so far. The batch holds every buffered voxel (with its
    /// collision probability, the prior where no state touched it) and every voxel a state
    /// box touched inside a snapshot cylinder: with its newest lidar features if a snapshot
    /// held it (even one the filter dropped), else as never seen (`voxel: None`). Its
    /// poses are the positions of the states stored after the previous batch's end.
    ///
    /// # Errors
    /// [`OGraphError::ResolutionMismatch`] if the log's resolution differs;
    /// [`OGraphError::NonFinite`], [`OGraphError::OutOfOrder`] if `until` is not finite or
    /// older than the last snapshot or batch end. On error nothing changes.
    pub fn take_batch(&mut self, log: &StateLog, until: f64) -> Result<MapBatch> {
        let res = log.config().resolution;
        if (res - self.config.resolution).abs() > RESOLUTION_TOLERANCE {
            return Err(OGraphError::ResolutionMismatch {
                what: "state log",
                expected: self.config.resolution,
                found: res,
            });
        }
        self.check_until(until)?;
        let collisions = match self.region() {
            Some(region) => Some(log.collision_map_in(&region, TimeWindow::until(until))?),
            None => None,
        };
        let after = self.last_batch_end.unwrap_or(f64::NEG_INFINITY);
        let poses: Vec<(f64, Point3<f64>)> = log
            .states_in(TimeWindow::until(until))
            .iter()
            .filter(|s| s.time > after)
            .map(|s| (s.time, s.position()))
            .collect();
        self.take_batch_with(collisions.as_ref(), poses, until)
    }

    fn check_until(&self, until: f64) -> Result<()> {
        if !until.is_finite() {
            return Err(OGraphError::NonFinite {
                what: "batch end",
                time: until,
            });
        }
        if let Some(last) = self.newest_time()
            && until < last
        {
            return Err(OGraphError::OutOfOrder {
                what: "batch end",
                time: until,
                last,
            });
        }
        Ok(())
    }

    /// [`take_batch`](Self::take_batch) with a collision map and poses from elsewhere: the
    /// collision map's voxels inside a snapshot cylinder are fused, the rest ignored.
    ///
    /// # Errors
    /// As [`take_batch`](Self::take_batch), and as [`MapBatch::new`] for the poses.
    pub fn take_batch_with(
        &mut self,
        collisions: Option<&CollisionMap>,
        poses: Vec<(f64, Point3<f64>)>,
        until: f64,
    ) -> Result<MapBatch> {
        self.check_until(until)?;
        let res = self.config.resolution;
        if let Some(c) = collisions
            && (c.resolution() - res).abs() > RESOLUTION_TOLERANCE
        {
            return Err(OGraphError::ResolutionMismatch {
                what: "collision map",
                expected: res,
                found: c.resolution(),
            });
        }
        let prior = collisions.map_or(0.5, |c| c.prior()) as f32;
        let mut voxels: Vec<(VoxelKey, BatchVoxel)> = self
            .stitched
            .iter()
            .map(|(k, v)| {
                let (p, label) = collisions
                    .and_then(|c| c.get(k))
                    .map_or((prior, Label::Unlabelled), |c| {
                        (c.probability as f32, c.label)
                    });
                (
                    *k,
                    BatchVoxel {
                        voxel: Some(*v),
                        collision_probability: p,
                        label,
                    },
                )
            })
            .collect();
        if let Some(c) = collisions {
            for (k, cell) in c.iter() {
                if !self.stitched.contains_key(k) && self.in_snapshot_region(&k.center(res)) {
                    voxels.push((
                        *k,
                        BatchVoxel {
                            voxel: self.filtered_near_robot.get(k).copied(),
                            collision_probability: cell.probability as f32,
                            label: cell.label,
                        },
                    ));
                }
            }
        }
        voxels.sort_unstable_by_key(|(k, _)| *k);
        let batch = MapBatch::new(res, until, voxels, poses)?;
        self.stitched.clear();
        self.filtered_near_robot.clear();
        self.snapshots.clear();
        self.last_batch_end = Some(until);
        Ok(batch)
    }
}
