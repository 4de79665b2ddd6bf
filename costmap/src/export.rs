//! Exports: map_server image (PGM, or PNG in scale mode) + YAML, numpy `.npy`, coloured PNG,
//! and all of them into a folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::config::{ExportConfig, PgmMode, invalid};
use crate::costmap::{
    CellState, Costmap, NAV2_INSCRIBED, NAV2_LETHAL, NAV2_MAX_SCALED, NAV2_UNKNOWN, occupancy_value,
};
use crate::error::{CostmapError, Result};

/// PNG colour of unknown cells.
pub const COLOR_UNKNOWN: [u8; 3] = [128, 128, 128];
/// PNG colour of lethal cells.
pub const COLOR_LETHAL: [u8; 3] = [220, 30, 30];
/// PNG colour of inscribed cells (inflation).
pub const COLOR_INSCRIBED: [u8; 3] = [140, 0, 0];
/// PNG colour of the cheapest observed cell; costlier cells shade towards [`COLOR_OBSERVED_COSTLY`].
pub const COLOR_OBSERVED_CHEAP: [u8; 3] = [40, 235, 40];
/// PNG colour of the costliest observed traversable cell.
pub const COLOR_OBSERVED_COSTLY: [u8; 3] = [0, 80, 0];
/// PNG colour of the cheapest virtual cell; costlier cells shade towards [`COLOR_VIRTUAL_COSTLY`].
pub const COLOR_VIRTUAL_CHEAP: [u8; 3] = [90, 140, 255];
/// PNG colour of the costliest virtual traversable cell.
pub const COLOR_VIRTUAL_COSTLY: [u8; 3] = [0, 0, 110];
/// PNG colour of the robot marker.
pub const COLOR_ROBOT: [u8; 3] = [255, 215, 0];
/// PNG colour of the robot marker's outline.
pub const COLOR_ROBOT_OUTLINE: [u8; 3] = [0, 0, 0];

/// Stem of the files [`Costmap::write_all`] writes (`costmap.png`, `costmap.pgm`, …).
pub const FILE_STEM: &str = "costmap";

/// The margin, in map_server occupancy units `(255 − grey) / 255`, that the greys of the
/// trinary image and the lethal and unknown greys of the scale image keep from the thresholds:
/// two grey levels. (The value greys of the scale image are classified by map_server's
/// rounding instead; each lies within 0.45 of its value, 0.05 from the rounding boundary.)
pub const MAP_SERVER_MARGIN: f64 = 2.0 / 255.0;

/// Grey of unknown cells in the trinary and scale images: map_server's own unknown grey
/// (occupancy 0.196), used whenever it lies between the thresholds with
/// [`MAP_SERVER_MARGIN`] to spare (the defaults); otherwise the grey halfway between them.
pub const PGM_UNKNOWN: u8 = 205;

/// Grey of lethal and inscribed cells in the trinary and scale images (black, occupancy 1).
pub const PGM_OCCUPIED: u8 = 0;

/// Pixel of unknown cells in the raw image (map_server reads values above 100 as −1).
pub const RAW_UNKNOWN: u8 = 255;

/// The files written by [`Costmap::write_all`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CostmapFiles {
    /// Coloured image, `costmap.png`.
    pub png: PathBuf,
    /// map_server image named by the YAML: `costmap.pgm` (trinary, raw) or
    /// `costmap_scale.png` (scale: RGBA, unknown cells transparent); see
    /// [`Costmap::map_image_file_name`].
    pub map_image: PathBuf,
    /// map_server metadata, `costmap.yaml`.
    pub yaml: PathBuf,
    /// Raw f32 cost grid, `costmap.npy`.
    pub npy: PathBuf,
}

fn lerp(a: [u8; 3], b: [u8; 3], t: f32) -> [u8; 3] {
    let mut out = [0u8; 3];
    for k in 0..3 {
        out[k] = (f32::from(a[k]) + (f32::from(b[k]) - f32::from(a[k])) * t).round() as u8;
    }
    out
}

/// Writes `bytes` to `path` atomically and durably: to a temporary file beside it, synced,
/// renamed over `path`, the directory synced. A failure leaves the previous `path` as it was.
fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        std::io::Write::write_all(&mut f, bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty())
            && let Ok(d) = std::fs::File::open(dir)
        {
            d.sync_all()?;
        }
        Ok(())
    };
    write().map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        CostmapError::Io {
            path: path.to_path_buf(),
            source,
        }
    })
}

