//! ROS 2 bags (docs/reference/bags.md): the reader against fixtures written by the Python
//! `rosbags` package with independently computed expectations (tests/data/make_bags.py), a
//! simulated bag against the recording of the same simulation, and the command line.
#![allow(clippy::unwrap_used, missing_docs)]

use std::path::{Path, PathBuf};

use crate::common::{assert_fails_with, bin, run_ok, write_tiny};
use forest_sim::{ScenePreset, SimConfig};
use trav_pipeline::recording::{Recording, write_simulation};
use trav_pipeline::ros::{Bag, BagConfig, BagSource, write_simulation_bag};
use trav_pipeline::source::{Event, ReplaySource, Source};
use voxmap::Ray;
use voxmap::na::Point3;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// (cloud, world point, origin, time) rows of an expected CSV.
fn expected(name: &str) -> Vec<(usize, Point3<f64>, Point3<f64>, f64)> {
    let text = std::fs::read_to_string(data(name)).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (
                v[0] as usize,
                Point3::new(v[1], v[2], v[3]),
                Point3::new(v[4], v[5], v[6]),
                v[7],
            )
        })
        .collect()
}

fn events(source: &mut dyn Source) -> Vec<Event> {
    let mut out = Vec::new();
    while let Some(e) = source.next_event().unwrap() {
        out.push(e);
    }
    out
}

fn sweeps(events: &[Event]) -> Vec<(f64, Vec<Ray>)> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Sweep { time, rays } => Some((*time, rays.clone())),
            Event::Pose { .. } => None,
        })
        .collect()
}

fn poses(events: &[Event]) -> Vec<(f64, bool)> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Pose {
                time, collision, ..
            } => Some((*time, *collision)),
            Event::Sweep { .. } => None,
        })
        .collect()
}

fn check_against(rows: &[(usize, Point3<f64>, Point3<f64>, f64)], got: &[(f64, Vec<Ray>)]) {
    let mut i = 0;
    for (c, (time, rays)) in got.iter().enumerate() {
        let mine: Vec<_> = rows.iter().filter(|r| r.0 == c).collect();
        assert_eq!(rays.len(), mine.len(), "cloud {c}");
        let latest = mine.iter().map(|r| r.3).fold(f64::NEG_INFINITY, f64::max);
        assert!(
            (time - latest).abs() < 1e-6,
            "cloud {c}: {time} vs {latest}"
        );
        for (ray, row) in rays.iter().zip(&mine) {
            // Absolute times in f64 seconds near 1.7e9 s resolve 0.24 µs: a metre per second
            // of motion is 0.24 µm.
            assert!(
                (ray.end - row.1).norm() < 1e-5,
                "point {i}: {} vs {}",
                ray.end,
                row.1
            );
            assert!((ray.origin - row.2).norm() < 1e-5, "origin {i}");
            assert_eq!(ray.return_number, 1, "no return field: first returns");
            i += 1;
        }
    }
    assert_eq!(i, rows.len());
}

/// An organised Ouster-style cloud (odd field order, uint32 `t` ns, padding, NaN points) in a
/// rosbag2 directory, deskewed through odom → base_link (interpolated) → os_sensor → os_lidar
/// (static): every point where the script's own lerp/slerp put it.
#[test]
fn ouster_fixture_points_land_where_rosbags_script_computed() {
    let mut src = BagSource::open(&data("ouster_bag"), &BagConfig::default()).unwrap();
    assert_eq!(src.plan().points_topic, "/ouster/points");
    assert_eq!(src.plan().sensor_frame, "os_lidar");
    let ev = events(&mut src);
    check_against(&expected("ouster_expected.csv"), &sweeps(&ev));
    // (1, 2) of both clouds, (2, 0) of the second.
    assert_eq!(src.stats().non_finite, 3);
    assert_eq!(src.stats().clouds, 2);
    let p = poses(&ev);
    assert_eq!(p.len(), 6);
    for (k, (t, c)) in p.iter().enumerate() {
        assert!((t - (1_700_000_000.0 + 0.1 * k as f64)).abs() < 1e-6);
        assert_eq!(*c, k == 2 || k == 3, "collision at {k}");
    }
    // Events in time order.
    for w in ev.windows(2) {
        assert!(w[0].time() <= w[1].time() + 1e-9);
    }
}

