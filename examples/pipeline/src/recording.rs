//! The recording format of DESIGN.md §5: `recording.toml`, `poses.tum`, `scans/*.ply`,
//! `collisions.csv` and the optional `labels.csv`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use voxmap::{Ray, VoxelKey};

use crate::ply::read_ply;

/// `recording.toml`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingMeta {
    /// Format version (1).
    #[serde(default = "one")]
    pub format_version: u32,
    /// Free text.
    #[serde(default)]
    pub notes: String,
    /// The lidar mount.
    pub sensor: SensorMount,
    /// The robot boxes.
    #[serde(default)]
    pub robot: RobotBoxes,
}

fn one() -> u32 {
    1
}

/// base_link → lidar.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorMount {
    /// Translation, metres.
    pub xyz: [f64; 3],
    /// Roll, pitch, yaw, radians.
    #[serde(default)]
    pub rpy: [f64; 3],
}

/// The robot boxes in base_link, `[min x, min y, min z, max x, max y, max z]`, metres.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotBoxes {
    /// Box of a free state.
    pub robot_box: [f64; 6],
    /// Box of a collision state.
    pub collision_box: [f64; 6],
}

impl Default for RobotBoxes {
    fn default() -> Self {
        Self {
            robot_box: [-0.8, -0.35, -0.5, 0.2, 0.35, 0.8],
            collision_box: [0.1, -0.35, -0.5, 0.4, 0.35, 0.8],
        }
    }
}

/// A time-stamped trajectory with interpolation.
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    /// Strictly increasing times, seconds.
    pub times: Vec<f64>,
    /// Poses base_link in world.
    pub poses: Vec<Isometry3<f64>>,
}

impl Trajectory {
    /// Reads a TUM trajectory ("t x y z qx qy qz qw" per line; `#` comments).
    pub fn read_tum(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        let mut traj = Trajectory::default();
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let v: Vec<f64> = line
                .split_whitespace()
                .map(|s| s.parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| anyhow::anyhow!("{}: line {}: not a number", path.display(), n + 1))?;
            if v.len() != 8 {
                bail!(
                    "{}: line {}: {} values, expected 8 (t x y z qx qy qz qw)",
                    path.display(),
                    n + 1,
                    v.len()
                );
            }
            if v.iter().any(|x| !x.is_finite()) {
                bail!("{}: line {}: non-finite value", path.display(), n + 1);
            }
            let q = Quaternion::new(v[7], v[4], v[5], v[6]);
            if (q.norm() - 1.0).abs() > 1e-3 {
                bail!(
                    "{}: line {}: quaternion norm {:.4} is not 1",
                    path.display(),
                    n + 1,
                    q.norm()
                );
            }
            if let Some(&last) = traj.times.last()
                && v[0] <= last
            {
                bail!(
                    "{}: line {}: time {} is not after the previous {last}",
                    path.display(),
                    n + 1,
                    v[0]
                );
            }
            traj.times.push(v[0]);
            traj.poses.push(Isometry3::from_parts(
                Translation3::new(v[1], v[2], v[3]),
                UnitQuaternion::from_quaternion(q),
            ));
        }
        if traj.times.is_empty() {
            bail!("{}: no poses", path.display());
        }
        Ok(traj)
    }

    /// The pose at time `t` (linear in translation, slerp in rotation), if `t` lies within the
    /// trajectory (plus `tolerance` seconds at either end, where the end pose is held).
    pub fn at(&self, t: f64, tolerance: f64) -> Option<Isometry3<f64>> {
        let (first, last) = (*self.times.first()?, *self.times.last()?);
        if !(t >= first - tolerance && t <= last + tolerance) {
            return None;
        }
        let i = self.times.partition_point(|&x| x <= t);
        if i == 0 {
            return Some(self.poses[0]);
        }
        if i == self.times.len() {
            return self.poses.last().copied();
        }
        let (t0, t1) = (self.times[i - 1], self.times[i]);
        let a = (t - t0) / (t1 - t0);
        let (p0, p1) = (&self.poses[i - 1], &self.poses[i]);
        let tr = p0.translation.vector.lerp(&p1.translation.vector, a);
        let rot = p0
            .rotation
            .try_slerp(&p1.rotation, a, 1e-9)
            .unwrap_or(p0.rotation);
        Some(Isometry3::from_parts(Translation3::from(tr), rot))
    }
}

/// A recording directory, opened (scans are read on demand).
#[derive(Clone, Debug)]
pub struct Recording {
    /// The directory.
    pub dir: PathBuf,
    /// `recording.toml`.
    pub meta: RecordingMeta,
    /// `poses.tum`.
    pub trajectory: Trajectory,
    /// `scans/*.ply`, sorted by name.
    pub scans: Vec<PathBuf>,
    /// `collisions.csv`: (time, collision?).
    pub collisions: Vec<(f64, bool)>,
}

/// One sweep as rays.
#[derive(Clone, Debug, Default)]
pub struct Sweep {
    /// The rays, in file order.
    pub rays: Vec<Ray>,
    /// Earliest and latest point time.
    pub time_span: (f64, f64),
    /// Points whose time lies outside the trajectory (skipped).
    pub outside_trajectory: usize,
}

/// Points may be this far (seconds) outside the trajectory; the end pose is held.
const TIME_TOLERANCE: f64 = 0.05;

