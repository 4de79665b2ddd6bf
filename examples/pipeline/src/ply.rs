//! A small, strict PLY codec for point clouds: `ascii` and `binary_little_endian` reading of the
//! vertex element with any scalar property types, and binary little-endian writing. The one PLY
//! reader and writer of the workspace: recording scans ([`crate::recording`]) and TE clouds.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;

use anyhow::{Context, Result, bail};

/// A scalar PLY property type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyType {
    /// `char` / `int8`.
    I8,
    /// `uchar` / `uint8`.
    U8,
    /// `short` / `int16`.
    I16,
    /// `ushort` / `uint16`.
    U16,
    /// `int` / `int32`.
    I32,
    /// `uint` / `uint32`.
    U32,
    /// `float` / `float32`.
    F32,
    /// `double` / `float64`.
    F64,
}

impl PlyType {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    /// The type's name in a PLY header (`uchar`, `float`, `double`, …).
    pub fn name(&self) -> &'static str {
        match self {
            Self::I8 => "char",
            Self::U8 => "uchar",
            Self::I16 => "short",
            Self::U16 => "ushort",
            Self::I32 => "int",
            Self::U32 => "uint",
            Self::F32 => "float",
            Self::F64 => "double",
        }
    }

    fn size(&self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn read_le(&self, b: &[u8]) -> f64 {
        match self {
            Self::I8 => b[0] as i8 as f64,
            Self::U8 => b[0] as f64,
            Self::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Self::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Self::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Self::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Self::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Self::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }

    /// `v` stored as this type, little endian: floats rounded to the type's precision,
    /// integers saturated to its range (fractions truncated).
    fn write_le(&self, v: f64, w: &mut dyn Write) -> std::io::Result<()> {
        match self {
            Self::I8 => w.write_all(&(v as i8).to_le_bytes()),
            Self::U8 => w.write_all(&(v as u8).to_le_bytes()),
            Self::I16 => w.write_all(&(v as i16).to_le_bytes()),
            Self::U16 => w.write_all(&(v as u16).to_le_bytes()),
            Self::I32 => w.write_all(&(v as i32).to_le_bytes()),
            Self::U32 => w.write_all(&(v as u32).to_le_bytes()),
            Self::F32 => w.write_all(&(v as f32).to_le_bytes()),
            Self::F64 => w.write_all(&v.to_le_bytes()),
        }
    }
}

/// The vertex element of a PLY file: property names and values as `f64`, row-major.
#[derive(Clone, Debug, Default)]
pub struct PlyCloud {
    /// Property names, in file order.
    pub names: Vec<String>,
    /// `rows × names.len()` values.
    pub values: Vec<f64>,
}

impl PlyCloud {
    /// Number of vertices.
    pub fn rows(&self) -> usize {
        if self.names.is_empty() {
            0
        } else {
            self.values.len() / self.names.len()
        }
    }

    /// Column index of a property.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
}

/// Reads the vertex element of a PLY file.
///
/// # Errors
/// A message naming the file for: a missing or malformed header, an unsupported format
/// (`binary_big_endian`), list properties on the vertex element, or a body shorter than the
/// header promises.
pub fn read_ply(path: &Path) -> Result<PlyCloud> {
    let file =
        std::fs::File::open(path).with_context(|| format!("{}: cannot open", path.display()))?;
    let file_len = file.metadata().map_or(u64::MAX, |m| m.len());
    let mut r = BufReader::new(file);
    let mut line = String::new();
    let mut header_len = 0u64;
    let mut next_line = |r: &mut BufReader<std::fs::File>, line: &mut String| -> Result<()> {
        line.clear();
        let n = r
            .read_line(line)
            .with_context(|| format!("{}: cannot read header", path.display()))?;
        if n == 0 {
            bail!("{}: PLY header ends before `end_header`", path.display());
        }
        header_len += n as u64;
        Ok(())
    };
    next_line(&mut r, &mut line)?;
    if line.trim() != "ply" {
        bail!(
            "{}: not a PLY file (first line is not `ply`)",
            path.display()
        );
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        next_line(&mut r, &mut line)?;
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.as_slice() {
            ["end_header"] => break,
            ["format", f, _v] => format = Some(f.to_string()),
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, count] => {
                let count: usize = count
                    .parse()
                    .with_context(|| format!("{}: bad element count `{count}`", path.display()))?;
                elements.push((name.to_string(), count, Vec::new()));
            }
            ["property", "list", ..] => {
                if elements.last().is_some_and(|e| e.0 == "vertex") {
                    bail!(
                        "{}: list properties on the vertex element are not supported",
                        path.display()
                    );
                }
            }
            ["property", ty, name] => {
                let ty = PlyType::parse(ty)
                    .with_context(|| format!("{}: unknown property type `{ty}`", path.display()))?;
                match elements.last_mut() {
                    Some(e) => e.2.push((name.to_string(), ty)),
                    None => bail!("{}: property before any element", path.display()),
                }
            }
            _ => bail!(
                "{}: malformed header line `{}`",
                path.display(),
                line.trim()
            ),
        }
    }
    let Some(vi) = elements.iter().position(|e| e.0 == "vertex") else {
        bail!("{}: no vertex element", path.display());
    };
    if vi != 0 {
        bail!("{}: the vertex element must come first", path.display());
    }
    let (_, count, props) = &elements[vi];
    let names: Vec<String> = props.iter().map(|p| p.0.clone()).collect();
    let body_len = file_len.saturating_sub(header_len);
    match format.as_deref() {
        // Checked against the file's size before anything is allocated: a header may claim
        // any count.
        Some("binary_little_endian") => {
            let stride: usize = props.iter().map(|p| p.1.size()).sum();
            let need = (stride as u64).checked_mul(*count as u64);
            if need.is_none_or(|n| n > body_len) {
                bail!(
                    "{}: body shorter than the {count} vertices the header declares ({body_len} bytes for {stride} a vertex)",
                    path.display()
                );
            }
        }
        // Every ascii value takes at least two bytes (a digit and a separator; the last one
        // may lack its newline).
        Some("ascii") if (*count as u64).saturating_mul(2 * props.len() as u64) > body_len + 1 => {
            bail!(
                "{}: {count} vertices declared, the file holds {body_len} bytes after the header",
                path.display()
            )
        }
        _ => {}
    }
    let mut values = Vec::with_capacity(count * props.len());
    match format.as_deref() {
        Some("binary_little_endian") => {
            let stride: usize = props.iter().map(|p| p.1.size()).sum();
            let mut body = vec![0u8; stride * count];
            r.read_exact(&mut body).with_context(|| {
                format!(
                    "{}: body shorter than the {count} vertices the header declares",
                    path.display()
                )
            })?;
            for rec in body.chunks_exact(stride) {
                let mut off = 0;
                for (_, ty) in props {
                    values.push(ty.read_le(&rec[off..]));
                    off += ty.size();
                }
            }
        }
        Some("ascii") => {
            let mut n = 0;
            while n < *count {
                line.clear();
                if r.read_line(&mut line)
                    .with_context(|| format!("{}: cannot read body", path.display()))?
                    == 0
                {
                    bail!(
                        "{}: {n} vertices, the header declares {count}",
                        path.display()
                    );
                }
                let t: Vec<&str> = line.split_whitespace().collect();
                if t.is_empty() {
                    continue;
                }
                if t.len() != props.len() {
                    bail!(
                        "{}: vertex {n} has {} values, expected {}",
                        path.display(),
                        t.len(),
                        props.len()
                    );
                }
                for v in t {
                    values.push(v.parse::<f64>().with_context(|| {
                        format!("{}: vertex {n}: `{v}` is not a number", path.display())
                    })?);
                }
                n += 1;
            }
        }
        Some(f) => bail!(
            "{}: unsupported PLY format `{f}` (ascii or binary_little_endian)",
            path.display()
        ),
        None => bail!("{}: PLY header has no format line", path.display()),
    }
    Ok(PlyCloud { names, values })
}