/// `pose_rate_hz` resamples the pose stream: at 20 Hz the sample between the 10 Hz stamps is
/// the interpolated pose (the script's robot_pose: translation (0.5 k, 0.2 k², 0.01 k)).
#[test]
fn pose_rate_resamples_the_chain() {
    let config = BagConfig {
        pose_rate_hz: 20.0,
        ..BagConfig::default()
    };
    let mut src = BagSource::open(&data("ouster_bag"), &config).unwrap();
    let ev = events(&mut src);
    let p: Vec<_> = ev
        .iter()
        .filter_map(|e| match e {
            Event::Pose { time, pose, .. } => Some((*time, *pose)),
            Event::Sweep { .. } => None,
        })
        .collect();
    assert_eq!(p.len(), 11);
    let (t, pose) = p[1];
    assert!((t - 1_700_000_000.05).abs() < 1e-6);
    let x = pose.translation.vector;
    assert!(
        (x - voxmap::na::Vector3::new(0.25, 0.1, 0.005)).norm() < 1e-6,
        "{x}"
    );
    let (_, pose) = p[4];
    let x = pose.translation.vector;
    assert!(
        (x - voxmap::na::Vector3::new(1.0, 0.8, 0.02)).norm() < 1e-6,
        "{x}"
    );
}

/// Big-endian CDR and big-endian cloud data, Velodyne fields (`time` float32 s), poses from
/// nav_msgs/Odometry in a bare .mcap file.
#[test]
fn big_endian_velodyne_fixture_with_odometry() {
    let config = BagConfig {
        odometry_topic: "/odom".into(),
        ..BagConfig::default()
    };
    let mut src = BagSource::open(&data("velodyne_be.mcap"), &config).unwrap();
    let ev = events(&mut src);
    check_against(&expected("velodyne_expected.csv"), &sweeps(&ev));
    assert_eq!(src.stats().non_finite, 1);
    let p = poses(&ev);
    assert_eq!(
        p.iter().map(|x| x.1).collect::<Vec<_>>(),
        vec![false, true, false, false]
    );
    // Without the odometry topic the bag has no pose source: an error naming /tf.
    let e = BagSource::open(&data("velodyne_be.mcap"), &BagConfig::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("no topic /tf (bag.tf_topic; the bag has /collision"),
        "{e}"
    );
    assert!(e.contains("velodyne_be.mcap"), "{e}");
}

