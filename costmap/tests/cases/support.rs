//! Support surface and column means.

use costmap::na::Point3;
use costmap::voxmap::VoxelKey;
use costmap::{CellState, ColumnMean, Costmap, CostmapConfig, TeVoxel};

use super::common;
use super::common::{far_away, layer};

fn build(voxels: &[TeVoxel], robot: Point3<f64>, config: &CostmapConfig) -> Costmap {
    common::build(voxels, &robot, config).unwrap()
}

#[test]
fn window_is_snapped_to_the_voxel_grid() {
    let config = CostmapConfig::default();
    let map = build(&[far_away()], Point3::new(0.03, -0.02, 0.0), &config);
    assert_eq!((map.cols(), map.rows()), (100, 100));
    assert_eq!(map.origin_key(), (-50, -51));
    assert!((map.origin().x + 5.0).abs() < 1e-12 && (map.origin().y + 5.1).abs() < 1e-12);
    assert_eq!(map.cell_at(-5.0, -5.1), Some((0, 0)));
    assert_eq!(map.cell_at(4.99, 4.89), Some((99, 99)));
    assert_eq!(map.cell_at(5.0, 0.0), None);
    let c = map.cell_center(0, 0);
    assert!((c.x + 4.95).abs() < 1e-12 && (c.y + 5.05).abs() < 1e-12);
}

#[test]
fn empty_window_is_all_unknown() {
    let map = build(&[far_away()], Point3::origin(), &CostmapConfig::default());
    assert_eq!(map.count(CellState::Unknown), 100 * 100);
    assert!(map.costs().iter().all(|c| c.is_nan()));
    assert!(map.nav2_costs().iter().all(|&v| v == costmap::NAV2_UNKNOWN));
}

#[test]
fn support_voxel_under_an_overhang() {
    let config = CostmapConfig::default();
    // Column A (key 3, 4): ground at key z −3 (centre −0.25 m) under a branch at key z 6
    // (centre 0.65 m > z_max 0.5 m). Column B (key −20, 10): only a branch at key z 6.
    let voxels = vec![
        TeVoxel::new(VoxelKey::new(3, 4, 6), 0.1),
        TeVoxel::new(VoxelKey::new(3, 4, -3), 0.8),
        TeVoxel::new(VoxelKey::new(-20, 10, 6), 0.1),
        // below the window (centre −1.05 m): ignored, so it cannot be the support voxel
        TeVoxel::new(VoxelKey::new(3, 4, -11), 0.0),
    ];
    let map = build(&voxels, Point3::origin(), &config);
    let (c, r) = map.cell_of_key(&VoxelKey::new(3, 4, 0)).unwrap();
    let cell = map.cell(c, r);
    assert_eq!(cell.state, CellState::Observed);
    assert!(
        (cell.height - (-0.25)).abs() < 1e-6,
        "height {}",
        cell.height
    );
    // The branch is one of the first N voxels above the support voxel: it is averaged, but it is
    // not the support.
    assert!((cell.mean_prob - 0.45).abs() < 1e-6);
    let (c, r) = map.cell_of_key(&VoxelKey::new(-20, 10, 0)).unwrap();
    assert_eq!(map.cell(c, r).state, CellState::Unknown);
    assert_eq!(map.count(CellState::Observed), 1);
}

#[test]
fn z_max_boundary_compares_voxel_centres() {
    let config = CostmapConfig::default();
    // Robot at z = 0.05: key z 5 has centre 0.55 = robot + 0.5 (supported), key 6 does not.
    let voxels = vec![
        TeVoxel::new(VoxelKey::new(0, 0, 5), 0.7),
        TeVoxel::new(VoxelKey::new(4, 0, 6), 0.7),
    ];
    let map = build(&voxels, Point3::new(0.0, 0.0, 0.05), &config);
    let (c, r) = map.cell_of_key(&VoxelKey::new(0, 0, 0)).unwrap();
    assert_eq!(map.cell(c, r).state, CellState::Observed);
    let (c, r) = map.cell_of_key(&VoxelKey::new(4, 0, 0)).unwrap();
    assert_eq!(map.cell(c, r).state, CellState::Unknown);
}

