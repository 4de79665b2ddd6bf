//! Object-level NTR growth (`OGraphConfig::ntr_growth_m`) against a brute-force reading of its
//! definition, and on a trunk standing on the ground.

use std::collections::{BTreeMap, BTreeSet};

use colmap::Label;
use ograph::{BatchVoxel, MapBatch, OGraph, OGraphConfig};
use voxmap::na::Point3;
use voxmap::{FeatureName, Voxel, VoxelKey};

use crate::common::RES;

/// A voxel with `hits` returns and `misses` rays passing through.
fn voxel(key: VoxelKey, hits: u32, misses: u32) -> Voxel {
    let mut v = Voxel::unobserved(key.center(RES));
    v.observed = true;
    v.sample_count = hits;
    v.hit_count = hits;
    v.miss_count = misses;
    v.log_odds = 1.0;
    v
}

/// A graph of one node at the origin holding `voxels` (all inside its region).
fn graph(voxels: &[(VoxelKey, Voxel, Label)], growth: f64, max_perm: f64) -> OGraph {
    let config = OGraphConfig {
        ntr_growth_m: growth,
        ntr_growth_max_permeability: max_perm,
        ..OGraphConfig::default()
    };
    graph_with(voxels, config)
}

/// A graph of one node at the origin holding `voxels`, with `config`.
fn graph_with(voxels: &[(VoxelKey, Voxel, Label)], config: OGraphConfig) -> OGraph {
    let mut g = OGraph::new(config).unwrap();
    let mut batch: Vec<(VoxelKey, BatchVoxel)> = voxels
        .iter()
        .map(|(k, v, l)| {
            let bv = BatchVoxel {
                voxel: Some(*v),
                collision_probability: 0.5,
                label: *l,
            };
            (*k, bv)
        })
        .collect();
    batch.sort_by_key(|(k, _)| *k);
    let batch = MapBatch::new(RES, 1.0, batch, vec![(0.0, Point3::origin())]).unwrap();
    g.update(&batch).unwrap();
    assert_eq!(g.voxel_count(), voxels.len(), "every test voxel is stored");
    g
}

/// The definition, read literally: an unlabelled voxel with returns and permeability at most
/// `max_perm` is grown when some NTR voxel with returns (a seed) reaches it through a chain of
/// such voxels, 26-neighbours, each within `growth` metres of the seed and not below it.
/// Computed per seed as a fixed point over the whole voxel list (no search order).
fn brute_force(
    voxels: &[(VoxelKey, Voxel, Label)],
    growth: f64,
    max_perm: f64,
) -> BTreeSet<VoxelKey> {
    let returns = |v: &Voxel| v.sample_count > 0 || v.secondary_count > 0;
    let candidates: Vec<VoxelKey> = voxels
        .iter()
        .filter(|(_, v, l)| {
            *l == Label::Unlabelled
                && returns(v)
                && f64::from(v.feature(FeatureName::Permeability)) <= max_perm
        })
        .map(|(k, _, _)| *k)
        .collect();
    let adjacent = |a: &VoxelKey, b: &VoxelKey| {
        a != b && (a.x - b.x).abs() <= 1 && (a.y - b.y).abs() <= 1 && (a.z - b.z).abs() <= 1
    };
    let mut grown = BTreeSet::new();
    for (s, v, l) in voxels {
        if *l != Label::NonTraversable || !returns(v) {
            continue;
        }
        let inside = |k: &VoxelKey| {
            let d = [k.x - s.x, k.y - s.y, k.z - s.z].map(|c| f64::from(c) * RES);
            d[2] >= 0.0 && (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() <= growth + 1e-9
        };
        let mut reached: BTreeSet<VoxelKey> = BTreeSet::new();
        loop {
            let before = reached.len();
            for c in candidates.iter().filter(|c| inside(c)) {
                if !reached.contains(c)
                    && (adjacent(c, s) || reached.iter().any(|r| adjacent(c, r)))
                {
                    reached.insert(*c);
                }
            }
            if reached.len() == before {
                break;
            }
        }
        grown.extend(reached);
    }
    grown
}

fn grown_keys(g: &OGraph, voxels: &[(VoxelKey, Voxel, Label)]) -> BTreeSet<VoxelKey> {
    voxels
        .iter()
        .filter(|(k, _, l)| {
            *l == Label::Unlabelled && g.training_label(k).unwrap() == Label::NonTraversable
        })
        .map(|(k, _, _)| *k)
        .collect()
}

/// Deterministic pseudo-random numbers.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self, n: u64) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 33) % n
    }
}

