//! Bad input and the TE cloud CSV reader.

use std::path::Path;

use costmap::na::{Point3, Vector3};
use costmap::voxmap::VoxelKey;
use costmap::{
    CostmapBuilder, CostmapConfig, CostmapError, ExportConfig, PgmMode, TePoint, TeVoxel,
    parse_te_cloud_csv, read_te_cloud_csv,
};

use super::common;

#[test]
fn bad_voxels_are_errors() {
    let config = CostmapConfig::default();
    let robot = Point3::origin();
    assert!(matches!(
        common::build(&[], &robot, &config),
        Err(CostmapError::EmptyInput)
    ));
    assert!(matches!(
        common::build_from_points(&[], &robot, &config),
        Err(CostmapError::EmptyInput)
    ));
    for bad in [f32::NAN, f32::INFINITY, -0.01, 1.01] {
        let voxels = vec![
            TeVoxel::new(VoxelKey::new(0, 0, 0), 0.5),
            // out of the window: still validated
            TeVoxel::new(VoxelKey::new(9999, 0, 0), bad),
        ];
        match common::build(&voxels, &robot, &config) {
            Err(CostmapError::InvalidProbability { index: 1, prob }) => {
                assert!(prob.is_nan() == bad.is_nan());
            }
            other => panic!("{bad}: {other:?}"),
        }
    }
    let err = common::build(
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
        common::build_from_points(&points, &robot, &config),
        Err(CostmapError::NonFinitePoint { index: 0, .. })
    ));
    // Probabilities of exactly 0 and 1 are fine.
    let ok = [
        TeVoxel::new(VoxelKey::new(0, 0, 0), 0.0),
        TeVoxel::new(VoxelKey::new(1, 0, 0), 1.0),
    ];
    assert!(common::build(&ok, &robot, &config).is_ok());
}

/// A config that fails validation: its error names `field` and the offending `value`.
fn assert_invalid(config: &CostmapConfig, field: &str, value: &str) {
    match CostmapBuilder::new(config.clone()) {
        Err(err @ CostmapError::InvalidConfig { .. }) => {
            let CostmapError::InvalidConfig {
                field: f,
                value: v,
                reason,
            } = &err
            else {
                unreachable!()
            };
            assert_eq!((*f, v.as_str()), (field, value), "{config:?}");
            assert!(!reason.is_empty());
            let msg = err.to_string();
            assert!(
                msg.starts_with(&format!("invalid costmap config `{field}` = {value}: ")),
                "{msg}"
            );
        }
        other => panic!("{field}: expected InvalidConfig, got {other:?}"),
    }
}

#[test]
fn bad_configs_are_errors() {
    let d = CostmapConfig::default;
    let cases: Vec<(CostmapConfig, &str, &str)> = vec![
        (
            CostmapConfig {
                kernel_size: 4,
                ..d()
            },
            "kernel_size",
            "4",
        ),
        (
            CostmapConfig {
                min_neighbours: 0,
                ..d()
            },
            "min_neighbours",
            "0",
        ),
        (
            CostmapConfig {
                min_neighbours: 25,
                ..d()
            },
            "min_neighbours",
            "25",
        ),
        (CostmapConfig { n_column: 0, ..d() }, "n_column", "0"),
        (
            CostmapConfig {
                resolution: 0.0,
                ..d()
            },
            "resolution",
            "0.0",
        ),
        (
            CostmapConfig {
                resolution: 1e-6,
                ..d()
            },
            "resolution",
            "1e-6",
        ),
        (
            CostmapConfig {
                window_max: Vector3::new(-6.0, 5.0, 1.0),
                ..d()
            },
            "window_min/window_max",
            "[-5.0, -6.0]",
        ),
        (
            CostmapConfig {
                lethal_threshold: 1.5,
                ..d()
            },
            "lethal_threshold",
            "1.5",
        ),
        (
            CostmapConfig {
                cost_offset: 0.0,
                ..d()
            },
            "cost_offset",
            "0.0",
        ),
        (
            CostmapConfig {
                virtual_extra_cost: -1.0,
                ..d()
            },
            "virtual_extra_cost",
            "-1.0",
        ),
        (
            CostmapConfig {
                virtual_extra_cost: f32::NAN,
                ..d()
            },
            "virtual_extra_cost",
            "NaN",
        ),
        (
            CostmapConfig {
                virtual_max_distance_m: Some(-0.1),
                ..d()
            },
            "virtual_max_distance_m",
            "-0.1",
        ),
        (
            CostmapConfig {
                virtual_max_distance_m: Some(f64::NAN),
                ..d()
            },
            "virtual_max_distance_m",
            "NaN",
        ),
        (
            CostmapConfig {
                virtual_max_distance_m: Some(f64::NEG_INFINITY),
                ..d()
            },
            "virtual_max_distance_m",
            "-inf",
        ),
    ];
    for (config, field, value) in &cases {
        assert_invalid(config, field, value);
    }
    // Bounds that are fine: no virtual cells at all, and beyond the window.
    for distance in [0.0, 0.05, 1e6] {
        let config = CostmapConfig {
            virtual_max_distance_m: Some(distance),
            ..d()
        };
        assert!(config.validate().is_ok(), "{distance}");
    }
}

