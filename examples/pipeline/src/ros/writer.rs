//! Writing ROS 2 bags: MCAP files with the `ros2` profile, `ros2msg` schemas and `cdr`
//! channels, as rosbag2 writes them (zstd-compressed chunks), optionally inside a rosbag2
//! directory with its `metadata.yaml`.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use forest_sim::{CollisionState, SimConfig, SimEvent, Simulator};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};

use super::msgs::{
    Header, TransformStamped, definitions, stamp_of, stamp_seconds, write_bool, write_tf_message,
};
use super::pointcloud2::{Datatype, PointField, write_point_cloud2};
use super::{Result, RosError};
use crate::recording::{RecordingSummary, RobotBoxes, Trajectory};

/// QoS of a latched topic (`/tf_static`: reliable, transient local, depth 1) as rosbag2
/// stores `offered_qos_profiles`, so that `ros2 bag play` latches it.
const LATCHED_QOS: &str = "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n  \
deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n    \
nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n    \
nsec: 4294967295\n  avoid_ros_namespace_conventions: false";

struct Channel {
    id: u16,
    type_name: String,
    qos: String,
    count: u64,
    sequence: u32,
}

/// A ROS 2 bag being written.
///
/// # Examples
/// ```no_run
/// use trav_pipeline::ros::{BagWriter, msgs};
///
/// let mut bag = BagWriter::create("out.mcap".as_ref()).unwrap();
/// bag.add_topic("/collision", msgs::definitions::bool(), None).unwrap();
/// bag.write("/collision", 12.5, &msgs::write_bool(true)).unwrap();
/// bag.finish().unwrap();
/// ```
pub struct BagWriter {
    file: PathBuf,
    dir: Option<PathBuf>,
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<String, Channel>,
    span: Option<(u64, u64)>,
}

fn ns(t: f64) -> Result<u64> {
    let (sec, nanosec) = stamp_of(t)?;
    u64::try_from(i64::from(sec) * 1_000_000_000 + i64::from(nanosec))
        .map_err(|_| RosError::Invalid(format!("log time {t} s is before the epoch")))
}

