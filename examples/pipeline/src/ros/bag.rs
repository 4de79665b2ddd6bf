//! Reading ROS 2 bags (MCAP storage, CDR messages): a bare `.mcap` file or a rosbag2 bag
//! directory (`metadata.yaml` and its `.mcap` files), streamed message by message.
//!
//! [`Bag::open`] reads the bag once: the topics and their counts, the whole tf tree (or the
//! odometry), the collision flags and the frames of the clouds (headers only: no cloud is
//! decoded). [`BagSource`] then streams the clouds in a second pass, one at a time.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use colmap::RobotBox;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::{Deserialize, Serialize};
use voxmap::Ray;

use super::cdr::CdrReader;
use super::deskew::deskew;
use super::msgs::{Header, read_bool, read_odometry, read_tf_message};
use super::pointcloud2::{FieldNames, PointCloud2};
use super::tf::TfBuffer;
use super::{Result, RosError};
use crate::recording::RobotBoxes;
use crate::source::{Event, Source};

/// The type name of point clouds.
pub const POINT_CLOUD2: &str = "sensor_msgs/msg/PointCloud2";
/// The type name of tf messages.
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
/// The type name of odometry.
pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
/// The type name of the collision flag.
pub const BOOL: &str = "std_msgs/msg/Bool";
/// The name of the MCAP metadata record that carries the robot boxes of a bag this crate
/// wrote (`robot_box`, `collision_box`: six comma-separated numbers each).
pub const ROBOT_METADATA: &str = "trav_pipeline.robot";

/// No MCAP record may be longer than this (an absurd length is an error, not an allocation).
const RECORD_LIMIT: usize = 1 << 30;
/// Nor longer than this many times its file (at least 1 MiB of it): a record beyond the file
/// can only come out of a compressed chunk, and lidar data compresses a few times, not 64.
/// The reader allocates a record's claimed length before reading it, so a length field
/// mutated within the 1 GiB limit would otherwise allocate up to 1 GiB for a small file.
const RECORD_FILE_RATIO: usize = 64;
/// Pose samples a plan may hold at `bag.pose_rate_hz` (80 MB; 27 hours at 100 Hz): a span
/// beyond it comes from a stamp far off, not from a recording.
const MAX_POSE_SAMPLES: f64 = 1e7;

/// Which topics, frames and fields of a bag the pipeline reads (`[bag]` of the run config;
/// docs/reference/bags.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BagConfig {
    /// The `sensor_msgs/msg/PointCloud2` topic; empty: the bag's only one.
    pub points_topic: String,
    /// The `tf2_msgs/msg/TFMessage` topic of time-stamped transforms.
    pub tf_topic: String,
    /// The `tf2_msgs/msg/TFMessage` topic of static transforms.
    pub tf_static_topic: String,
    /// A `nav_msgs/msg/Odometry` topic giving `header.frame_id` → `child_frame_id` (the robot
    /// in the fixed frame), added to the tf tree; empty: poses from the tf topics only.
    pub odometry_topic: String,
    /// The `std_msgs/msg/Bool` collision-flag topic (true: the robot is in collision; held
    /// until the next message, at its log time); empty: no flags (all free).
    pub collision_topic: String,
    /// The world frame of the pipeline (`odom` or `map`).
    pub fixed_frame: String,
    /// The robot's frame (the robot boxes are in it).
    pub base_frame: String,
    /// The lidar's frame; empty: the clouds' `header.frame_id`.
    pub sensor_frame: String,
    /// Pose samples of base_link per second; 0: one at every stamp of the dynamic transforms
    /// between the fixed and the base frame.
    pub pose_rate_hz: f64,
    /// A transform's end pose is held this long beyond its first and last stamp, seconds
    /// (points further out are skipped).
    pub time_tolerance_s: f64,
    /// The cloud's field names.
    pub fields: FieldNames,
    /// The robot boxes in base_frame; `None`: those a bag written by this crate carries, else
    /// the defaults (the paper's, the simulator's).
    pub robot: Option<RobotBoxes>,
}

impl Default for BagConfig {
    fn default() -> Self {
        Self {
            points_topic: String::new(),
            tf_topic: "/tf".into(),
            tf_static_topic: "/tf_static".into(),
            odometry_topic: String::new(),
            collision_topic: "/collision".into(),
            fixed_frame: "odom".into(),
            base_frame: "base_link".into(),
            sensor_frame: String::new(),
            pose_rate_hz: 0.0,
            time_tolerance_s: 0.05,
            fields: FieldNames::default(),
            robot: None,
        }
    }
}

