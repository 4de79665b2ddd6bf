//! The live node's logic, independent of the transport: ROS 2 messages in (clouds, tf,
//! collision flags), [`OnlineSession`] inputs out, and the session's results as ROS 2
//! messages (the costmap, the TE cloud, a status text). `dds::Node` (feature `ros2-node`)
//! runs it over DDS; docs/reference/node.md.
//!
//! # Frames and times
//! Every input is in data time, the clock of the message stamps (the robot's, or the
//! simulation's). A cloud waits until the tf data covers its newest point (at most
//! [`NodeConfig::tf_wait_s`] wall seconds), then each point is moved into
//! [`NodeConfig::fixed_frame`] at its own time ([`deskew()`]). A base_link pose is pushed at
//! every new stamp of the `/tf` transforms at which the tf tree gives `fixed_frame` →
//! `base_frame`. A collision flag (`std_msgs/Bool` has no stamp) holds from the newest pose
//! stamp at its arrival.
//!
//! # Errors
//! A malformed message (bad CDR, a NaN transform, a cloud without `x`) is skipped and
//! counted by topic in [`NodeStats::malformed`], with its error in
//! [`NodeStats::last_errors`]; only errors of the session itself stop the node.

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};
use voxmap::VoxelKey;

use super::RosError;
use super::deskew::deskew;
use super::msgs::{read_bool, read_tf_message, write_occupancy_grid, write_string};
use super::pointcloud2::{CloudPoint, FieldNames, PointCloud2};
use super::results::{occupancy_grid, te_cloud};
use super::tf::TfBuffer;
use crate::recording::RobotBoxes;
use crate::session::OnlineSession;
use crate::source::Event;

/// DDS reliability of a topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reliability {
    /// Every sample is delivered (resent until acknowledged).
    Reliable,
    /// Samples may be lost; a best-effort reader matches reliable and best-effort writers.
    BestEffort,
}

/// DDS durability of a topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Durability {
    /// Only readers present at a write get it.
    Volatile,
    /// The writer keeps its last `depth` samples for readers that join later (latched).
    TransientLocal,
}

/// The QoS of one topic (history keep-last `depth`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QosConfig {
    /// `reliable` or `best_effort`.
    pub reliability: Reliability,
    /// `volatile` or `transient_local`.
    pub durability: Durability,
    /// Samples kept (history keep-last).
    pub depth: u32,
}

impl QosConfig {
    const fn new(reliability: Reliability, durability: Durability, depth: u32) -> Self {
        Self {
            reliability,
            durability,
            depth,
        }
    }
}

/// The QoS of every topic of the node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NodeQos {
    /// The cloud subscription (best effort: matches the sensor-data QoS of lidar drivers).
    pub points: QosConfig,
    /// The `/tf` subscription.
    pub tf: QosConfig,
    /// The `/tf_static` subscription (transient local: gets the latched transforms).
    pub tf_static: QosConfig,
    /// The collision-flag subscription.
    pub collision: QosConfig,
    /// The costmap publication (reliable + transient local, as map_server's `/map`).
    pub costmap: QosConfig,
    /// The TE cloud publication.
    pub te_cloud: QosConfig,
    /// The status publication.
    pub status: QosConfig,
}

impl Default for NodeQos {
    fn default() -> Self {
        use Durability::{TransientLocal, Volatile};
        use Reliability::{BestEffort, Reliable};
        Self {
            points: QosConfig::new(BestEffort, Volatile, 10),
            tf: QosConfig::new(Reliable, Volatile, 100),
            tf_static: QosConfig::new(Reliable, TransientLocal, 100),
            collision: QosConfig::new(Reliable, Volatile, 10),
            costmap: QosConfig::new(Reliable, TransientLocal, 1),
            te_cloud: QosConfig::new(Reliable, Volatile, 1),
            status: QosConfig::new(Reliable, Volatile, 10),
        }
    }
}

