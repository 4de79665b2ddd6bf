//! The exact voxel walk against a brute-force segment / box intersection.

use proptest::prelude::*;
use voxmap::VoxelKey;
use voxmap::na::Point3;

/// Length of the part of segment `a → b` inside the voxel cube `key` (slab method); negative
/// when the segment misses the cube.
fn inside_length(a: &Point3<f64>, b: &Point3<f64>, key: VoxelKey, res: f64) -> f64 {
    let lo = key.min_corner(res);
    let d = b - a;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for ax in 0..3 {
        let (l, h) = (lo[ax], lo[ax] + res);
        if d[ax].abs() < 1e-15 {
            if a[ax] < l || a[ax] >= h {
                return -1.0;
            }
        } else {
            let (mut ta, mut tb) = ((l - a[ax]) / d[ax], (h - a[ax]) / d[ax]);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
        }
    }
    (t1 - t0) * d.norm()
}

fn check(a: Point3<f64>, b: Point3<f64>, res: f64) {
    let walk = voxmap::walk_voxels(&a, &b, res);
    let end = VoxelKey::from_point(&b, res);
    // Every walked voxel is distinct, not the end voxel, and touched by the segment.
    let mut sorted = walk.clone();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted.len(), walk.len(), "walk revisits a voxel");
    assert!(!walk.contains(&end));
    for k in &walk {
        assert!(
            inside_length(&a, &b, *k, res) > -1e-9,
            "walked voxel {k} not on the segment"
        );
    }
    // Every voxel the segment crosses with a non-negligible length is walked (or is the end).
    let lo = VoxelKey::from_point(&Point3::new(a.x.min(b.x), a.y.min(b.y), a.z.min(b.z)), res);
    let hi = VoxelKey::from_point(&Point3::new(a.x.max(b.x), a.y.max(b.y), a.z.max(b.z)), res);
    for x in lo.x..=hi.x {
        for y in lo.y..=hi.y {
            for z in lo.z..=hi.z {
                let k = VoxelKey::new(x, y, z);
                if k != end && inside_length(&a, &b, k, res) > 1e-7 {
                    assert!(
                        walk.contains(&k),
                        "voxel {k} crossed by the segment but not walked"
                    );
                }
            }
        }
    }
    // The walk is connected: consecutive voxels are face neighbours.
    for w in walk.windows(2) {
        let d = (w[1].x - w[0].x).abs() + (w[1].y - w[0].y).abs() + (w[1].z - w[0].z).abs();
        assert_eq!(d, 1);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]
    #[test]
    fn walk_equals_brute_force(
        a in prop::array::uniform3(-3.0f64..3.0),
        b in prop::array::uniform3(-3.0f64..3.0),
        res in prop::sample::select(vec![0.1, 0.25, 0.05]),
    ) {
        check(Point3::from(a), Point3::from(b), res);
    }
}

#[test]
fn walk_along_axes_and_diagonals() {
    check(
        Point3::new(0.05, 0.05, 0.05),
        Point3::new(2.05, 0.05, 0.05),
        0.1,
    );
    check(
        Point3::new(0.05, 0.05, 0.05),
        Point3::new(-1.05, 1.05, 0.05),
        0.1,
    );
    check(
        Point3::new(0.01, 0.02, 0.03),
        Point3::new(1.01, 1.02, 1.03),
        0.1,
    );
}