#[test]
fn malformed_and_incomplete_bags_are_errors_naming_the_file() {
    let config = BagConfig {
        collision_topic: String::new(),
        ..BagConfig::default()
    };
    let mut src = BagSource::open(&data("bad_cloud.mcap"), &config).unwrap();
    let e = src.next_event().unwrap_err().to_string();
    assert!(
        e.contains("bad_cloud.mcap: topic /points message 0: PointCloud2: data holds 60 bytes"),
        "{e}"
    );
    // The collision topic is required unless switched off.
    let e = BagSource::open(&data("bad_cloud.mcap"), &BagConfig::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no topic /collision"), "{e}");
    let e = BagSource::open(
        &data("ouster_bag"),
        &BagConfig {
            points_topic: "/nope".into(),
            ..BagConfig::default()
        },
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("no topic /nope") && e.contains("/ouster/points"),
        "{e}"
    );
    let e = BagSource::open(
        &data("ouster_bag"),
        &BagConfig {
            fixed_frame: "map".into(),
            ..BagConfig::default()
        },
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("tf does not connect `map` and `base_link` (frames found: base_link, odom, os_lidar, os_sensor)"),
        "{e}"
    );
    // A truncated file, and one that is no MCAP at all.
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(data("velodyne_be.mcap")).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = Bag::open(&cut, &BagConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut.mcap") && e.contains("MCAP"), "{e}");
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    let e = Bag::open(&junk, &BagConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("junk.mcap"), "{e}");
    // A directory without metadata.yaml is its .mcap files in name order: cut.mcap first.
    let e = Bag::open(dir.path(), &BagConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut.mcap: MCAP"), "{e}");
    let empty = tempfile::tempdir().unwrap();
    let e = Bag::open(empty.path(), &BagConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no .mcap file"), "{e}");
}

/// 1 s of the industrial scene on 12 × 12 m with a sparse lidar.
fn small() -> SimConfig {
    let mut c = SimConfig::new(ScenePreset::Indust, 2, 1.0 / 60.0);
    c.scene.size = nalgebra::Vector2::new(12.0, 12.0);
    c.lidar.columns = 90;
    c
}

/// The bag of a simulation replays as its recording does: the same events in the same
/// order, poses to 1e-9, the same rays to float32 precision (the recording stores world
/// points as float32, the bag sensor-frame points).
#[test]
fn a_simulated_bag_replays_as_its_recording() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let bag = dir.path().join("sim.mcap");
    let a = write_simulation(&small(), &rec).unwrap();
    let b = write_simulation_bag(&small(), &bag).unwrap();
    assert_eq!(
        (a.sweeps, a.points, a.pose_samples),
        (b.sweeps, b.points, b.pose_samples)
    );
    assert_eq!(a.collision_events, b.collision_events);
    let mut replay = ReplaySource::new(Recording::open(&rec).unwrap());
    let mut src = BagSource::open(&bag, &BagConfig::default()).unwrap();
    assert_eq!(src.robot_boxes(), replay.robot_boxes());
    assert_eq!(src.span().0, replay.span().0);
    let (ea, eb) = (events(&mut replay), events(&mut src));
    assert_eq!(ea.len(), eb.len());
    let mut rays = 0;
    for (x, y) in ea.iter().zip(&eb) {
        assert!(
            (x.time() - y.time()).abs() < 1e-6,
            "{} vs {}",
            x.time(),
            y.time()
        );
        match (x, y) {
            (
                Event::Pose {
                    pose: pa,
                    collision: ca,
                    ..
                },
                Event::Pose {
                    pose: pb,
                    collision: cb,
                    ..
                },
            ) => {
                assert_eq!(ca, cb);
                let d = pa.inverse() * pb;
                assert!(d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-8);
            }
            (Event::Sweep { rays: ra, .. }, Event::Sweep { rays: rb, .. }) => {
                assert_eq!(ra.len(), rb.len());
                for (p, q) in ra.iter().zip(rb) {
                    assert!((p.origin - q.origin).norm() < 1e-6);
                    assert!((p.end - q.end).norm() < 1e-4, "{} vs {}", p.end, q.end);
                    assert_eq!(p.intensity, q.intensity);
                    assert_eq!(p.return_number, q.return_number);
                    rays += 1;
                }
            }
            _ => panic!("events differ: {x:?} vs {y:?}"),
        }
    }
    assert_eq!(rays, a.points);
    // Both directory and file bags are written; the directory has rosbag2's metadata.yaml.
    let bag_dir = dir.path().join("simbag");
    write_simulation_bag(&small(), &bag_dir).unwrap();
    let meta = std::fs::read_to_string(bag_dir.join("metadata.yaml")).unwrap();
    assert!(meta.contains("storage_identifier: mcap"), "{meta}");
    assert!(meta.contains("- simbag_0.mcap"), "{meta}");
    let info = Bag::open(&bag_dir, &BagConfig::default()).unwrap();
    assert_eq!(info.topic("/points").unwrap().count, a.sweeps);
    assert_eq!(info.topic("/tf").unwrap().count, a.pose_samples);
    assert_eq!(info.topic("/tf_static").unwrap().count, 1);
}

/// Rows of a voxel CSV keyed by their first three columns.
fn csv_rows(p: &Path) -> (String, std::collections::BTreeMap<String, Vec<f64>>) {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let rows = lines
        .map(|l| {
            let parts: Vec<&str> = l.splitn(4, ',').collect();
            (
                parts[..3].join(","),
                parts[3]
                    .split(',')
                    .map(|v| v.parse().unwrap_or(f64::NAN))
                    .collect(),
            )
        })
        .collect();
    (header, rows)
}

/// `map --bag` on `simulate --format mcap` maps what `map --recording` maps from the same
/// simulation: the same voxels and features but for the few voxels where a point's float32
/// rounding (world frame in the recording, lidar frame in the bag) crosses a voxel face.
#[test]
fn map_bag_matches_map_recording_of_the_same_simulation() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let c = cfg.to_str().unwrap();
    let rec = dir.path().join("rec");
    let bag = dir.path().join("sim.mcap");
    for (out, format) in [(&rec, "recording"), (&bag, "mcap")] {
        run_ok(&[
            "simulate",
            "--scene",
            "dense",
            "--seed",
            "3",
            "--minutes",
            "0.1",
            "--config",
            c,
            "--format",
            format,
            "--out",
            out.to_str().unwrap(),
        ]);
    }
    let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
    run_ok(&[
        "map",
        "--recording",
        rec.to_str().unwrap(),
        "--out",
        a.to_str().unwrap(),
    ]);
    run_ok(&[
        "map",
        "--bag",
        bag.to_str().unwrap(),
        "--out",
        b.to_str().unwrap(),
    ]);
    let ((ha, ra), (hb, rb)) = (csv_rows(&a), csv_rows(&b));
    assert_eq!(ha, hb);
    assert!(ra.len() > 1000, "{} voxels", ra.len());
    let only_one = ra.keys().filter(|k| !rb.contains_key(*k)).count()
        + rb.keys().filter(|k| !ra.contains_key(*k)).count();
    let mut differ = 0;
    for (k, va) in &ra {
        let Some(vb) = rb.get(k) else { continue };
        let same = va
            .iter()
            .zip(vb)
            .all(|(x, y)| (x.is_nan() && y.is_nan()) || (x - y).abs() <= 1e-3 * (1.0 + x.abs()));
        differ += usize::from(!same);
    }
    let n = ra.len() as f64;
    assert!(
        (only_one as f64) < 0.001 * n,
        "{only_one} of {n} voxels in one map only"
    );
    assert!((differ as f64) < 0.001 * n, "{differ} of {n} voxels differ");
    eprintln!("map --bag vs --recording: {n} voxels, {only_one} in one only, {differ} differ");
}

#[test]
fn bag_info_describes_the_bag_and_what_the_pipeline_reads() {
    let out = run_ok(&["bag", "info", data("ouster_bag").to_str().unwrap()]);
    for needle in [
        "/ouster/points",
        "sensor_msgs/msg/PointCloud2",
        "2 msgs",
        "6 msgs",
        "frame os_lidar",
        "odom → base_link (6 stamps)",
        "os_sensor → os_lidar (static)",
        "points:     /ouster/points (2 clouds, frame os_lidar)",
        "poses:      base_link in odom from /tf (6 samples",
        "collisions: /collision (2 of 6 flags true)",
        "duration:   0.500 s",
    ] {
        assert!(out.contains(needle), "`{needle}` missing in\n{out}");
    }
    // A bag lacking what is needed: the description, then one error line naming the topic.
    let o = bin()
        .args(["bag", "info", data("velodyne_be.mcap").to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("cannot run: "), "{stdout}");
    assert_fails_with(
        &["bag", "info", data("velodyne_be.mcap").to_str().unwrap()],
        "no topic /tf",
    );
    assert_fails_with(&["bag", "info", "/no/such.mcap"], "/no/such.mcap");
    assert_fails_with(
        &[
            "map",
            "--bag",
            data("bad_cloud.mcap").to_str().unwrap(),
            "--out",
            "/tmp/x.csv",
        ],
        "no topic /collision",
    );
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bag.toml");
    std::fs::write(&cfg, "[bag]\ncollision_topic = \"\"\n").unwrap();
    let out = dir.path().join("x.csv");
    assert_fails_with(
        &[
            "map",
            "--bag",
            data("bad_cloud.mcap").to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        "topic /points message 0: PointCloud2: data holds 60 bytes",
    );
    assert_fails_with(
        &[
            "map",
            "--bag",
            "x.mcap",
            "--recording",
            "r",
            "--out",
            out.to_str().unwrap(),
        ],
        "cannot be used with",
    );
    assert_fails_with(
        &[
            "run",
            "--bag",
            "x.mcap",
            "--recording",
            "r",
            "--out",
            out.to_str().unwrap(),
        ],
        "cannot be used with",
    );
    // bench map --bag integrates every deskewed point of the fixture.
    let line = run_ok(&[
        "bench",
        "map",
        "--bag",
        data("ouster_bag").to_str().unwrap(),
    ]);
    let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    assert_eq!(
        v["rays"].as_u64().unwrap() as usize,
        expected("ouster_expected.csv").len()
    );
    // simulate --format mcap refuses to overwrite a bag without --force.
    let sim = dir.path().join("s.mcap");
    let tiny = write_tiny(dir.path());
    let args = [
        "simulate",
        "--minutes",
        "0.02",
        "--config",
        tiny.to_str().unwrap(),
        "--format",
        "mcap",
        "--out",
        sim.to_str().unwrap(),
    ];
    run_ok(&args);
    assert_fails_with(&args, "exists; pass --force to replace it");
    let mut forced = args.to_vec();
    forced.push("--force");
    run_ok(&forced);
    // The odometry fixture maps with a config naming its topic.
    std::fs::write(&cfg, "[bag]\nodometry_topic = \"/odom\"\n").unwrap();
    run_ok(&[
        "map",
        "--bag",
        data("velodyne_be.mcap").to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.lines().count() > 9, "{text}");
}

/// `run --bag` on the bag of a simulation follows the path `run --recording` follows on the
/// recording of the same simulation (the graph cycles, their nodes and times), and writes
/// `--out-bag`.
#[test]
fn run_bag_follows_the_recording_path() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_tiny(dir.path());
    let c = cfg.to_str().unwrap();
    let rec = dir.path().join("rec");
    let bag = dir.path().join("simbag");
    for (out, format) in [(&rec, "recording"), (&bag, "mcap")] {
        run_ok(&[
            "simulate",
            "--scene",
            "dense",
            "--seed",
            "4",
            "--minutes",
            "0.35",
            "--config",
            c,
            "--format",
            format,
            "--out",
            out.to_str().unwrap(),
        ]);
    }
    let csv = dir.path().join("test.csv");
    run_ok(&[
        "map",
        "--labels",
        "--recording",
        rec.to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
    ]);
    let t = csv.to_str().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let out_bag = dir.path().join("results.mcap");
    run_ok(&[
        "run",
        "--quiet",
        "--recording",
        rec.to_str().unwrap(),
        "--test-csv",
        t,
        "--config",
        c,
        "--out",
        a.to_str().unwrap(),
    ]);
    run_ok(&[
        "run",
        "--quiet",
        "--bag",
        bag.to_str().unwrap(),
        "--test-csv",
        t,
        "--config",
        c,
        "--out",
        b.to_str().unwrap(),
        "--out-bag",
        out_bag.to_str().unwrap(),
    ]);
    let (va, vb) = (
        crate::common::read_json(&a.join("report.json")),
        crate::common::read_json(&b.join("report.json")),
    );
    let path = |v: &serde_json::Value| -> Vec<(u64, u64, u64)> {
        v["graph_cycles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                (
                    c["cycle"].as_u64().unwrap(),
                    c["nodes"].as_u64().unwrap(),
                    (c["t_s"].as_f64().unwrap() * 10.0).round() as u64,
                )
            })
            .collect()
    };
    assert_eq!(path(&va).len(), 3, "{va}");
    assert_eq!(path(&va), path(&vb));
    let voxels = |v: &serde_json::Value| -> Vec<f64> {
        v["graph_cycles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["voxels"].as_f64().unwrap())
            .collect()
    };
    for (x, y) in voxels(&va).iter().zip(voxels(&vb)) {
        assert!((x - y).abs() <= 0.01 * x, "graph voxels {x} vs {y}");
    }
    // The results bag: a costmap, a TE cloud and the path, in odom.
    let res = Bag::open(&out_bag, &BagConfig::default()).unwrap();
    let types: Vec<(&str, &str, usize)> = res
        .topics
        .iter()
        .map(|t| (t.topic.as_str(), t.type_name.as_str(), t.count))
        .collect();
    assert_eq!(
        types,
        vec![
            ("/costmap", "nav_msgs/msg/OccupancyGrid", 1),
            ("/path", "nav_msgs/msg/Path", 1),
            ("/te_cloud", "sensor_msgs/msg/PointCloud2", 1),
        ]
    );
    assert!(res.topic("/te_cloud").unwrap().frames.contains("odom"));
}

/// Every truncation and many corruptions of a fixture bag are errors or clean reads, never a
/// panic.
#[test]
fn cut_and_corrupted_bags_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(data("velodyne_be.mcap")).unwrap();
    let config = BagConfig {
        odometry_topic: "/odom".into(),
        ..BagConfig::default()
    };
    let path = dir.path().join("x.mcap");
    let read = |b: &[u8]| -> bool {
        std::fs::write(&path, b).unwrap();
        match BagSource::open(&path, &config) {
            Ok(mut src) => loop {
                match src.next_event() {
                    Ok(Some(_)) => {}
                    Ok(None) => break true,
                    Err(e) => {
                        assert!(e.to_string().contains("x.mcap"), "{e}");
                        break false;
                    }
                }
            },
            Err(e) => {
                assert!(e.to_string().contains("x.mcap"), "{e}");
                false
            }
        }
    };
    assert!(read(&bytes));
    let mut errors = 0;
    for cut in (0..bytes.len()).step_by(97) {
        errors += usize::from(!read(&bytes[..cut]));
    }
    assert!(errors > 0);
    for at in (0..bytes.len()).step_by(61) {
        let mut b = bytes.clone();
        b[at] ^= 0x5a;
        read(&b);
    }
}

/// A directory without metadata.yaml holding two .mcap files (a split bag) is read file after
/// file, each file with its own channel ids.
#[test]
fn a_split_bag_reads_every_file() {
    let dir = tempfile::tempdir().unwrap();
    let one = data("ouster_bag/ouster_bag.mcap");
    std::fs::copy(&one, dir.path().join("split_0.mcap")).unwrap();
    std::fs::copy(data("bad_cloud.mcap"), dir.path().join("split_1.mcap")).unwrap();
    let config = BagConfig {
        points_topic: "/ouster/points".into(),
        ..BagConfig::default()
    };
    let bag = Bag::open(dir.path(), &config).unwrap();
    assert_eq!(bag.files.len(), 2);
    assert_eq!(bag.topic("/ouster/points").unwrap().count, 2);
    assert_eq!(bag.topic("/points").unwrap().count, 1);
    // The second file's /tf repeats stamps of odom → base_link with other poses: the later
    // message replaces the earlier at the same stamp, as a tf buffer does.
    assert_eq!(bag.topic("/tf").unwrap().count, 8);
    let mut src = BagSource::new(bag).unwrap();
    assert_eq!(sweeps(&events(&mut src)).len(), 2);
}

/// Found by `fuzz_bag_mcap`: the Velodyne fixture with a record longer than what is left of
/// its uncompressed chunk. mcap 0.26's reader panicked on it (a subtraction underflow);
/// reading it is now an error naming the file, with every configuration the fuzz target tries.
#[test]
fn a_record_overrunning_its_chunk_is_an_error_naming_the_file() {
    let path = data("fuzz_chunk_overrun.mcap");
    for config in [
        BagConfig::default(),
        BagConfig {
            odometry_topic: "/odom".into(),
            ..BagConfig::default()
        },
    ] {
        let result = BagSource::open(&path, &config)
            .map_err(anyhow::Error::from)
            .and_then(|mut src| {
                while src.next_event()?.is_some() {}
                Ok(())
            });
        let e = format!("{:#}", result.unwrap_err());
        assert!(e.contains("fuzz_chunk_overrun.mcap"), "{e}");
    }
}
