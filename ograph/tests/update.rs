//! The graph update: overlap updates, cylinder bounds, unobserved voxels, costs.

use std::collections::BTreeMap;

use colmap::Label;
use ograph::{BatchVoxel, GraphVoxel, MapBatch, OGraph, OGraphConfig, OGraphError};
use proptest::prelude::*;
use voxmap::na::Point3;
use voxmap::{Voxel, VoxelKey};

use crate::common::{RES, in_cylinder, observed, run_cycles, setup};

fn stored(graph: &OGraph) -> BTreeMap<VoxelKey, GraphVoxel> {
    graph.voxels().unwrap().into_iter().collect()
}

#[test]
fn overlap_update_changes_exactly_the_batch_voxels() {
    let config = OGraphConfig::default();
    let (mut log, mut buffer, mut graph) = setup(&config);
    run_cycles(&mut log, &mut buffer, &mut graph, 0, 2, 20.0);
    let before = stored(&graph);
    let nodes_before = graph.nodes().to_vec();
    assert!(before.len() > 1000);
    // A batch revisiting the start: new values for some stored voxels, a few new ones.
    let mut voxels: Vec<(VoxelKey, BatchVoxel)> = Vec::new();
    for (i, (k, g)) in before.iter().enumerate() {
        if i % 5 == 0 && k.x < 60 {
            let mut v = g.voxel;
            v.sample_count += 100;
            voxels.push((
                *k,
                BatchVoxel {
                    voxel: Some(v),
                    collision_probability: 0.9,
                    label: Label::Traversable,
                },
            ));
        }
    }
    // A voxel above the start, inside the first node's padded cylinder, not stored yet.
    let first = graph.nodes()[0];
    let new_key = (10..18)
        .flat_map(|y| (2..14).map(move |z| VoxelKey::new(10, y, z)))
        .find(|k| !before.contains_key(k) && in_cylinder(&config, &first.position, k))
        .unwrap();
    voxels.push((
        new_key,
        BatchVoxel {
            voxel: Some(observed(new_key, 50.0)),
            collision_probability: 0.5,
            label: Label::Unlabelled,
        },
    ));
    let far = VoxelKey::new(10, 0, 40); // 4 m up: outside every cylinder
    voxels.push((
        far,
        BatchVoxel {
            voxel: Some(observed(far, 50.0)),
            collision_probability: 0.5,
            label: Label::Unlabelled,
        },
    ));
    voxels.sort_by_key(|(k, _)| *k);
    let batch = MapBatch::new(RES, 100.0, voxels.clone(), vec![]).unwrap();
    let report = graph.update(&batch).unwrap();
    assert_eq!(report.new_nodes, 0);
    assert_eq!(report.inserted, 1);
    assert_eq!(report.outside, 1);
    assert_eq!(report.replaced, voxels.len() - 2);
    assert_eq!(
        report.inserted + report.replaced + report.outside,
        report.batch_voxels
    );
    let after = stored(&graph);
    assert_eq!(after.len(), before.len() + 1);
    for (k, g) in &after {
        match batch.get(k) {
            Some(bv) => {
                assert_eq!(Some(g.voxel), bv.voxel, "{k}");
                assert_eq!(g.collision_probability, bv.collision_probability);
            }
            None => assert_eq!(
                Some(g),
                before.get(k),
                "{k} changed but is not in the batch"
            ),
        }
    }
    assert!(!after.contains_key(&far));
    // Exactly the nodes holding a batch voxel are marked as updated in this cycle.
    for (n, old) in graph.nodes().iter().zip(&nodes_before) {
        let holds = voxels
            .iter()
            .any(|(k, _)| *k != far && in_cylinder(&config, &n.position, k));
        assert_eq!(n.updated_cycle == graph.cycle(), holds, "node {}", n.id);
        if !holds {
            assert_eq!(n.updated_cycle, old.updated_cycle);
        }
    }
}

