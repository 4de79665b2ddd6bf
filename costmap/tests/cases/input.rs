//! Bad input and the TE cloud CSV reader.

use std::path::Path;

use costmap::na::Point3;
use costmap::voxmap::VoxelKey;
use costmap::{
    Costmap, CostmapConfig, CostmapError, TePoint, TeVoxel, parse_te_cloud_csv, read_te_cloud_csv,
};

#[test]
fn bad_voxels_are_errors() {
    let config = CostmapConfig::default();
    let robot = Point3::origin();
    assert!(matches!(
        Costmap::build(&[], &robot, &config),
        Err(CostmapError::EmptyInput)
    ));
    assert!(matches!(
        Costmap::from_points(&[], &robot, &config),
        Err(CostmapError::EmptyInput)
    ));
    for bad in [f32::NAN, f32::INFINITY, -0.01, 1.01] {
        let voxels = vec![
            TeVoxel::new(VoxelKey::new(0, 0, 0), 0.5),
            // out of the window: still validated
            TeVoxel::new(VoxelKey::new(9999, 0, 0), bad),
        ];
        match Costmap::build(&voxels, &robot, &config) {
            Err(CostmapError::InvalidProbability { index: 1, prob }) => {
                assert!(prob.is_nan() == bad.is_nan());
            }
            other => panic!("{bad}: {other:?}"),
        }
    }
    let err = Costmap::build(
        &[TeVoxel::new(VoxelKey::new(0, 0, 0), 0.5)],
        &Point3::new(f64::NAN, 0.0, 0.0),
        &config,
    )
    .unwrap_err();
    assert!(matches!(err, CostmapError::NonFiniteRobot { .. }));
    let points = [TePoint {
        position: Point3::new(0.0, f64::INFINITY, 0.0),
        prob: 0.5,
    }];
    assert!(matches!(
        Costmap::from_points(&points, &robot, &config),
        Err(CostmapError::NonFinitePoint { index: 0, .. })
    ));
    // Probabilities of exactly 0 and 1 are fine.
    let ok = [
        TeVoxel::new(VoxelKey::new(0, 0, 0), 0.0),
        TeVoxel::new(VoxelKey::new(1, 0, 0), 1.0),
    ];
    assert!(Costmap::build(&ok, &robot, &config).is_ok());
}

#[test]
fn bad_configs_are_errors() {
    let bad = [
        CostmapConfig {
            kernel_size: 4,
            ..CostmapConfig::default()
        },
        CostmapConfig {
            min_neighbours: 0,
            ..CostmapConfig::default()
        },
        CostmapConfig {
            min_neighbours: 25,
            ..CostmapConfig::default()
        },
        CostmapConfig {
            n_column: 0,
            ..CostmapConfig::default()
        },
        CostmapConfig {
            resolution: 0.0,
            ..CostmapConfig::default()
        },
        CostmapConfig {
            resolution: 1e-6,
            ..CostmapConfig::default()
        },
        CostmapConfig {
            window_max: [-6.0, 5.0, 1.0],
            ..CostmapConfig::default()
        },
        CostmapConfig {
            lethal_threshold: 1.5,
            ..CostmapConfig::default()
        },
        CostmapConfig {
            cost_offset: 0.0,
            ..CostmapConfig::default()
        },
    ];
    for config in bad {
        let err = config.build().unwrap_err();
        assert!(
            matches!(err, CostmapError::InvalidConfig { .. }),
            "{config:?}"
        );
        assert!(err.to_string().contains("invalid costmap config"));
    }
}