/// The `.mcap` files of a bag: the file itself, or those `metadata.yaml` lists
/// (`relative_file_paths`), or every `*.mcap` of the directory in name order.
///
/// # Errors
/// A missing path, or a directory without `.mcap` files.
pub fn bag_files(path: &Path) -> Result<Vec<PathBuf>> {
    let bag_err = |m: &str| RosError::Bag {
        path: path.to_path_buf(),
        message: m.to_string(),
    };
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    if !path.is_dir() {
        return Err(bag_err("no such bag (a .mcap file or a rosbag2 directory)"));
    }
    let meta = path.join("metadata.yaml");
    if meta.is_file() {
        let text = std::fs::read_to_string(&meta).map_err(|source| RosError::Io {
            path: meta.clone(),
            source,
        })?;
        if let Some(storage) = yaml_value(&text, "storage_identifier")
            && storage != "mcap"
        {
            return Err(RosError::Bag {
                path: meta,
                message: format!(
                    "storage_identifier `{storage}`: only mcap bags are read (convert with `ros2 bag convert`)"
                ),
            });
        }
        let files = yaml_list(&text, "relative_file_paths");
        if !files.is_empty() {
            let files: Vec<PathBuf> = files.iter().map(|f| path.join(f)).collect();
            if let Some(missing) = files.iter().find(|f| !f.is_file()) {
                return Err(RosError::Bag {
                    path: meta,
                    message: format!("lists {}, which does not exist", missing.display()),
                });
            }
            return Ok(files);
        }
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|source| RosError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(bag_err("directory holds no .mcap file"));
    }
    Ok(files)
}

/// The scalar of `key:` anywhere in a YAML text (first match, quotes trimmed).
fn yaml_value(text: &str, key: &str) -> Option<String> {
    text.lines().find_map(|l| {
        let v = l.trim().strip_prefix(key)?.strip_prefix(':')?;
        Some(v.trim().trim_matches(['\'', '"']).to_string())
    })
}

/// The items of the block list `key:` (`- item` lines below it).
fn yaml_list(text: &str, key: &str) -> Vec<String> {
    let mut lines = text.lines().skip_while(|l| l.trim() != format!("{key}:"));
    lines.next();
    lines
        .map(str::trim)
        .take_while(|l| l.starts_with("- "))
        .map(|l| l[2..].trim().trim_matches(['\'', '"']).to_string())
        .collect()
}

/// One message of a bag, owned.
#[derive(Clone, Debug)]
pub struct BagMessage {
    /// The file it is in.
    pub file: PathBuf,
    /// Its topic.
    pub topic: String,
    /// The topic's type (schema name).
    pub type_name: String,
    /// The channel's message encoding.
    pub encoding: String,
    /// Index on its topic, from 0.
    pub index: usize,
    /// Log time, nanoseconds.
    pub log_time: u64,
    /// The serialised message.
    pub data: Vec<u8>,
}

impl BagMessage {
    /// `err` about this message.
    pub fn error(&self, err: RosError) -> RosError {
        RosError::Message {
            file: self.file.clone(),
            topic: self.topic.clone(),
            index: self.index,
            source: Box::new(err),
        }
    }
}

/// Whether every length-prefixed field of an MCAP schema, channel or metadata record fits in
/// the bytes left of `data` (strings and byte arrays: a u32 length; maps: a u32 byte length
/// of string pairs). Other records have no length field to check.
fn lengths_fit(opcode: u8, data: &[u8]) -> bool {
    use mcap::records::op;
    fn take<'a>(b: &mut &'a [u8], n: usize) -> Option<&'a [u8]> {
        if n > b.len() {
            return None;
        }
        let (head, rest) = b.split_at(n);
        *b = rest;
        Some(head)
    }
    fn len32(b: &mut &[u8]) -> Option<usize> {
        let raw = take(b, 4)?;
        Some(u32::from_le_bytes([raw[0], raw[1], raw[2], raw[3]]) as usize)
    }
    fn bytes(b: &mut &[u8]) -> Option<()> {
        let n = len32(b)?;
        take(b, n).map(|_| ())
    }
    fn map(b: &mut &[u8]) -> Option<()> {
        let n = len32(b)?;
        let mut inner = take(b, n)?;
        while !inner.is_empty() {
            bytes(&mut inner)?;
            bytes(&mut inner)?;
        }
        Some(())
    }
    let mut b = data;
    let fits = match opcode {
        op::SCHEMA => take(&mut b, 2)
            .and_then(|_| bytes(&mut b))
            .and_then(|_| bytes(&mut b))
            .and_then(|_| bytes(&mut b)),
        op::CHANNEL => take(&mut b, 4)
            .and_then(|_| bytes(&mut b))
            .and_then(|_| bytes(&mut b))
            .and_then(|_| map(&mut b)),
        op::METADATA => bytes(&mut b).and_then(|_| map(&mut b)),
        _ => Some(()),
    };
    fits.is_some()
}

/// One step of the MCAP reader, owned (so that a panic inside the reader stays contained).
enum Step {
    /// The file ended.
    End,
    /// The reader failed.
    Failed(mcap::McapError),
    /// The reader wants this many more bytes.
    Read(usize),
    /// A record: opcode and body.
    Record(u8, Vec<u8>),
}

