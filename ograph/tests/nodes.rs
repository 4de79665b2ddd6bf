//! Node allocation, edges and the spatial index.

use ograph::{MapBatch, OGraph, OGraphConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use voxmap::VoxelKey;
use voxmap::na::Point3;

use crate::common::{RES, in_cylinder, run_cycles, setup};

fn random_walk(seed: u64, n: usize) -> Vec<(f64, Point3<f64>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
    (0..n)
        .map(|i| {
            yaw += rng.random_range(-0.3..0.3);
            x += 0.05 * yaw.cos();
            y += 0.05 * yaw.sin();
            (0.1 * i as f64, Point3::new(x, y, 0.1 * (0.2 * x).sin()))
        })
        .collect()
}

#[test]
fn nodes_are_spaced_and_cover_every_pose() {
    let config = OGraphConfig::default();
    let mut graph = OGraph::new(config.clone()).unwrap();
    let poses = random_walk(3, 3000);
    // Three batches.
    for chunk in poses.chunks(1000) {
        let t_end = chunk.last().unwrap().0;
        graph
            .update(&MapBatch::new(RES, t_end, vec![], chunk.to_vec()).unwrap())
            .unwrap();
    }
    let nodes = graph.nodes();
    assert!(nodes.len() > 20);
    // Every pair at least d_node apart (brute force).
    for (i, a) in nodes.iter().enumerate() {
        assert_eq!(a.id as usize, i);
        for b in &nodes[i + 1..] {
            assert!(
                (a.position - b.position).norm() >= config.node_distance_m,
                "{} {}",
                a.id,
                b.id
            );
        }
    }
    // Every pose within d_node of a node created no later than the pose.
    for (t, p) in &poses {
        assert!(
            nodes
                .iter()
                .any(|n| n.time <= *t && (n.position - p).norm() < config.node_distance_m + 1e-12)
        );
    }
    // Nodes are poses, in time order, created in the cycle of their batch.
    assert!(nodes.windows(2).all(|w| w[0].time < w[1].time));
    assert!(
        nodes
            .iter()
            .all(|n| poses.iter().any(|(t, p)| *t == n.time && *p == n.position))
    );
    assert!(nodes.iter().all(|n| (1..=3).contains(&n.created_cycle)));
    // Edges: each new node (but the first) has exactly one incoming edge, from an older node.
    assert_eq!(graph.edges().len(), nodes.len() - 1);
    for (i, &(a, b)) in graph.edges().iter().enumerate() {
        assert_eq!(b as usize, i + 1);
        assert!(a < b);
    }
}

#[test]
fn spatial_index_equals_brute_force() {
    let config = OGraphConfig::default();
    let mut graph = OGraph::new(config.clone()).unwrap();
    let poses = random_walk(11, 2000);
    graph
        .update(&MapBatch::new(RES, 200.0, vec![], poses).unwrap())
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let nodes = graph.nodes();
    let (lo, hi) = nodes.iter().fold(
        (
            Point3::new(f64::MAX, f64::MAX, 0.0),
            Point3::new(f64::MIN, f64::MIN, 0.0),
        ),
        |(a, b), n| {
            (
                Point3::new(a.x.min(n.position.x), a.y.min(n.position.y), 0.0),
                Point3::new(b.x.max(n.position.x), b.y.max(n.position.y), 0.0),
            )
        },
    );
    for _ in 0..500 {
        let p = Point3::new(
            rng.random_range(lo.x - 3.0..hi.x + 3.0),
            rng.random_range(lo.y - 3.0..hi.y + 3.0),
            rng.random_range(-1.0..1.0),
        );
        let key = VoxelKey::from_point(&p, RES);
        let brute: Vec<u32> = nodes
            .iter()
            .filter(|n| in_cylinder(&config, &n.position, &key))
            .map(|n| n.id)
            .collect();
        assert_eq!(graph.nodes_containing(&key), brute);
        for radius in [0.3, 1.0, 5.0] {
            let brute = nodes
                .iter()
                .map(|n| ((n.position - p).norm(), n.id))
                .filter(|(d, _)| *d <= radius)
                .min_by(|a, b| a.partial_cmp(b).unwrap())
                .map(|(_, id)| id);
            assert_eq!(graph.nearest_node(&p, radius), brute, "radius {radius}");
        }
    }
}

#[test]
fn revisits_do_not_add_nodes() {
    let config = OGraphConfig::default();
    let (mut log, mut buffer, mut graph) = setup(&config);
    run_cycles(&mut log, &mut buffer, &mut graph, 0, 1, 20.0);
    let n = graph.nodes().len();
    // The same positions again, later.
    let poses: Vec<_> = graph
        .nodes()
        .iter()
        .map(|node| (100.0 + node.time, node.position))
        .collect();
    let report = graph
        .update(&MapBatch::new(RES, 200.0, vec![], poses).unwrap())
        .unwrap();
    assert_eq!(report.new_nodes, 0);
    assert_eq!(graph.nodes().len(), n);
}