#[test]
fn robot_only_voxels_enter_unobserved_and_keep_older_features() {
    let config = OGraphConfig::default();
    let mut graph = OGraph::new(config).unwrap();
    let seen = VoxelKey::new(0, 0, 0);
    let unseen = VoxelKey::new(1, 0, 0);
    let first = MapBatch::new(
        RES,
        1.0,
        vec![(
            seen,
            BatchVoxel {
                voxel: Some(observed(seen, 0.0)),
                collision_probability: 0.5,
                label: Label::Unlabelled,
            },
        )],
        vec![(0.0, Point3::origin())],
    )
    .unwrap();
    graph.update(&first).unwrap();
    let robot = |p: f32, label| BatchVoxel {
        voxel: None,
        collision_probability: p,
        label,
    };
    let second = MapBatch::new(
        RES,
        2.0,
        vec![
            (seen, robot(0.05, Label::NonTraversable)),
            (unseen, robot(0.8, Label::Traversable)),
        ],
        vec![],
    )
    .unwrap();
    graph.update(&second).unwrap();
    let s = graph.get(&seen).unwrap().unwrap();
    assert_eq!(s.voxel, observed(seen, 0.0), "features kept");
    assert!(s.observed());
    assert_eq!(
        (s.collision_probability, s.label),
        (0.05, Label::NonTraversable)
    );
    let u = graph.get(&unseen).unwrap().unwrap();
    assert!(!u.observed());
    assert_eq!(u.voxel, Voxel::unobserved(unseen.center(RES)));
    assert_eq!(u.label, Label::Traversable);
}

#[test]
fn submaps_are_the_stored_voxels_in_each_cylinder() {
    let config = OGraphConfig::default();
    let (mut log, mut buffer, mut graph) = setup(&config);
    run_cycles(&mut log, &mut buffer, &mut graph, 0, 2, 20.0);
    let all = graph.voxels().unwrap();
    assert!(all.windows(2).all(|w| w[0].0 < w[1].0));
    assert_eq!(all.len(), graph.voxel_count());
    for node in graph.nodes().iter().step_by(3) {
        let sub = graph.submap(node.id).unwrap();
        let brute: Vec<(VoxelKey, GraphVoxel)> = all
            .iter()
            .filter(|(k, _)| in_cylinder(&config, &node.position, k))
            .copied()
            .collect();
        assert_eq!(sub, brute, "node {}", node.id);
        assert!(!sub.is_empty());
    }
    // Cylinder bounds: voxels just inside and outside the radius and the height.
    let n = graph.nodes()[3];
    let r = config.region_radius_m();
    let (lo, hi) = config.region_z_m();
    for (p, inside) in [
        (
            Point3::new(n.position.x + r - 0.06, n.position.y, n.position.z),
            true,
        ),
        (
            Point3::new(n.position.x + r + 0.06, n.position.y, n.position.z),
            false,
        ),
        (
            Point3::new(n.position.x, n.position.y, n.position.z + hi - 0.06),
            true,
        ),
        (
            Point3::new(n.position.x, n.position.y, n.position.z + hi + 0.06),
            false,
        ),
        (
            Point3::new(n.position.x, n.position.y, n.position.z + lo + 0.06),
            true,
        ),
        (
            Point3::new(n.position.x, n.position.y, n.position.z + lo - 0.06),
            false,
        ),
    ] {
        let k = VoxelKey::from_point(&p, RES);
        assert_eq!(in_cylinder(&config, &n.position, &k), inside, "{p}");
        assert_eq!(graph.nodes_containing(&k).contains(&n.id), inside);
    }
    assert!(graph.submap(10_000).is_err());
}

#[test]
fn memory_and_time_are_reported() {
    let config = OGraphConfig::default();
    let (mut log, mut buffer, mut graph) = setup(&config);
    run_cycles(&mut log, &mut buffer, &mut graph, 0, 1, 40.0);
    let m = graph.memory();
    assert_eq!(m.nodes, graph.nodes().len());
    assert_eq!(m.voxels, graph.voxel_count());
    assert!(m.bytes >= m.voxels * std::mem::size_of::<GraphVoxel>());
    assert!(m.bytes < m.voxels * 3 * std::mem::size_of::<GraphVoxel>() + (1 << 20));
    // An empty batch costs nothing and changes nothing.
    let before = graph.clone();
    let report = graph
        .update(&MapBatch::new(RES, 40.0, vec![], vec![]).unwrap())
        .unwrap();
    assert_eq!(
        (report.inserted, report.replaced, report.nodes_updated),
        (0, 0, 0)
    );
    assert_eq!(graph.voxels().unwrap(), before.voxels().unwrap());
}