#[test]
fn unobserved_voxels_are_not_support() {
    let mut below = TeVoxel::new(VoxelKey::new(1, 1, -5), 0.0);
    below.observed = false;
    let voxels = vec![below, TeVoxel::new(VoxelKey::new(1, 1, -2), 0.9)];
    let map = build(&voxels, Point3::origin(), &CostmapConfig::default());
    let (c, r) = map.cell_of_key(&VoxelKey::new(1, 1, 0)).unwrap();
    let cell = map.cell(c, r);
    assert!((cell.height - (-0.15)).abs() < 1e-6);
    assert!((cell.mean_prob - 0.9).abs() < 1e-6);
}

/// p(TR) of key z in the test column: distinct values.
fn p_of(z: i32) -> f32 {
    0.05 * (z + 4) as f32
}

#[test]
fn mean_over_the_first_n_voxels() {
    // The paper's mean of all N (the default takes the 3 lowest: tested below).
    let config = CostmapConfig {
        column_lowest: 0,
        ..CostmapConfig::default()
    };
    // A full column from key z −3 up to 15; the window reaches key z 9.
    let mut voxels: Vec<TeVoxel> = (-3..=15)
        .rev()
        .map(|z| TeVoxel::new(VoxelKey::new(-7, 2, z), p_of(z)))
        .collect();
    voxels.push(TeVoxel::new(VoxelKey::new(0, 0, 8), 0.5));
    let map = build(&voxels, Point3::origin(), &config);
    let (c, r) = map.cell_of_key(&VoxelKey::new(-7, 2, 0)).unwrap();
    let expected: f64 = (-3..-3 + 10).map(|z| f64::from(p_of(z))).sum::<f64>() / 10.0;
    assert!((f64::from(map.cell(c, r).mean_prob) - expected).abs() < 1e-6);
}

#[test]
fn sparse_columns_and_duplicates() {
    // Sparse column: voxels at key z −3, 0, 2, 7, 8 plus a duplicate of key 0.
    let zs = [8, -3, 2, 0, 7];
    let mut voxels: Vec<TeVoxel> = zs
        .iter()
        .map(|&z| TeVoxel::new(VoxelKey::new(5, 5, z), p_of(z)))
        .collect();
    voxels.push(TeVoxel::new(VoxelKey::new(5, 5, 0), 1.0));
    let p0 = (f64::from(p_of(0)) + 1.0) / 2.0; // the duplicate key averages first
    let key = VoxelKey::new(5, 5, 0);

    let mut config = CostmapConfig {
        n_column: 3,
        column_lowest: 0,
        ..CostmapConfig::default()
    };
    let map = build(&voxels, Point3::origin(), &config);
    let (c, r) = map.cell_of_key(&key).unwrap();
    let first_three = (f64::from(p_of(-3)) + p0 + f64::from(p_of(2))) / 3.0;
    assert!((f64::from(map.cell(c, r).mean_prob) - first_three).abs() < 1e-6);

    // Fewer voxels than N: the mean of all of them.
    config.n_column = 10;
    let map = build(&voxels, Point3::origin(), &config);
    let all =
        (f64::from(p_of(-3)) + p0 + [2, 7, 8].iter().map(|&z| f64::from(p_of(z))).sum::<f64>())
            / 5.0;
    assert!((f64::from(map.cell(c, r).mean_prob) - all).abs() < 1e-6);

    // Height span: only the slots −3 ..= −3 + N − 1 count.
    config.column_mean = ColumnMean::HeightSpan;
    config.n_column = 4; // slots −3..=0
    let map = build(&voxels, Point3::origin(), &config);
    let span = (f64::from(p_of(-3)) + p0) / 2.0;
    assert!((f64::from(map.cell(c, r).mean_prob) - span).abs() < 1e-6);
}

