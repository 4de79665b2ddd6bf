//! `sensor_msgs/msg/PointCloud2`: decoded from its `fields` (any order and offsets, any
//! `point_step` with padding, organised or not, either endianness, every datatype), and
//! encoded for the bags the pipeline writes.

use serde::{Deserialize, Serialize};

use super::cdr::{CdrReader, CdrWriter};
use super::msgs::Header;
use super::{Result, RosError};

/// `sensor_msgs/msg/PointField` datatypes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Datatype {
    /// `INT8 = 1`.
    Int8,
    /// `UINT8 = 2`.
    Uint8,
    /// `INT16 = 3`.
    Int16,
    /// `UINT16 = 4`.
    Uint16,
    /// `INT32 = 5`.
    Int32,
    /// `UINT32 = 6`.
    Uint32,
    /// `FLOAT32 = 7`.
    Float32,
    /// `FLOAT64 = 8`.
    Float64,
}

impl Datatype {
    /// The datatype of a `PointField.datatype` code.
    ///
    /// # Errors
    /// A code other than 1–8.
    pub fn from_code(code: u8) -> Result<Self> {
        Ok(match code {
            1 => Self::Int8,
            2 => Self::Uint8,
            3 => Self::Int16,
            4 => Self::Uint16,
            5 => Self::Int32,
            6 => Self::Uint32,
            7 => Self::Float32,
            8 => Self::Float64,
            c => {
                return Err(RosError::PointCloud(format!(
                    "unknown PointField datatype {c} (1..=8: INT8..FLOAT64)"
                )));
            }
        })
    }

    /// The `PointField.datatype` code.
    pub fn code(self) -> u8 {
        self as u8 + 1
    }

    /// Bytes of one value.
    pub fn size(self) -> usize {
        match self {
            Self::Int8 | Self::Uint8 => 1,
            Self::Int16 | Self::Uint16 => 2,
            Self::Int32 | Self::Uint32 | Self::Float32 => 4,
            Self::Float64 => 8,
        }
    }

    /// Whether the type is floating point.
    pub fn is_float(self) -> bool {
        matches!(self, Self::Float32 | Self::Float64)
    }

    /// The value at the start of `b` (at least [`size`](Self::size) bytes), as f64.
    fn read(self, b: &[u8], big_endian: bool) -> f64 {
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if big_endian {
                    <$t>::from_be_bytes(a) as f64
                } else {
                    <$t>::from_le_bytes(a) as f64
                }
            }};
        }
        match self {
            Self::Int8 => num!(i8, 1),
            Self::Uint8 => f64::from(b[0]),
            Self::Int16 => num!(i16, 2),
            Self::Uint16 => num!(u16, 2),
            Self::Int32 => num!(i32, 4),
            Self::Uint32 => num!(u32, 4),
            Self::Float32 => num!(f32, 4),
            Self::Float64 => num!(f64, 8),
        }
    }
}

/// `sensor_msgs/msg/PointField`.
#[derive(Clone, Debug, PartialEq)]
pub struct PointField {
    /// Name.
    pub name: String,
    /// Byte offset in the point.
    pub offset: u32,
    /// Datatype.
    pub datatype: Datatype,
    /// Number of values (the pipeline reads the first).
    pub count: u32,
}

/// A `sensor_msgs/msg/PointCloud2` message, its data borrowed.
#[derive(Clone, Debug, PartialEq)]
pub struct PointCloud2<'a> {
    /// Stamp and sensor frame.
    pub header: Header,
    /// Rows (1: unorganised).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// The fields.
    pub fields: Vec<PointField>,
    /// Whether the values are big endian.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// `row_step × height` bytes.
    pub data: &'a [u8],
    /// No invalid points (not trusted: every point is checked).
    pub is_dense: bool,
}

/// Names of the fields the pipeline reads; the first name of a list present in the cloud is
/// used. Defaults match velodyne_pointcloud (`x y z intensity ring time`) and ouster-ros
/// (`x y z intensity t reflectivity ring ambient range`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FieldNames {
    /// The x coordinate (sensor frame, metres).
    pub x: String,
    /// The y coordinate.
    pub y: String,
    /// The z coordinate.
    pub z: String,
    /// Intensity candidates (absent: 0).
    pub intensity: Vec<String>,
    /// Per-point time candidates, relative to the header stamp: a float type is seconds
    /// (Velodyne `time`), an integer type nanoseconds (Ouster `t`). Absent: every point at
    /// the stamp.
    pub time: Vec<String>,
    /// Return-number candidates (1 first / strongest, 2 second, anything else unknown (0),
    /// which the map skips; `ring` is a laser index, not a return). Absent: every point a
    /// first return (1), as a recording without `return_number`.
    pub return_number: Vec<String>,
}

