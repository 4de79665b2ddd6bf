//! A user who depends only on the library crates and takes their `Default` configs gets the
//! configuration the project measured best; each `paper()` preset has exactly the paper's
//! values (docs/ARCHITECTURE.md, "Defaults"; typed here from the paper, not read from the code).
#![allow(clippy::unwrap_used)]

use colmap::na::{Isometry3, Point3};
use colmap::{ColMapConfig, KeyRange, Label, RobotBox, StateLog, TimeWindow, VoxelKey};
use ograph::{OGraphConfig, VoxelFilter};
use trav_net::{AugmentConfig, OnlineConfig, TrainConfig};
use voxmap::{FeatureName, FeatureSet};

/// The label a single 1 s collision at the origin gives the voxel column ahead of the front
/// plate at height `z` (base_link at z = 0; the collision box spans z −0.5 … 0.8).
fn collision_label(config: ColMapConfig, z: f64) -> Option<Label> {
    let mut log = StateLog::new(config).unwrap();
    for i in 0..10 {
        log.push(0.1 * f64::from(i), Isometry3::identity(), true)
            .unwrap();
    }
    let region = KeyRange::from_world(
        &Point3::new(-1.0, -1.0, -1.0),
        &Point3::new(1.0, 1.0, 1.0),
        0.1,
    )
    .unwrap();
    let map = log
        .collision_map_in(&region, TimeWindow::until(1.0))
        .unwrap();
    map.get(&VoxelKey::from_point(&Point3::new(0.25, 0.0, z), 0.1))
        .map(|c| c.label)
}

#[test]
fn default_colmap_leaves_the_ground_contact_unlabelled_and_paper_labels_it() {
    // The box bottom is z = −0.5: the voxel just above it (−0.45) lies inside the 0.15 m
    // clearance, the one at −0.25 above it; the box top is 0.8.
    assert_eq!(collision_label(ColMapConfig::default(), -0.45), None);
    assert_eq!(
        collision_label(ColMapConfig::default(), -0.25),
        Some(Label::NonTraversable)
    );
    assert_eq!(
        collision_label(ColMapConfig::paper(), -0.45),
        Some(Label::NonTraversable)
    );
    assert_eq!(ColMapConfig::default().collision_ground_clearance_m, 0.15);
}

#[test]
fn default_graph_trains_on_voxels_with_returns_and_grows_ntr_labels() {
    let c = OGraphConfig::default();
    assert_eq!(c.sample_filter, Some(VoxelFilter::WithReturns));
    assert_eq!((c.ntr_growth_m, c.ntr_growth_max_permeability), (0.5, 0.5));
}