#[test]
fn growth_matches_the_brute_force_definition_on_random_clouds() {
    for seed in 0..6u64 {
        let mut rng = Lcg(seed);
        let mut cells: BTreeMap<VoxelKey, (Voxel, Label)> = BTreeMap::new();
        for _ in 0..400 {
            let k = VoxelKey::new(
                rng.next(9) as i32 - 4,
                rng.next(9) as i32 - 4,
                rng.next(8) as i32 - 2,
            );
            // Some voxels without returns (free space a robot box touched).
            let hits = if rng.next(6) == 0 {
                0
            } else {
                1 + rng.next(9) as u32
            };
            let v = voxel(k, hits, rng.next(10) as u32);
            let l = match rng.next(10) {
                0 => Label::NonTraversable,
                1 => Label::Traversable,
                _ => Label::Unlabelled,
            };
            cells.insert(k, (v, l));
        }
        let voxels: Vec<(VoxelKey, Voxel, Label)> =
            cells.into_iter().map(|(k, (v, l))| (k, v, l)).collect();
        for (growth, max_perm) in [(0.0, 1.0), (0.15, 1.0), (0.3, 0.5), (0.45, 0.8), (0.3, 0.0)] {
            let g = graph(&voxels, growth, max_perm);
            let want = brute_force(&voxels, growth, max_perm);
            assert_eq!(
                grown_keys(&g, &voxels),
                want,
                "seed {seed}, {growth} m, {max_perm}"
            );
            assert_eq!(g.grown_ntr(), want.len());
            if growth > 0.2 && max_perm >= 0.5 {
                assert!(!want.is_empty(), "the test exercises growth (seed {seed})");
            }
            // Stored labels never change: labelled voxels keep theirs.
            for (k, _, l) in &voxels {
                if *l != Label::Unlabelled {
                    assert_eq!(g.training_label(k).unwrap(), *l);
                }
            }
        }
    }
}

#[test]
fn growth_covers_a_bumped_trunk_but_not_the_ground_or_permeable_vegetation() {
    let mut voxels = Vec::new();
    // Flat ground at z = -3 (0.3 m below base_link), x, y in -8..8.
    for x in -8..8 {
        for y in -8..8 {
            voxels.push((
                VoxelKey::new(x, y, -3),
                voxel(VoxelKey::new(x, y, -3), 9, 1),
                Label::Unlabelled,
            ));
        }
    }
    // A trunk 0.3 m across (x 5..8, y -1..2) from the ground up; its face towards the robot
    // (x = 5) was bumped between z = -1 and 3.
    for x in 5..8 {
        for y in -1..2 {
            for z in -2..6 {
                let k = VoxelKey::new(x, y, z);
                let l = if x == 5 && (-1..4).contains(&z) {
                    Label::NonTraversable
                } else {
                    Label::Unlabelled
                };
                voxels.push((k, voxel(k, 10, 1), l));
            }
        }
    }
    // A permeable bush touching the trunk's side, and a TR voxel the robot drove through.
    for z in -1..2 {
        let k = VoxelKey::new(6, 2, z);
        voxels.push((k, voxel(k, 2, 8), Label::Unlabelled));
    }
    let tr = VoxelKey::new(4, 0, 0);
    voxels.push((tr, voxel(tr, 5, 1), Label::Traversable));
    let g = graph(&voxels, 0.5, 0.5);
    // The trunk's far side (x = 7) at the bumped heights and above them, within 0.5 m.
    assert_eq!(
        g.training_label(&VoxelKey::new(7, 0, 0)).unwrap(),
        Label::NonTraversable
    );
    assert_eq!(
        g.training_label(&VoxelKey::new(7, 1, 2)).unwrap(),
        Label::NonTraversable
    );
    assert_eq!(
        g.training_label(&VoxelKey::new(6, 0, 5)).unwrap(),
        Label::NonTraversable
    );
    // Not below the lowest contact (z = -1): the trunk's foot and the ground stay unlabelled.
    assert_eq!(
        g.training_label(&VoxelKey::new(6, 0, -2)).unwrap(),
        Label::Unlabelled
    );
    assert_eq!(
        g.training_label(&VoxelKey::new(4, 0, -3)).unwrap(),
        Label::Unlabelled
    );
    // The permeable bush (permeability 0.8) and the TR voxel keep theirs.
    assert_eq!(
        g.training_label(&VoxelKey::new(6, 2, 0)).unwrap(),
        Label::Unlabelled
    );
    assert_eq!(g.training_label(&tr).unwrap(), Label::Traversable);
    // Without the permeability limit the bush is grown; without growth nothing is.
    let open = graph(&voxels, 0.5, 1.0);
    assert_eq!(
        open.training_label(&VoxelKey::new(6, 2, 0)).unwrap(),
        Label::NonTraversable
    );
    let off = graph(&voxels, 0.0, 1.0);
    assert_eq!(off.grown_ntr(), 0);
    // Training cubes carry the grown labels.
    let set = voxmap::FeatureSet::ohm();
    let s = g.sample(0, &set).unwrap().unwrap();
    let far = VoxelKey::new(7, 0, 0);
    let row = s
        .coords
        .iter()
        .position(|c| *c == [far.x - s.origin.x, far.y - s.origin.y, far.z - s.origin.z])
        .unwrap();
    assert!(s.label_mask[row] && s.labels[row] == 0.0);
}