/// One property of a PLY file to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlyColumn<'a> {
    /// Property name.
    pub name: &'a str,
    /// Stored type.
    pub ty: PlyType,
}

/// A header element: name, count, properties.
type Element = (String, usize, Vec<(String, PlyType)>);

/// Writes a binary little-endian PLY file with one vertex element, atomically: the header
/// lists `columns` in order, then `rows` records of `value(row, column)` stored as each
/// column's type ([`write_ply_with_comments`] without comments).
///
/// # Errors
/// If the file cannot be written, naming it.
pub fn write_ply(
    path: &Path,
    columns: &[PlyColumn<'_>],
    rows: usize,
    value: impl Fn(usize, usize) -> f64,
) -> Result<()> {
    write_ply_with_comments(path, &[], columns, rows, value)
}

/// Writes a binary little-endian PLY file with one vertex element, atomically and durably
/// ([`crate::durable::write_atomic`]): `ply`, the format line, one `comment` line per entry of
/// `comments`, `element vertex {rows}`, a `property` line per column, `end_header`, then `rows`
/// records of `value(row, column)` stored as each column's type (integers saturate).
///
/// # Examples
/// ```no_run
/// use trav_pipeline::ply::{PlyColumn, PlyType, read_ply, write_ply_with_comments};
///
/// let columns = [
///     PlyColumn { name: "x", ty: PlyType::F64 },
///     PlyColumn { name: "label", ty: PlyType::U8 },
/// ];
/// write_ply_with_comments("two.ply".as_ref(), &["two points"], &columns, 2, |r, j| {
///     [[0.5, 1.0], [1.5, 0.0]][r][j]
/// })?;
/// let cloud = read_ply("two.ply".as_ref())?;
/// assert_eq!(cloud.values, vec![0.5, 1.0, 1.5, 0.0]);
/// # Ok::<(), anyhow::Error>(())
/// ```
///
/// # Errors
/// A comment with a line break, or a write failure, naming the file.
pub fn write_ply_with_comments(
    path: &Path,
    comments: &[&str],
    columns: &[PlyColumn<'_>],
    rows: usize,
    value: impl Fn(usize, usize) -> f64,
) -> Result<()> {
    let mut header = String::from("ply\nformat binary_little_endian 1.0\n");
    for c in comments {
        if c.contains(['\n', '\r']) {
            bail!("{}: PLY comment `{c}` spans lines", path.display());
        }
        header.push_str(&format!("comment {c}\n"));
    }
    header.push_str(&format!("element vertex {rows}\n"));
    for c in columns {
        header.push_str(&format!("property {} {}\n", c.ty.name(), c.name));
    }
    header.push_str("end_header\n");
    crate::durable::write_atomic_with(path, |w| {
        w.write_all(header.as_bytes())?;
        for r in 0..rows {
            for (j, c) in columns.iter().enumerate() {
                c.ty.write_le(value(r, j), w)?;
            }
        }
        Ok(())
    })
}