/// The messages of a bag's files in file order, read with bounded memory.
struct Messages {
    files: Vec<PathBuf>,
    next_file: usize,
    current: Option<(File, LinearReader)>,
    /// schema id → (name, encoding), per file.
    schemas: HashMap<u16, (String, String)>,
    /// channel id → (topic, schema id, message encoding), per file.
    channels: HashMap<u16, (String, u16, String)>,
    counts: HashMap<String, usize>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Only messages of these topics are returned (all when `None`).
    only: Option<BTreeSet<String>>,
}

impl Messages {
    fn new(files: Vec<PathBuf>, only: Option<BTreeSet<String>>) -> Self {
        Self {
            files,
            next_file: 0,
            current: None,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            counts: HashMap::new(),
            metadata: Vec::new(),
            only,
        }
    }

    fn file(&self) -> PathBuf {
        self.files[self.next_file.saturating_sub(1)].clone()
    }

    fn next_message(&mut self) -> Result<Option<BagMessage>> {
        loop {
            if self.current.is_none() {
                let Some(path) = self.files.get(self.next_file) else {
                    return Ok(None);
                };
                let file = File::open(path).map_err(|source| RosError::Io {
                    path: path.clone(),
                    source,
                })?;
                let file_len = file.metadata().map_or(0, |m| m.len());
                let limit = usize::try_from(file_len)
                    .unwrap_or(usize::MAX)
                    .max(1 << 20)
                    .saturating_mul(RECORD_FILE_RATIO)
                    .min(RECORD_LIMIT);
                let reader = LinearReader::new_with_options(
                    LinearReaderOptions::default().with_record_length_limit(limit),
                );
                self.current = Some((file, reader));
                self.next_file += 1;
                self.schemas.clear();
                self.channels.clear();
            }
            let path = self.file();
            let mcap_err = |source| RosError::Mcap {
                path: path.clone(),
                source,
            };
            let Some((file, reader)) = self.current.as_mut() else {
                continue;
            };
            // mcap 0.26's reader panics on some malformed chunks (in debug builds: a record
            // longer than what is left of its uncompressed chunk underflows a subtraction;
            // release builds wrap and read on). Its calls are isolated here and a panic is an
            // error naming the file; the reader is not used again after one.
            let step = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                match reader.next_event() {
                    None => Step::End,
                    Some(Err(e)) => Step::Failed(e),
                    Some(Ok(LinearReadEvent::ReadRequest(n))) => Step::Read(n),
                    Some(Ok(LinearReadEvent::Record { data, opcode })) => {
                        Step::Record(opcode, data.to_vec())
                    }
                }
            }));
            let (opcode, data) = match step {
                Err(panic) => {
                    self.current = None;
                    let why = panic
                        .downcast_ref::<&str>()
                        .map(|s| s.to_string())
                        .or_else(|| panic.downcast_ref::<String>().cloned())
                        .unwrap_or_default();
                    return Err(RosError::Bag {
                        path,
                        message: format!(
                            "MCAP: a malformed record or chunk made the mcap reader fail ({why})"
                        ),
                    });
                }
                Ok(Step::End) => {
                    self.current = None;
                    continue;
                }
                Ok(Step::Failed(e)) => return Err(mcap_err(e)),
                Ok(Step::Read(n)) => {
                    let buf = reader.insert(n);
                    let k = file.read(buf).map_err(|source| RosError::Io {
                        path: path.clone(),
                        source,
                    })?;
                    reader.notify_read(k);
                    continue;
                }
                Ok(Step::Record(opcode, data)) => (opcode, data),
            };
            // Only the records read below are parsed: the parser allocates what a record's
            // count fields claim before checking them against the record's length, so a
            // corrupt index or statistics record (never used here) would allocate gigabytes
            // (found by `fuzz_bag_mcap`: 1.9 GB for a 13 kB file).
            use mcap::records::op;
            if ![op::SCHEMA, op::CHANNEL, op::MESSAGE, op::METADATA].contains(&opcode) {
                continue;
            }
            // Nor is a record whose length fields claim more than it holds (the parser would
            // allocate them first: a schema's data length of 1.9·10^9 in the same fuzz input).
            if !lengths_fit(opcode, &data) {
                return Err(RosError::Bag {
                    path,
                    message: format!(
                        "MCAP: a length field of a record (opcode {opcode:#04x}, {} bytes) \
                         claims more than the record holds",
                        data.len()
                    ),
                });
            }
            match mcap::parse_record(opcode, &data).map_err(mcap_err)? {
                mcap::records::Record::Schema { header, .. } => {
                    self.schemas
                        .insert(header.id, (header.name, header.encoding));
                }
                mcap::records::Record::Channel(c) => {
                    self.channels
                        .insert(c.id, (c.topic, c.schema_id, c.message_encoding));
                }
                mcap::records::Record::Metadata(m) => self.metadata.push((m.name, m.metadata)),
                mcap::records::Record::Message { header, data } => {
                    let Some((topic, schema_id, encoding)) = self.channels.get(&header.channel_id)
                    else {
                        return Err(RosError::Bag {
                            path,
                            message: format!(
                                "message on channel {} before its channel record",
                                header.channel_id
                            ),
                        });
                    };
                    let count = self.counts.entry(topic.clone()).or_insert(0);
                    let index = *count;
                    *count += 1;
                    if self.only.as_ref().is_some_and(|o| !o.contains(topic)) {
                        continue;
                    }
                    let type_name = self
                        .schemas
                        .get(schema_id)
                        .map_or_else(String::new, |(n, _)| n.clone());
                    return Ok(Some(BagMessage {
                        file: path,
                        topic: topic.clone(),
                        type_name,
                        encoding: encoding.clone(),
                        index,
                        log_time: header.log_time,
                        data: data.into_owned(),
                    }));
                }
                _ => {}
            }
        }
    }
}

