//! The ROS 2 messages the pipeline reads and writes, decoded from and encoded to CDR, and
//! their definitions as rosbag2 stores them in an MCAP schema (encoding `ros2msg`: the type's
//! `.msg` text, then each nested type after a line of 80 `=` and `MSG: pkg/Type`).

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use super::cdr::{CdrReader, CdrWriter};
use super::{Result, RosError};

/// `builtin_interfaces/msg/Time` as seconds since the epoch (f64) from `sec` and `nanosec`.
pub fn stamp_seconds(sec: i32, nanosec: u32) -> f64 {
    f64::from(sec) + f64::from(nanosec) * 1e-9
}

/// Seconds as `builtin_interfaces/msg/Time` (`sec`, `nanosec`), rounded to the nanosecond.
///
/// # Errors
/// A time that is not finite or outside the `int32` seconds of the message.
pub fn stamp_of(seconds: f64) -> Result<(i32, u32)> {
    let ns = (seconds * 1e9).round();
    if !ns.is_finite() || ns < f64::from(i32::MIN) * 1e9 || ns >= f64::from(i32::MAX) * 1e9 {
        return Err(RosError::Invalid(format!(
            "time {seconds} s does not fit a builtin_interfaces/Time"
        )));
    }
    let sec = (ns / 1e9).floor();
    let nanosec = (ns - sec * 1e9).clamp(0.0, 999_999_999.0);
    Ok((sec as i32, nanosec as u32))
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    /// Stamp, seconds since the epoch.
    pub stamp: f64,
    /// The frame of the data.
    pub frame_id: String,
}

impl Header {
    /// Decodes a header.
    ///
    /// # Errors
    /// A truncated message.
    pub fn read(r: &mut CdrReader<'_>) -> Result<Self> {
        let sec = r.i32()?;
        let nanosec = r.u32()?;
        Ok(Self {
            stamp: stamp_seconds(sec, nanosec),
            frame_id: r.string()?,
        })
    }

    /// Encodes the header.
    ///
    /// # Errors
    /// A stamp outside `builtin_interfaces/Time`.
    pub fn write(&self, w: &mut CdrWriter) -> Result<()> {
        let (sec, nanosec) = stamp_of(self.stamp)?;
        w.i32(sec);
        w.u32(nanosec);
        w.string(&self.frame_id);
        Ok(())
    }
}

fn read_pose(r: &mut CdrReader<'_>) -> Result<Isometry3<f64>> {
    let [x, y, z] = r.f64_array::<3>()?;
    let [qx, qy, qz, qw] = r.f64_array::<4>()?;
    isometry(x, y, z, Quaternion::new(qw, qx, qy, qz))
}

fn isometry(x: f64, y: f64, z: f64, q: Quaternion<f64>) -> Result<Isometry3<f64>> {
    let n = q.norm();
    if ![x, y, z, n].iter().all(|v| v.is_finite()) || (n - 1.0).abs() > 1e-3 {
        return Err(RosError::Invalid(format!(
            "transform ({x}, {y}, {z}) with quaternion norm {n} is not a rigid transform"
        )));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_quaternion(q),
    ))
}

fn write_pose(w: &mut CdrWriter, pose: &Isometry3<f64>) {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    for v in [t.x, t.y, t.z, q.i, q.j, q.k, q.w] {
        w.f64(v);
    }
}

/// `geometry_msgs/msg/TransformStamped`: `child_frame_id` in `header.frame_id`.
#[derive(Clone, Debug, PartialEq)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child frame in the parent frame.
    pub transform: Isometry3<f64>,
}

/// Decodes a `tf2_msgs/msg/TFMessage`.
///
/// # Errors
/// A truncated or malformed message (a transform that is not rigid).
pub fn read_tf_message(bytes: &[u8]) -> Result<Vec<TransformStamped>> {
    let mut r = CdrReader::new(bytes)?;
    // A transform takes at least 4 + 4 + 4 + 56 + 4 bytes.
    let n = r.sequence_len(72)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let header = Header::read(&mut r)?;
        let child_frame_id = r.string()?;
        let transform = read_pose(&mut r)?;
        out.push(TransformStamped {
            header,
            child_frame_id,
            transform,
        });
    }
    Ok(out)
}

