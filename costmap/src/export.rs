//! Exports: map_server PGM + YAML, numpy `.npy`, coloured PNG, and all of them into a folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::config::PgmMode;
use crate::costmap::{
    CellState, Costmap, NAV2_INSCRIBED, NAV2_LETHAL, NAV2_MAX_SCALED, NAV2_UNKNOWN,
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

/// Names of the files [`Costmap::write_all`] writes.
pub const FILE_STEM: &str = "costmap";

/// The files written by [`Costmap::write_all`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CostmapFiles {
    /// Coloured image.
    pub png: PathBuf,
    /// map_server image.
    pub pgm: PathBuf,
    /// map_server metadata.
    pub yaml: PathBuf,
    /// Raw f32 cost grid.
    pub npy: PathBuf,
}

fn lerp(a: [u8; 3], b: [u8; 3], t: f32) -> [u8; 3] {
    let mut out = [0u8; 3];
    for k in 0..3 {
        out[k] = (f32::from(a[k]) + (f32::from(b[k]) - f32::from(a[k])) * t).round() as u8;
    }
    out
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|source| CostmapError::Io {
        path: path.to_path_buf(),
        source,
    })
}

impl Costmap {
    /// The PGM pixel of each cell in map_server's convention, row-major with row 0 the **top**
    /// of the image = the window's maximum y.
    fn pgm_pixels(&self) -> Vec<u8> {
        let e = &self.config.export;
        // Lowest pixel map_server still reads as free: occ = 1 − p/255 < free_thresh.
        let free_min = ((255.0 * (1.0 - e.free_thresh)).floor() as i64 + 1).clamp(0, 255) as f32;
        let mut unknown = (255.0 * (1.0 - e.free_thresh)).floor();
        if 1.0 - unknown / 255.0 > e.occupied_thresh || 1.0 - unknown / 255.0 < e.free_thresh {
            unknown = (255.0 * (1.0 - 0.5 * (e.free_thresh + e.occupied_thresh))).round();
        }
        let mut out = Vec::with_capacity(self.cols * self.rows);
        for row in (0..self.rows).rev() {
            for &v in &self.nav2[row * self.cols..(row + 1) * self.cols] {
                let lethal = v == NAV2_LETHAL || v == NAV2_INSCRIBED;
                let t = f32::from(v.saturating_sub(1)) / f32::from(NAV2_MAX_SCALED - 1);
                out.push(match e.pgm_mode {
                    PgmMode::Trinary if lethal => 0,
                    PgmMode::Trinary if v == NAV2_UNKNOWN => unknown as u8,
                    PgmMode::Trinary => (255.0 - t * (255.0 - free_min)).round() as u8,
                    PgmMode::Raw if lethal => 100,
                    PgmMode::Raw if v == NAV2_UNKNOWN => 255,
                    PgmMode::Raw => (f32::from(v) * 100.0 / 254.0).round().clamp(1.0, 99.0) as u8,
                });
            }
        }
        out
    }

    /// The grid as a binary PGM (P5) for ROS map_server: one byte per cell, first image row =
    /// the window's maximum y (map_server's convention), encoded by
    /// [`ExportConfig::pgm_mode`](crate::ExportConfig::pgm_mode).
    ///
    /// Trinary (default, `negate: 0`): lethal and inscribed cells 0 (black, occupied), unknown
    /// 205 (map_server's unknown grey), traversable cells from 255 (cheapest) down to the lowest
    /// pixel map_server still reads as free (206 with `free_thresh` 0.196), darker = costlier.
    pub fn to_pgm(&self) -> Vec<u8> {
        let mut out = format!("P5\n{} {}\n255\n", self.cols, self.rows).into_bytes();
        out.extend(self.pgm_pixels());
        out
    }

    /// The map_server YAML for the PGM named `image`: `image`, `mode`, `resolution`, `origin`
    /// (`[x, y, yaw]` of the image's lower-left corner = the window's minimum corner),
    /// `negate`, `occupied_thresh`, `free_thresh`.
    pub fn to_map_yaml(&self, image: &str) -> String {
        let e = &self.config.export;
        let o = self.origin();
        let mut s = String::new();
        // Writing into a String cannot fail.
        let _ = writeln!(s, "image: {image}");
        let _ = writeln!(s, "mode: {}", e.pgm_mode.as_str());
        let _ = writeln!(s, "resolution: {:?}", self.config.resolution);
        let _ = writeln!(s, "origin: [{:?}, {:?}, 0.0]", o.x, o.y);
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
        let mut out = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut out, w, h);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder.write_header()?;
            writer.write_image_data(&rgb)?;
            writer.finish()?;
        }
        Ok(out)
    }

    /// Writes `costmap.png`, `costmap.pgm`, `costmap.yaml` (referring to `costmap.pgm`) and
    /// `costmap.npy` into `dir`, creating it if needed.
    ///
    /// # Errors
    /// [`CostmapError::Io`] naming the path that failed, [`CostmapError::Png`].
    pub fn write_all(&self, dir: impl AsRef<Path>) -> Result<CostmapFiles> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|source| CostmapError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let files = CostmapFiles {
            png: dir.join(format!("{FILE_STEM}.png")),
            pgm: dir.join(format!("{FILE_STEM}.pgm")),
            yaml: dir.join(format!("{FILE_STEM}.yaml")),
            npy: dir.join(format!("{FILE_STEM}.npy")),
        };
        write_file(&files.png, &self.to_png()?)?;
        write_file(&files.pgm, &self.to_pgm())?;
        write_file(
            &files.yaml,
            self.to_map_yaml(&format!("{FILE_STEM}.pgm")).as_bytes(),
        )?;
        write_file(&files.npy, &self.to_npy())?;
        Ok(files)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use crate::{Costmap, CostmapConfig, TeVoxel};
    use nalgebra::Point3;
    use voxmap::VoxelKey;

    #[test]
    fn npy_header_is_padded_for_any_shape() {
        for (w, h) in [(0.1, 0.1), (1.0, 0.3), (10.0, 10.0), (123.4, 0.7)] {
            let config = CostmapConfig {
                window_min: [-w / 2.0, -h / 2.0, -1.0],
                window_max: [w / 2.0, h / 2.0, 1.0],
                min_neighbours: 1,
                ..CostmapConfig::default()
            };
            let map = Costmap::build(
                &[TeVoxel::new(VoxelKey::new(0, 0, 0), 0.5)],
                &Point3::origin(),
                &config,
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
