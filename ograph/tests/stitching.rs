//! Snapshot buffering, newest-wins stitching and collision fusion.

use colmap::{ColMapConfig, Label, StateLog, TimeWindow};
use ograph::{MapBatch, OGraph, OGraphConfig, OGraphError, SnapshotBuffer, VoxelFilter};
use voxmap::na::{Isometry3, Point3};
use voxmap::{Voxel, VoxelKey};

use crate::common::{RES, observed};

#[test]
fn newest_snapshot_wins_per_voxel() {
    let config = OGraphConfig::default();
    let mut buffer = SnapshotBuffer::new(config.clone()).unwrap();
    let a = VoxelKey::new(0, 0, 0);
    let b = VoxelKey::new(1, 0, 0);
    let c = VoxelKey::new(2, 0, 0);
    buffer
        .push_snapshot(
            0.0,
            Point3::origin(),
            vec![(a, observed(a, 0.0)), (b, observed(b, 0.0))],
        )
        .unwrap();
    buffer
        .push_snapshot(
            1.0,
            Point3::origin(),
            vec![(b, observed(b, 1.0)), (c, observed(c, 1.0))],
        )
        .unwrap();
    buffer
        .push_snapshot(2.0, Point3::origin(), vec![(c, observed(c, 2.0))])
        .unwrap();
    assert_eq!(buffer.len(), 3);
    assert_eq!(buffer.voxel(&a), Some(&observed(a, 0.0)));
    assert_eq!(buffer.voxel(&b), Some(&observed(b, 1.0)));
    assert_eq!(buffer.voxel(&c), Some(&observed(c, 2.0)));
    // The batch holds the same, sorted, with the prior where no state touched a voxel.
    let batch = buffer.take_batch_with(None, vec![], 3.0).unwrap();
    let keys: Vec<VoxelKey> = batch.voxels().iter().map(|(k, _)| *k).collect();
    assert_eq!(keys, vec![a, b, c]);
    assert_eq!(batch.get(&b).unwrap().voxel, Some(observed(b, 1.0)));
    assert!(
        batch
            .voxels()
            .iter()
            .all(|(_, v)| v.collision_probability == 0.5 && v.label == Label::Unlabelled)
    );
    assert!(buffer.is_empty());
}