/// The live node's configuration (`[node]` of the run config; docs/reference/node.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NodeConfig {
    /// The node's name (in the status messages).
    pub node_name: String,
    /// The namespace relative topic names resolve in (`/`: none).
    pub namespace: String,
    /// The DDS domain (`ROS_DOMAIN_ID`), 0–232.
    pub domain_id: u16,
    /// The `sensor_msgs/msg/PointCloud2` topic.
    pub points_topic: String,
    /// The `tf2_msgs/msg/TFMessage` topic of time-stamped transforms.
    pub tf_topic: String,
    /// The `tf2_msgs/msg/TFMessage` topic of static transforms.
    pub tf_static_topic: String,
    /// The `std_msgs/msg/Bool` collision-flag topic; empty: no flags (all free).
    pub collision_topic: String,
    /// The `nav_msgs/msg/OccupancyGrid` costmap topic.
    pub costmap_topic: String,
    /// The `sensor_msgs/msg/PointCloud2` TE cloud topic (voxel centres with p(TR)); empty:
    /// not published.
    pub te_cloud_topic: String,
    /// The `std_msgs/msg/String` status topic (one JSON object a message); empty: not
    /// published.
    pub status_topic: String,
    /// The world frame of the pipeline and of the outputs (`odom` or `map`).
    pub fixed_frame: String,
    /// The robot's frame (the robot boxes are in it).
    pub base_frame: String,
    /// The lidar's frame; empty: the clouds' `header.frame_id`.
    pub sensor_frame: String,
    /// The cloud's field names.
    pub fields: FieldNames,
    /// A transform's end pose is held this long beyond its first and last stamp, seconds.
    pub time_tolerance_s: f64,
    /// A cloud waits at most this long for the tf data to cover its newest point, wall
    /// seconds; then its points outside the tf data are skipped.
    pub tf_wait_s: f64,
    /// Transforms older than this behind the newest stamp are forgotten, seconds.
    pub tf_history_s: f64,
    /// The session's reorder window, data seconds: inputs arriving up to this much out of
    /// time order are sorted (a cloud's newest point against the poses already pushed).
    pub reorder_window_s: f64,
    /// Costmap, TE cloud and status messages per second, Hz.
    pub publish_rate_hz: f64,
    /// Half extent of the TE cloud around the robot, metres.
    pub te_half_extent_m: f64,
    /// Per-topic QoS.
    pub qos: NodeQos,
    /// The robot boxes in base_frame; `None`: the defaults (colmap's).
    pub robot: Option<RobotBoxes>,
}

impl Default for NodeConfig {
    fn default() -> Self {
        Self {
            node_name: "trav_pipeline".into(),
            namespace: "/".into(),
            domain_id: 0,
            points_topic: "/points".into(),
            tf_topic: "/tf".into(),
            tf_static_topic: "/tf_static".into(),
            collision_topic: "/collision".into(),
            costmap_topic: "/trav/costmap".into(),
            te_cloud_topic: "/trav/te_cloud".into(),
            status_topic: "/trav/status".into(),
            fixed_frame: "odom".into(),
            base_frame: "base_link".into(),
            sensor_frame: String::new(),
            fields: FieldNames::default(),
            time_tolerance_s: 0.05,
            tf_wait_s: 0.5,
            tf_history_s: 30.0,
            reorder_window_s: 0.5,
            publish_rate_hz: 1.0,
            te_half_extent_m: 10.0,
            qos: NodeQos::default(),
            robot: None,
        }
    }
}

impl NodeConfig {
    /// Checks the values.
    ///
    /// # Errors
    /// A message naming the key.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let positive = [
            ("publish_rate_hz", self.publish_rate_hz),
            ("te_half_extent_m", self.te_half_extent_m),
            ("tf_history_s", self.tf_history_s),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("node.{key} = {v}: must be positive"));
            }
        }
        let non_negative = [
            ("time_tolerance_s", self.time_tolerance_s),
            ("tf_wait_s", self.tf_wait_s),
            ("reorder_window_s", self.reorder_window_s),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("node.{key} = {v}: must be 0 or more"));
            }
        }
        if self.domain_id > 232 {
            return Err(format!(
                "node.domain_id = {}: DDS domains are 0–232",
                self.domain_id
            ));
        }
        for (key, topic) in [
            ("points_topic", &self.points_topic),
            ("tf_topic", &self.tf_topic),
            ("tf_static_topic", &self.tf_static_topic),
            ("costmap_topic", &self.costmap_topic),
        ] {
            if topic.is_empty() {
                return Err(format!("node.{key} is empty"));
            }
        }
        for (key, frame) in [
            ("fixed_frame", &self.fixed_frame),
            ("base_frame", &self.base_frame),
        ] {
            if frame.is_empty() {
                return Err(format!("node.{key} is empty"));
            }
        }
        if self.qos.costmap.depth == 0 || self.qos.points.depth == 0 {
            return Err("node.qos: a depth of 0 keeps nothing".into());
        }
        Ok(())
    }

    /// The fully qualified name of `topic`: absolute names as they are, relative ones in
    /// [`NodeConfig::namespace`].
    pub fn resolve(&self, topic: &str) -> String {
        if topic.starts_with('/') {
            return topic.to_string();
        }
        let ns = self.namespace.trim_end_matches('/');
        if ns.is_empty() {
            format!("/{topic}")
        } else if ns.starts_with('/') {
            format!("{ns}/{topic}")
        } else {
            format!("/{ns}/{topic}")
        }
    }

    /// The DDS topic of ROS topic `topic` (`/points` → `rt/points`).
    pub fn dds_topic(&self, topic: &str) -> String {
        format!("rt{}", self.resolve(topic))
    }

    /// The publishing period.
    pub fn publish_period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.publish_rate_hz)
    }
}

