//! Exact voxel traversal of a segment (Amanatides & Woo, 1987).

use nalgebra::Point3;

use crate::VoxelKey;

/// Calls `visit` for every voxel the segment `start → end` passes through, in order from the
/// voxel of `start`, **excluding** the voxel of `end`. Returns the number of voxels visited.
///
/// Both points are in the world frame; `inv_res` is `1 / resolution`. Ties (the segment
/// crossing an edge or corner exactly) step x before y before z. The walk is bounded by the
/// Manhattan distance between the two keys, so rounding can never make it run away.
#[inline]
pub(crate) fn walk_segment(
    start: &Point3<f64>,
    end: &Point3<f64>,
    inv_res: f64,
    mut visit: impl FnMut(VoxelKey),
) -> usize {
    let o = [start.x * inv_res, start.y * inv_res, start.z * inv_res];
    let e = [end.x * inv_res, end.y * inv_res, end.z * inv_res];
    let mut cur = [
        o[0].floor() as i32,
        o[1].floor() as i32,
        o[2].floor() as i32,
    ];
    let last = [
        e[0].floor() as i32,
        e[1].floor() as i32,
        e[2].floor() as i32,
    ];
    let steps_total = (last[0] - cur[0]).unsigned_abs()
        + (last[1] - cur[1]).unsigned_abs()
        + (last[2] - cur[2]).unsigned_abs();
    let mut step = [0i32; 3];
    // Axes that have reached the end voxel's coordinate never move again: their boundary
    // parameter is infinite, so the choice below is two comparisons.
    let mut t_max = [f64::INFINITY; 3];
    let mut t_delta = [0.0f64; 3];
    for a in 0..3 {
        let d = e[a] - o[a];
        if last[a] > cur[a] {
            step[a] = 1;
            t_delta[a] = 1.0 / d;
            t_max[a] = ((cur[a] as f64 + 1.0) - o[a]) / d;
        } else if last[a] < cur[a] {
            step[a] = -1;
            t_delta[a] = -1.0 / d;
            t_max[a] = (cur[a] as f64 - o[a]) / d;
        }
    }
    for _ in 0..steps_total {
        visit(VoxelKey::new(cur[0], cur[1], cur[2]));
        // The axis whose boundary comes first; ties step x before y before z.
        let axis = if t_max[0] <= t_max[1] {
            if t_max[0] <= t_max[2] { 0 } else { 2 }
        } else if t_max[1] <= t_max[2] {
            1
        } else {
            2
        };
        cur[axis] += step[axis];
        t_max[axis] = if cur[axis] == last[axis] {
            f64::INFINITY
        } else {
            t_max[axis] + t_delta[axis]
        };
    }
    steps_total as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_aligned_walk() {
        let mut keys = Vec::new();
        walk_segment(
            &Point3::new(0.05, 0.05, 0.05),
            &Point3::new(0.55, 0.05, 0.05),
            10.0,
            |k| keys.push(k),
        );
        assert_eq!(keys.len(), 5);
        for (i, k) in keys.iter().enumerate() {
            assert_eq!(*k, VoxelKey::new(i as i32, 0, 0));
        }
    }

    #[test]
    fn same_voxel_visits_nothing() {
        let n = walk_segment(
            &Point3::new(0.01, 0.01, 0.01),
            &Point3::new(0.09, 0.02, 0.03),
            10.0,
            |_| panic!("no voxel"),
        );
        assert_eq!(n, 0);
    }
}