/// A topic of a bag.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicInfo {
    /// Name.
    pub topic: String,
    /// Type (schema name; empty without a schema).
    pub type_name: String,
    /// Message encoding (`cdr`).
    pub encoding: String,
    /// Messages.
    pub count: usize,
    /// First and last log time, seconds.
    pub span: (f64, f64),
    /// For point clouds: the frames of their headers.
    pub frames: BTreeSet<String>,
}

/// A bag, read once: topics, tf tree, collision flags (the clouds stay on disk).
#[derive(Clone, Debug)]
pub struct Bag {
    /// The path given (file or directory).
    pub path: PathBuf,
    /// Its `.mcap` files.
    pub files: Vec<PathBuf>,
    /// Every topic, sorted by name.
    pub topics: Vec<TopicInfo>,
    /// The tf tree (and the odometry, as an edge).
    pub tf: TfBuffer,
    /// The collision flags: (log time, flag), in time order.
    pub collisions: Vec<(f64, bool)>,
    /// The robot boxes the bag carries (bags this crate wrote).
    pub robot: Option<RobotBoxes>,
    /// The configuration.
    pub config: BagConfig,
}

fn seconds(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

fn parse_box(s: &str) -> Option<RobotBox> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse().ok())
        .collect::<Option<_>>()?;
    (v.len() == 6 && v.iter().all(|x| x.is_finite()))
        .then(|| RobotBox::new([v[0], v[1], v[2]], [v[3], v[4], v[5]]))
}

impl Bag {
    /// Reads the bag at `path` once (see the module docs).
    ///
    /// # Errors
    /// An unreadable or malformed file, a malformed tf / odometry / collision message or
    /// cloud header (naming the file, topic and message index), a tf tree with conflicts.
    pub fn open(path: &Path, config: &BagConfig) -> Result<Self> {
        let files = bag_files(path)?;
        let mut msgs = Messages::new(files.clone(), None);
        let mut topics: BTreeMap<String, TopicInfo> = BTreeMap::new();
        let mut tf = TfBuffer::new(config.time_tolerance_s);
        let mut collisions = Vec::new();
        let check_type = |m: &BagMessage, want: &str| -> Result<()> {
            if m.type_name != want || m.encoding != "cdr" {
                return Err(m.error(RosError::Invalid(format!(
                    "type {} ({}), expected {want} (cdr)",
                    m.type_name, m.encoding
                ))));
            }
            Ok(())
        };
        while let Some(m) = msgs.next_message()? {
            let t = seconds(m.log_time);
            let info = topics.entry(m.topic.clone()).or_insert_with(|| TopicInfo {
                topic: m.topic.clone(),
                type_name: m.type_name.clone(),
                encoding: m.encoding.clone(),
                count: 0,
                span: (t, t),
                frames: BTreeSet::new(),
            });
            info.count += 1;
            info.span = (info.span.0.min(t), info.span.1.max(t));
            let topic = m.topic.as_str();
            if topic == config.tf_topic || topic == config.tf_static_topic {
                check_type(&m, TF_MESSAGE)?;
                let is_static = topic == config.tf_static_topic;
                for t in read_tf_message(&m.data).map_err(|e| m.error(e))? {
                    tf.insert(&t, is_static).map_err(|e| m.error(e))?;
                }
            } else if !config.odometry_topic.is_empty() && topic == config.odometry_topic {
                check_type(&m, ODOMETRY)?;
                let t = read_odometry(&m.data).map_err(|e| m.error(e))?;
                tf.insert(&t, false).map_err(|e| m.error(e))?;
            } else if !config.collision_topic.is_empty() && topic == config.collision_topic {
                check_type(&m, BOOL)?;
                collisions.push((t, read_bool(&m.data).map_err(|e| m.error(e))?));
            } else if m.type_name == POINT_CLOUD2 && m.encoding == "cdr" {
                let header = CdrReader::new(&m.data)
                    .and_then(|mut r| Header::read(&mut r))
                    .map_err(|e| m.error(e))?;
                if !info.frames.contains(&header.frame_id) {
                    info.frames.insert(header.frame_id);
                }
            }
        }
        collisions.sort_by(|a: &(f64, bool), b| a.0.total_cmp(&b.0));
        let robot = msgs
            .metadata
            .iter()
            .find(|(name, _)| name == ROBOT_METADATA)
            .and_then(|(_, m)| {
                Some(RobotBoxes {
                    robot_box: parse_box(m.get("robot_box")?)?,
                    collision_box: parse_box(m.get("collision_box")?)?,
                })
            });
        Ok(Self {
            path: path.to_path_buf(),
            files,
            topics: topics.into_values().collect(),
            tf,
            collisions,
            robot,
            config: config.clone(),
        })
    }