/// The node's inputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Input {
    /// A `PointCloud2`.
    Points,
    /// A `TFMessage` of time-stamped transforms.
    Tf,
    /// A `TFMessage` of static transforms.
    TfStatic,
    /// A `Bool` collision flag.
    Collision,
}

/// Counters of a node.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct NodeStats {
    /// Clouds received.
    pub clouds: usize,
    /// Clouds pushed to the session as sweeps.
    pub sweeps: usize,
    /// Points turned into rays.
    pub points: usize,
    /// Points skipped for a NaN / infinite coordinate or time.
    pub non_finite: usize,
    /// Points skipped for a time outside the tf data.
    pub outside_tf: usize,
    /// Clouds skipped because tf never connected their frame to the fixed frame in time.
    pub clouds_without_tf: usize,
    /// Pose samples pushed.
    pub poses: usize,
    /// Collision flags pushed.
    pub collisions: usize,
    /// Malformed messages skipped, by topic.
    pub malformed: BTreeMap<String, usize>,
    /// The newest error of each topic with skipped messages (or clouds without tf).
    pub last_errors: BTreeMap<String, String>,
    /// Costmaps published.
    pub costmaps: usize,
    /// TE clouds published.
    pub te_clouds: usize,
    /// Wall seconds from receiving the newest cloud pushed to the session to building the
    /// newest costmap (`None` before the first costmap); the session integrates a cloud once
    /// [`NodeConfig::reorder_window_s`] of newer data has arrived.
    pub cloud_to_costmap_s: Option<f64>,
    /// Wall seconds to decode, deskew and push the newest cloud.
    pub cloud_processing_s: f64,
}

/// A cloud waiting for its tf data.
#[derive(Clone, Debug)]
struct PendingCloud {
    received: Instant,
    frame: String,
    points: Vec<CloudPoint>,
    latest: f64,
}

/// The results of one publishing step, serialised (CDR with the encapsulation header).
#[derive(Clone, Debug, Default)]
pub struct Outputs {
    /// The costmap (`None` before any model or while the window has no voxel with returns).
    pub costmap: Option<Vec<u8>>,
    /// The TE cloud (`None` as the costmap, or when not published).
    pub te_cloud: Option<Vec<u8>>,
    /// The status text (JSON) as a `std_msgs/String`.
    pub status: Vec<u8>,
    /// The status as JSON.
    pub status_json: serde_json::Value,
}

/// The live node's logic over an [`OnlineSession`]: see the [module docs](self).
pub struct NodeCore {
    config: NodeConfig,
    tf: TfBuffer,
    pending: VecDeque<PendingCloud>,
    last_pose_time: Option<f64>,
    pending_collision: Option<bool>,
    /// Receipt time of the newest cloud pushed.
    newest_cloud: Option<Instant>,
    stats: NodeStats,
    started: Instant,
}

