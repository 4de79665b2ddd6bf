//! The rigid-world (geometric occupancy) baseline: p(TR) from geometry alone, as a stack that
//! treats everything occupied as an obstacle sees the world.

use std::collections::{HashMap, HashSet};

use serde::{Deserialize, Serialize};
use voxmap::{Voxel, VoxelKey};

/// Parameters of [`rigid_world_probs`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RigidWorldConfig {
    /// Occupied voxels at most this high above the local ground are ground (roughness,
    /// litter), metres. A robot whose body reaches the ground is stopped by any rigid object,
    /// so the step is small.
    pub step_height_m: f64,
    /// Occupied voxels higher than this above the local ground pass over the robot, metres.
    pub clearance_height_m: f64,
    /// Radius of the neighbourhood whose lowest voxel is a column's local ground, cells.
    pub ground_radius_cells: usize,
}

impl Default for RigidWorldConfig {
    fn default() -> Self {
        Self {
            step_height_m: 0.15,
            clearance_height_m: 1.4,
            ground_radius_cells: 1,
        }
    }
}

/// The rigid-world p(TR) of `voxels` (keys at `resolution` metres): a voxel column is an
/// obstacle when it holds an occupied voxel (log-odds > 0, p_occ > 0.5) higher than
/// `step_height_m` above the local ground and at most `clearance_height_m` above it, the local
/// ground being the lowest given voxel in the column's `(2r+1)²` neighbourhood (r =
/// `ground_radius_cells`, so the ground hidden under a stem still counts). Every voxel of an
/// obstacle column gets p = 0 (lethal), every other voxel p = 1: grass, bushes and saplings
/// are obstacles exactly as trunks are. Pass the voxels with returns of a local map.
///
/// # Examples
/// ```
/// use costmap::{RigidWorldConfig, rigid_world_probs};
/// use costmap::voxmap::{Voxel, VoxelKey, na::Point3};
/// let occupied = |x, z| {
///     let mut v = Voxel::unobserved(Point3::origin());
///     v.log_odds = 2.0;
///     (VoxelKey::new(x, 0, z), v)
/// };
/// // Flat ground at z = 0, a 0.5 m post at x = 3.
/// let mut voxels: Vec<_> = (0..6).map(|x| occupied(x, 0)).collect();
/// voxels.extend((1..6).map(|z| occupied(3, z)));
/// let p = rigid_world_probs(&voxels, 0.1, &RigidWorldConfig::default());
/// assert_eq!(p[0], 1.0); // ground
/// assert_eq!(p[3], 0.0); // the post's column, its ground voxel included
/// ```
pub fn rigid_world_probs(
    voxels: &[(VoxelKey, Voxel)],
    resolution: f64,
    config: &RigidWorldConfig,
) -> Vec<f32> {
    let mut lowest: HashMap<(i32, i32), i32> = HashMap::new();
    for (k, _) in voxels {
        lowest
            .entry((k.x, k.y))
            .and_modify(|z| *z = (*z).min(k.z))
            .or_insert(k.z);
    }
    let r = config.ground_radius_cells.min(i32::MAX as usize) as i32;
    let ground = |x: i32, y: i32| -> i32 {
        let mut g = i32::MAX;
        for dy in -r..=r {
            for dx in -r..=r {
                if let Some(&z) = lowest.get(&(x.saturating_add(dx), y.saturating_add(dy))) {
                    g = g.min(z);
                }
            }
        }
        g
    };
    let mut grounds: HashMap<(i32, i32), i32> = HashMap::with_capacity(lowest.len());
    let mut obstacles: HashSet<(i32, i32)> = HashSet::new();
    for (k, v) in voxels {
        if v.log_odds <= 0.0 {
            continue;
        }
        let col = (k.x, k.y);
        let g = *grounds.entry(col).or_insert_with(|| ground(k.x, k.y));
        let h = (f64::from(k.z) - f64::from(g)) * resolution;
        if h > config.step_height_m && h <= config.clearance_height_m {
            obstacles.insert(col);
        }
    }
    voxels
        .iter()
        .map(|(k, _)| {
            if obstacles.contains(&(k.x, k.y)) {
                0.0
            } else {
                1.0
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn occupied_columns_above_the_ground_are_obstacles() {
        let res = 0.1;
        let voxel = |log_odds: f32| {
            let mut v = Voxel::unobserved(Point3::origin());
            v.observed = true;
            v.log_odds = log_odds;
            v.sample_count = 1;
            v
        };
        let mut voxels = Vec::new();
        for x in 0..10 {
            for y in 0..10 {
                voxels.push((VoxelKey::new(x, y, 0), voxel(2.0)));
            }
        }
        // A stem at (5, 5): occupied from 0.1 to 1.0 m; the ground under it is hidden.
        voxels.retain(|(k, _)| *k != VoxelKey::new(5, 5, 0));
        for z in 1..=10 {
            voxels.push((VoxelKey::new(5, 5, z), voxel(1.0)));
        }
        // Seen-through vegetation (returns, but free) at 0.5 m; a branch at 2 m; a pebble at 0.2 m.
        voxels.push((VoxelKey::new(2, 2, 5), voxel(-0.5)));
        voxels.push((VoxelKey::new(7, 2, 20), voxel(3.0)));
        voxels.push((VoxelKey::new(2, 7, 2), voxel(3.0)));
        let loose = RigidWorldConfig {
            step_height_m: 0.25,
            clearance_height_m: 1.4,
            ground_radius_cells: 1,
        };
        let p = rigid_world_probs(&voxels, res, &loose);
        assert_eq!(p.len(), voxels.len());
        for ((k, _), p) in voxels.iter().zip(&p) {
            let expect = if (k.x, k.y) == (5, 5) { 0.0 } else { 1.0 };
            assert_eq!(*p, expect, "{k:?}");
        }
        // A lower step height makes the pebble an obstacle too.
        let strict = RigidWorldConfig {
            step_height_m: 0.15,
            ..loose
        };
        let p = rigid_world_probs(&voxels, res, &strict);
        let pebble = voxels
            .iter()
            .position(|(k, _)| *k == VoxelKey::new(2, 7, 2))
            .unwrap();
        assert_eq!(p[pebble], 0.0);
    }
}