fn encode_png(width: u32, height: u32, color: png::ColorType, data: &[u8]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut out, width, height);
        encoder.set_color(color);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(data)?;
        writer.finish()?;
    }
    Ok(out)
}

/// map_server's occupancy of a grey pixel with `negate: 0`.
fn occupancy(grey: u8) -> f64 {
    (255.0 - f64::from(grey)) / 255.0
}

/// The grey whose occupancy is nearest `occupancy`.
fn grey_of(occupancy: f64) -> u8 {
    (255.0 * (1.0 - occupancy)).round().clamp(0.0, 255.0) as u8
}

/// Largest distance, in value units, between a scale-mode value and map_server's unrounded
/// reading of its grey (`100 · ratio`); 0.5 would be the rounding boundary.
const SCALE_TOLERANCE: f64 = 0.45;

/// The greys of the trinary and scale images for the configured thresholds.
struct Greys {
    /// Grey of unknown cells.
    unknown: u8,
    /// Darkest grey of a trinary traversable cell (occupancy at most half of `free_thresh`).
    free_darkest: u8,
    /// Scale-mode grey of the occupancy values 1..=99.
    scale: [u8; 99],
}

impl Greys {
    fn new(e: &ExportConfig) -> Self {
        let (free, occupied) = (e.free_thresh, e.occupied_thresh);
        let preferred = occupancy(PGM_UNKNOWN);
        let unknown =
            if free + MAP_SERVER_MARGIN <= preferred && preferred <= occupied - MAP_SERVER_MARGIN {
                PGM_UNKNOWN
            } else {
                grey_of(0.5 * (free + occupied))
            };
        let free_darkest = (255.0 * (1.0 - 0.5 * free)).ceil().clamp(0.0, 255.0) as u8;
        let mut scale = [0u8; 99];
        for (k, grey) in scale.iter_mut().enumerate() {
            let value = (k + 1) as f64;
            *grey = grey_of(free + (occupied - free) * value / 100.0);
        }
        Self {
            unknown,
            free_darkest,
            scale,
        }
    }

    /// The trinary grey of a traversable cell with Nav2 value `nav2` (1..=252): 255 for the
    /// cheapest, `free_darkest` for the costliest.
    fn trinary(&self, nav2: u8) -> u8 {
        let t = f32::from(nav2.saturating_sub(1)) / f32::from(NAV2_MAX_SCALED - 1);
        (255.0 - t.min(1.0) * f32::from(255 - self.free_darkest)).round() as u8
    }

    /// The scale grey of an occupancy value 0..=99.
    fn scale(&self, value: i8) -> u8 {
        match value {
            1..=99 => self.scale[value as usize - 1],
            _ => 255,
        }
    }
}

