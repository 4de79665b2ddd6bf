//! Decoded lidar points to world-frame rays, each point moved with the tf chain at its own
//! time (per-point deskew): shared by bag replay ([`BagSource`](super::BagSource)) and the
//! live node.

use nalgebra::{Isometry3, Point3};
use voxmap::Ray;

use super::pointcloud2::CloudPoint;
use super::tf::TfBuffer;
use super::{Result, RosError};

/// The rays of one cloud.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DeskewedCloud {
    /// The newest point's time (the sweep's timestamp), seconds; `-inf` without rays.
    pub time: f64,
    /// One ray per point the tf data covers: from the sensor origin to the point, both in
    /// the fixed frame at the point's time.
    pub rays: Vec<Ray>,
    /// Points skipped for a time outside the tf data.
    pub outside_tf: usize,
}

/// Moves `points` (in `frame`, absolute times) into `fixed_frame` with `tf`, each at its own
/// time; points whose time the tf data does not cover are skipped and counted.
///
/// # Frames
/// A ray's origin is `frame`'s origin and its end the point, both in `fixed_frame` at the
/// point's time.
///
/// # Errors
/// Frames the tree does not connect, or another tf error than a time out of range.
pub fn deskew(
    points: &[CloudPoint],
    tf: &TfBuffer,
    fixed_frame: &str,
    frame: &str,
) -> Result<DeskewedCloud> {
    let chain = tf.chain(fixed_frame, frame)?;
    let mut out = DeskewedCloud {
        time: f64::NEG_INFINITY,
        rays: Vec::with_capacity(points.len()),
        outside_tf: 0,
    };
    let mut cache: Option<(f64, Isometry3<f64>)> = None;
    for p in points {
        let pose = match cache {
            Some((t, pose)) if t == p.time => pose,
            _ => match chain.at(p.time) {
                Ok(pose) => {
                    cache = Some((p.time, pose));
                    pose
                }
                Err(RosError::TimeOutOfRange { .. }) => {
                    out.outside_tf += 1;
                    continue;
                }
                Err(e) => return Err(e),
            },
        };
        out.time = out.time.max(p.time);
        let [x, y, z] = p.position;
        out.rays.push(Ray {
            origin: Point3::from(pose.translation.vector),
            end: pose * Point3::new(x, y, z),
            intensity: p.intensity,
            return_number: p.return_number,
        });
    }
    Ok(out)
}
