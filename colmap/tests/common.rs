//! Shared helpers and an independent separating-axis reference.

use colmap::na::{Isometry3, Matrix3, UnitQuaternion, Vector3};
use colmap::{KeyRange, OrientedBox, VoxelKey};

/// A pose from a position and yaw (radians).
pub fn pose_xyz_yaw(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Vector3::new(x, y, z).into(),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

/// The signed separation of a voxel cube and an oriented box: the largest gap over the 15
/// separating axes (3 box faces, 3 voxel faces, 9 edge cross products), each axis normalised.
/// Positive: separated by that distance; negative: they overlap at least that deeply along
/// every axis. Written independently of the crate's implementation, in `f64`.
pub fn sat_separation(obb: &OrientedBox, key: VoxelKey, resolution: f64) -> f64 {
    let r: Matrix3<f64> = obb.pose.rotation.to_rotation_matrix().into_inner();
    let box_axes = [
        r.column(0).into_owned(),
        r.column(1).into_owned(),
        r.column(2).into_owned(),
    ];
    let world_axes = [Vector3::x(), Vector3::y(), Vector3::z()];
    let h = obb.half_extents;
    let hv = 0.5 * resolution;
    let d = key.center(resolution).coords - obb.pose.translation.vector;
    let mut axes: Vec<Vector3<f64>> = Vec::new();
    axes.extend(box_axes.iter().copied());
    axes.extend(world_axes.iter().copied());
    for a in &box_axes {
        for e in &world_axes {
            let c = a.cross(e);
            if c.norm() > 1e-9 {
                axes.push(c.normalize());
            }
        }
    }
    axes.iter()
        .map(|n| {
            let rb: f64 = (0..3).map(|i| h[i] * box_axes[i].dot(n).abs()).sum();
            let rv: f64 = world_axes.iter().map(|e| hv * e.dot(n).abs()).sum();
            d.dot(n).abs() - rb - rv
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Every key of a range, in key order.
pub fn keys_of(range: &KeyRange) -> Vec<VoxelKey> {
    let mut keys = Vec::new();
    for x in range.min.x..=range.max.x {
        for y in range.min.y..=range.max.y {
            for z in range.min.z..=range.max.z {
                keys.push(VoxelKey::new(x, y, z));
            }
        }
    }
    keys
}

/// A range grown by `margin` voxels on every side.
pub fn grow(range: &KeyRange, margin: i32) -> KeyRange {
    KeyRange::new(
        range.min.offset(-margin, -margin, -margin),
        range.max.offset(margin, margin, margin),
    )
}