impl Recording {
    /// Opens and validates a recording directory.
    pub fn open(dir: &Path) -> Result<Self> {
        if !dir.is_dir() {
            bail!("{}: recording directory does not exist", dir.display());
        }
        let meta_path = dir.join("recording.toml");
        let text = std::fs::read_to_string(&meta_path)
            .with_context(|| format!("{}: cannot read", meta_path.display()))?;
        let meta: RecordingMeta = toml::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: {}", meta_path.display(), e.message()))?;
        if meta.format_version != 1 {
            bail!(
                "{}: format_version {} (this build reads 1)",
                meta_path.display(),
                meta.format_version
            );
        }
        if meta
            .sensor
            .xyz
            .iter()
            .chain(&meta.sensor.rpy)
            .any(|v| !v.is_finite())
        {
            bail!("{}: sensor xyz / rpy must be finite", meta_path.display());
        }
        let trajectory = Trajectory::read_tum(&dir.join("poses.tum"))?;
        let scan_dir = dir.join("scans");
        let mut scans: Vec<PathBuf> = std::fs::read_dir(&scan_dir)
            .with_context(|| format!("{}: cannot list scans", scan_dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("ply")))
            .collect();
        scans.sort();
        if scans.is_empty() {
            bail!("{}: no .ply scans", scan_dir.display());
        }
        let collisions = read_collisions(&dir.join("collisions.csv"))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            meta,
            trajectory,
            scans,
            collisions,
        })
    }

    /// The lidar origin in base_link.
    pub fn sensor_offset(&self) -> Vector3<f64> {
        Vector3::from(self.meta.sensor.xyz)
    }

    /// Reads scan `i` into rays: the origin of each point is `pose(time) · extrinsic`.
    pub fn sweep(&self, i: usize) -> Result<Sweep> {
        let path = &self.scans[i];
        let cloud = read_ply(path)?;
        let col = |n: &str| cloud.column(n);
        let (Some(ix), Some(iy), Some(iz)) = (col("x"), col("y"), col("z")) else {
            bail!("{}: vertex properties must include x, y, z", path.display());
        };
        let Some(it) = col("time") else {
            bail!(
                "{}: vertex property `time` (double, seconds) is missing",
                path.display()
            );
        };
        let ii = col("intensity");
        let ir = col("return_number");
        let c = cloud.names.len();
        let offset = Point3::from(self.sensor_offset());
        let mut sweep = Sweep {
            rays: Vec::with_capacity(cloud.rows()),
            time_span: (f64::INFINITY, f64::NEG_INFINITY),
            outside_trajectory: 0,
        };
        // Points of one column share a time: cache the last interpolated pose.
        let mut cache: Option<(f64, Point3<f64>)> = None;
        for r in 0..cloud.rows() {
            let v = &cloud.values[r * c..(r + 1) * c];
            let t = v[it];
            let origin = match cache {
                Some((ct, o)) if ct == t => o,
                _ => match self.trajectory.at(t, TIME_TOLERANCE) {
                    Some(pose) => {
                        let o = pose * offset;
                        cache = Some((t, o));
                        o
                    }
                    None => {
                        sweep.outside_trajectory += 1;
                        continue;
                    }
                },
            };
            sweep.time_span.0 = sweep.time_span.0.min(t);
            sweep.time_span.1 = sweep.time_span.1.max(t);
            let ret = ir.map(|j| v[j]).unwrap_or(1.0);
            sweep.rays.push(Ray {
                origin,
                end: Point3::new(v[ix], v[iy], v[iz]),
                intensity: ii.map(|j| v[j] as f32).unwrap_or(0.0),
                return_number: if ret == 1.0 || ret == 2.0 {
                    ret as u8
                } else {
                    0
                },
            });
        }
        Ok(sweep)
    }
}

fn read_collisions(path: &Path) -> Result<Vec<(f64, bool)>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim() == "time,state" => {}
        _ => bail!("{}: header must be `time,state`", path.display()),
    }
    let mut out: Vec<(f64, bool)> = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let Some((t, s)) = line.split_once(',') else {
            bail!("{}: line {}: expected `time,state`", path.display(), n + 1);
        };
        let t: f64 = t
            .trim()
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .with_context(|| format!("{}: line {}: bad time `{t}`", path.display(), n + 1))?;
        let collision = match s.trim() {
            "free" => false,
            "collision" => true,
            other => bail!(
                "{}: line {}: state `{other}` must be free or collision",
                path.display(),
                n + 1
            ),
        };
        if let Some(&(last, _)) = out.last()
            && t < last
        {
            bail!(
                "{}: line {}: time {t} is before the previous {last}",
                path.display(),
                n + 1
            );
        }
        out.push((t, collision));
    }
    Ok(out)
}

/// Reads `labels.csv` ("x,y,z,label", voxel centres, 1 TR / 0 NTR) into keys at `resolution`.
pub fn read_labels(path: &Path, resolution: f64) -> Result<HashMap<VoxelKey, u8>> {
    let table = voxmap::read_voxel_csv(path, resolution)?;
    let Some(labels) = table.labels else {
        bail!("{}: no `label` column", path.display());
    };
    Ok(table
        .keys
        .into_iter()
        .zip(labels.into_iter().map(|l| l.label))
        .collect())
}