#[test]
fn bad_batches_change_nothing() {
    let config = OGraphConfig::default();
    let (mut log, mut buffer, mut graph) = setup(&config);
    run_cycles(&mut log, &mut buffer, &mut graph, 0, 1, 10.0);
    let before = graph.clone();
    let old = MapBatch::new(RES, 5.0, vec![], vec![(1.0, Point3::origin())]).unwrap();
    assert!(matches!(
        graph.update(&old),
        Err(OGraphError::OutOfOrder { .. })
    ));
    let coarse = MapBatch::new(0.2, 20.0, vec![], vec![]).unwrap();
    assert!(matches!(
        graph.update(&coarse),
        Err(OGraphError::ResolutionMismatch { .. })
    ));
    assert!(
        MapBatch::new(
            RES,
            20.0,
            vec![],
            vec![(1.0, Point3::new(f64::NAN, 0.0, 0.0))]
        )
        .is_err()
    );
    assert!(
        MapBatch::new(
            RES,
            20.0,
            vec![],
            vec![(2.0, Point3::origin()), (1.0, Point3::origin())]
        )
        .is_err()
    );
    assert_eq!(graph, before);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Whatever the poses and voxels, no stored voxel lies outside every node's cylinder, and
    /// every batch voxel inside some node's cylinder is stored.
    #[test]
    fn no_voxel_outside_every_cylinder_is_stored(
        poses in prop::collection::vec((-3.0f64..3.0, -3.0f64..3.0, -0.5f64..0.5), 1..12),
        keys in prop::collection::btree_set((-40i32..40, -40i32..40, -15i32..15), 0..400),
        d_node in 0.3f64..1.5,
        radius in 0.3f64..2.5,
    ) {
        let config = OGraphConfig { node_distance_m: d_node, radius_m: radius, ..Default::default() };
        let mut graph = OGraph::new(config.clone()).unwrap();
        let poses: Vec<(f64, Point3<f64>)> =
            poses.iter().enumerate().map(|(i, &(x, y, z))| (i as f64, Point3::new(x, y, z))).collect();
        let voxels: Vec<(VoxelKey, BatchVoxel)> = keys
            .iter()
            .map(|&(x, y, z)| {
                let k = VoxelKey::new(x, y, z);
                (k, BatchVoxel { voxel: Some(observed(k, 0.0)), collision_probability: 0.5, label: Label::Unlabelled })
            })
            .collect();
        // Two batches: nodes first, then voxels.
        let half = poses.len() / 2;
        graph.update(&MapBatch::new(RES, 100.0, voxels[..voxels.len() / 2].to_vec(), poses[..half].to_vec()).unwrap()).unwrap();
        graph.update(&MapBatch::new(RES, 200.0, voxels[voxels.len() / 2..].to_vec(), poses[half..].iter().map(|(t, p)| (t + 100.0, *p)).collect()).unwrap()).unwrap();
        let nodes = graph.nodes().to_vec();
        for (k, _) in graph.voxels().unwrap() {
            prop_assert!(nodes.iter().any(|n| in_cylinder(&config, &n.position, &k)), "{} outside every cylinder", k);
        }
        // The second batch's voxels inside a cylinder are all stored.
        for (k, _) in &voxels[voxels.len() / 2..] {
            let inside = nodes.iter().any(|n| in_cylinder(&config, &n.position, k));
            prop_assert_eq!(graph.get(k).unwrap().is_some(), inside);
        }
        // Submaps hold only their cylinder.
        for n in &nodes {
            for (k, _) in graph.submap(n.id).unwrap() {
                prop_assert!(in_cylinder(&config, &n.position, &k));
            }
        }
    }
}