/// Checks that the thresholds classify every grey the configured mode writes: the free,
/// unknown and lethal greys with [`MAP_SERVER_MARGIN`] to spare, the scale value greys within
/// [`SCALE_TOLERANCE`] of their value (part of [`ExportConfig::validate`]).
pub(crate) fn check_thresholds(e: &ExportConfig) -> Result<()> {
    if e.pgm_mode == PgmMode::Raw {
        return Ok(()); // map_server ignores the thresholds in raw mode
    }
    let (free, occupied) = (e.free_thresh, e.occupied_thresh);
    let mode = e.pgm_mode.as_str();
    if occupancy(PGM_OCCUPIED) < occupied + MAP_SERVER_MARGIN {
        return Err(invalid(
            "export.occupied_thresh",
            occupied,
            format!("{mode} mode: black (lethal) must read occupied: need ≤ 1 − 2/255 ≈ 0.992"),
        ));
    }
    let greys = Greys::new(e);
    let unknown = occupancy(greys.unknown);
    if !(free + MAP_SERVER_MARGIN <= unknown && unknown <= occupied - MAP_SERVER_MARGIN) {
        return Err(invalid(
            "export.occupied_thresh",
            occupied,
            format!(
                "{mode} mode: no grey between free_thresh ({free}) and occupied_thresh for \
                 unknown cells: need occupied_thresh − free_thresh ≥ 5/255 ≈ 0.02"
            ),
        ));
    }
    match e.pgm_mode {
        PgmMode::Trinary if occupancy(greys.free_darkest) + MAP_SERVER_MARGIN > free => {
            Err(invalid(
                "export.free_thresh",
                free,
                "trinary mode: white must read free: need ≥ 4/255 ≈ 0.016",
            ))
        }
        PgmMode::Scale => {
            for (k, &grey) in greys.scale.iter().enumerate() {
                let read = 100.0 * (occupancy(grey) - free) / (occupied - free);
                if (read - (k + 1) as f64).abs() > SCALE_TOLERANCE {
                    return Err(invalid(
                        "export.occupied_thresh",
                        occupied,
                        format!(
                            "scale mode: occupied_thresh − free_thresh (free_thresh {free}) \
                             must be ≥ 0.44 so that each value 1–99 has its own grey"
                        ),
                    ));
                }
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

/// Decimals that print every multiple of `resolution` exactly: the decimals of `resolution`
/// itself, at least 1 (so that YAML reads a float), at most 9 (for resolutions such as 1/3).
fn decimals(resolution: f64) -> usize {
    (1..=9)
        .find(|&d| {
            let scaled = resolution * 10f64.powi(d as i32);
            (scaled - scaled.round()).abs() <= 1e-6
        })
        .unwrap_or(9)
}

impl Costmap {
    /// The grey (or raw) pixel of each cell in map_server's convention, row-major with row 0
    /// the **top** of the image = the window's maximum y.
    fn map_pixels(&self) -> Vec<u8> {
        let e = &self.config.export;
        let greys = Greys::new(e);
        let mut out = Vec::with_capacity(self.cols * self.rows);
        for row in (0..self.rows).rev() {
            for &v in &self.nav2[row * self.cols..(row + 1) * self.cols] {
                let lethal = v == NAV2_LETHAL || v == NAV2_INSCRIBED;
                out.push(match e.pgm_mode {
                    PgmMode::Trinary | PgmMode::Scale if lethal => PGM_OCCUPIED,
                    PgmMode::Trinary | PgmMode::Scale if v == NAV2_UNKNOWN => greys.unknown,
                    PgmMode::Trinary => greys.trinary(v),
                    PgmMode::Scale => greys.scale(occupancy_value(v)),
                    PgmMode::Raw if v == NAV2_UNKNOWN => RAW_UNKNOWN,
                    PgmMode::Raw => occupancy_value(v) as u8,
                });
            }
        }
        out
    }

    /// The grid as a binary PGM (P5): one byte per cell, first image row = the window's
    /// maximum y (map_server's convention), encoded by
    /// [`ExportConfig::pgm_mode`](crate::ExportConfig::pgm_mode) (see [`PgmMode`]).
    ///
    /// Trinary (default): lethal and inscribed cells 0, unknown [`PGM_UNKNOWN`], traversable
    /// cells from 255 (cheapest) down to the grey whose occupancy is half of `free_thresh`.
    /// Raw: the occupancy values ([`occupancy_value`]), unknown [`RAW_UNKNOWN`].
    ///
    /// Scale: the greys of the scale image **without its alpha channel**, so unknown cells read
    /// as a mid value, not as unknown: map_server needs [`Costmap::to_map_image`] (a PNG with
    /// alpha) in that mode, which [`Costmap::write_all`] writes.
    pub fn to_pgm(&self) -> Vec<u8> {
        let mut out = format!("P5\n{} {}\n255\n", self.cols, self.rows).into_bytes();
        out.extend(self.map_pixels());
        out
    }

    /// The file name of the map_server image [`Costmap::write_all`] writes and the YAML names:
    /// `costmap.pgm` in trinary and raw mode, `costmap_scale.png` in scale mode.
    pub fn map_image_file_name(&self) -> String {
        match self.config.export.pgm_mode {
            PgmMode::Scale => format!("{FILE_STEM}_scale.png"),
            PgmMode::Trinary | PgmMode::Raw => format!("{FILE_STEM}.pgm"),
        }
    }

    /// The map_server image: [`Costmap::to_pgm`] in trinary and raw mode; in scale mode an
    /// RGBA PNG (8 bit, grey in R = G = B) whose unknown cells are fully transparent and all
    /// others opaque, as map_server reads unknown from the alpha channel in scale mode (the
    /// layout Nav2's map_saver writes).
    ///
    /// # Errors
    /// [`CostmapError::Png`] if the encoder fails.
    pub fn to_map_image(&self) -> Result<Vec<u8>> {
        if self.config.export.pgm_mode != PgmMode::Scale {
            return Ok(self.to_pgm());
        }
        let greys = self.map_pixels();
        let mut rgba = Vec::with_capacity(4 * greys.len());
        let flipped = (0..self.rows)
            .rev()
            .flat_map(|row| row * self.cols..(row + 1) * self.cols);
        for (grey, i) in greys.iter().zip(flipped) {
            let alpha = if self.nav2[i] == NAV2_UNKNOWN { 0 } else { 255 };
            rgba.extend_from_slice(&[*grey, *grey, *grey, alpha]);
        }
        encode_png(
            self.cols as u32,
            self.rows as u32,
            png::ColorType::Rgba,
            &rgba,
        )
    }

    /// The map_server YAML for the image named `image`: `image`, `mode`, `resolution`,
    /// `origin` (`[x, y, yaw]` of the image's lower-left corner = the window's minimum corner),
    /// `negate: 0`, `occupied_thresh`, `free_thresh`.
    ///
    /// `resolution` and `origin` are printed with the decimals of the resolution (at least 1,
    /// at most 9): `-3.3` at 0.1 m, `-1.65` at 0.05 m, never `-3.3000000000000003`.
    pub fn to_map_yaml(&self, image: &str) -> String {
        let e = &self.config.export;
        let o = self.origin();
        let d = decimals(self.config.resolution);
        let mut s = String::new();
        // Writing into a String cannot fail.
        let _ = writeln!(s, "image: {image}");
        let _ = writeln!(s, "mode: {}", e.pgm_mode.as_str());
        let _ = writeln!(s, "resolution: {:.d$}", self.config.resolution);
        let _ = writeln!(s, "origin: [{:.d$}, {:.d$}, 0.0]", o.x, o.y);
        let _ = writeln!(s, "negate: 0");
        let _ = writeln!(s, "occupied_thresh: {:?}", e.occupied_thresh);
        let _ = writeln!(s, "free_thresh: {:?}", e.free_thresh);
        s
    }

    /// The cost grid as a numpy `.npy` (format 1.0): `<f4`, C order, shape `(rows, cols)` =
    /// `[y, x]`, row 0 at the window's minimum y, column 0 at its minimum x, value = cell cost
    /// (`+inf` lethal or inscribed, NaN unknown).
    pub fn to_npy(&self) -> Vec<u8> {
        let mut header = format!(
            "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}), }}",
            self.rows, self.cols
        );
        // magic (6) + version (2) + header length (2) + header + '\n', padded to 64 bytes.
        let unpadded = 10 + header.len() + 1;
        header.extend(std::iter::repeat_n(
            ' ',
            unpadded.next_multiple_of(64) - unpadded,
        ));
        header.push('\n');
        let mut out = Vec::with_capacity(10 + header.len() + 4 * self.cost.len());
        out.extend_from_slice(b"\x93NUMPY\x01\x00");
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        for c in &self.cost {
            out.extend_from_slice(&c.to_le_bytes());
        }
        out
    }

    /// The colour of one cell in the PNG.
    fn cell_color(&self, i: usize) -> [u8; 3] {
        let v = self.nav2[i];
        let t = f32::from(v.saturating_sub(1)) / f32::from(NAV2_MAX_SCALED - 1);
        match (v, self.state[i]) {
            (NAV2_UNKNOWN, _) => COLOR_UNKNOWN,
            (NAV2_LETHAL, _) => COLOR_LETHAL,
            (NAV2_INSCRIBED, _) => COLOR_INSCRIBED,
            (_, CellState::Virtual) => lerp(COLOR_VIRTUAL_CHEAP, COLOR_VIRTUAL_COSTLY, t),
            _ => lerp(COLOR_OBSERVED_CHEAP, COLOR_OBSERVED_COSTLY, t),
        }
    }

    /// The RGB pixels of the PNG, row-major, top row = maximum y, with the robot marker.
    pub(crate) fn png_pixels(&self) -> (u32, u32, Vec<u8>) {
        let e = &self.config.export;
        let s = e.png_pixels_per_cell as usize;
        let (w, h) = (self.cols * s, self.rows * s);
        let mut rgb = vec![0u8; w * h * 3];
        for py in 0..h {
            let row = self.rows - 1 - py / s;
            for px in 0..w {
                let color = self.cell_color(row * self.cols + px / s);
                rgb[(py * w + px) * 3..(py * w + px) * 3 + 3].copy_from_slice(&color);
            }
        }
        // Robot marker: a filled disc with an outline, in pixel coordinates.
        let o = self.origin();
        let px_per_m = s as f64 / self.config.resolution;
        let cx = (self.robot.x - o.x) * px_per_m;
        let cy = h as f64 - (self.robot.y - o.y) * px_per_m;
        let radius = (e.robot_marker_radius * px_per_m).max(2.0);
        for py in 0..h {
            for px in 0..w {
                let d = (px as f64 + 0.5 - cx).hypot(py as f64 + 0.5 - cy);
                if d <= radius {
                    let color = if d > radius - 1.0 {
                        COLOR_ROBOT_OUTLINE
                    } else {
                        COLOR_ROBOT
                    };
                    rgb[(py * w + px) * 3..(py * w + px) * 3 + 3].copy_from_slice(&color);
                }
            }
        }
        (w as u32, h as u32, rgb)
    }

    /// The coloured PNG (RGB, 8 bit): observed traversable cells green (brighter = cheaper),
    /// virtual traversable cells blue (brighter = cheaper), lethal red, inscribed dark red,
    /// unknown grey, the robot a yellow disc; top row = maximum y, each cell
    /// [`png_pixels_per_cell`](crate::ExportConfig::png_pixels_per_cell) pixels wide.
    ///
    /// # Errors
    /// [`CostmapError::Png`] if the encoder fails.
    pub fn to_png(&self) -> Result<Vec<u8>> {
        let (w, h, rgb) = self.png_pixels();
        encode_png(w, h, png::ColorType::Rgb, &rgb)
    }

    /// Writes `costmap.png` (coloured), the map_server image ([`Costmap::map_image_file_name`]:
    /// `costmap.pgm`, or `costmap_scale.png` in scale mode), `costmap.yaml` (naming that image)
    /// and `costmap.npy` into `dir`, creating it if needed. Each file is written atomically
    /// (a temporary file renamed over it, synced): a crash or a failed write leaves every file
    /// its previous complete version or its new one.
    ///
    /// # Errors
    /// [`CostmapError::Io`] naming the path that failed, [`CostmapError::Png`].
    pub fn write_all(&self, dir: impl AsRef<Path>) -> Result<CostmapFiles> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|source| CostmapError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let image = self.map_image_file_name();
        let files = CostmapFiles {
            png: dir.join(format!("{FILE_STEM}.png")),
            map_image: dir.join(&image),
            yaml: dir.join(format!("{FILE_STEM}.yaml")),
            npy: dir.join(format!("{FILE_STEM}.npy")),
        };
        write_file(&files.png, &self.to_png()?)?;
        write_file(&files.map_image, &self.to_map_image()?)?;
        write_file(&files.yaml, self.to_map_yaml(&image).as_bytes())?;
        write_file(&files.npy, &self.to_npy())?;
        Ok(files)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use crate::{
        CellState, Costmap, CostmapBuilder, CostmapConfig, ExportConfig, PgmMode, TeVoxel,
    };
    use nalgebra::{Point3, Vector3};
    use voxmap::VoxelKey;

    /// A 256 × 1 map whose cell `i` has Nav2 value `i` (0 free … 255 unknown).
    fn every_nav2_value(export: ExportConfig) -> Costmap {
        let n = 256;
        Costmap {
            config: CostmapConfig {
                export,
                ..CostmapConfig::default()
            },
            robot: Point3::origin(),
            origin_key: (0, 0),
            z_levels: (0, 1),
            voxels_in_window: 0,
            cols: n,
            rows: 1,
            mean_prob: vec![0.5; n],
            height: vec![0.0; n],
            state: vec![CellState::Observed; n],
            cost: vec![1.0; n],
            nav2: (0..=255).collect(),
            virtual_sweep: vec![0; n],
        }
    }

    /// What each mode should make map_server read for Nav2 value `v`.
    fn intended(mode: PgmMode, v: u8) -> i32 {
        match (mode, v) {
            (_, 255) => -1,
            (_, 253 | 254) => 100,
            (_, 0) => 0,
            (PgmMode::Trinary, _) => 0,
            (_, v) => ((f64::from(v) * 100.0 / 254.0).round() as i32).clamp(1, 99),
        }
    }

    /// nav2_map_server's reading of one grey (alpha given separately; PGMs are opaque).
    fn read(mode: PgmMode, grey: u8, alpha: u8, free: f64, occupied: f64) -> i32 {
        let occ = 1.0 - f64::from(grey) / 255.0;
        match mode {
            PgmMode::Raw => {
                if grey <= 100 {
                    i32::from(grey)
                } else {
                    -1
                }
            }
            PgmMode::Trinary if occupied < occ => 100,
            PgmMode::Trinary if occ < free => 0,
            PgmMode::Trinary => -1,
            PgmMode::Scale if alpha != 255 => -1,
            PgmMode::Scale if occupied < occ => 100,
            PgmMode::Scale if occ < free => 0,
            PgmMode::Scale => ((occ - free) / (occupied - free) * 100.0).round_ties_even() as i32,
        }
    }

    #[test]
    fn every_nav2_value_reads_back_in_every_mode() {
        for mode in [PgmMode::Trinary, PgmMode::Scale, PgmMode::Raw] {
            for (free, occupied) in [(0.1, 0.9), (0.196, 0.65), (0.0, 0.99), (0.25, 0.75)] {
                if mode == PgmMode::Trinary && free == 0.0 {
                    continue; // white cannot read free
                }
                let export = ExportConfig {
                    pgm_mode: mode,
                    free_thresh: free,
                    occupied_thresh: occupied,
                    ..ExportConfig::default()
                };
                export.validate().unwrap();
                let map = every_nav2_value(export);
                let greys = map.map_pixels();
                let alphas: Vec<u8> = if mode == PgmMode::Scale {
                    let png = map.to_map_image().unwrap();
                    let decoder = png::Decoder::new(std::io::Cursor::new(png));
                    let mut reader = decoder.read_info().unwrap();
                    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
                    reader.next_frame(&mut buf).unwrap();
                    for (k, px) in buf.chunks_exact(4).enumerate() {
                        assert_eq!([px[0], px[1], px[2]], [greys[k]; 3]);
                    }
                    buf.chunks_exact(4).map(|px| px[3]).collect()
                } else {
                    vec![255; 256]
                };
                for v in 0..=255u8 {
                    let i = usize::from(v);
                    let got = read(mode, greys[i], alphas[i], free, occupied);
                    assert_eq!(
                        got,
                        intended(mode, v),
                        "{mode:?} ({free}, {occupied}) nav2 {v} grey {}",
                        greys[i]
                    );
                    let value_grey = mode == PgmMode::Scale && v <= 252;
                    if mode != PgmMode::Raw && !value_grey {
                        let occ = 1.0 - f64::from(greys[i]) / 255.0;
                        for t in [free, occupied] {
                            assert!(
                                (occ - t).abs() >= super::MAP_SERVER_MARGIN - 1e-12,
                                "{mode:?} ({free}, {occupied}) nav2 {v} grey {}",
                                greys[i]
                            );
                        }
                    }
                }
                // Scale greys get darker as the cost grows.
                if mode == PgmMode::Scale {
                    assert!(greys[1..=252].windows(2).all(|w| w[0] >= w[1]));
                }
            }
        }
    }

    #[test]
    fn decimals_follow_the_resolution() {
        for (r, d) in [
            (0.1, 1),
            (0.05, 2),
            (0.25, 2),
            (0.125, 3),
            (1.0, 1),
            (2.0, 1),
        ] {
            assert_eq!(super::decimals(r), d, "{r}");
        }
        assert_eq!(super::decimals(1.0 / 3.0), 9);
    }

    #[test]
    fn npy_header_is_padded_for_any_shape() {
        for (w, h) in [(0.1, 0.1), (1.0, 0.3), (10.0, 10.0), (123.4, 0.7)] {
            let config = CostmapConfig {
                window_min: Vector3::new(-w / 2.0, -h / 2.0, -1.0),
                window_max: Vector3::new(w / 2.0, h / 2.0, 1.0),
                min_neighbours: 1,
                ..CostmapConfig::default()
            };
            let map = CostmapBuilder::new(config)
                .unwrap()
                .build(
                    &[TeVoxel::new(VoxelKey::new(0, 0, 0), 0.5)],
                    &Point3::origin(),
                )
                .unwrap();
            let npy = map.to_npy();
            let len = u16::from_le_bytes([npy[8], npy[9]]) as usize;
            assert_eq!((10 + len) % 64, 0);
            assert_eq!(npy.len(), 10 + len + 4 * map.cols() * map.rows());
            assert_eq!(npy[10 + len - 1], b'\n');
        }
    }
}