    /// The topic named `name`.
    pub fn topic(&self, name: &str) -> Option<&TopicInfo> {
        self.topics.iter().find(|t| t.topic == name)
    }

    /// Every message of the bag, in file order (log-time order within a file rosbag2 or this
    /// crate wrote), read one at a time: for replaying a bag elsewhere (over DDS in the node's
    /// test).
    pub fn messages(&self) -> impl Iterator<Item = Result<BagMessage>> + use<> {
        let mut messages = Messages::new(self.files.clone(), None);
        let mut failed = false;
        std::iter::from_fn(move || {
            if failed {
                return None;
            }
            let next = messages.next_message().transpose();
            failed = matches!(next, Some(Err(_)));
            next
        })
    }

    /// First and last log time of the bag, seconds.
    pub fn span(&self) -> (f64, f64) {
        self.topics
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |s, t| {
                (s.0.min(t.span.0), s.1.max(t.span.1))
            })
    }

    fn error(&self, message: String) -> RosError {
        RosError::Bag {
            path: self.path.clone(),
            message,
        }
    }

    fn listing(&self) -> String {
        if self.topics.is_empty() {
            return "the bag has no messages".into();
        }
        let list: Vec<String> = self
            .topics
            .iter()
            .map(|t| format!("{} ({})", t.topic, t.type_name))
            .collect();
        format!("the bag has {}", list.join(", "))
    }

    /// What the pipeline reads from the bag: the cloud topic and frame, the pose chain and
    /// its samples, the collision topic.
    ///
    /// # Errors
    /// A missing topic (the message names it and lists the bag's topics), several cloud
    /// topics without `points_topic`, or frames the tf tree does not connect (listing the
    /// frames found).
    pub fn plan(&self) -> Result<Plan> {
        let c = &self.config;
        let clouds: Vec<&TopicInfo> = self
            .topics
            .iter()
            .filter(|t| t.type_name == POINT_CLOUD2)
            .collect();
        let points = if c.points_topic.is_empty() {
            match clouds.as_slice() {
                [one] => *one,
                [] => {
                    return Err(self.error(format!("no {POINT_CLOUD2} topic ({})", self.listing())));
                }
                many => {
                    let names: Vec<&str> = many.iter().map(|t| t.topic.as_str()).collect();
                    return Err(self.error(format!(
                        "{} {POINT_CLOUD2} topics ({}): set bag.points_topic",
                        many.len(),
                        names.join(", ")
                    )));
                }
            }
        } else {
            let Some(t) = self.topic(&c.points_topic) else {
                return Err(self.error(format!(
                    "no topic {} (bag.points_topic; {})",
                    c.points_topic,
                    self.listing()
                )));
            };
            if t.type_name != POINT_CLOUD2 {
                return Err(self.error(format!(
                    "topic {} is {}, not {POINT_CLOUD2}",
                    t.topic, t.type_name
                )));
            }
            t
        };
        let sensor_frame = if c.sensor_frame.is_empty() {
            match points.frames.iter().collect::<Vec<_>>().as_slice() {
                [one] => (*one).clone(),
                [] => return Err(self.error(format!("topic {} has no cloud", points.topic))),
                many => {
                    return Err(self.error(format!(
                        "the clouds of {} are in {} frames ({}): set bag.sensor_frame",
                        points.topic,
                        many.len(),
                        many.iter()
                            .map(|s| s.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )));
                }
            }
        } else {
            c.sensor_frame.clone()
        };
        let pose_topic = if c.odometry_topic.is_empty() {
            c.tf_topic.clone()
        } else {
            c.odometry_topic.clone()
        };
        if self.topic(&pose_topic).is_none() {
            let key = if c.odometry_topic.is_empty() {
                "bag.tf_topic"
            } else {
                "bag.odometry_topic"
            };
            return Err(self.error(format!("no topic {pose_topic} ({key}; {})", self.listing())));
        }
        if !c.collision_topic.is_empty() && self.topic(&c.collision_topic).is_none() {
            return Err(self.error(format!(
                "no topic {} (bag.collision_topic; set it to \"\" to run without collision flags; {})",
                c.collision_topic,
                self.listing()
            )));
        }
        let connected = |target: &str, source: &str| -> Result<()> {
            self.tf.chain(target, source).map(|_| ()).map_err(|_| {
                self.error(format!(
                    "tf does not connect `{target}` and `{source}` (frames found: {})",
                    self.tf.frames().join(", ")
                ))
            })
        };
        connected(&c.fixed_frame, &c.base_frame)?;
        connected(&c.fixed_frame, &sensor_frame)?;
        let stamps = self.tf.chain_stamps(&c.fixed_frame, &c.base_frame)?;
        let Some((first, last)) = self.tf.chain_span(&c.fixed_frame, &c.base_frame)? else {
            return Err(self.error(format!(
                "`{}` → `{}` is static: no pose stream",
                c.fixed_frame, c.base_frame
            )));
        };
        let pose_times: Vec<f64> = if c.pose_rate_hz > 0.0 {
            // The span in f64 seconds near 1.7e9 is off by up to 0.24 µs: a sample at the
            // last stamp counts.
            let samples = ((last - first) * c.pose_rate_hz + 1e-6).floor();
            if !samples.is_finite() || samples >= MAX_POSE_SAMPLES {
                return Err(self.error(format!(
                    "bag.pose_rate_hz = {} over the tf span {first:.6}–{last:.6} s of `{}` → \
                     `{}` gives {samples:.0} pose samples, more than {MAX_POSE_SAMPLES:.0}: a \
                     stamp is far off (or lower bag.pose_rate_hz)",
                    c.pose_rate_hz, c.fixed_frame, c.base_frame
                )));
            }
            let n = samples as usize;
            (0..=n).map(|i| first + i as f64 / c.pose_rate_hz).collect()
        } else {
            stamps
                .into_iter()
                .filter(|&t| t >= first && t <= last)
                .collect()
        };
        Ok(Plan {
            points_topic: points.topic.clone(),
            point_clouds: points.count,
            sensor_frame,
            pose_topic,
            pose_times,
            collision_topic: (!c.collision_topic.is_empty()).then(|| c.collision_topic.clone()),
            robot: c.robot.or(self.robot).unwrap_or_default(),
        })
    }

    /// The collision flag at `t`: the last flag at or before it (free before the first).
    pub fn collision_at(&self, t: f64) -> bool {
        let i = self.collisions.partition_point(|&(ct, _)| ct <= t + 1e-6);
        i > 0 && self.collisions[i - 1].1
    }

    /// A `ros2 bag info`-like description: files, span, topics with types and counts, the tf
    /// tree, and what the pipeline uses (or why it cannot).
    pub fn info(&self) -> String {
        let mut s = String::new();
        let (t0, t1) = self.span();
        let bytes: u64 = self
            .files
            .iter()
            .filter_map(|f| std::fs::metadata(f).ok())
            .map(|m| m.len())
            .sum();
        s.push_str(&format!(
            "bag:        {} ({} file{}, {bytes} bytes)\n",
            self.path.display(),
            self.files.len(),
            if self.files.len() == 1 { "" } else { "s" }
        ));
        let total: usize = self.topics.iter().map(|t| t.count).sum();
        if total > 0 {
            s.push_str(&format!(
                "duration:   {:.3} s ({t0:.6} – {t1:.6})\n",
                t1 - t0
            ));
        }
        s.push_str(&format!("messages:   {total}\ntopics:\n"));
        for t in &self.topics {
            let frames = if t.frames.is_empty() {
                String::new()
            } else {
                format!(
                    " frame {}",
                    t.frames.iter().cloned().collect::<Vec<_>>().join(", ")
                )
            };
            s.push_str(&format!(
                "  {:<24} {:<32} {:>7} msgs  {}{frames}\n",
                t.topic, t.type_name, t.count, t.encoding
            ));
        }
        s.push_str("tf tree:\n");
        for (parent, child, is_static, n) in self.tf.edges() {
            let kind = if is_static {
                "static".to_string()
            } else {
                format!("{n} stamps")
            };
            s.push_str(&format!("  {parent} → {child} ({kind})\n"));
        }
        s.push_str("pipeline:\n");
        match self.plan() {
            Ok(p) => {
                s.push_str(&format!(
                    "  points:     {} ({} clouds, frame {})\n",
                    p.points_topic, p.point_clouds, p.sensor_frame
                ));
                let (a, b) = (
                    p.pose_times.first().copied().unwrap_or(f64::NAN),
                    p.pose_times.last().copied().unwrap_or(f64::NAN),
                );
                s.push_str(&format!(
                    "  poses:      {} in {} from {} ({} samples, {a:.6} – {b:.6})\n",
                    self.config.base_frame,
                    self.config.fixed_frame,
                    p.pose_topic,
                    p.pose_times.len()
                ));
                match &p.collision_topic {
                    Some(t) => s.push_str(&format!(
                        "  collisions: {t} ({} of {} flags true)\n",
                        self.collisions.iter().filter(|c| c.1).count(),
                        self.collisions.len()
                    )),
                    None => s.push_str("  collisions: none (bag.collision_topic is empty)\n"),
                }
                let f = |b: &RobotBox| {
                    format!(
                        "[{}, {}, {}, {}, {}, {}]",
                        b.min[0], b.min[1], b.min[2], b.max[0], b.max[1], b.max[2]
                    )
                };
                let from = if self.config.robot.is_some() {
                    "bag.robot"
                } else if self.robot.is_some() {
                    "the bag's metadata"
                } else {
                    "defaults"
                };
                s.push_str(&format!(
                    "  robot:      robot_box {} collision_box {} ({from})\n",
                    f(&p.robot.robot_box),
                    f(&p.robot.collision_box)
                ));
            }
            Err(e) => s.push_str(&format!("  cannot run: {e}\n")),
        }
        s
    }
}