#[test]
fn the_lowest_k_of_a_column_decide_for_a_log_in_grass() {
    // One column: ground at key z −3 (p 0.9), a log at z −2 … 0 (p 0.1, 0.15, 0.2), grass above
    // at z 1 … 6 (p 0.95). The paper's mean of the first N = 10 is above λ = 0.3; the mean of
    // the 3 lowest is the log's.
    let key = |z| VoxelKey::new(5, 5, z);
    let mut voxels = vec![TeVoxel::new(key(-3), 0.9)];
    voxels.extend(
        [0.1, 0.15, 0.2]
            .iter()
            .zip(-2..)
            .map(|(&p, z)| TeVoxel::new(key(z), p)),
    );
    voxels.extend((1..=6).map(|z| TeVoxel::new(key(z), 0.95)));
    let ps: Vec<f64> = voxels.iter().map(|v| f64::from(v.prob)).collect();
    let mean = ps.iter().sum::<f64>() / ps.len() as f64;
    assert!(mean > 0.3);
    let mut config = CostmapConfig {
        column_lowest: 0,
        ..CostmapConfig::default()
    };
    let cell = |map: &Costmap| {
        let (c, r) = map.cell_of_key(&key(-3)).unwrap();
        map.cell(c, r)
    };
    let map = build(&voxels, Point3::origin(), &config);
    assert!((f64::from(cell(&map).mean_prob) - mean).abs() < 1e-6);
    assert!(cell(&map).cost.is_finite());
    config.column_lowest = 3;
    let map = build(&voxels, Point3::origin(), &config);
    assert!((f64::from(cell(&map).mean_prob) - 0.15).abs() < 1e-6);
    assert!(cell(&map).cost.is_infinite(), "lethal: below λ");
    // One misjudged voxel in a column of grass moves the lowest-3 mean by a third of its error.
    let mut grass: Vec<TeVoxel> = (-3..=6).map(|z| TeVoxel::new(key(z), 0.9)).collect();
    grass[4].prob = 0.0;
    let map = build(&grass, Point3::origin(), &config);
    assert!((f64::from(cell(&map).mean_prob) - 0.6).abs() < 1e-6);
    // A column of k or fewer voxels averages them all.
    config.column_lowest = 20;
    let map = build(&voxels, Point3::origin(), &config);
    assert!((f64::from(cell(&map).mean_prob) - mean).abs() < 1e-6);
    // The default is k = 3.
    assert_eq!(CostmapConfig::default().column_lowest, 3);
}

#[test]
fn points_and_keys_build_the_same_map() {
    let config = CostmapConfig::default();
    let voxels = layer(-30, 30, -30, 30, -3, |x, y| 0.5 + 0.004 * (x + y) as f32);
    let points: Vec<costmap::TePoint> = voxels
        .iter()
        .map(|v| costmap::TePoint {
            position: v.key.center(config.resolution),
            prob: v.prob,
        })
        .collect();
    let robot = Point3::new(0.2, -0.3, 0.1);
    let a = build(&voxels, robot, &config);
    let b = common::build_from_points(&points, &robot, &config).unwrap();
    assert_eq!(a.states(), b.states());
    assert_eq!(a.nav2_costs(), b.nav2_costs());
    for (x, y) in a.costs().iter().zip(b.costs()) {
        assert!(x == y || (x.is_nan() && y.is_nan()));
    }
}

