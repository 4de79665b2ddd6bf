//! Oriented boxes in the world frame and the exact enumeration of the voxels they intersect.

use glamx::Pose3;
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Vector3};
use parry3d::query::details::intersection_test_cuboid_cuboid;
use parry3d::shape::Cuboid;
use voxmap::VoxelKey;

use crate::config::RobotBox;
use crate::region::KeyRange;

/// A voxel counts as intersecting a box only if it penetrates the box by more than this,
/// metres: voxels that merely touch a box face (zero-volume contact, common when a box face
/// lies on a voxel boundary) are not updated. Far below any voxel size, far above the
/// rounding error of the `f32` box test on box-relative coordinates (~1e-7 m).
pub const CONTACT_TOLERANCE_M: f64 = 1e-5;

/// A box with a pose in the world frame: a [`RobotBox`] placed by a robot state.
///
/// # Frames
/// `pose` maps the box's own frame (centred, axis-aligned with `base_link`) to the world,
/// metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedBox {
    /// Pose of the box centre in the world.
    pub pose: Isometry3<f64>,
    /// Half extents along the box's own axes, metres.
    pub half_extents: Vector3<f64>,
}

impl OrientedBox {
    /// The box `robot_box` of a robot at `base_link` pose `state_pose` (world frame).
    ///
    /// # Examples
    /// ```
    /// use colmap::{OrientedBox, RobotBox};
    /// use voxmap::na::Isometry3;
    /// let b = OrientedBox::from_state(&Isometry3::translation(1.0, 0.0, 0.0),
    ///                                 &RobotBox::new([0.0, -0.5, -0.5], [1.0, 0.5, 0.5]));
    /// assert!((b.pose.translation.vector.x - 1.5).abs() < 1e-12);
    /// ```
    pub fn from_state(state_pose: &Isometry3<f64>, robot_box: &RobotBox) -> Self {
        let centre = robot_box.center();
        Self {
            pose: state_pose * Translation3::new(centre.x, centre.y, centre.z),
            half_extents: robot_box.half_extents(),
        }
    }

    /// The world-frame axis-aligned bounds of the box, `(min, max)`.
    pub fn world_bounds(&self) -> (Point3<f64>, Point3<f64>) {
        let r = self.pose.rotation.to_rotation_matrix().into_inner();
        let extent = r.abs() * self.half_extents;
        let c = Point3::from(self.pose.translation.vector);
        (c - extent, c + extent)
    }

    /// The inclusive range of voxel keys whose cubes can intersect the box (its bounds).
    pub fn candidate_keys(&self, resolution: f64) -> KeyRange {
        let (lo, hi) = self.world_bounds();
        KeyRange::new(
            VoxelKey::from_point(&lo, resolution),
            VoxelKey::from_point(&hi, resolution),
        )
    }

    /// Calls `visit` on every voxel (within `clip`) whose cube intersects the box with
    /// positive volume (penetration above [`CONTACT_TOLERANCE_M`]), in key order.
    ///
    /// Candidates come from the box's world bounds; each one is decided exactly: voxels
    /// separated along a face axis of the box or of the voxel are rejected, voxels whose
    /// centre lies in the box accepted, and the rest (near the box surface) decided by
    /// parry's exact cuboid–cuboid test on box-relative coordinates (small numbers, so `f32`
    /// is precise wherever the map lies).
    pub fn for_each_intersecting_voxel(
        &self,
        resolution: f64,
        clip: Option<&KeyRange>,
        mut visit: impl FnMut(VoxelKey),
    ) {
        let mut range = self.candidate_keys(resolution);
        if let Some(clip) = clip {
            match range.intersection(clip) {
                Some(r) => range = r,
                None => return,
            }
        }
        let rot: Matrix3<f64> = self.pose.rotation.to_rotation_matrix().into_inner();
        // World -> box frame.
        let rot_t = rot.transpose();
        let centre = self.pose.translation.vector;
        let h = self.half_extents;
        let hv = 0.5 * resolution - CONTACT_TOLERANCE_M;
        // Radius of the (shrunk) voxel projected on each box axis: hv · Σ_j |a_i · e_j|.
        let abs_t = rot_t.abs();
        let voxel_radius = Vector3::new(
            hv * abs_t.row(0).sum(),
            hv * abs_t.row(1).sum(),
            hv * abs_t.row(2).sum(),
        );
        let box_cuboid = Cuboid::new(glamx::Vec3::new(h.x as f32, h.y as f32, h.z as f32));
        let voxel_cuboid = Cuboid::new(glamx::Vec3::splat(hv as f32));
        let voxel_rotation: nalgebra::UnitQuaternion<f32> = self.pose.rotation.inverse().cast();
        let world_extent = rot.abs() * h;
        for x in range.min.x..=range.max.x {
            for y in range.min.y..=range.max.y {
                for z in range.min.z..=range.max.z {
                    let key = VoxelKey::new(x, y, z);
                    let v = key.center(resolution).coords - centre;
                    // World-axis separation (the voxel's own face normals).
                    if (0..3).any(|i| v[i].abs() > world_extent[i] + hv) {
                        continue;
                    }
                    let d = rot_t * v;
                    // Box-axis separation.
                    if (0..3).any(|i| d[i].abs() > h[i] + voxel_radius[i]) {
                        continue;
                    }
                    // The voxel centre is inside the box: a common point of the box and the
                    // (shrunk) voxel, so they intersect.
                    if (0..3).all(|i| d[i].abs() <= h[i]) {
                        visit(key);
                        continue;
                    }
                    // Boundary voxel: the exact test (edge-edge axes included).
                    let pos12 = Pose3::from(Isometry3::from_parts(
                        Translation3::new(d.x as f32, d.y as f32, d.z as f32),
                        voxel_rotation,
                    ));
                    if intersection_test_cuboid_cuboid(&pos12, &box_cuboid, &voxel_cuboid) {
                        visit(key);
                    }
                }
            }
        }
    }

    /// The keys of every voxel whose cube intersects the box, sorted.
    ///
    /// # Examples
    /// ```
    /// use colmap::{OrientedBox, RobotBox};
    /// use voxmap::na::Isometry3;
    /// // A 0.3 m cube centred on a voxel centre covers 3 × 3 × 3 voxels of 0.1 m.
    /// let b = OrientedBox::from_state(&Isometry3::translation(0.05, 0.05, 0.05),
    ///                                 &RobotBox::new([-0.15; 3], [0.15; 3]));
    /// assert_eq!(b.intersecting_voxels(0.1).len(), 27);
    /// ```
    pub fn intersecting_voxels(&self, resolution: f64) -> Vec<VoxelKey> {
        let mut keys = Vec::new();
        self.for_each_intersecting_voxel(resolution, None, |k| keys.push(k));
        keys
    }
}
