//! Training samples: cubes, features, labels, determinism, change flags.

use colmap::Label;
use ograph::{OGraphConfig, TrainingSample};
use voxmap::{FeatureSet, VoxelKey};

use crate::common::{in_cylinder, run_cycles, setup};

#[test]
fn cubes_hold_the_submap_inside_the_cube_with_its_features_and_labels() {
    // The paper's config: no sample filter, so a cube holds the whole submap inside it.
    let config = OGraphConfig::paper();
    let (mut log, mut buffer, mut graph) = setup(&config);
    run_cycles(&mut log, &mut buffer, &mut graph, 0, 2, 40.0);
    for set in [
        FeatureSet::ohm(),
        FeatureSet::occ_int_hm_mr(),
        FeatureSet::parse("permeability,hit_count").unwrap(),
    ] {
        let samples = graph.samples(&set).unwrap();
        assert!(samples.is_ready(), "{} samples", samples.len());
        assert_eq!(samples.len() + samples.skipped_nodes, graph.nodes().len());
        let c = set.len();
        for s in &samples.samples {
            let node = graph.node(s.node_id).unwrap();
            assert_eq!(
                s.origin,
                VoxelKey::from_point(&node.position, 0.1).offset(-16, -16, -16)
            );
            assert!(s.len() >= config.min_cube_voxels && s.labelled() >= 1);
            assert_eq!(s.features.len(), s.len() * c);
            assert_eq!(
                (s.labels.len(), s.label_mask.len(), s.observed.len()),
                (s.len(), s.len(), s.len())
            );
            // Brute force: the node's submap restricted to the cube, in key order.
            let expected: Vec<_> = graph
                .submap(s.node_id)
                .unwrap()
                .into_iter()
                .filter(|(k, _)| {
                    let d = [k.x - s.origin.x, k.y - s.origin.y, k.z - s.origin.z];
                    d.iter().all(|v| (0..32).contains(v))
                })
                .collect();
            assert_eq!(expected.len(), s.len());
            for (i, (k, g)) in expected.iter().enumerate() {
                assert_eq!(
                    s.coords[i],
                    [k.x - s.origin.x, k.y - s.origin.y, k.z - s.origin.z]
                );
                assert!(s.coords[i].iter().all(|v| (0..32).contains(v)));
                assert!(in_cylinder(&config, &node.position, k));
                for (j, &name) in set.names().iter().enumerate() {
                    assert_eq!(
                        s.features[i * c + j].to_bits(),
                        g.voxel.feature(name).to_bits()
                    );
                }
                assert_eq!(s.label_mask[i], g.label != Label::Unlabelled);
                assert_eq!(
                    s.labels[i],
                    if g.label == Label::Traversable {
                        1.0
                    } else {
                        0.0
                    }
                );
                assert_eq!(s.observed[i], g.voxel.observed);
            }
        }
    }
    // Both classes and unobserved robot-only voxels occur.
    let samples = graph.samples(&FeatureSet::ohm()).unwrap();
    let all = |f: &dyn Fn(&TrainingSample, usize) -> bool| {
        samples
            .samples
            .iter()
            .any(|s| (0..s.len()).any(|i| f(s, i)))
    };
    assert!(all(&|s, i| s.label_mask[i] && s.labels[i] == 1.0));
    assert!(all(&|s, i| s.label_mask[i] && s.labels[i] == 0.0));
    assert!(all(&|s, i| !s.observed[i]));
}

#[test]
fn samples_are_reproducible() {
    let config = OGraphConfig::default();
    let build = || {
        let (mut log, mut buffer, mut graph) = setup(&config);
        run_cycles(&mut log, &mut buffer, &mut graph, 0, 2, 20.0);
        graph
    };
    let (a, b) = (build(), build());
    assert_eq!(a, b);
    let set = FeatureSet::ohm();
    let (sa, sb) = (a.samples(&set).unwrap(), b.samples(&set).unwrap());
    assert_eq!(sa, sb);
    assert_eq!(sa, a.samples(&set).unwrap());
    assert!(sa.samples.windows(2).all(|w| w[0].node_id < w[1].node_id));
    #[cfg(feature = "persistence")]
    assert_eq!(a.to_bytes().unwrap(), b.to_bytes().unwrap());
}