impl BagWriter {
    /// Creates a bag at `out`: a bare MCAP file if `out` ends in `.mcap`, else a rosbag2
    /// directory `out/` (new or empty) with `out/NAME_0.mcap` and, at [`finish`](Self::finish),
    /// `out/metadata.yaml`.
    ///
    /// # Errors
    /// The file or directory cannot be created.
    pub fn create(out: &Path) -> Result<Self> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| RosError::Io { path, source }
        };
        let is_file = out
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
        let (file, dir) = if is_file {
            if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
                std::fs::create_dir_all(parent).map_err(io(parent))?;
            }
            (out.to_path_buf(), None)
        } else {
            std::fs::create_dir_all(out).map_err(io(out))?;
            let name = out
                .file_name()
                .map_or_else(|| "bag".to_string(), |n| n.to_string_lossy().into_owned());
            (out.join(format!("{name}_0.mcap")), Some(out.to_path_buf()))
        };
        let f = File::create(&file).map_err(io(&file))?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("trav-pipeline ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(f))
            .map_err(|source| RosError::Mcap {
                path: file.clone(),
                source,
            })?;
        Ok(Self {
            file,
            dir,
            writer,
            channels: HashMap::new(),
            span: None,
        })
    }

    /// The MCAP file.
    pub fn file(&self) -> &Path {
        &self.file
    }

    fn mcap_err(&self) -> impl Fn(mcap::McapError) -> RosError + '_ {
        |source| RosError::Mcap {
            path: self.file.clone(),
            source,
        }
    }

    /// Adds `topic` of the type `(type name, definition)` ([`definitions`]), with rosbag2's
    /// `offered_qos_profiles` (`None`: the default QoS).
    ///
    /// # Errors
    /// A write failure.
    pub fn add_topic(
        &mut self,
        topic: &str,
        (type_name, definition): (&str, String),
        qos: Option<&str>,
    ) -> Result<()> {
        let schema = self
            .writer
            .add_schema(type_name, "ros2msg", definition.as_bytes())
            .map_err(self.mcap_err())?;
        let mut meta = BTreeMap::new();
        meta.insert(
            "offered_qos_profiles".to_string(),
            qos.unwrap_or_default().to_string(),
        );
        let id = self
            .writer
            .add_channel(schema, topic, "cdr", &meta)
            .map_err(self.mcap_err())?;
        self.channels.insert(
            topic.to_string(),
            Channel {
                id,
                type_name: type_name.to_string(),
                qos: qos.unwrap_or_default().to_string(),
                count: 0,
                sequence: 0,
            },
        );
        Ok(())
    }

    /// Writes one serialised message on `topic` at log time `time` (seconds).
    ///
    /// # Errors
    /// An unknown topic, a time before the epoch, a write failure.
    pub fn write(&mut self, topic: &str, time: f64, data: &[u8]) -> Result<()> {
        let log_time = ns(time)?;
        let Some(c) = self.channels.get_mut(topic) else {
            return Err(RosError::Invalid(format!("topic {topic} was not added")));
        };
        c.count += 1;
        c.sequence = c.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: c.id,
            sequence: c.sequence,
            log_time,
            publish_time: log_time,
        };
        self.span = Some(self.span.map_or((log_time, log_time), |(a, b)| {
            (a.min(log_time), b.max(log_time))
        }));
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|source| RosError::Mcap {
                path: self.file.clone(),
                source,
            })
    }

    /// Writes an MCAP metadata record.
    ///
    /// # Errors
    /// A write failure.
    pub fn write_metadata(&mut self, name: &str, values: BTreeMap<String, String>) -> Result<()> {
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata: values,
            })
            .map_err(self.mcap_err())
    }

    /// Finishes the MCAP file (summary, indexes) and, for a bag directory, writes its
    /// `metadata.yaml` (rosbag2 format version 5).
    ///
    /// # Errors
    /// A write failure.
    pub fn finish(mut self) -> Result<()> {
        self.writer.finish().map_err(self.mcap_err())?;
        let Some(dir) = &self.dir else {
            return Ok(());
        };
        let (start, end) = self.span.unwrap_or((0, 0));
        let total: u64 = self.channels.values().map(|c| c.count).sum();
        let mut topics: Vec<(&String, &Channel)> = self.channels.iter().collect();
        topics.sort_by_key(|(_, c)| c.id);
        let name = self
            .file
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        let mut y = format!(
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  \
             duration:\n    nanoseconds: {}\n  starting_time:\n    nanoseconds_since_epoch: {start}\n  \
             message_count: {total}\n  topics_with_message_count:\n",
            end - start
        );
        for (topic, c) in topics {
            y.push_str(&format!(
                "    - topic_metadata:\n        name: {topic}\n        type: {}\n        \
                 serialization_format: cdr\n        offered_qos_profiles: \"{}\"\n      \
                 message_count: {}\n",
                c.type_name,
                c.qos.replace('\n', "\\n"),
                c.count
            ));
        }
        y.push_str(&format!(
            "  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n    - {name}\n  \
             files:\n    - path: {name}\n      starting_time:\n        nanoseconds_since_epoch: {start}\n      \
             duration:\n        nanoseconds: {}\n      message_count: {total}\n",
            end - start
        ));
        let path = dir.join("metadata.yaml");
        std::fs::write(&path, y).map_err(|source| RosError::Io { path, source })
    }
}

/// Topics and frames of a simulated bag.
pub mod sim_names {
    /// The cloud topic.
    pub const POINTS: &str = "/points";
    /// The collision flag topic.
    pub const COLLISION: &str = "/collision";
    /// The fixed frame.
    pub const ODOM: &str = "odom";
    /// The robot frame.
    pub const BASE_LINK: &str = "base_link";
    /// The lidar frame.
    pub const LIDAR: &str = "lidar";
}