#[test]
fn the_filter_keeps_voxels_with_returns() {
    let mut buffer = SnapshotBuffer::new(OGraphConfig::default()).unwrap();
    let free = VoxelKey::new(0, 0, 5);
    let mut v = Voxel::unobserved(free.center(RES));
    v.observed = true;
    v.log_odds = -1.2;
    let hit = VoxelKey::new(0, 0, 0);
    assert_eq!(
        buffer
            .push_snapshot(
                0.0,
                Point3::origin(),
                vec![(free, v), (hit, observed(hit, 0.0))]
            )
            .unwrap(),
        1
    );
    assert!(buffer.voxel(&free).is_none());
    let mut all = SnapshotBuffer::new(OGraphConfig {
        voxel_filter: VoxelFilter::AllMeasured,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(
        all.push_snapshot(0.0, Point3::origin(), vec![(free, v)])
            .unwrap(),
        1
    );
}

#[test]
fn snapshots_are_due_every_interval() {
    let mut buffer = SnapshotBuffer::new(OGraphConfig::default()).unwrap();
    let mut taken = 0;
    for i in 0..100 {
        let t = 0.1 * i as f64;
        if buffer.is_due(t) {
            buffer.push_snapshot(t, Point3::origin(), vec![]).unwrap();
            taken += 1;
        }
    }
    assert_eq!(taken, 10);
    let times: Vec<f64> = buffer.snapshots().iter().map(|s| s.time).collect();
    for (i, t) in times.iter().enumerate() {
        assert!((t - i as f64).abs() < 1e-9);
    }
}

#[test]
fn collision_map_is_fused_and_robot_only_voxels_are_included() {
    let config = OGraphConfig::default();
    let mut log = StateLog::new(ColMapConfig::default()).unwrap();
    let mut buffer = SnapshotBuffer::new(config.clone()).unwrap();
    // The robot drives over ground seen by the lidar at z key -3 (centre -0.25).
    let ground: Vec<(VoxelKey, Voxel)> = (-10..30)
        .flat_map(|x| (-5..5).map(move |y| VoxelKey::new(x, y, -3)))
        .map(|k| (k, observed(k, 0.0)))
        .collect();
    // Observed free space above it (no returns: filtered out), along x at y = 0, z key 0.
    let free: Vec<(VoxelKey, Voxel)> = (-10..30)
        .map(|x| VoxelKey::new(x, 0, 0))
        .map(|k| {
            let mut v = Voxel::unobserved(k.center(RES));
            v.observed = true;
            v.log_odds = -2.0;
            v.miss_count = 9;
            (k, v)
        })
        .collect();
    let snap: Vec<_> = ground.iter().chain(&free).copied().collect();
    let taken = buffer
        .push_snapshot(0.0, Point3::new(1.0, 0.0, 0.0), snap)
        .unwrap();
    assert_eq!(taken, ground.len());
    for i in 0..20 {
        let t = 0.1 * i as f64;
        log.push(t, Isometry3::translation(0.05 * i as f64, 0.0, 0.0), false)
            .unwrap();
    }
    let batch = buffer.take_batch(&log, 2.0).unwrap();
    let cmap = log.collision_map(TimeWindow::until(2.0)).unwrap();
    let (r, lo, hi) = config.snapshot_cylinder_m();
    let centre = Point3::new(1.0, 0.0, 0.0);
    let in_snapshot = |k: &VoxelKey| {
        let c = k.center(RES);
        let (dx, dy) = (c.x - centre.x, c.y - centre.y);
        dx * dx + dy * dy <= r * r && c.z >= lo && c.z <= hi
    };
    // Every snapshot voxel, with the collision map's belief (or the prior).
    for (k, v) in &ground {
        let bv = batch.get(k).unwrap();
        assert_eq!(bv.voxel, Some(*v));
        let expected = cmap.get(k).map_or(0.5, |c| c.probability as f32);
        assert_eq!(bv.collision_probability, expected);
    }
    // Every robot-touched voxel in the snapshot cylinder, unobserved where the lidar did not see it.
    let (mut robot_only, mut robot_seen) = (0, 0);
    for (k, cell) in cmap.iter() {
        match batch.get(k) {
            Some(bv) => {
                assert_eq!(bv.collision_probability, cell.probability as f32);
                assert_eq!(bv.label, cell.label);
                if !ground.iter().any(|(g, _)| g == k) {
                    robot_only += 1;
                    // Filtered-out free space keeps its features within the robot reach of
                    // the snapshot centre (x = 1 ± 1.5 m); beyond, it counts as never seen.
                    let seen = free.iter().find(|(f, _)| f == k).map(|(_, v)| *v);
                    let reach = (k.center(RES).x - 1.0).abs() <= config.robot_reach_m;
                    assert_eq!(bv.voxel, seen.filter(|_| reach), "{k}");
                    robot_seen += usize::from(bv.voxel.is_some());
                }
            }
            None => assert!(!in_snapshot(k), "{k} missing"),
        }
    }
    assert!(
        robot_only > robot_seen && robot_seen > 0,
        "{robot_only} {robot_seen}"
    );
    assert!(
        free.iter()
            .any(|(k, _)| batch.get(k).is_some_and(|b| b.voxel.is_none()))
    );
    assert_eq!(batch.len(), ground.len() + robot_only);
    // The driven-over ground is labelled traversable.
    let driven = batch.get(&VoxelKey::new(5, 0, -3)).unwrap();
    assert_eq!(driven.label, Label::Traversable);
    // Poses: every stored state.
    assert_eq!(batch.poses().len(), log.len());
}

#[test]
fn bad_input_is_rejected_and_nothing_is_lost() {
    let config = OGraphConfig::default();
    let mut buffer = SnapshotBuffer::new(config.clone()).unwrap();
    let k = VoxelKey::new(0, 0, 0);
    buffer
        .push_snapshot(5.0, Point3::origin(), vec![(k, observed(k, 5.0))])
        .unwrap();
    let e = buffer
        .push_snapshot(4.0, Point3::origin(), vec![(k, observed(k, 4.0))])
        .unwrap_err();
    assert!(matches!(e, OGraphError::OutOfOrder { .. }), "{e}");
    assert!(
        buffer
            .push_snapshot(f64::NAN, Point3::origin(), vec![])
            .is_err()
    );
    assert!(
        buffer
            .push_snapshot(6.0, Point3::new(f64::INFINITY, 0.0, 0.0), vec![])
            .is_err()
    );
    assert_eq!(buffer.voxel(&k), Some(&observed(k, 5.0)));
    assert_eq!(buffer.snapshots().len(), 1);
    // A log of another resolution.
    let log = StateLog::new(ColMapConfig {
        resolution: 0.2,
        ..Default::default()
    })
    .unwrap();
    assert!(matches!(
        buffer.take_batch(&log, 6.0),
        Err(OGraphError::ResolutionMismatch { .. })
    ));
    // A batch end before the last snapshot.
    let log = StateLog::new(ColMapConfig::default()).unwrap();
    assert!(matches!(
        buffer.take_batch(&log, 4.0),
        Err(OGraphError::OutOfOrder { .. })
    ));
    assert_eq!(buffer.len(), 1);
    let batch = buffer.take_batch(&log, 6.0).unwrap();
    assert_eq!(batch.len(), 1);
    // Unsorted batches are refused.
    let v = *batch.get(&k).unwrap();
    assert!(matches!(
        ograph::MapBatch::new(RES, 1.0, vec![(VoxelKey::new(1, 0, 0), v), (k, v)], vec![]),
        Err(OGraphError::UnsortedBatch { index: 1 })
    ));
}

#[test]
fn capture_reads_the_local_map_cylinder() {
    use voxmap::{Ray, VoxMapConfig, VoxelMap};
    let config = OGraphConfig {
        voxel_filter: VoxelFilter::AllMeasured,
        ..Default::default()
    };
    let mut map = VoxelMap::new(VoxMapConfig::default()).unwrap();
    let sensor = Point3::new(0.0, 0.0, 0.5);
    let rays: Vec<Ray> = (0..400)
        .map(|i| {
            Ray::new(
                sensor,
                Point3::new(-4.0 + 0.02 * i as f64, 0.3 * ((i % 7) as f64 - 3.0), -0.35),
                50.0,
            )
        })
        .collect();
    map.integrate(&rays);
    let mut buffer = SnapshotBuffer::new(config.clone()).unwrap();
    let robot = Point3::origin();
    assert!(buffer.capture(0.0, &map, &robot).unwrap());
    assert!(!buffer.capture(0.5, &map, &robot).unwrap(), "not due yet");
    let (r, lo, hi) = config.snapshot_cylinder_m();
    let expected = map.voxels_in_cylinder(&robot, r, lo, hi);
    assert!(!expected.is_empty());
    assert_eq!(buffer.len(), expected.len());
    for (k, v) in &expected {
        assert_eq!(buffer.voxel(k), Some(v));
    }
    let coarse = VoxelMap::new(VoxMapConfig {
        resolution: 0.2,
        ..Default::default()
    })
    .unwrap();
    assert!(matches!(
        buffer.capture(5.0, &coarse, &robot),
        Err(OGraphError::ResolutionMismatch { .. })
    ));
}

#[test]
fn the_constructors_name_a_bad_config_field_and_its_value() {
    let cases = [
        (
            OGraphConfig {
                radius_m: 0.0,
                ..Default::default()
            },
            "radius_m",
            "0.0",
        ),
        (
            OGraphConfig {
                snapshot_interval_s: f64::NEG_INFINITY,
                ..Default::default()
            },
            "snapshot_interval_s",
            "-inf",
        ),
        (
            OGraphConfig {
                cube_voxels: 0,
                ..Default::default()
            },
            "cube_voxels",
            "0",
        ),
    ];
    for (config, want_field, want_value) in cases {
        let from_buffer = SnapshotBuffer::new(config.clone()).unwrap_err();
        let from_graph = OGraph::new(config).unwrap_err();
        for err in [from_buffer, from_graph] {
            let OGraphError::InvalidConfig { field, value, .. } = &err else {
                panic!("expected InvalidConfig for `{want_field}`, got {err:?}");
            };
            assert_eq!((*field, value.as_str()), (want_field, want_value));
            let prefix = format!("invalid ograph config `{want_field}` = {want_value}: ");
            assert!(err.to_string().starts_with(&prefix), "{err}");
        }
    }
    // The resolution argument of a hand-built batch is named the same way.
    let err = MapBatch::new(-0.1, 0.0, Vec::new(), Vec::new()).unwrap_err();
    assert!(
        matches!(&err, OGraphError::InvalidConfig { field: "resolution", value, .. } if value == "-0.1"),
        "{err:?}"
    );
}

#[test]
fn a_resumed_buffer_snapshots_and_batches_as_the_one_it_continues() {
    let config = OGraphConfig::default();
    let a = VoxelKey::new(0, 0, 0);
    let mut log = StateLog::new(ColMapConfig::default()).unwrap();
    for i in 0..=20 {
        let t = 0.1 * f64::from(i);
        log.push(t, Isometry3::translation(0.0, 0.0, 0.0), false)
            .unwrap();
    }
    let mut original = SnapshotBuffer::new(config.clone()).unwrap();
    original
        .push_snapshot(0.0, Point3::origin(), vec![(a, observed(a, 0.0))])
        .unwrap();
    original
        .push_snapshot(1.0, Point3::origin(), vec![(a, observed(a, 1.0))])
        .unwrap();
    original.take_batch(&log, 1.5).unwrap();
    let (last_snapshot, last_batch_end) = original.times();
    assert_eq!((last_snapshot, last_batch_end), (Some(1.0), Some(1.5)));

    let mut resumed =
        SnapshotBuffer::resume(config.clone(), last_snapshot, last_batch_end).unwrap();
    assert_eq!(resumed.times(), original.times());
    for t in [1.2, 1.9, 2.0, 2.5] {
        assert_eq!(resumed.is_due(t), original.is_due(t), "t = {t}");
    }
    // Nothing older than the last batch end is accepted, as by the original.
    assert!(matches!(
        resumed.push_snapshot(1.4, Point3::origin(), vec![]),
        Err(OGraphError::OutOfOrder { .. })
    ));
    // The next window's batch holds the same poses (those after the last batch end).
    for b in [&mut original, &mut resumed] {
        b.push_snapshot(2.0, Point3::origin(), vec![(a, observed(a, 2.0))])
            .unwrap();
    }
    let x = original.take_batch(&log, 2.0).unwrap();
    let y = resumed.take_batch(&log, 2.0).unwrap();
    assert_eq!(format!("{x:?}"), format!("{y:?}"));
    assert!(SnapshotBuffer::resume(config, Some(f64::NAN), None).is_err());
}
