//! The recording writer: files, schema, PLY layout, origin consistency.

use forest_sim::na::{Point3, Vector3};
use forest_sim::{ScenePreset, SimConfig, Simulator, write_recording};

fn small() -> SimConfig {
    let mut c = SimConfig::new(ScenePreset::Indust, 2, 1.0 / 60.0);
    c.scene.size = [12.0, 12.0];
    c.lidar.columns = 90;
    c
}

#[test]
fn writes_every_file_of_the_format() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("REC");
    let summary = write_recording(&small(), &rec).unwrap();
    assert_eq!(summary.sweeps, 10);
    assert_eq!(summary.pose_samples, 11);
    assert!((summary.duration_s - 1.0).abs() < 1e-6);

    let meta: toml::Table =
        toml::from_str(&std::fs::read_to_string(rec.join("recording.toml")).unwrap()).unwrap();
    assert_eq!(meta["format_version"].as_integer(), Some(1));
    assert!(meta["notes"].as_str().is_some());
    let xyz: Vec<f64> = meta["sensor"]["xyz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_float().unwrap())
        .collect();
    assert_eq!(xyz, vec![-0.3, 0.0, 0.7]);
    assert_eq!(meta["sensor"]["rpy"].as_array().unwrap().len(), 3);
    assert_eq!(meta["robot"]["robot_box"].as_array().unwrap().len(), 6);
    assert_eq!(
        meta["robot"]["collision_box"].as_array().unwrap()[0].as_float(),
        Some(0.1)
    );

    let poses = std::fs::read_to_string(rec.join("poses.tum")).unwrap();
    let lines: Vec<&str> = poses.lines().collect();
    assert_eq!(lines.len(), 11);
    let first: Vec<f64> = lines[0].split(' ').map(|v| v.parse().unwrap()).collect();
    assert_eq!(first.len(), 8);
    assert!((first[0] - 1_700_000_000.0).abs() < 1e-6);
    let q = Vector3::new(first[4], first[5], first[6]).norm_squared() + first[7] * first[7];
    assert!((q - 1.0).abs() < 1e-6);

    let collisions = std::fs::read_to_string(rec.join("collisions.csv")).unwrap();
    let mut rows = collisions.lines();
    assert_eq!(rows.next(), Some("time,state"));
    assert!(rows.all(|r| r.ends_with(",free") || r.ends_with(",collision")));

    let labels = std::fs::read_to_string(rec.join("labels.csv")).unwrap();
    assert!(labels.starts_with("x,y,z,label\n"));
    assert_eq!(labels.lines().count(), summary.labelled_voxels + 1);

    // PLY: header, then 3 + 1 doubles, a float and a uchar per vertex.
    let ply = std::fs::read(rec.join("scans").join("000003.ply")).unwrap();
    let end = b"end_header\n";
    let at = ply.windows(end.len()).position(|w| w == end).unwrap() + end.len();
    let header = std::str::from_utf8(&ply[..at]).unwrap();
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"));
    let props: Vec<&str> = header
        .lines()
        .filter(|l| l.starts_with("property"))
        .collect();
    assert_eq!(
        props,
        vec![
            "property double x",
            "property double y",
            "property double z",
            "property double time",
            "property float intensity",
            "property uchar return_number",
        ]
    );
    let n: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .parse()
        .unwrap();
    assert!(n > 0);
    assert_eq!(ply.len() - at, n * 37);
    let rn = ply[at + 36];
    assert!(rn == 1 || rn == 2);
    let t = f64::from_le_bytes(ply[at + 24..at + 32].try_into().unwrap());
    assert!((1_700_000_000.3..1_700_000_000.4 + 1e-6).contains(&t));
}

#[test]
fn point_origin_is_the_interpolated_pose_times_the_extrinsic() {
    let mut c = small();
    c.drift.xy_per_sqrt_m = 0.05; // visible drift
    let mut sim = Simulator::new(c.clone()).unwrap();
    let mount = Point3::from(Vector3::from(c.lidar.mount_xyz));
    let mut prev = sim.pose().clone();
    sim.set_velocity(forest_sim::VelocityCommand {
        linear: 0.5,
        angular: 0.3,
    });
    for _ in 0..5 {
        let step = sim.step();
        for p in &step.sweep.points {
            let s = (p.time - prev.time) / (step.pose.time - prev.time);
            let pose = prev.estimated.lerp_slerp(&step.pose.estimated, s);
            assert!((pose * mount - p.origin).norm() < 1e-6);
        }
        prev = step.pose;
    }
    // The estimate drifted away from the truth.
    let p = sim.pose();
    assert!((p.estimated.translation.vector - p.truth.translation.vector).norm() > 0.0);
}