/// A pose sample rounded as a recording stores it (time to 1 µs, translation and quaternion
/// to 1e-9), so that a bag and a recording of one simulation carry the same poses.
fn as_recorded(time: f64, pose: &Isometry3<f64>) -> (f64, Isometry3<f64>) {
    let r = |v: f64, d: usize| -> f64 { format!("{v:.d$}").parse().unwrap_or(v) };
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    let rot = UnitQuaternion::from_quaternion(Quaternion::new(
        r(q.w, 9),
        r(q.i, 9),
        r(q.j, 9),
        r(q.k, 9),
    ));
    (
        r(time, 6),
        Isometry3::from_parts(Translation3::new(r(t.x, 9), r(t.y, 9), r(t.z, 9)), rot),
    )
}

/// The fields of a simulated cloud, Velodyne-style: `x y z intensity` float32, `time`
/// float32 seconds after the stamp, `return_number` uint8 (1 or 2), 24 bytes a point.
fn sim_fields() -> Vec<PointField> {
    let f = |name: &str, offset: u32, datatype: Datatype| PointField {
        name: name.into(),
        offset,
        datatype,
        count: 1,
    };
    vec![
        f("x", 0, Datatype::Float32),
        f("y", 4, Datatype::Float32),
        f("z", 8, Datatype::Float32),
        f("intensity", 12, Datatype::Float32),
        f("time", 16, Datatype::Float32),
        f("return_number", 20, Datatype::Uint8),
    ]
}

const SIM_POINT_STEP: u32 = 24;

/// Writes the simulator's data as a ROS 2 bag.
struct SimBag {
    bag: BagWriter,
    extrinsic: Isometry3<f64>,
    trajectory: Trajectory,
    pending: Vec<forest_sim::Sweep>,
    summary: RecordingSummary,
    in_collision: bool,
}

impl SimBag {
    /// The cloud of `sweep` in the lidar frame at each point's time.
    fn write_sweep(&mut self, sweep: &forest_sim::Sweep) -> Result<()> {
        let (sec, nanosec) = stamp_of(sweep.start_time)?;
        let stamp = stamp_seconds(sec, nanosec);
        let mut data = Vec::with_capacity(sweep.points.len() * SIM_POINT_STEP as usize);
        let mut cache: Option<(f64, Isometry3<f64>)> = None;
        let mut latest = stamp;
        for p in &sweep.points {
            let inverse = match cache {
                Some((t, inv)) if t == p.time => inv,
                _ => {
                    // Beyond the last pose the end pose is held, as the reader does.
                    let pose = self
                        .trajectory
                        .at(p.time, f64::INFINITY)
                        .unwrap_or_else(Isometry3::identity);
                    let inv = (pose * self.extrinsic).inverse();
                    cache = Some((p.time, inv));
                    inv
                }
            };
            latest = latest.max(p.time);
            let s = inverse * Point3::from(p.position.coords);
            for v in [
                s.x as f32,
                s.y as f32,
                s.z as f32,
                p.intensity,
                (p.time - stamp) as f32,
            ] {
                data.extend_from_slice(&v.to_le_bytes());
            }
            data.extend_from_slice(&[p.return_number, 0, 0, 0]);
        }
        let header = Header {
            stamp,
            frame_id: sim_names::LIDAR.into(),
        };
        let msg = write_point_cloud2(&header, &sim_fields(), SIM_POINT_STEP, &data)?;
        self.bag.write(sim_names::POINTS, latest, &msg)?;
        self.summary.sweeps += 1;
        self.summary.points += sweep.points.len();
        self.summary.second_returns += sweep.second_returns();
        Ok(())
    }

    fn flush(&mut self, until: f64) -> Result<()> {
        let ready = |s: &forest_sim::Sweep| s.points.iter().all(|p| p.time <= until);
        while self.pending.first().is_some_and(ready) {
            let s = self.pending.remove(0);
            self.write_sweep(&s)?;
        }
        Ok(())
    }