/// Encodes a `tf2_msgs/msg/TFMessage`.
///
/// # Errors
/// A stamp outside `builtin_interfaces/Time`.
pub fn write_tf_message(transforms: &[TransformStamped]) -> Result<Vec<u8>> {
    let mut w = CdrWriter::new();
    w.len(transforms.len());
    for t in transforms {
        t.header.write(&mut w)?;
        w.string(&t.child_frame_id);
        write_pose(&mut w, &t.transform);
    }
    Ok(w.finish())
}

/// The pose part of a `nav_msgs/msg/Odometry`: `child_frame_id` in `header.frame_id`.
///
/// # Errors
/// A truncated or malformed message.
pub fn read_odometry(bytes: &[u8]) -> Result<TransformStamped> {
    let mut r = CdrReader::new(bytes)?;
    let header = Header::read(&mut r)?;
    let child_frame_id = r.string()?;
    let transform = read_pose(&mut r)?;
    // The covariances and the twist follow; nothing of them is used, but they must be there.
    if r.remaining() < 36 * 8 {
        return Err(RosError::Cdr(
            "truncated: the pose covariance (36 float64) is missing".into(),
        ));
    }
    Ok(TransformStamped {
        header,
        child_frame_id,
        transform,
    })
}

/// Decodes a `std_msgs/msg/Bool`.
///
/// # Errors
/// A truncated message.
pub fn read_bool(bytes: &[u8]) -> Result<bool> {
    CdrReader::new(bytes)?.bool()
}

/// Encodes a `std_msgs/msg/Bool`.
pub fn write_bool(v: bool) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.bool(v);
    w.finish()
}

/// `nav_msgs/msg/OccupancyGrid`: row-major cells from `origin`, x fastest; 0–100 occupancy,
/// -1 unknown.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyGrid {
    /// Stamp and frame.
    pub header: Header,
    /// Cell side, metres.
    pub resolution: f32,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// The corner of cell (0, 0) in the frame.
    pub origin: Isometry3<f64>,
    /// The cells.
    pub data: Vec<i8>,
}

/// Encodes a `nav_msgs/msg/OccupancyGrid` (its `map_load_time` is the header's stamp).
///
/// # Errors
/// A stamp outside `builtin_interfaces/Time`, or `data` not `width × height` cells.
pub fn write_occupancy_grid(g: &OccupancyGrid) -> Result<Vec<u8>> {
    if g.data.len() as u64 != u64::from(g.width) * u64::from(g.height) {
        return Err(RosError::Invalid(format!(
            "occupancy grid of {} × {} with {} cells",
            g.width,
            g.height,
            g.data.len()
        )));
    }
    let mut w = CdrWriter::new();
    g.header.write(&mut w)?;
    let (sec, nanosec) = stamp_of(g.header.stamp)?;
    w.i32(sec);
    w.u32(nanosec);
    w.f32(g.resolution);
    w.u32(g.width);
    w.u32(g.height);
    write_pose(&mut w, &g.origin);
    w.len(g.data.len());
    for &c in &g.data {
        w.i8(c);
    }
    Ok(w.finish())
}

/// Decodes a `nav_msgs/msg/OccupancyGrid` (its `map_load_time` is not kept).
///
/// # Errors
/// A truncated or malformed message, or `data` not `width × height` cells.
pub fn read_occupancy_grid(bytes: &[u8]) -> Result<OccupancyGrid> {
    let mut r = CdrReader::new(bytes)?;
    let header = Header::read(&mut r)?;
    let _load_time = (r.i32()?, r.u32()?);
    let resolution = r.f32()?;
    let width = r.u32()?;
    let height = r.u32()?;
    let origin = read_pose(&mut r)?;
    let n = r.sequence_len(1)?;
    if n as u64 != u64::from(width) * u64::from(height) {
        return Err(RosError::Invalid(format!(
            "occupancy grid of {width} × {height} with {n} cells"
        )));
    }
    let data = r.bytes(n)?.iter().map(|&b| b as i8).collect();
    Ok(OccupancyGrid {
        header,
        resolution,
        width,
        height,
        origin,
        data,
    })
}