#[test]
fn config_defaults_and_serde() {
    let config = CostmapConfig::default();
    assert_eq!(config.window_min, [-5.0, -5.0, -1.0]);
    assert_eq!(config.window_max, [5.0, 5.0, 1.0]);
    assert_eq!((config.resolution, config.z_max), (0.1, 0.5));
    assert_eq!(
        (config.n_column, config.kernel_size, config.min_neighbours),
        (10, 5, 5)
    );
    assert_eq!(config.lethal_threshold, 0.3);
    assert_eq!(
        (config.cost_scale, config.cost_decay, config.cost_offset),
        (10.0, 6.0, 1.0)
    );
    assert!(config.inflation.is_none() && config.max_slope.is_none());
    assert_eq!(config.virtual_extra_cost, 0.0);
    let text = toml::to_string(&config).unwrap();
    let back: CostmapConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, config);
    // Partial files keep the defaults; extras switch on with their Nav2 defaults.
    let partial: CostmapConfig = toml::from_str("z_max = 0.7\n[inflation]\n").unwrap();
    assert_eq!(partial.z_max, 0.7);
    assert_eq!(partial.inflation.unwrap().inflation_radius, 0.55);
    assert!(toml::from_str::<CostmapConfig>("zmax = 1.0").is_err());
}

fn csv(text: &str) -> Result<Vec<TePoint>, CostmapError> {
    parse_te_cloud_csv(text, Path::new("cloud.csv"))
}

fn csv_error(text: &str) -> (usize, String) {
    match csv(text) {
        Err(e @ CostmapError::Csv { line, .. }) => (line, e.to_string()),
        other => panic!("{other:?}"),
    }
}

#[test]
fn te_cloud_csv_reads_columns_by_name() {
    let points =
        csv("id,prob,z,x,label,y\n7,0.25,0.05,1.5,1,-2\n\n8,1,0.15,-0.05,0,3.25\r\n").unwrap();
    assert_eq!(points.len(), 2);
    assert_eq!(points[0].position, Point3::new(1.5, -2.0, 0.05));
    assert_eq!(points[0].prob, 0.25);
    assert_eq!(points[1].position, Point3::new(-0.05, 3.25, 0.15));
    assert_eq!(points[1].prob, 1.0);
    // A UTF-8 byte order mark before the header is ignored.
    assert_eq!(csv("\u{feff}x,y,z,prob\n1,2,3,0.5\n").unwrap().len(), 1);

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("te.csv");
    std::fs::write(&path, "x,y,z,prob\n0.05,0.05,-0.25,0.9\n").unwrap();
    let points = read_te_cloud_csv(&path).unwrap();
    let map = Costmap::from_points(&points, &Point3::origin(), &CostmapConfig::default()).unwrap();
    let (c, r) = map.cell_at(0.05, 0.05).unwrap();
    assert!((map.cell(c, r).mean_prob - 0.9).abs() < 1e-6);
    let err = read_te_cloud_csv(dir.path().join("missing.csv")).unwrap_err();
    assert!(matches!(err, CostmapError::Io { .. }));
    assert!(err.to_string().contains("missing.csv"));
}

#[test]
fn te_cloud_csv_errors_name_the_line() {
    let (line, msg) = csv_error("x,y,prob\n1,2,0.5\n");
    assert_eq!(line, 1);
    assert!(msg.contains("cloud.csv") && msg.contains("`z`"), "{msg}");
    let (line, msg) = csv_error("x,y,z,prob\n1,2,3,0.5\n1,2,abc,0.5\n");
    assert_eq!(line, 3);
    assert!(msg.contains("line 3") && msg.contains("abc"), "{msg}");
    let (line, msg) = csv_error("x,y,z,prob\n1,2,3,0.5\n1,2,3,NaN\n");
    assert_eq!(line, 3);
    assert!(msg.contains("not finite"), "{msg}");
    let (line, msg) = csv_error("x,y,z,prob\n1,2,3,1.5\n");
    assert_eq!(line, 2);
    assert!(msg.contains("outside [0, 1]"), "{msg}");
    let (line, _) = csv_error("x,y,z,prob\n1,inf,3,0.5\n");
    assert_eq!(line, 2);
    let (line, msg) = csv_error("x,y,z,prob\n1,2\n");
    assert_eq!(line, 2);
    assert!(msg.contains("fields"), "{msg}");
    let (_, msg) = csv_error("x,y,z,prob\n");
    assert!(msg.contains("no data rows"), "{msg}");
    let (line, _) = csv_error("");
    assert_eq!(line, 1);
}