impl NodeCore {
    /// A node core with `config` (validated by the caller).
    pub fn new(config: NodeConfig) -> Self {
        Self {
            tf: TfBuffer::new(config.time_tolerance_s),
            config,
            pending: VecDeque::new(),
            last_pose_time: None,
            pending_collision: None,
            newest_cloud: None,
            stats: NodeStats::default(),
            started: Instant::now(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &NodeConfig {
        &self.config
    }

    /// The counters.
    pub fn stats(&self) -> &NodeStats {
        &self.stats
    }

    /// The tf tree received so far.
    pub fn tf(&self) -> &TfBuffer {
        &self.tf
    }

    /// Clouds waiting for tf data.
    pub fn pending_clouds(&self) -> usize {
        self.pending.len()
    }

    fn topic(&self, input: Input) -> &str {
        match input {
            Input::Points => &self.config.points_topic,
            Input::Tf => &self.config.tf_topic,
            Input::TfStatic => &self.config.tf_static_topic,
            Input::Collision => &self.config.collision_topic,
        }
    }

    fn skip(&mut self, input: Input, err: &RosError) {
        self.count_malformed(input, &err.to_string());
    }

    /// Counts a message of `input` skipped for `error` (e.g. one the transport could not
    /// decode).
    pub fn count_malformed(&mut self, input: Input, error: &str) {
        let topic = self.topic(input).to_string();
        *self.stats.malformed.entry(topic.clone()).or_insert(0) += 1;
        self.stats.last_errors.insert(topic, error.to_string());
    }

    /// Takes in one message (`bytes`: CDR with its encapsulation header) received at `now`.
    /// A malformed message is skipped and counted.
    ///
    /// # Errors
    /// An error of the session (front end, learner, checkpoint write).
    pub fn handle(
        &mut self,
        session: &mut OnlineSession,
        input: Input,
        bytes: &[u8],
        now: Instant,
    ) -> Result<()> {
        match input {
            Input::Points => match self.decode_cloud(bytes, now) {
                Ok(cloud) => {
                    self.stats.clouds += 1;
                    self.pending.push_back(cloud);
                }
                Err(e) => self.skip(input, &e),
            },
            Input::Tf | Input::TfStatic => {
                let transforms = match read_tf_message(bytes) {
                    Ok(t) => t,
                    Err(e) => {
                        self.skip(input, &e);
                        return Ok(());
                    }
                };
                let is_static = input == Input::TfStatic;
                let mut stamps = Vec::new();
                for t in &transforms {
                    match self.tf.insert(t, is_static) {
                        Ok(()) if !is_static => stamps.push(t.header.stamp),
                        Ok(()) => {}
                        Err(e) => self.skip(input, &e),
                    }
                }
                stamps.sort_by(f64::total_cmp);
                stamps.dedup();
                for s in stamps {
                    self.pose_at(session, s)?;
                }
                if let Some(&newest) = self.tf_newest().as_ref() {
                    self.tf.forget_before(newest - self.config.tf_history_s);
                }
            }
            Input::Collision => match read_bool(bytes) {
                Ok(flag) => match self.last_pose_time {
                    Some(t) => {
                        session.push_collision(t, flag)?;
                        self.stats.collisions += 1;
                    }
                    None => self.pending_collision = Some(flag),
                },
                Err(e) => self.skip(input, &e),
            },
        }
        self.flush(session, now, false)
    }

    /// The newest stamp of the pose chain.
    fn tf_newest(&self) -> Option<f64> {
        let c = &self.config;
        self.tf
            .chain_span(&c.fixed_frame, &c.base_frame)
            .ok()
            .flatten()
            .map(|(_, last)| last)
    }

    /// Pushes the base pose at `stamp` when it is new and the tree gives it.
    fn pose_at(&mut self, session: &mut OnlineSession, stamp: f64) -> Result<()> {
        if self.last_pose_time.is_some_and(|t| stamp <= t) {
            return Ok(());
        }
        let c = &self.config;
        let Ok(pose) = self.tf.lookup(&c.fixed_frame, &c.base_frame, stamp) else {
            return Ok(());
        };
        if self.last_pose_time.is_none()
            && let Some(flag) = self.pending_collision.take()
        {
            session.push_collision(stamp, flag)?;
            self.stats.collisions += 1;
        }
        session.push_pose(stamp, pose)?;
        self.last_pose_time = Some(stamp);
        self.stats.poses += 1;
        Ok(())
    }

    fn decode_cloud(&mut self, bytes: &[u8], now: Instant) -> super::Result<PendingCloud> {
        let cloud = PointCloud2::from_cdr(bytes)?;
        let decoded = cloud.points(&self.config.fields)?;
        self.stats.non_finite += decoded.non_finite;
        let frame = if self.config.sensor_frame.is_empty() {
            cloud.header.frame_id.clone()
        } else {
            self.config.sensor_frame.clone()
        };
        let latest = decoded
            .points
            .iter()
            .map(|p| p.time)
            .fold(f64::NEG_INFINITY, f64::max);
        Ok(PendingCloud {
            received: now,
            frame,
            points: decoded.points,
            latest,
        })
    }

    /// Whether tf covers `cloud` now: its frame connects to the fixed frame and every dynamic
    /// edge reaches its newest point.
    fn covered(&self, cloud: &PendingCloud) -> Option<bool> {
        let span = self
            .tf
            .chain_span(&self.config.fixed_frame, &cloud.frame)
            .ok()?;
        Some(span.is_none_or(|(_, last)| last + self.config.time_tolerance_s >= cloud.latest))
    }

    /// Pushes the waiting clouds that tf covers, or that waited [`NodeConfig::tf_wait_s`]
    /// (every one with `force`), oldest first.
    ///
    /// # Errors
    /// An error of the session.
    pub fn flush(&mut self, session: &mut OnlineSession, now: Instant, force: bool) -> Result<()> {
        let wait = Duration::from_secs_f64(self.config.tf_wait_s);
        while let Some(cloud) = self.pending.front() {
            let covered = self.covered(cloud);
            let timed_out = force || now.saturating_duration_since(cloud.received) >= wait;
            if covered != Some(true) && !timed_out {
                break;
            }
            let Some(cloud) = self.pending.pop_front() else {
                break;
            };
            let start = Instant::now();
            let rays = match deskew(
                &cloud.points,
                &self.tf,
                &self.config.fixed_frame,
                &cloud.frame,
            ) {
                Ok(r) => r,
                Err(e) => {
                    self.stats.clouds_without_tf += 1;
                    self.stats
                        .last_errors
                        .insert(self.config.points_topic.clone(), e.to_string());
                    continue;
                }
            };
            self.stats.outside_tf += rays.outside_tf;
            if rays.rays.is_empty() {
                continue;
            }
            self.stats.points += rays.rays.len();
            self.stats.sweeps += 1;
            session.push_event(Event::Sweep {
                time: rays.time,
                rays: rays.rays,
            })?;
            self.newest_cloud = Some(cloud.received);
            self.stats.cloud_processing_s = start.elapsed().as_secs_f64();
        }
        Ok(())
    }

    /// The costmap, TE cloud and status of the session now, serialised; the costmap and TE
    /// cloud around the newest pose, in the fixed frame, stamped with the newest pose's time.
    ///
    /// # Errors
    /// A failed prediction or costmap build.
    pub fn outputs(&mut self, session: &mut OnlineSession) -> Result<Outputs> {
        let mut out = Outputs::default();
        let frame = self.config.fixed_frame.clone();
        if let (Some(pose), Some(stamp)) = (session.pose(), self.last_pose_time) {
            let robot = robot_position(&pose);
            if let Some(costmap) = session.costmap_around(&robot)? {
                let grid = occupancy_grid(&costmap, &frame, stamp);
                out.costmap = Some(write_occupancy_grid(&grid).context("costmap message")?);
                self.stats.costmaps += 1;
                self.stats.cloud_to_costmap_s =
                    self.newest_cloud.map(|t| t.elapsed().as_secs_f64());
            }
            if !self.config.te_cloud_topic.is_empty()
                && let Some(te) =
                    session.traversability_around(&robot, self.config.te_half_extent_m)?
            {
                let res = session.local_map().resolution();
                let voxels: Vec<(VoxelKey, f32)> = te.iter().map(|v| (v.key, v.prob)).collect();
                out.te_cloud =
                    Some(te_cloud(&voxels, res, &frame, stamp).context("TE cloud message")?);
                self.stats.te_clouds += 1;
            }
        }
        out.status_json = self.status(session);
        out.status = write_string(&out.status_json.to_string());
        Ok(out)
    }

    /// The status: the node's counters and the session's graph and training state.
    pub fn status(&self, session: &OnlineSession) -> serde_json::Value {
        let graph = session.graph();
        let s = session.stats();
        serde_json::json!({
            "node": self.config.node_name,
            "uptime_s": self.started.elapsed().as_secs_f64(),
            "data_time_s": self.last_pose_time,
            "pending_clouds": self.pending.len(),
            "input": self.stats,
            "late_inputs": s.late,
            "graph_cycles": session.graph_cycles().len(),
            "graph_nodes": graph.nodes().len(),
            "training_cycles": session.training_cycles().len(),
            "model": session.latest_model().is_some(),
        })
    }
}

/// The robot's position of a base pose.
fn robot_position(pose: &Isometry3<f64>) -> Point3<f64> {
    Point3::from(pose.translation.vector)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn topics_resolve_in_the_namespace() {
        let mut c = NodeConfig::default();
        assert_eq!(c.dds_topic("/points"), "rt/points");
        assert_eq!(c.dds_topic("points"), "rt/points");
        c.namespace = "/robot1/".into();
        assert_eq!(c.dds_topic("points"), "rt/robot1/points");
        assert_eq!(c.dds_topic("/tf"), "rt/tf");
        c.namespace = "robot2".into();
        assert_eq!(c.resolve("scan"), "/robot2/scan");
    }

    /// Garbage on every input, a NaN transform, a cloud without `x` and a cloud whose frame
    /// tf never connects are counted by topic; nothing panics or stops the node.
    #[test]
    fn bad_messages_are_counted_by_topic() {
        use crate::ros::cdr::CdrWriter;
        use crate::ros::msgs::{Header, TransformStamped, write_tf_message};
        use crate::ros::pointcloud2::{Datatype, PointField, write_point_cloud2};
        use crate::session::SessionConfig;

        let mut session = OnlineSession::new(SessionConfig::default(), None).unwrap();
        let mut core = NodeCore::new(NodeConfig {
            tf_wait_s: 0.0,
            ..NodeConfig::default()
        });
        let now = Instant::now();
        for input in [Input::Points, Input::Tf, Input::TfStatic, Input::Collision] {
            core.handle(&mut session, input, &[0, 1, 0, 0], now)
                .unwrap();
            core.handle(&mut session, input, &[9, 9, 9, 9, 9], now)
                .unwrap();
        }
        // A transform with a NaN translation.
        let mut w = CdrWriter::new();
        w.len(1);
        Header {
            stamp: 1.0,
            frame_id: "odom".into(),
        }
        .write(&mut w)
        .unwrap();
        w.string("base_link");
        for v in [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] {
            w.f64(v);
        }
        core.handle(&mut session, Input::Tf, &w.finish(), now)
            .unwrap();
        // A cloud with only `y`, and a good cloud in a frame tf does not know.
        let field = |name: &str, offset| PointField {
            name: name.into(),
            offset,
            datatype: Datatype::Float32,
            count: 1,
        };
        let header = Header {
            stamp: 1.0,
            frame_id: "lidar".into(),
        };
        let no_x = write_point_cloud2(&header, &[field("y", 0)], 4, &[0; 8]).unwrap();
        core.handle(&mut session, Input::Points, &no_x, now)
            .unwrap();
        let xyz = [field("x", 0), field("y", 4), field("z", 8)];
        let mut data = Vec::new();
        for v in [1.0f32, 2.0, 0.5] {
            data.extend_from_slice(&v.to_le_bytes());
        }
        let cloud = write_point_cloud2(&header, &xyz, 12, &data).unwrap();
        let tf = TransformStamped {
            header: Header {
                stamp: 1.0,
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            transform: Isometry3::identity(),
        };
        core.handle(
            &mut session,
            Input::Tf,
            &write_tf_message(&[tf]).unwrap(),
            now,
        )
        .unwrap();
        core.handle(&mut session, Input::Points, &cloud, now)
            .unwrap();
        core.flush(&mut session, now, true).unwrap();

        let s = core.stats();
        assert_eq!(s.malformed["/points"], 3, "{s:?}");
        assert_eq!(s.malformed["/tf"], 3, "{s:?}");
        assert_eq!(s.malformed["/tf_static"], 2, "{s:?}");
        assert_eq!(s.malformed["/collision"], 2, "{s:?}");
        assert!(
            s.last_errors["/tf"].contains("not a rigid transform"),
            "{s:?}"
        );
        assert_eq!(
            (s.clouds, s.sweeps, s.clouds_without_tf),
            (1, 0, 1),
            "{s:?}"
        );
        assert!(s.last_errors["/points"].contains("lidar"), "{s:?}");
        assert_eq!(s.poses, 1);
        let status = core.status(&session);
        assert_eq!(status["input"]["malformed"]["/tf"], 3);
        session.shutdown().unwrap();
    }

    #[test]
    fn bad_values_name_their_key() {
        assert!(NodeConfig::default().validate().is_ok());
        let c = NodeConfig {
            publish_rate_hz: 0.0,
            ..NodeConfig::default()
        };
        assert!(c.validate().unwrap_err().contains("publish_rate_hz"));
        let c = NodeConfig {
            domain_id: 300,
            ..NodeConfig::default()
        };
        assert!(c.validate().unwrap_err().contains("domain_id"));
        let c = NodeConfig {
            tf_wait_s: f64::NAN,
            ..NodeConfig::default()
        };
        assert!(c.validate().unwrap_err().contains("tf_wait_s"));
    }
}