/// What the pipeline reads from a bag ([`Bag::plan`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The cloud topic.
    pub points_topic: String,
    /// Clouds on it.
    pub point_clouds: usize,
    /// The lidar frame.
    pub sensor_frame: String,
    /// The topic the poses come from (tf or odometry).
    pub pose_topic: String,
    /// The times of the pose samples, seconds.
    pub pose_times: Vec<f64>,
    /// The collision topic, if any.
    pub collision_topic: Option<String>,
    /// The robot boxes.
    pub robot: RobotBoxes,
}

/// Counts of a [`BagSource`]'s points so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BagStats {
    /// Clouds read.
    pub clouds: usize,
    /// Points turned into rays.
    pub points: usize,
    /// Points skipped for a NaN / infinite coordinate or time.
    pub non_finite: usize,
    /// Points skipped for a time outside the tf data.
    pub outside_tf: usize,
}

/// A bag as the pipeline's event stream: base_link poses (with the collision flag) at the
/// plan's pose times, and one sweep per cloud with every point moved into the fixed frame at
/// its own time (deskewed); a sweep's time is its latest point's. Clouds are read and decoded
/// one at a time.
pub struct BagSource {
    bag: Bag,
    plan: Plan,
    messages: Messages,
    next_pose: usize,
    sweep: Option<(f64, Vec<Ray>)>,
    stats: BagStats,
}