    fn write_pose(&mut self, time: f64, pose: &Isometry3<f64>, collision: bool) -> Result<()> {
        let (time, pose) = as_recorded(time, pose);
        if self.trajectory.times.last().is_some_and(|&t| time <= t) {
            return Err(RosError::Invalid(format!(
                "pose sample time {time} is not after the previous one"
            )));
        }
        if self.trajectory.times.is_empty() {
            let mount = TransformStamped {
                header: Header {
                    stamp: time,
                    frame_id: sim_names::BASE_LINK.into(),
                },
                child_frame_id: sim_names::LIDAR.into(),
                transform: self.extrinsic,
            };
            self.bag
                .write("/tf_static", time, &write_tf_message(&[mount])?)?;
        }
        self.trajectory.times.push(time);
        self.trajectory.poses.push(pose);
        // Sweeps that end before this sample have every pose they need now.
        self.flush(time)?;
        let tf = TransformStamped {
            header: Header {
                stamp: time,
                frame_id: sim_names::ODOM.into(),
            },
            child_frame_id: sim_names::BASE_LINK.into(),
            transform: pose,
        };
        self.bag.write("/tf", time, &write_tf_message(&[tf])?)?;
        self.bag
            .write(sim_names::COLLISION, time, &write_bool(collision))?;
        self.summary.pose_samples += 1;
        if collision {
            self.summary.collision_samples += 1;
            if !self.in_collision {
                self.summary.collision_events += 1;
            }
        }
        self.in_collision = collision;
        Ok(())
    }
}

fn box_text(b: &colmap::RobotBox) -> String {
    [b.min, b.max]
        .iter()
        .flatten()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// Simulates `config` (the operator driving for `config.duration_s`) and writes it as a ROS 2
/// bag at `out` ([`BagWriter::create`]): `/points` (`sensor_msgs/msg/PointCloud2` in the
/// `lidar` frame, stamp = sweep start, per-point `time` float32 seconds after it), `/tf`
/// (`odom` → `base_link` at every pose sample, the estimated drifting pose), `/tf_static`
/// (`base_link` → `lidar`, the mount), `/collision` (`std_msgs/msg/Bool` at every pose
/// sample), and the robot boxes as the MCAP metadata record
/// [`ROBOT_METADATA`](super::bag::ROBOT_METADATA). No ground truth is written (a bag has no
/// place for labels).
///
/// # Errors
/// The simulator's configuration errors, and write failures naming the file.
pub fn write_simulation_bag(config: &SimConfig, out: &Path) -> Result<RecordingSummary> {
    let sim =
        Simulator::new(config.clone()).map_err(|e| RosError::Invalid(format!("simulator: {e}")))?;
    let mut bag = BagWriter::create(out)?;
    bag.add_topic(sim_names::POINTS, definitions::point_cloud2(), None)?;
    bag.add_topic("/tf", definitions::tf_message(), None)?;
    bag.add_topic("/tf_static", definitions::tf_message(), Some(LATCHED_QOS))?;
    bag.add_topic(sim_names::COLLISION, definitions::bool(), None)?;
    let boxes = RobotBoxes::of_simulation(&config.robot);
    bag.write_metadata(
        super::bag::ROBOT_METADATA,
        BTreeMap::from([
            ("robot_box".to_string(), box_text(&boxes.robot_box)),
            ("collision_box".to_string(), box_text(&boxes.collision_box)),
        ]),
    )?;
    let mut w = SimBag {
        bag,
        extrinsic: config.lidar.extrinsic(),
        trajectory: Trajectory::default(),
        pending: Vec::new(),
        summary: RecordingSummary::default(),
        in_collision: false,
    };
    let mut events = sim.events();
    for event in events.by_ref() {
        match event {
            SimEvent::Pose(p) => w.write_pose(
                p.time,
                &p.estimated,
                p.collision == CollisionState::Collision,
            )?,
            SimEvent::Sweep(s) => w.pending.push(s),
        }
    }
    w.flush(f64::INFINITY)?;
    let mut summary = w.summary;
    summary.distance_m = events.simulator().distance_driven();
    summary.duration_s = match (w.trajectory.times.first(), w.trajectory.times.last()) {
        (Some(a), Some(b)) => b - a,
        _ => 0.0,
    };
    w.bag.finish()?;
    Ok(summary)
}
