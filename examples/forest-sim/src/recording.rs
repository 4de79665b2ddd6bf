//! The recording writer (DESIGN.md §5): what the pipeline replays.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{ForestSimError, Result};
use crate::labels::GroundTruth;
use crate::lidar::{LidarConfig, Sweep};
use crate::robot::RobotConfig;
use crate::sim::{CollisionState, PoseSample, SimConfig, SimEvent, Simulator};

/// `recording.toml`'s `[sensor]` table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorMeta {
    /// base_link → lidar translation (lidar origin in base_link), metres.
    pub xyz: [f64; 3],
    /// Static mount orientation (roll, pitch, yaw), radians; the spin is inside the sensor.
    pub rpy: [f64; 3],
}

/// `recording.toml`'s `[robot]` table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotMeta {
    /// Free-state box in base_link `[min xyz, max xyz]`, metres.
    pub robot_box: [f64; 6],
    /// Collision-state box in base_link, metres.
    pub collision_box: [f64; 6],
}

/// The contents of `recording.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordingMeta {
    /// Always 1.
    pub format_version: u32,
    /// Free text.
    pub notes: String,
    /// Sensor extrinsic.
    pub sensor: SensorMeta,
    /// Robot boxes.
    pub robot: RobotMeta,
}

impl RecordingMeta {
    /// The metadata for a sensor and robot.
    pub fn new(lidar: &LidarConfig, robot: &RobotConfig, notes: String) -> Self {
        Self {
            format_version: 1,
            notes,
            sensor: SensorMeta {
                xyz: lidar.mount_xyz,
                rpy: lidar.mount_rpy,
            },
            robot: RobotMeta {
                robot_box: robot.robot_box,
                collision_box: robot.collision_box,
            },
        }
    }
}

/// Counts of a written recording.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RecordingSummary {
    /// Sweeps written (`scans/*.ply`).
    pub sweeps: usize,
    /// Points written.
    pub points: usize,
    /// Second returns among them.
    pub second_returns: usize,
    /// Pose samples written (`poses.tum`, `collisions.csv`).
    pub pose_samples: usize,
    /// Pose samples flagged `collision`.
    pub collision_samples: usize,
    /// Collision episodes (runs of consecutive `collision` samples).
    pub collision_events: usize,
    /// Length of the run, seconds.
    pub duration_s: f64,
    /// Distance driven (true), metres.
    pub distance_m: f64,
    /// Labelled voxels in `labels.csv` (0 if none was written).
    pub labelled_voxels: usize,
    /// Of which traversable.
    pub traversable_voxels: usize,
}

/// Streaming writer of a recording directory.
#[derive(Debug)]
pub struct RecordingWriter {
    dir: PathBuf,
    poses: BufWriter<File>,
    collisions: BufWriter<File>,
    summary: RecordingSummary,
    first_time: Option<f64>,
    last_time: f64,
    in_collision: bool,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ForestSimError + '_ {
    move |source| ForestSimError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn create(path: PathBuf) -> Result<BufWriter<File>> {
    let file = File::create(&path).map_err(io_err(&path))?;
    Ok(BufWriter::new(file))
}

impl RecordingWriter {
    /// Create `dir` (and `dir/scans`) and write `recording.toml`.
    ///
    /// # Errors
    /// [`ForestSimError::Io`] when the directory or a file cannot be created.
    pub fn create(dir: &Path, meta: &RecordingMeta) -> Result<Self> {
        let scans = dir.join("scans");
        std::fs::create_dir_all(&scans).map_err(io_err(&scans))?;
        let text = toml::to_string(meta).map_err(|e| ForestSimError::Serialize {
            what: "recording.toml",
            message: e.to_string(),
        })?;
        let meta_path = dir.join("recording.toml");
        std::fs::write(&meta_path, text).map_err(io_err(&meta_path))?;
        let poses = create(dir.join("poses.tum"))?;
        let mut collisions = create(dir.join("collisions.csv"))?;
        let path = dir.join("collisions.csv");
        writeln!(collisions, "time,state").map_err(io_err(&path))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            poses,
            collisions,
            summary: RecordingSummary::default(),
            first_time: None,
            last_time: 0.0,
            in_collision: false,
        })
    }

    /// Append a pose sample to `poses.tum` (estimated pose) and `collisions.csv`.
    ///
    /// # Errors
    /// [`ForestSimError::Io`] on a write failure.
    pub fn write_pose(&mut self, pose: &PoseSample) -> Result<()> {
        let t = &pose.estimated.translation.vector;
        let q = pose.estimated.rotation.quaternion();
        let path = self.dir.join("poses.tum");
        writeln!(
            self.poses,
            "{:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
            pose.time, t.x, t.y, t.z, q.i, q.j, q.k, q.w
        )
        .map_err(io_err(&path))?;
        let path = self.dir.join("collisions.csv");
        writeln!(
            self.collisions,
            "{:.6},{}",
            pose.time,
            pose.collision.as_str()
        )
        .map_err(io_err(&path))?;
        self.summary.pose_samples += 1;
        let collision = pose.collision == CollisionState::Collision;
        if collision {
            self.summary.collision_samples += 1;
            if !self.in_collision {
                self.summary.collision_events += 1;
            }
        }
        self.in_collision = collision;
        self.first_time.get_or_insert(pose.time);
        self.last_time = pose.time;
        Ok(())
    }

    /// Write one sweep as `scans/NNNNNN.ply` (binary little endian).
    ///
    /// # Errors
    /// [`ForestSimError::Io`] on a write failure.
    pub fn write_sweep(&mut self, sweep: &Sweep) -> Result<()> {
        let path = self
            .dir
            .join("scans")
            .join(format!("{:06}.ply", self.summary.sweeps));
        write_ply(&path, sweep)?;
        self.summary.sweeps += 1;
        self.summary.points += sweep.points.len();
        self.summary.second_returns += sweep.second_returns();
        Ok(())
    }

    /// Write `labels.csv`.
    ///
    /// # Errors
    /// [`ForestSimError::Io`] on a write failure.
    pub fn write_labels(&mut self, labels: &GroundTruth) -> Result<()> {
        labels.write_csv(&self.dir.join("labels.csv"))?;
        let (tr, _) = labels.class_counts();
        self.summary.labelled_voxels = labels.len();
        self.summary.traversable_voxels = tr;
        Ok(())
    }

    /// Flush everything and return the counts.
    ///
    /// # Errors
    /// [`ForestSimError::Io`] on a write failure.
    pub fn finish(mut self) -> Result<RecordingSummary> {
        let path = self.dir.join("poses.tum");
        self.poses.flush().map_err(io_err(&path))?;
        let path = self.dir.join("collisions.csv");
        self.collisions.flush().map_err(io_err(&path))?;
        self.summary.duration_s = self.first_time.map_or(0.0, |t0| self.last_time - t0);
        Ok(self.summary)
    }
}