#[test]
fn thresholds_and_change_flags() {
    let config = OGraphConfig::default();
    let (mut log, mut buffer, mut graph) = setup(&config);
    run_cycles(&mut log, &mut buffer, &mut graph, 0, 1, 30.0);
    let first: Vec<u32> = graph.nodes().iter().map(|n| n.id).collect();
    run_cycles(&mut log, &mut buffer, &mut graph, 1, 1, 30.0);
    let set = FeatureSet::ohm();
    let samples = graph.samples(&set).unwrap();
    // Nodes created in cycle 2 are new since cycle 1; old nodes far behind the robot are not changed.
    for s in &samples.samples {
        assert_eq!(s.new_since(1), !first.contains(&s.node_id));
        if s.new_since(1) {
            assert!(s.changed_since(1));
        }
    }
    assert!(
        samples.samples.iter().any(|s| !s.changed_since(1)),
        "the start was not revisited"
    );
    let ordered = samples.changed_first(1);
    assert_eq!(ordered.len(), samples.len());
    let k = ordered.iter().take_while(|s| s.changed_since(1)).count();
    assert!(ordered[k..].iter().all(|s| !s.changed_since(1)));
    assert!(ordered[..k].windows(2).all(|w| w[0].node_id < w[1].node_id));
    // Raising the voxel threshold above any cube's size leaves none.
    let strict = ograph::OGraph::new(OGraphConfig {
        min_cube_voxels: 1_000_000,
        ..config.clone()
    })
    .unwrap();
    assert!(strict.samples(&set).unwrap().is_empty());
    #[cfg(feature = "persistence")]
    {
        // The thresholds survive a save and load.
        let bytes = graph.to_bytes().unwrap();
        let back = ograph::OGraph::from_bytes(&bytes, std::path::Path::new("mem")).unwrap();
        assert_eq!(back.samples(&set).unwrap(), samples);
    }
    let max = samples.samples.iter().map(|s| s.len()).max().unwrap();
    let mut cfg_bytes_graph = ograph::OGraph::new(OGraphConfig {
        min_cube_voxels: max,
        ..config
    })
    .unwrap();
    // Feed the same batches: exactly the largest cubes remain.
    let (mut log2, mut buffer2, _) = setup(cfg_bytes_graph.config());
    run_cycles(&mut log2, &mut buffer2, &mut cfg_bytes_graph, 0, 2, 30.0);
    let remaining = cfg_bytes_graph.samples(&set).unwrap();
    assert!(remaining.samples.iter().all(|s| s.len() == max));
    assert!(!remaining.is_empty());
}

#[test]
fn a_sample_filter_keeps_exactly_the_voxels_it_passes() {
    // Unfiltered first (the paper's config), then the filter set on a copy.
    let config = OGraphConfig::paper();
    let (mut log, mut buffer, mut graph) = setup(&config);
    run_cycles(&mut log, &mut buffer, &mut graph, 0, 2, 40.0);
    let set = FeatureSet::ohm();
    let all = graph.samples(&set).unwrap();
    let filtered_graph = {
        let mut g = graph.clone();
        g.set_sample_filter(Some(ograph::VoxelFilter::WithReturns));
        g
    };
    let filtered = filtered_graph.samples(&set).unwrap();
    assert!(!filtered.is_empty());
    let mut dropped = 0;
    for s in &filtered.samples {
        let full: &TrainingSample = all
            .samples
            .iter()
            .find(|a| a.node_id == s.node_id)
            .expect("a filtered cube is a cube of the unfiltered graph");
        // Brute force: the unfiltered cube's rows whose graph voxel has returns.
        let submap: std::collections::BTreeMap<VoxelKey, ograph::GraphVoxel> =
            graph.submap(s.node_id).unwrap().into_iter().collect();
        let keep: Vec<usize> = (0..full.len())
            .filter(|&i| {
                let c = full.coords[i];
                let k = full.origin.offset(c[0], c[1], c[2]);
                ograph::VoxelFilter::WithReturns.keeps(&submap[&k].voxel)
            })
            .collect();
        dropped += full.len() - keep.len();
        assert_eq!(s.len(), keep.len());
        for (j, &i) in keep.iter().enumerate() {
            assert_eq!(s.coords[j], full.coords[i]);
            assert_eq!(s.label_mask[j], full.label_mask[i]);
            assert_eq!(s.labels[j], full.labels[i]);
        }
    }
    // The robot-box voxels without returns are what the filter removes.
    assert!(
        dropped > 0,
        "the fixture has labelled voxels without returns"
    );
}

#[test]
fn iterating_the_voxels_visits_exactly_the_sorted_list() {
    let config = OGraphConfig::default();
    let (mut log, mut buffer, mut graph) = setup(&config);
    run_cycles(&mut log, &mut buffer, &mut graph, 0, 2, 40.0);
    let mut visited: Vec<(VoxelKey, ograph::GraphVoxel)> = Vec::new();
    graph
        .for_each_voxel_unsorted(|k, v| visited.push((k, *v)))
        .unwrap();
    visited.sort_unstable_by_key(|(k, _)| *k);
    let listed = graph.voxels().unwrap();
    assert!(!listed.is_empty());
    assert_eq!(visited, listed);
}