impl BagSource {
    /// Opens the bag at `path` with `config` and plans what it reads.
    ///
    /// # Errors
    /// [`Bag::open`] and [`Bag::plan`].
    pub fn open(path: &Path, config: &BagConfig) -> Result<Self> {
        Self::new(Bag::open(path, config)?)
    }

    /// The stream of an opened bag.
    ///
    /// # Errors
    /// [`Bag::plan`].
    pub fn new(bag: Bag) -> Result<Self> {
        let plan = bag.plan()?;
        let messages = Messages::new(
            bag.files.clone(),
            Some(BTreeSet::from([plan.points_topic.clone()])),
        );
        Ok(Self {
            bag,
            plan,
            messages,
            next_pose: 0,
            sweep: None,
            stats: BagStats::default(),
        })
    }

    /// The plan.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The bag.
    pub fn bag(&self) -> &Bag {
        &self.bag
    }

    /// The counts so far.
    pub fn stats(&self) -> BagStats {
        self.stats
    }

    /// The next cloud as world-frame rays (`None` at the end).
    fn next_sweep(&mut self) -> Result<Option<(f64, Vec<Ray>)>> {
        let Some(m) = self.messages.next_message()? else {
            return Ok(None);
        };
        let cloud = PointCloud2::from_cdr(&m.data).map_err(|e| m.error(e))?;
        let decoded = cloud
            .points(&self.bag.config.fields)
            .map_err(|e| m.error(e))?;
        let frame = if self.bag.config.sensor_frame.is_empty() {
            cloud.header.frame_id.as_str()
        } else {
            self.bag.config.sensor_frame.as_str()
        };
        let cloud = deskew(
            &decoded.points,
            &self.bag.tf,
            &self.bag.config.fixed_frame,
            frame,
        )
        .map_err(|e| m.error(e))?;
        self.stats.clouds += 1;
        self.stats.non_finite += decoded.non_finite;
        self.stats.outside_tf += cloud.outside_tf;
        let (latest, rays) = (cloud.time, cloud.rays);
        self.stats.points += rays.len();
        Ok(Some((latest, rays)))
    }