#[test]
fn default_online_learner_warms_up_averages_and_fits_its_cycle() {
    let c = OnlineConfig::default();
    assert_eq!(c.lr_warmup_steps, 100);
    assert_eq!(c.train.ema_decay, 0.99);
    assert_eq!(c.train.batch_size, 16);
    assert_eq!(c.replay_capacity, 256, "a bounded replay set");
    assert_eq!(c.replay_budget_mb, 64.0, "in bytes too");
    assert_eq!(
        c.train.max_batch_voxels, 100_000,
        "a training step's memory bounded"
    );
    assert!(
        c.cycle_period_s < 40.0,
        "the budget leaves room for the step in flight"
    );
    // A config file that names only some keys keeps the measured defaults of the others.
    let partial: OnlineConfig = serde_json::from_str(r#"{"n_adapt": 8}"#).unwrap();
    assert_eq!(partial.lr_warmup_steps, 100);
    let partial: ColMapConfig = serde_json::from_str(r#"{"prior": 0.5}"#).unwrap();
    assert_eq!(partial.collision_ground_clearance_m, 0.15);
}

#[test]
fn default_features_are_ohm_without_counts() {
    let d = FeatureSet::default();
    assert_eq!(d, FeatureSet::ohm_ratio());
    for counted in [
        FeatureName::HitCount,
        FeatureName::MissCount,
        FeatureName::MeanCount,
    ] {
        assert!(!d.names().contains(&counted));
    }
    assert!(d.names().contains(&FeatureName::Permeability));
}

#[test]
fn colmap_paper_is_the_papers_values() {
    let c = ColMapConfig::paper();
    assert_eq!(c.sample_rate_hz, 10.0);
    assert_eq!(c.min_free_motion_m, 0.3);
    assert_eq!(c.min_free_interval_s, 0.2);
    assert_eq!(c.free_holdoff_after_collision_s, 1.5);
    assert_eq!(
        c.robot_box,
        RobotBox::new([-0.8, -0.35, -0.5], [0.2, 0.35, 0.8])
    );
    assert_eq!(
        c.collision_box,
        RobotBox::new([0.1, -0.35, -0.5], [0.4, 0.35, 0.8])
    );
    assert_eq!((c.u_free, c.u_collision, c.prior), (0.55, 0.05, 0.5));
    assert_eq!((c.tr_threshold, c.ntr_threshold), (0.65, 0.35));
    assert_eq!(c.collision_ground_clearance_m, 0.0);
    assert_eq!(c.resolution, 0.1);
}

#[test]
fn ograph_paper_is_the_papers_values() {
    let c = OGraphConfig::paper();
    assert_eq!(c.node_distance_m, 0.5);
    assert_eq!(
        (c.radius_m, c.z_min_m, c.z_max_m, c.padding_m),
        (2.0, -0.5, 0.8, 0.2)
    );
    assert_eq!(c.snapshot_interval_s, 1.0);
    assert_eq!(
        (c.cube_voxels, c.min_cube_voxels, c.min_cubes_per_cycle),
        (32, 100, 10)
    );
    assert_eq!(c.cycle_period_s, 40.0);
    assert_eq!(c.sample_filter, None);
    assert_eq!(c.ntr_growth_m, 0.0);
    assert_eq!(c.resolution, 0.1);
}

#[test]
fn online_paper_is_the_papers_values() {
    let c = OnlineConfig::paper();
    assert_eq!(c.n_adapt, 40);
    assert_eq!(c.cycle_period_s, 40.0);
    assert_eq!(c.lr_warmup_steps, 0);
    assert_eq!(c.replay_capacity, 0, "the paper keeps every cube");
    assert_eq!(c.replay_budget_mb, 0.0);
    assert_eq!(c.train.max_batch_voxels, 0);
    let t: &TrainConfig = &c.train;
    assert_eq!((t.lr, t.fine_tune_lr, t.weight_decay), (5e-4, 1e-4, 9e-4));
    assert_eq!((t.batch_size, t.epochs, t.patience), (64, 150, 2));
    assert_eq!((t.weight_ntr, t.weight_tr), (2.0, 0.5));
    assert_eq!(t.ema_decay, 0.0);
    assert_eq!(t.swa_start_steps, None);
    let a: &AugmentConfig = &t.augment;
    assert!(a.enabled);
    assert_eq!(
        (
            a.drop_voxel_p,
            a.rotate_p,
            a.mirror_x_p,
            a.mirror_y_p,
            a.shift_p
        ),
        (0.05, 0.5, 0.25, 0.25, 0.25)
    );
    assert_eq!((a.shift_min, a.shift_max), (1, 5));
    // The online network of the paper's robot: 4 levels, C = 8.
    assert_eq!((c.net.levels, c.net.base_width), (4, 8));
}

#[test]
fn feature_set_paper_is_the_papers_ohm_in_its_order() {
    use FeatureName as F;
    let want = [
        F::HitCount,
        F::MissCount,
        F::MeanCount,
        F::OccupancyLogProbability,
        F::IntensityMean,
        F::IntensityCovariance,
        F::CovarianceXxSqrt,
        F::CovarianceXySqrt,
        F::CovarianceXzSqrt,
        F::CovarianceYySqrt,
        F::CovarianceYzSqrt,
        F::CovarianceZzSqrt,
    ];
    assert_eq!(FeatureSet::paper().names(), &want);
}

#[test]
fn costmap_paper_is_the_papers_values() {
    let c = costmap::CostmapConfig::paper();
    assert_eq!(c.window_min, costmap::na::Vector3::new(-5.0, -5.0, -1.0));
    assert_eq!(c.window_max, costmap::na::Vector3::new(5.0, 5.0, 1.0));
    assert_eq!((c.resolution, c.z_max, c.n_column), (0.1, 0.5, 10));
    assert_eq!((c.kernel_size, c.min_neighbours), (5, 5));
    // Pass 2 floods every gap; virtual cells cost what their neighbours do.
    assert_eq!(c.virtual_max_distance_m, None);
    assert_eq!(c.virtual_extra_cost, 0.0);
    assert_eq!(c.lethal_threshold, 0.3);
    assert_eq!(
        (c.cost_scale, c.cost_decay, c.cost_offset),
        (10.0, 6.0, 1.0)
    );
    assert!(c.inflation.is_none() && c.max_slope.is_none());
    assert_eq!(c.column_lowest, 0);
}

#[test]
fn default_costmap_keeps_virtual_cells_near_what_was_seen() {
    let d = costmap::CostmapConfig::default();
    let bound = d.virtual_max_distance_m.expect("bounded by default");
    assert!(bound > 0.0 && bound < 5.0, "{bound}");
    // Measured: an extra cost on virtual cells loses goals, so it stays the paper's 0.
    assert_eq!(d.virtual_extra_cost, 0.0);
    // Measured on navigation: a cell's p̄ from its column's 3 least traversable voxels.
    assert_eq!(d.column_lowest, 3);
    // Everything else is the paper's.
    let paper = costmap::CostmapConfig {
        virtual_max_distance_m: d.virtual_max_distance_m,
        virtual_extra_cost: d.virtual_extra_cost,
        column_lowest: d.column_lowest,
        ..costmap::CostmapConfig::paper()
    };
    assert_eq!(paper, d);
}