/// Decodes a `std_msgs/msg/String`.
///
/// # Errors
/// A truncated message or text that is not UTF-8.
pub fn read_string(bytes: &[u8]) -> Result<String> {
    CdrReader::new(bytes)?.string()
}

/// Encodes a `std_msgs/msg/String`.
pub fn write_string(text: &str) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.string(text);
    w.finish()
}

/// The DDS type name ROS 2 gives a message type: `pkg/msg/Type` → `pkg::msg::dds_::Type_`.
///
/// # Examples
/// ```
/// use trav_pipeline::ros::msgs::dds_type_name;
///
/// assert_eq!(
///     dds_type_name("sensor_msgs/msg/PointCloud2"),
///     "sensor_msgs::msg::dds_::PointCloud2_"
/// );
/// ```
pub fn dds_type_name(ros_type: &str) -> String {
    match ros_type.rsplit_once('/') {
        Some((package, name)) => format!("{}::dds_::{name}_", package.replace('/', "::")),
        None => format!("{ros_type}_"),
    }
}

/// Encodes a `nav_msgs/msg/Path` of `poses` (time, pose) in `header.frame_id`.
///
/// # Errors
/// A stamp outside `builtin_interfaces/Time`.
pub fn write_path(header: &Header, poses: &[(f64, Isometry3<f64>)]) -> Result<Vec<u8>> {
    let mut w = CdrWriter::new();
    header.write(&mut w)?;
    w.len(poses.len());
    for (t, pose) in poses {
        Header {
            stamp: *t,
            frame_id: header.frame_id.clone(),
        }
        .write(&mut w)?;
        write_pose(&mut w, pose);
    }
    Ok(w.finish())
}

/// The separator between the types of a `ros2msg` schema.
const SEPARATOR: &str =
    "================================================================================";

fn definition(main: &str, deps: &[(&str, &str)]) -> String {
    let mut s = main.to_string();
    for (name, text) in deps {
        s.push_str(&format!("\n{SEPARATOR}\nMSG: {name}\n{text}"));
    }
    s
}

const HEADER: (&str, &str) = (
    "std_msgs/Header",
    "builtin_interfaces/Time stamp\nstring frame_id\n",
);
const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");
const POSE: (&str, &str) = (
    "geometry_msgs/Pose",
    "Point position\nQuaternion orientation\n",
);
const POINT: (&str, &str) = ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n");
const VECTOR3: (&str, &str) = ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n");
const QUATERNION: (&str, &str) = (
    "geometry_msgs/Quaternion",
    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
);

/// The `ros2msg` definitions of the types this module writes: (type name, schema text).
pub mod definitions {
    use super::*;

    /// `sensor_msgs/msg/PointCloud2`.
    pub fn point_cloud2() -> (&'static str, String) {
        (
            "sensor_msgs/msg/PointCloud2",
            definition(
                "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\n\
                 bool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n",
                &[
                    HEADER,
                    TIME,
                    (
                        "sensor_msgs/PointField",
                        "uint8 INT8 = 1\nuint8 UINT8 = 2\nuint8 INT16 = 3\nuint8 UINT16 = 4\n\
                         uint8 INT32 = 5\nuint8 UINT32 = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\n\
                         string name\nuint32 offset\nuint8 datatype\nuint32 count\n",
                    ),
                ],
            ),
        )
    }

    /// `tf2_msgs/msg/TFMessage`.
    pub fn tf_message() -> (&'static str, String) {
        (
            "tf2_msgs/msg/TFMessage",
            definition(
                "geometry_msgs/TransformStamped[] transforms\n",
                &[
                    (
                        "geometry_msgs/TransformStamped",
                        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
                    ),
                    HEADER,
                    TIME,
                    (
                        "geometry_msgs/Transform",
                        "Vector3 translation\nQuaternion rotation\n",
                    ),
                    VECTOR3,
                    QUATERNION,
                ],
            ),
        )
    }