    /// Most points outside the tf data: the clouds and the poses do not belong together.
    fn check_alignment(&self) -> Result<()> {
        let s = self.stats;
        if s.outside_tf * 2 <= s.points + s.outside_tf {
            return Ok(());
        }
        let span = self
            .bag
            .tf
            .chain_span(&self.bag.config.fixed_frame, &self.bag.config.base_frame)
            .ok()
            .flatten()
            .unwrap_or((f64::NAN, f64::NAN));
        Err(self.bag.error(format!(
            "{} of {} points of {} lie outside the time span of the tf data ({:.3}–{:.3} s)",
            s.outside_tf,
            s.points + s.outside_tf,
            self.plan.points_topic,
            span.0,
            span.1
        )))
    }
}

impl Source for BagSource {
    fn next_event(&mut self) -> anyhow::Result<Option<Event>> {
        while self.sweep.is_none() {
            match self.next_sweep()? {
                Some((_, rays)) if rays.is_empty() => {}
                Some(s) => self.sweep = Some(s),
                None => break,
            }
        }
        let pose_time = self.plan.pose_times.get(self.next_pose).copied();
        match (pose_time, &self.sweep) {
            (Some(tp), Some((ts, _))) if tp <= *ts => {}
            (None, None) => {
                self.check_alignment()?;
                return Ok(None);
            }
            (None, Some(_)) | (Some(_), Some(_)) => {
                let (time, rays) = self.sweep.take().unwrap_or_default();
                return Ok(Some(Event::Sweep { time, rays }));
            }
            (Some(_), None) => {}
        }
        let c = &self.bag.config;
        let time = self.plan.pose_times[self.next_pose];
        self.next_pose += 1;
        let pose = self.bag.tf.lookup(&c.fixed_frame, &c.base_frame, time)?;
        Ok(Some(Event::Pose {
            time,
            pose,
            collision: self.bag.collision_at(time),
        }))
    }

    fn span(&self) -> (f64, f64) {
        let t = &self.plan.pose_times;
        let first = t.first().copied().unwrap_or(0.0);
        (first, t.last().copied().unwrap_or(first) - first)
    }

    fn robot_boxes(&self) -> RobotBoxes {
        self.plan.robot
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A bag of one cloud topic and a tf chain odom → base_link (dynamic, stamps `first` and
    /// `last`) → lidar (static), planned at 20 Hz without collision flags.
    fn plan_of(first: f64, last: f64) -> Result<Plan> {
        use crate::ros::msgs::{Header, TransformStamped};
        let edge = |t: f64, parent: &str, child: &str| TransformStamped {
            header: Header {
                stamp: t,
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            transform: nalgebra::Isometry3::identity(),
        };
        let mut tf = TfBuffer::new(0.05);
        tf.insert(&edge(first, "odom", "base_link"), false)?;
        tf.insert(&edge(last, "odom", "base_link"), false)?;
        tf.insert(&edge(0.0, "base_link", "lidar"), true)?;
        let topic = |name: &str, type_name: &str, frames: &[&str]| TopicInfo {
            topic: name.into(),
            type_name: type_name.into(),
            encoding: "cdr".into(),
            count: 1,
            span: (first, last),
            frames: frames.iter().map(|f| f.to_string()).collect(),
        };
        let bag = Bag {
            path: PathBuf::from("far.mcap"),
            files: vec![PathBuf::from("far.mcap")],
            topics: vec![
                topic("/points", POINT_CLOUD2, &["lidar"]),
                topic("/tf", TF_MESSAGE, &[]),
            ],
            tf,
            collisions: Vec::new(),
            robot: None,
            config: BagConfig {
                collision_topic: String::new(),
                pose_rate_hz: 20.0,
                ..BagConfig::default()
            },
        };
        bag.plan()
    }

    /// A tf stamp 2·10^9 s after the first at 20 Hz would be 4·10^10 pose samples (320 GB):
    /// refused before allocating, naming the key; a span of 1 s gives its 21 samples.
    #[test]
    fn a_far_stamp_with_a_pose_rate_is_an_error_not_an_allocation() {
        assert_eq!(plan_of(1.0, 2.0).unwrap().pose_times.len(), 21);
        let e = plan_of(1.0, 2.0e9).unwrap_err().to_string();
        assert!(
            e.contains("far.mcap") && e.contains("bag.pose_rate_hz"),
            "{e}"
        );
        assert!(e.contains("pose samples"), "{e}");
    }

    #[test]
    fn metadata_yaml_lists() {
        let text = "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  relative_file_paths:\n    - a_0.mcap\n    - 'a_1.mcap'\n  duration:\n";
        assert_eq!(
            yaml_list(text, "relative_file_paths"),
            vec!["a_0.mcap", "a_1.mcap"]
        );
        assert_eq!(
            yaml_value(text, "storage_identifier").as_deref(),
            Some("mcap")
        );
        assert_eq!(parse_box("1,2,3, 4,5,6").unwrap().max, [4.0, 5.0, 6.0]);
        assert!(parse_box("1,2,3").is_none());
    }
}
