//! Ground-truth labels agree with the objects' placement.

use forest_sim::na::Point3;
use forest_sim::{
    ObjectKind, ObjectShape, Scene, SceneConfig, ScenePreset, Terrain, Traversability, VoxelKey,
    VoxelSource,
};

use crate::common::{flat, scene, trunk};

#[test]
fn a_trunk_on_flat_ground_is_labelled_exactly() {
    let res = 0.1;
    let (cx, cy, r, h) = (1.03, -0.97, 0.25, 2.0);
    let s = scene(flat(3.0), vec![trunk(cx, cy, r, h)]);
    let truth = s.ground_truth(res).unwrap();
    assert_eq!(truth.resolution(), res);
    let half_diag = res * 0.5 * std::f64::consts::SQRT_2;
    for (key, label) in truth.iter() {
        let c = key.center(res);
        let radial = (c.x - cx).hypot(c.y - cy);
        if *label == Traversability::NonTraversable {
            // Only voxels whose cube can reach the trunk.
            assert!(radial <= r + half_diag + 1e-9 && c.z < h + res, "{key:?}");
        } else {
            // TR only on the ground (z = 0 lies in voxel layer 0).
            assert_eq!(key.z, 0, "{key:?}");
        }
    }
    // Every voxel whose centre is inside the trunk is NTR.
    for k in 0..20 {
        for j in -15..-4 {
            for i in 5..16 {
                let key = VoxelKey::new(i, j, k);
                let c = key.center(res);
                if (c.x - cx).hypot(c.y - cy) < r {
                    assert_eq!(truth.get(&key), Some(Traversability::NonTraversable));
                }
            }
        }
    }
    // Open ground is TR, air is unlabelled.
    assert_eq!(
        truth.at_point(&Point3::new(-2.0, 2.0, 0.01)),
        Some(Traversability::Traversable)
    );
    assert_eq!(truth.at_point(&Point3::new(-2.0, 2.0, 0.5)), None);
}

#[test]
fn steep_ground_is_ntr() {
    // A ramp rising at 45° for x > 0, flat for x < 0.
    let (nx, ny, cell) = (41, 11, 0.1);
    let heights: Vec<f64> = (0..ny)
        .flat_map(|_| (0..nx).map(move |i| (i as f64 * cell - 2.0).max(0.0)))
        .collect();
    let terrain =
        Terrain::from_heights([-2.0, -0.5], cell, nx, ny, heights, 30f64.to_radians()).unwrap();
    let s = Scene::from_parts(terrain, vec![], [-1.5, 0.0, 0.0]).unwrap();
    let truth = s.ground_truth(0.1).unwrap();
    assert_eq!(
        truth.at_point(&Point3::new(-1.0, 0.0, 0.0)),
        Some(Traversability::Traversable)
    );
    assert_eq!(
        truth.at_point(&Point3::new(1.05, 0.0, 1.05)),
        Some(Traversability::NonTraversable)
    );
    // No object: the ground decides every label, and every label has its source.
    assert!(
        truth
            .iter()
            .all(|(k, _)| truth.source(k) == Some(VoxelSource::Ground))
    );
}

#[test]
fn generated_scene_labels_follow_its_objects() {
    let mut config = SceneConfig::preset(ScenePreset::Dense, 21);
    config.size = [14.0, 14.0];
    let scene = Scene::generate(&config).unwrap();
    let truth = scene.ground_truth(0.1).unwrap();
    let (tr, ntr) = truth.class_counts();
    assert!(tr > 0 && ntr > 0);
    assert!(truth.iter().all(|(k, _)| truth.source(k).is_some()));
    let mut checked = 0;
    for object in scene.objects() {
        if let (ObjectKind::Trunk, ObjectShape::Cylinder { base, .. }) =
            (object.kind, &object.shape)
        {
            let ground = scene.terrain().height(base.x, base.y);
            let p = Point3::new(base.x, base.y, ground + 0.5);
            assert_eq!(truth.at_point(&p), Some(Traversability::NonTraversable));
            let key = VoxelKey::from_point(&p, 0.1);
            assert_eq!(
                truth.source(&key),
                Some(VoxelSource::Object(ObjectKind::Trunk))
            );
            checked += 1;
        }
    }
    assert!(checked > 0);
    // The start area is clear: ground labels there are TR (no NTR object, gentle slope).
    let [sx, sy] = config.start_xy();
    let z = scene.terrain().height(sx, sy);
    assert_eq!(
        truth.at_point(&Point3::new(sx, sy, z)),
        Some(Traversability::Traversable)
    );
}