impl Default for FieldNames {
    fn default() -> Self {
        Self {
            x: "x".into(),
            y: "y".into(),
            z: "z".into(),
            intensity: vec!["intensity".into()],
            time: vec!["time".into(), "t".into()],
            return_number: vec!["return_number".into()],
        }
    }
}

/// One decoded point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CloudPoint {
    /// Position in the cloud's frame, metres.
    pub position: [f64; 3],
    /// Absolute time, seconds (stamp + the point's offset).
    pub time: f64,
    /// Intensity (0 without the field).
    pub intensity: f32,
    /// Return number: 1, 2, or 0 unknown (1 without a return field).
    pub return_number: u8,
}

/// A decoded cloud.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DecodedCloud {
    /// The finite points, in data order (row by row).
    pub points: Vec<CloudPoint>,
    /// Points skipped for a NaN or infinite coordinate or time.
    pub non_finite: usize,
    /// The time field used, if any.
    pub time_field: Option<String>,
}

impl<'a> PointCloud2<'a> {
    /// Decodes the message (CDR) and checks its layout: every field within `point_step`,
    /// `row_step ≥ width × point_step`, `data` exactly `row_step × height` bytes.
    ///
    /// # Errors
    /// Truncated CDR, an unknown datatype, or an inconsistent layout.
    pub fn from_cdr(bytes: &'a [u8]) -> Result<Self> {
        let mut r = CdrReader::new(bytes)?;
        let header = Header::read(&mut r)?;
        let height = r.u32()?;
        let width = r.u32()?;
        // A field takes at least 4 + 1 (name) + 3 + 4 + 1 + 3 + 4 bytes.
        let n = r.sequence_len(16)?;
        let mut fields = Vec::with_capacity(n);
        for _ in 0..n {
            let name = r.string()?;
            let offset = r.u32()?;
            let datatype = Datatype::from_code(r.u8()?)
                .map_err(|e| RosError::PointCloud(format!("field `{name}`: {e}")))?;
            let count = r.u32()?;
            fields.push(PointField {
                name,
                offset,
                datatype,
                count,
            });
        }
        let is_bigendian = r.bool()?;
        let point_step = r.u32()?;
        let row_step = r.u32()?;
        let len = r.sequence_len(1)?;
        let data = r.bytes(len)?;
        let is_dense = r.bool()?;
        let cloud = Self {
            header,
            height,
            width,
            fields,
            is_bigendian,
            point_step,
            row_step,
            data,
            is_dense,
        };
        cloud.validate()?;
        Ok(cloud)
    }

    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(RosError::PointCloud(m));
        for f in &self.fields {
            let end = u64::from(f.offset) + f.datatype.size() as u64 * u64::from(f.count.max(1));
            if end > u64::from(self.point_step) {
                return bad(format!(
                    "field `{}` ends at byte {end}, beyond point_step {}",
                    f.name, self.point_step
                ));
            }
        }
        let row = u64::from(self.width) * u64::from(self.point_step);
        if u64::from(self.row_step) < row {
            return bad(format!(
                "row_step {} is less than width {} × point_step {}",
                self.row_step, self.width, self.point_step
            ));
        }
        let expected = u64::from(self.row_step) * u64::from(self.height);
        if self.data.len() as u64 != expected {
            return bad(format!(
                "data holds {} bytes, row_step {} × height {} = {expected}",
                self.data.len(),
                self.row_step,
                self.height
            ));
        }
        Ok(())
    }

    /// Points in the cloud (`width × height`).
    pub fn len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Whether the cloud has no point.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The field named `name`.
    pub fn field(&self, name: &str) -> Option<&PointField> {
        self.fields.iter().find(|f| f.name == name)
    }

    fn first_field(&self, names: &[String]) -> Option<&PointField> {
        names.iter().find_map(|n| self.field(n))
    }

    /// Decodes the points with the fields `names`: absolute point times (stamp + offset),
    /// NaN / infinite points skipped and counted.
    ///
    /// # Errors
    /// A coordinate field missing (the message lists the fields the cloud has).
    pub fn points(&self, names: &FieldNames) -> Result<DecodedCloud> {
        let coord = |n: &str| {
            self.field(n).ok_or_else(|| {
                RosError::PointCloud(format!(
                    "no field `{n}` (the cloud has {})",
                    self.fields
                        .iter()
                        .map(|f| f.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })
        };
        let (fx, fy, fz) = (coord(&names.x)?, coord(&names.y)?, coord(&names.z)?);
        let fi = self.first_field(&names.intensity);
        let ft = self.first_field(&names.time);
        let fr = self.first_field(&names.return_number);
        let be = self.is_bigendian;
        let get = |p: &[u8], f: &PointField| f.datatype.read(&p[f.offset as usize..], be);
        let time_scale = ft.map_or(0.0, |f| if f.datatype.is_float() { 1.0 } else { 1e-9 });
        let mut out = DecodedCloud {
            points: Vec::with_capacity(self.len()),
            non_finite: 0,
            time_field: ft.map(|f| f.name.clone()),
        };
        let (step, row_step) = (self.point_step as usize, self.row_step as usize);
        if self.is_empty() {
            // `height` may be up to 2^32 rows of width 0 (an empty `data` allows it): no
            // loop over rows that hold nothing.
            return Ok(out);
        }
        for row in 0..self.height as usize {
            for col in 0..self.width as usize {
                let start = row * row_step + col * step;
                let p = &self.data[start..start + step];
                let position = [get(p, fx), get(p, fy), get(p, fz)];
                let dt = ft.map_or(0.0, |f| get(p, f) * time_scale);
                let time = self.header.stamp + dt;
                if !(position.iter().all(|v| v.is_finite()) && time.is_finite()) {
                    out.non_finite += 1;
                    continue;
                }
                let ret = fr.map_or(1.0, |f| get(p, f));
                out.points.push(CloudPoint {
                    position,
                    time,
                    intensity: fi.map_or(0.0, |f| get(p, f) as f32),
                    return_number: if ret == 1.0 || ret == 2.0 {
                        ret as u8
                    } else {
                        0
                    },
                });
            }
        }
        Ok(out)
    }
}

/// Encodes an unorganised, little-endian `PointCloud2` of `width` points of `fields` laid out
/// in `point_step` bytes each (`data`: `width × point_step` bytes).
///
/// # Errors
/// A stamp outside `builtin_interfaces/Time`, or `data` of another length.
pub fn write_point_cloud2(
    header: &Header,
    fields: &[PointField],
    point_step: u32,
    data: &[u8],
) -> Result<Vec<u8>> {
    if point_step == 0 || !data.len().is_multiple_of(point_step as usize) {
        return Err(RosError::Invalid(format!(
            "{} bytes of points are not a multiple of point_step {point_step}",
            data.len()
        )));
    }
    let width = data.len() / point_step as usize;
    let mut w = CdrWriter::new();
    header.write(&mut w)?;
    w.u32(1);
    w.len(width);
    w.len(fields.len());
    for f in fields {
        w.string(&f.name);
        w.u32(f.offset);
        w.u8(f.datatype.code());
        w.u32(f.count);
    }
    w.bool(false);
    w.u32(point_step);
    w.len(data.len());
    w.byte_sequence(data);
    w.bool(true);
    Ok(w.finish())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::float_cmp)]
    use super::*;

    fn field(name: &str, offset: u32, datatype: Datatype) -> PointField {
        PointField {
            name: name.into(),
            offset,
            datatype,
            count: 1,
        }
    }

    /// A PointCloud2 message by hand: the header, the fields, then the layout words.
    #[allow(clippy::too_many_arguments)]
    fn message(
        stamp: (i32, u32),
        fields: &[PointField],
        big_endian: bool,
        height: u32,
        width: u32,
        point_step: u32,
        row_step: u32,
        data: &[u8],
    ) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.i32(stamp.0);
        w.u32(stamp.1);
        w.string("lidar");
        w.u32(height);
        w.u32(width);
        w.len(fields.len());
        for f in fields {
            w.string(&f.name);
            w.u32(f.offset);
            w.u8(f.datatype.code());
            w.u32(f.count);
        }
        w.bool(big_endian);
        w.u32(point_step);
        w.u32(row_step);
        w.byte_sequence(data);
        w.bool(false);
        w.finish()
    }

    /// 2^32 − 1 rows of width 0 (row_step 0, no data: a consistent layout) decode at once to
    /// no point: no loop over empty rows (a hang of minutes before).
    #[test]
    fn billions_of_empty_rows_decode_at_once() {
        let xyz = [
            field("x", 0, Datatype::Float32),
            field("y", 4, Datatype::Float32),
            field("z", 8, Datatype::Float32),
        ];
        let b = message((1, 0), &xyz, false, u32::MAX, 0, 12, 0, &[]);
        let cloud = PointCloud2::from_cdr(&b).unwrap();
        let start = std::time::Instant::now();
        let decoded = cloud.points(&FieldNames::default()).unwrap();
        assert!(decoded.points.is_empty() && decoded.non_finite == 0);
        assert!(start.elapsed().as_secs_f64() < 1.0, "{:?}", start.elapsed());
    }

    /// Every datatype as a coordinate or attribute, big and little endian, with padding
    /// between fields and at the end of rows of an organised cloud.
    #[test]
    fn every_datatype_endianness_padding_and_organised_rows() {
        for big in [false, true] {
            let put = |out: &mut Vec<u8>, bytes_le: &[u8]| {
                let mut b = bytes_le.to_vec();
                if big {
                    b.reverse();
                }
                out.extend_from_slice(&b);
            };
            // Layout (40 bytes a point): x f64 @0, y i16 @8, z i8 @10, pad, intensity u16 @12,
            // time u32 @16 (ns), return u8 @20, pad, ring u16 @22, y2 f32 @24, pad to 40.
            let fields = vec![
                field("t", 16, Datatype::Uint32),
                field("x", 0, Datatype::Float64),
                field("z", 10, Datatype::Int8),
                field("y", 8, Datatype::Int16),
                field("intensity", 12, Datatype::Uint16),
                field("return_type", 20, Datatype::Uint8),
                field("ring", 22, Datatype::Uint16),
                field("yf", 24, Datatype::Float32),
                field("yi", 28, Datatype::Int32),
            ];
            let (width, height, step) = (2u32, 2u32, 40u32);
            let row_step = width * step + 8; // 8 bytes of row padding
            let mut data = Vec::new();
            for r in 0..height {
                for c in 0..width {
                    let k = (r * width + c) as i32;
                    let mut p = Vec::new();
                    put(&mut p, &(1.5 + f64::from(k)).to_le_bytes());
                    put(&mut p, &(-300 - k as i16).to_le_bytes());
                    p.push((-5 - k as i8) as u8);
                    p.push(0xee); // padding
                    put(&mut p, &(60000u16 + k as u16).to_le_bytes());
                    p.extend_from_slice(&[0xee, 0xee]);
                    put(&mut p, &(1_000_000u32 * (k as u32 + 1)).to_le_bytes());
                    p.push(if k == 3 { 7 } else { (k % 2 + 1) as u8 });
                    p.push(0xee);
                    put(&mut p, &(k as u16 + 40).to_le_bytes());
                    put(&mut p, &(0.25f32 * k as f32).to_le_bytes());
                    put(&mut p, &(-70_000 * k).to_le_bytes());
                    p.resize(step as usize, 0xee);
                    data.extend_from_slice(&p);
                }
                data.extend_from_slice(&[0xab; 8]);
            }
            let bytes = message(
                (100, 500_000_000),
                &fields,
                big,
                height,
                width,
                step,
                row_step,
                &data,
            );
            let cloud = PointCloud2::from_cdr(&bytes).unwrap();
            assert_eq!(cloud.len(), 4);
            let names = FieldNames {
                return_number: vec!["return_type".into()],
                ..FieldNames::default()
            };
            let d = cloud.points(&names).unwrap();
            assert_eq!(d.time_field.as_deref(), Some("t"));
            assert_eq!(d.points.len(), 4);
            for (k, p) in d.points.iter().enumerate() {
                let kf = k as f64;
                assert_eq!(p.position, [1.5 + kf, -300.0 - kf, -5.0 - kf], "big {big}");
                assert_eq!(p.intensity, 60000.0 + k as f32);
                assert!((p.time - (100.5 + 1e-3 * (kf + 1.0))).abs() < 1e-9);
                assert_eq!(p.return_number, if k == 3 { 0 } else { (k % 2 + 1) as u8 });
            }
            // The other datatypes as coordinates.
            let other = FieldNames {
                x: "ring".into(),
                y: "yf".into(),
                z: "yi".into(),
                ..FieldNames::default()
            };
            let d = cloud.points(&other).unwrap();
            for (k, p) in d.points.iter().enumerate() {
                assert_eq!(
                    p.position,
                    [k as f64 + 40.0, 0.25 * k as f64, -70_000.0 * k as f64]
                );
            }
        }
    }

    #[test]
    fn velodyne_float_time_and_non_finite_points() {
        let fields = vec![
            field("x", 0, Datatype::Float32),
            field("y", 4, Datatype::Float32),
            field("z", 8, Datatype::Float32),
            field("intensity", 12, Datatype::Float32),
            field("ring", 16, Datatype::Uint16),
            field("time", 18, Datatype::Float32),
        ];
        let mut data = Vec::new();
        for (k, x) in [1.0f32, f32::NAN, 3.0, f32::INFINITY].iter().enumerate() {
            for v in [*x, 2.0, -1.0, 9.0] {
                data.extend_from_slice(&v.to_le_bytes());
            }
            data.extend_from_slice(&3u16.to_le_bytes());
            data.extend_from_slice(&(0.025f32 * k as f32).to_le_bytes());
        }
        let bytes = message((7, 0), &fields, false, 1, 4, 22, 88, &data);
        let d = PointCloud2::from_cdr(&bytes)
            .unwrap()
            .points(&FieldNames::default())
            .unwrap();
        assert_eq!(d.non_finite, 2);
        assert_eq!(d.points.len(), 2);
        assert_eq!(d.points[1].position, [3.0, 2.0, -1.0]);
        assert!((d.points[1].time - (7.0 + f64::from(0.05f32))).abs() < 1e-12);
        assert_eq!(
            d.points[1].return_number, 1,
            "ring is not a return: first returns"
        );
    }

    #[test]
    fn layout_errors() {
        let xyz = vec![
            field("x", 0, Datatype::Float32),
            field("y", 4, Datatype::Float32),
            field("z", 8, Datatype::Float32),
        ];
        let err = |b: Vec<u8>| PointCloud2::from_cdr(&b).unwrap_err().to_string();
        let e = err(message((0, 0), &xyz, false, 1, 2, 10, 20, &[0; 20]));
        assert!(e.contains("beyond point_step 10"), "{e}");
        let e = err(message((0, 0), &xyz, false, 1, 2, 12, 20, &[0; 20]));
        assert!(e.contains("row_step 20 is less than"), "{e}");
        let e = err(message((0, 0), &xyz, false, 2, 2, 12, 24, &[0; 40]));
        assert!(e.contains("data holds 40 bytes"), "{e}");
        let mut bad = xyz.clone();
        bad.push(field("x2", 0, Datatype::Float32));
        let mut b = message((0, 0), &bad, false, 1, 1, 12, 12, &[0; 12]);
        // Patch the last field's datatype byte to 9: name "x2\0" ends, offset u32, datatype.
        let at = b.windows(3).position(|w| w == b"x2\0").unwrap() + 3 + 1 + 4;
        b[at] = 9;
        let e = err(b);
        assert!(e.contains("unknown PointField datatype 9"), "{e}");
        let b = message((0, 0), &xyz, false, 1, 1, 12, 12, &[0; 12]);
        assert!(PointCloud2::from_cdr(&b[..b.len() - 3]).is_err());
        let e = PointCloud2::from_cdr(&message((0, 0), &xyz[..2], false, 1, 1, 12, 12, &[0; 12]))
            .unwrap()
            .points(&FieldNames::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("no field `z` (the cloud has x, y)"), "{e}");
    }

    #[test]
    fn the_writer_round_trips() {
        let fields = vec![
            field("x", 0, Datatype::Float32),
            field("y", 4, Datatype::Float32),
            field("z", 8, Datatype::Float32),
            field("time", 12, Datatype::Float32),
        ];
        let mut data = Vec::new();
        for v in [1.0f32, 2.0, 3.0, 0.5] {
            data.extend_from_slice(&v.to_le_bytes());
        }
        let h = Header {
            stamp: 3.0,
            frame_id: "s".into(),
        };
        let b = write_point_cloud2(&h, &fields, 16, &data).unwrap();
        let c = PointCloud2::from_cdr(&b).unwrap();
        assert_eq!((c.width, c.height, c.row_step), (1, 1, 16));
        let d = c.points(&FieldNames::default()).unwrap();
        assert_eq!(d.points[0].position, [1.0, 2.0, 3.0]);
        assert_eq!(d.points[0].time, 3.5);
    }
}