/// Write one sweep as a binary little-endian PLY with vertex properties
/// `double x, double y, double z, double time, float intensity, uchar return_number`.
///
/// # Errors
/// [`ForestSimError::Io`] on a write failure.
pub fn write_ply(path: &Path, sweep: &Sweep) -> Result<()> {
    let mut w = create(path.to_path_buf())?;
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment forest-sim sweep {} start {:.6}\n\
         element vertex {}\nproperty double x\nproperty double y\nproperty double z\n\
         property double time\nproperty float intensity\nproperty uchar return_number\n\
         end_header\n",
        sweep.index,
        sweep.start_time,
        sweep.points.len()
    );
    let err = io_err(path);
    let mut buf = Vec::with_capacity(header.len() + sweep.points.len() * 37);
    buf.extend_from_slice(header.as_bytes());
    for p in &sweep.points {
        buf.extend_from_slice(&p.position.x.to_le_bytes());
        buf.extend_from_slice(&p.position.y.to_le_bytes());
        buf.extend_from_slice(&p.position.z.to_le_bytes());
        buf.extend_from_slice(&p.time.to_le_bytes());
        buf.extend_from_slice(&p.intensity.to_le_bytes());
        buf.push(p.return_number);
    }
    w.write_all(&buf).map_err(err)?;
    w.flush().map_err(io_err(path))
}

/// Simulate `config` with the operator driving for `config.duration_s` and write the
/// recording (with `labels.csv` at `config.label_resolution`) into `out_dir`.
///
/// # Errors
/// Configuration and placement errors, [`ForestSimError::Io`] on a write failure.
pub fn write_recording(config: &SimConfig, out_dir: &Path) -> Result<RecordingSummary> {
    let sim = Simulator::new(config.clone())?;
    let notes = format!(
        "forest-sim: scene {} seed {} ({} x {} m), run seed {}, {:.1} s of operator-driven \
         data collection. The VLP-16 is tilted {} deg and spun about the mount's z axis at {} Hz \
         inside the sensor; points are in the estimated (drifting) world frame.",
        config.scene.preset.name(),
        config.scene.seed,
        config.scene.size[0],
        config.scene.size[1],
        config.seed,
        config.duration_s,
        config.lidar.tilt_deg,
        config.lidar.spin_rate_hz
    );
    let meta = RecordingMeta::new(&config.lidar, &config.robot, notes);
    let labels = sim.scene().ground_truth(config.label_resolution)?;
    let mut writer = RecordingWriter::create(out_dir, &meta)?;
    let mut events = sim.events();
    for event in events.by_ref() {
        match event {
            SimEvent::Pose(p) => writer.write_pose(&p)?,
            SimEvent::Sweep(s) => writer.write_sweep(&s)?,
        }
    }
    writer.write_labels(&labels)?;
    let distance = events.simulator().distance_driven();
    let mut summary = writer.finish()?;
    summary.distance_m = distance;
    Ok(summary)
}