#[test]
fn bad_export_thresholds_are_errors() {
    let with = |mode: PgmMode, free: f64, occupied: f64| CostmapConfig {
        export: ExportConfig {
            pgm_mode: mode,
            free_thresh: free,
            occupied_thresh: occupied,
            ..ExportConfig::default()
        },
        ..CostmapConfig::default()
    };
    let (t, s, r) = (PgmMode::Trinary, PgmMode::Scale, PgmMode::Raw);
    // Ranges, any mode.
    for mode in [t, s, r] {
        assert_invalid(&with(mode, -0.1, 0.65), "export.free_thresh", "-0.1");
        assert_invalid(&with(mode, 0.5, 0.4), "export.occupied_thresh", "0.4");
        assert_invalid(&with(mode, 0.2, 1.5), "export.occupied_thresh", "1.5");
    }
    // Black (occupancy 1) must read occupied with two grey levels to spare.
    assert_invalid(&with(t, 0.1, 1.0), "export.occupied_thresh", "1.0");
    assert_invalid(&with(s, 0.1, 0.995), "export.occupied_thresh", "0.995");
    // No room for the unknown grey between the thresholds.
    assert_invalid(&with(t, 0.5, 0.51), "export.occupied_thresh", "0.51");
    // White must read free in trinary mode.
    assert_invalid(&with(t, 0.0, 0.65), "export.free_thresh", "0.0");
    // Scale mode: too narrow a span for 99 distinct greys (0.4 · 255 ≈ 102 greys).
    assert_invalid(&with(s, 0.2, 0.6), "export.occupied_thresh", "0.6");
    // Fine: the defaults, map_server's classic pair (0.196 / 0.65) and a wide scale span, and
    // raw mode ignores the greys (only the ranges count).
    for (mode, free, occupied) in [
        (t, 0.1, 0.9),
        (s, 0.1, 0.9),
        (t, 0.196, 0.65),
        (s, 0.196, 0.65),
        (s, 0.0, 0.99),
        (r, 0.0, 1.0),
        (r, 0.5, 0.51),
    ] {
        assert!(
            with(mode, free, occupied).validate().is_ok(),
            "{mode:?} {free} {occupied}"
        );
    }
}