    /// `std_msgs/msg/Bool`.
    pub fn bool() -> (&'static str, String) {
        ("std_msgs/msg/Bool", "bool data\n".to_string())
    }

    /// `nav_msgs/msg/OccupancyGrid`.
    pub fn occupancy_grid() -> (&'static str, String) {
        (
            "nav_msgs/msg/OccupancyGrid",
            definition(
                "std_msgs/Header header\nMapMetaData info\nint8[] data\n",
                &[
                    HEADER,
                    TIME,
                    (
                        "nav_msgs/MapMetaData",
                        "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\n\
                         uint32 height\ngeometry_msgs/Pose origin\n",
                    ),
                    POSE,
                    POINT,
                    QUATERNION,
                ],
            ),
        )
    }

    /// `std_msgs/msg/String`.
    pub fn string() -> (&'static str, String) {
        ("std_msgs/msg/String", "string data\n".to_string())
    }

    /// `nav_msgs/msg/Path`.
    pub fn path() -> (&'static str, String) {
        (
            "nav_msgs/msg/Path",
            definition(
                "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
                &[
                    HEADER,
                    TIME,
                    (
                        "geometry_msgs/PoseStamped",
                        "std_msgs/Header header\nPose pose\n",
                    ),
                    POSE,
                    POINT,
                    QUATERNION,
                ],
            ),
        )
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A TFMessage with one transform, byte by byte as the CDR rules lay it out.
    #[test]
    fn tf_message_bytes_by_hand() {
        let mut b = vec![0, 1, 0, 0];
        b.extend_from_slice(&1u32.to_le_bytes()); // one transform
        b.extend_from_slice(&10i32.to_le_bytes()); // sec
        b.extend_from_slice(&500_000_000u32.to_le_bytes()); // nanosec
        b.extend_from_slice(&5u32.to_le_bytes());
        b.extend_from_slice(b"odom\0");
        b.extend_from_slice(&[0, 0, 0]); // align 4
        b.extend_from_slice(&10u32.to_le_bytes());
        b.extend_from_slice(b"base_link\0");
        // offset now 4+4+4+4+5+3+4+10 = 38: align to 40 for the doubles.
        b.extend_from_slice(&[0, 0]);
        for v in [1.0f64, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let t = read_tf_message(&b).unwrap();
        assert_eq!(t.len(), 1);
        assert_eq!(t[0].header.frame_id, "odom");
        assert_eq!(t[0].child_frame_id, "base_link");
        assert!((t[0].header.stamp - 10.5).abs() < 1e-12);
        assert_eq!(t[0].transform.translation.vector.z, 3.0);
        assert_eq!(write_tf_message(&t).unwrap(), b);
        assert!(read_tf_message(&b[..b.len() - 1]).is_err());
    }

    #[test]
    fn stamps_round_to_the_nanosecond() {
        assert_eq!(stamp_of(1.25).unwrap(), (1, 250_000_000));
        assert_eq!(stamp_of(-0.5).unwrap(), (-1, 500_000_000));
        assert!(stamp_of(f64::NAN).is_err());
        assert!(stamp_of(1e12).is_err());
        let (s, n) = stamp_of(1_700_000_000.123_456_7).unwrap();
        assert!((stamp_seconds(s, n) - 1_700_000_000.123_456_7).abs() < 1e-6);
    }

    #[test]
    fn a_rotation_that_is_not_unit_is_an_error() {
        let mut w = CdrWriter::new();
        w.len(1);
        Header {
            stamp: 0.0,
            frame_id: "a".into(),
        }
        .write(&mut w)
        .unwrap();
        w.string("b");
        for v in [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0] {
            w.f64(v);
        }
        let e = read_tf_message(&w.finish()).unwrap_err().to_string();
        assert!(e.contains("quaternion norm 2"), "{e}");
    }
}