#[test]
fn input_order_does_not_matter() {
    let config = CostmapConfig::default();
    let mut rng = super::common::Lcg(3);
    let mut voxels = Vec::new();
    for _ in 0..20_000 {
        let key = VoxelKey::new(
            (rng.next_f64() * 80.0) as i32 - 40,
            (rng.next_f64() * 80.0) as i32 - 40,
            (rng.next_f64() * 12.0) as i32 - 5,
        );
        // Many duplicate keys with different probabilities.
        voxels.push(TeVoxel::new(key, rng.next_f64() as f32));
    }
    let a = build(&voxels, Point3::new(0.1, 0.2, 0.0), &config);
    // Fisher–Yates shuffle.
    for i in (1..voxels.len()).rev() {
        let j = (rng.next_f64() * (i + 1) as f64) as usize;
        voxels.swap(i, j);
    }
    let b = build(&voxels, Point3::new(0.1, 0.2, 0.0), &config);
    assert_eq!(a.states(), b.states());
    let bits = |m: &Costmap| -> Vec<u32> {
        m.costs()
            .iter()
            .chain(m.mean_probs())
            .chain(m.heights())
            .map(|v| v.to_bits())
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
}

/// Every value of a costmap, floats as bits (NaN compares equal to itself).
#[derive(Debug, PartialEq)]
struct Fingerprint {
    floats: Vec<u32>,
    states: Vec<CellState>,
    nav2: Vec<u8>,
    sweeps: Vec<u16>,
    origin_key: (i32, i32),
    voxels_in_window: usize,
}

fn fingerprint(m: &Costmap) -> Fingerprint {
    Fingerprint {
        floats: m
            .costs()
            .iter()
            .chain(m.mean_probs())
            .chain(m.heights())
            .map(|v| v.to_bits())
            .collect(),
        states: m.states().to_vec(),
        nav2: m.nav2_costs().to_vec(),
        sweeps: m.virtual_sweeps().to_vec(),
        origin_key: m.origin_key(),
        voxels_in_window: m.voxels_in_window(),
    }
}

/// A builder's scratch buffers carry nothing from one build into the next: after a dense,
/// lethal-rich scene a sparse patch elsewhere (virtual cells bounded by the distance, slope and
/// inflation on) comes out exactly as from a new builder, and so does the dense scene after it.
#[test]
fn a_reused_builder_builds_what_a_new_one_builds() {
    let config = CostmapConfig {
        inflation: Some(costmap::InflationConfig::default()),
        max_slope: Some(costmap::SlopeConfig::default()),
        virtual_extra_cost: 1.0,
        ..CostmapConfig::default()
    };
    let mut rng = common::Lcg(11);
    let dense: Vec<TeVoxel> = (0..30_000)
        .map(|_| {
            let key = VoxelKey::new(
                (rng.next_f64() * 120.0) as i32 - 60,
                (rng.next_f64() * 120.0) as i32 - 60,
                (rng.next_f64() * 8.0) as i32 - 4,
            );
            TeVoxel::new(key, rng.next_f64() as f32)
        })
        .collect();
    let (dense_robot, sparse_robot) = (Point3::new(0.1, 0.2, 0.0), Point3::new(20.37, -7.81, 0.3));
    let sparse = layer(195, 215, -90, -70, 0, |x, y| {
        0.4 + 0.02 * ((x + y) % 20) as f32
    });
    let mut reused = costmap::CostmapBuilder::new(config.clone()).unwrap();
    let first = reused.build(&dense, &dense_robot).unwrap();
    assert!(first.count(CellState::Observed) > 5_000);
    let second = reused.build(&sparse, &sparse_robot).unwrap();
    assert!(second.count(CellState::Virtual) > 0 && second.count(CellState::Unknown) > 0);
    assert_eq!(
        fingerprint(&second),
        fingerprint(&build(&sparse, sparse_robot, &config))
    );
    let third = reused.build(&dense, &dense_robot).unwrap();
    assert_eq!(fingerprint(&third), fingerprint(&first));
    assert_eq!(reused.config(), &config);
}

#[test]
fn voxels_in_window_counts_what_the_window_holds() {
    let robot = Point3::new(0.03, -0.02, 0.0);
    let config = CostmapConfig::default();
    // Window keys: x −50..50, y −51..49, z −10..10 (ends excluded).
    let mut unobserved = TeVoxel::new(VoxelKey::new(1, 1, 0), 0.5);
    unobserved.observed = false;
    let voxels = vec![
        TeVoxel::new(VoxelKey::new(0, 0, -3), 0.9),  // inside
        TeVoxel::new(VoxelKey::new(0, 0, -3), 0.7),  // inside, same key: counted again
        TeVoxel::new(VoxelKey::new(49, 48, 9), 0.9), // inside, top corner
        TeVoxel::new(VoxelKey::new(0, 0, -10), 0.9), // inside, lowest level
        TeVoxel::new(VoxelKey::new(50, 0, 0), 0.9),  // x beyond
        TeVoxel::new(VoxelKey::new(0, -52, 0), 0.9), // y beyond
        TeVoxel::new(VoxelKey::new(0, 0, 10), 0.9),  // above the top level
        TeVoxel::new(VoxelKey::new(0, 0, -11), 0.9), // below the lowest level
        unobserved,                                  // no measurement
    ];
    let map = build(&voxels, robot, &config);
    assert_eq!(map.voxels_in_window(), 4);
    let (lo, hi) = (map.window_min(), map.window_max());
    for (got, want) in [
        (lo.x, -5.0),
        (lo.y, -5.1),
        (lo.z, -1.0),
        (hi.x, 5.0),
        (hi.y, 4.9),
        (hi.z, 1.0),
    ] {
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    }
    // Ground 3 m below the robot: nothing in the window, a valid all-unknown costmap.
    let deep = layer(-50, 50, -50, 50, -30, |_, _| 0.9);
    let map = build(&deep, robot, &config);
    assert_eq!(map.voxels_in_window(), 0);
    assert_eq!(map.count(CellState::Observed), 0);
    assert_eq!(map.count(CellState::Unknown), 100 * 100);
    // The same ground at the robot's height: every voxel is in the window.
    let ground = layer(-50, 50, -50, 49, -3, |_, _| 0.9);
    assert_eq!(
        build(&ground, robot, &config).voxels_in_window(),
        ground.len()
    );
}