/// The robot's box at a contact with a trunk also covered a permeable bush beside it: the
/// gate keeps the trunk's NTR labels and drops the bush's, which then seed no growth.
#[test]
fn the_collision_gate_keeps_ntr_labels_on_the_rigid_object_only() {
    let mut voxels = Vec::new();
    // The trunk's bumped face (permeability 1/11) and a bush in the box (2 hits, 8 misses:
    // 0.8), both NTR; an unlabelled dense twig (0.1) touching only the bush.
    for z in 0..3 {
        let trunk = VoxelKey::new(5, 0, z);
        voxels.push((trunk, voxel(trunk, 10, 1), Label::NonTraversable));
        let bush = VoxelKey::new(5, 3, z);
        voxels.push((bush, voxel(bush, 2, 8), Label::NonTraversable));
    }
    let twig = VoxelKey::new(5, 4, 1);
    voxels.push((twig, voxel(twig, 9, 1), Label::Unlabelled));
    let gated = |limit: f64| {
        graph_with(
            &voxels,
            OGraphConfig {
                ntr_growth_m: 0.3,
                ntr_growth_max_permeability: 1.0,
                collision_ntr_max_permeability: limit,
                ..OGraphConfig::default()
            },
        )
    };
    let label = |g: &OGraph, k: VoxelKey| g.training_label(&k).unwrap();
    // Off (1, the paper): every NTR label trains, and the bush grows into the twig.
    let off = gated(1.0);
    assert_eq!(label(&off, VoxelKey::new(5, 3, 1)), Label::NonTraversable);
    assert_eq!(label(&off, twig), Label::NonTraversable);
    // At 0.5: the trunk keeps NTR, the bush trains unlabelled and grows nothing.
    let g = gated(0.5);
    for z in 0..3 {
        assert_eq!(label(&g, VoxelKey::new(5, 0, z)), Label::NonTraversable);
        assert_eq!(label(&g, VoxelKey::new(5, 3, z)), Label::Unlabelled);
    }
    assert_eq!(label(&g, twig), Label::Unlabelled);
    assert_eq!(g.grown_ntr(), 0);
    // A limit just above the bush's permeability (0.8, an f32 feature) keeps its label.
    assert_eq!(
        label(&gated(0.81), VoxelKey::new(5, 3, 1)),
        Label::NonTraversable
    );
    // The setter gives what the configuration gives, and refuses a bad value unchanged.
    let mut set = gated(1.0);
    set.set_collision_ntr_max_permeability(0.5).unwrap();
    assert_eq!(label(&set, VoxelKey::new(5, 3, 1)), Label::Unlabelled);
    assert_eq!((set.grown_ntr(), label(&set, twig)), (0, Label::Unlabelled));
    assert!(set.set_collision_ntr_max_permeability(f64::NAN).is_err());
    assert!(set.set_collision_ntr_max_permeability(1.5).is_err());
    assert_eq!(set.config().collision_ntr_max_permeability, 0.5);
}

#[cfg(feature = "persistence")]
#[test]
fn growth_is_set_on_a_loaded_graph_and_checked() {
    let k = VoxelKey::new(0, 0, 0);
    let n = VoxelKey::new(1, 0, 0);
    let voxels = vec![
        (k, voxel(k, 5, 0), Label::NonTraversable),
        (n, voxel(n, 5, 0), Label::Unlabelled),
    ];
    let mut g = graph(&voxels, 0.0, 1.0);
    assert_eq!(g.training_label(&n).unwrap(), Label::Unlabelled);
    g.set_ntr_growth(0.2, 1.0).unwrap();
    assert_eq!(g.training_label(&n).unwrap(), Label::NonTraversable);
    assert!(g.set_ntr_growth(f64::NAN, 1.0).is_err());
    assert!(g.set_ntr_growth(0.2, 1.5).is_err());
    // A failed change keeps the previous setting.
    assert_eq!(g.config().ntr_growth_m, 0.2);
    assert_eq!(g.training_label(&n).unwrap(), Label::NonTraversable);
    let dir = std::env::temp_dir().join(format!("ograph-growth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("g.og");
    g.save(&path).unwrap();
    let back = OGraph::load(&path).unwrap();
    assert_eq!(back.training_label(&n).unwrap(), Label::NonTraversable);
    std::fs::remove_dir_all(&dir).unwrap();
}