#[test]
fn paper_and_default_configs() {
    let paper = CostmapConfig::paper();
    assert_eq!(paper.window_min, Vector3::new(-5.0, -5.0, -1.0));
    assert_eq!(paper.window_max, Vector3::new(5.0, 5.0, 1.0));
    assert_eq!((paper.resolution, paper.z_max), (0.1, 0.5));
    assert_eq!(
        (paper.n_column, paper.kernel_size, paper.min_neighbours),
        (10, 5, 5)
    );
    assert_eq!(paper.lethal_threshold, 0.3);
    assert_eq!(
        (paper.cost_scale, paper.cost_decay, paper.cost_offset),
        (10.0, 6.0, 1.0)
    );
    assert!(paper.inflation.is_none() && paper.max_slope.is_none());
    assert_eq!(paper.virtual_extra_cost, 0.0);
    assert_eq!(paper.virtual_max_distance_m, None);
    assert!(paper.validate().is_ok());
    // The default differs from the paper in the virtual-cell distance and the column's lowest
    // voxels only (its extra cost is the paper's 0: measured on navigation).
    let config = CostmapConfig::default();
    assert_eq!(config.virtual_max_distance_m, Some(1.0));
    assert_eq!(config.virtual_extra_cost, 0.0);
    assert_eq!(config.column_lowest, 3);
    assert_eq!(paper.column_lowest, 0);
    assert_eq!(
        CostmapConfig {
            virtual_max_distance_m: None,
            virtual_extra_cost: 0.0,
            column_lowest: 0,
            ..config.clone()
        },
        paper
    );
    assert_eq!(config.export.pgm_mode, PgmMode::Trinary);
    assert_eq!(
        (config.export.free_thresh, config.export.occupied_thresh),
        (0.1, 0.9)
    );
}

#[test]
fn config_serde_round_trips_and_spells_no_limit() {
    for config in [CostmapConfig::default(), CostmapConfig::paper()] {
        let text = toml::to_string(&config).unwrap();
        let back: CostmapConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, config, "{text}");
        let json = serde_json::to_string(&config).unwrap();
        let back: CostmapConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, config, "{json}");
    }
    // TOML has no null: `inf` is the unlimited flood fill, and that is how None is written.
    assert!(
        toml::to_string(&CostmapConfig::paper())
            .unwrap()
            .contains("virtual_max_distance_m = inf")
    );
    let unlimited: CostmapConfig = toml::from_str("virtual_max_distance_m = inf").unwrap();
    assert_eq!(unlimited.virtual_max_distance_m, None);
    let bounded: CostmapConfig = toml::from_str("virtual_max_distance_m = 0.5").unwrap();
    assert_eq!(bounded.virtual_max_distance_m, Some(0.5));
    let json: CostmapConfig = serde_json::from_str(r#"{"virtual_max_distance_m": null}"#).unwrap();
    assert_eq!(json.virtual_max_distance_m, None);
    // −inf is not "no limit": it stays and fails validation.
    let negative: CostmapConfig = toml::from_str("virtual_max_distance_m = -inf").unwrap();
    assert_eq!(negative.virtual_max_distance_m, Some(f64::NEG_INFINITY));
    assert!(negative.validate().is_err());
    // Partial files keep the defaults; extras switch on with their Nav2 defaults.
    let partial: CostmapConfig = toml::from_str("z_max = 0.7\n[inflation]\n").unwrap();
    assert_eq!(partial.z_max, 0.7);
    assert_eq!(partial.virtual_max_distance_m, Some(1.0));
    assert_eq!(partial.inflation.unwrap().inflation_radius, 0.55);
    assert!(toml::from_str::<CostmapConfig>("zmax = 1.0").is_err());
    let scale: CostmapConfig = toml::from_str("[export]\npgm_mode = \"scale\"\n").unwrap();
    assert_eq!(scale.export.pgm_mode, PgmMode::Scale);
    // The window offsets are vectors in the API and `[x, y, z]` arrays in a file.
    let text = toml::to_string(&CostmapConfig::default()).unwrap();
    assert!(text.contains("window_min = [-5.0, -5.0, -1.0]\n"), "{text}");
    assert!(text.contains("window_max = [5.0, 5.0, 1.0]\n"), "{text}");
    let window: CostmapConfig = toml::from_str("window_max = [4.0, 3.0, 2.5]").unwrap();
    assert_eq!(window.window_max, Vector3::new(4.0, 3.0, 2.5));
    assert_eq!(
        serde_json::to_string(&window.window_max).unwrap(),
        "[4.0,3.0,2.5]"
    );
    for short_or_long in [
        "window_min = [1.0, 2.0]",
        "window_min = [1.0, 2.0, 3.0, 4.0]",
    ] {
        assert!(toml::from_str::<CostmapConfig>(short_or_long).is_err());
    }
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
    let map =
        common::build_from_points(&points, &Point3::origin(), &CostmapConfig::default()).unwrap();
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
