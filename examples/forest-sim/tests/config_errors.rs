//! Bad configuration gives a clear error, never a panic.

use forest_sim::{
    ForestSimError, LidarConfig, Scene, SceneConfig, ScenePreset, SimConfig, Simulator,
};

fn invalid(config: &SceneConfig) -> &'static str {
    match Scene::generate(config) {
        Err(ForestSimError::InvalidConfig { field, .. }) => field,
        other => panic!("expected InvalidConfig, got {other:?}"),
    }
}

#[test]
fn negative_or_zero_sizes_are_rejected() {
    let mut c = SceneConfig::default();
    c.size = [-5.0, 30.0];
    assert_eq!(invalid(&c), "scene.size[0]");
    c.size = [30.0, 0.0];
    assert_eq!(invalid(&c), "scene.size[1]");
    let mut c = SceneConfig::default();
    c.population.trunk_diameter = [0.3, 0.1];
    assert_eq!(invalid(&c), "population.trunk_diameter");
    let mut c = SceneConfig::default();
    c.terrain.cell = f64::NAN;
    assert_eq!(invalid(&c), "terrain.cell");
}

#[test]
fn impossible_densities_are_rejected() {
    let mut c = SceneConfig::default();
    c.population.bush_density = [0.5, 1.5];
    assert_eq!(invalid(&c), "population.bush_density[1]");
    let mut c = SceneConfig::default();
    c.population.bush_ntr_density = -0.1;
    assert_eq!(invalid(&c), "population.bush_ntr_density");
    let mut c = SceneConfig::default();
    c.population.trunks = -1.0;
    assert_eq!(invalid(&c), "population.trunks");
    // More trunk footprint than ground.
    let mut c = SceneConfig::default();
    c.population.trunks = 1000.0;
    assert_eq!(invalid(&c), "population");
}

#[test]
fn unplaceable_objects_are_a_placement_error() {
    let mut c = SceneConfig::preset(ScenePreset::Sparse, 1);
    c.size = [10.0, 10.0];
    c.start_clearance = 50.0; // nothing may stand anywhere
    match Scene::generate(&c) {
        Err(ForestSimError::Placement {
            requested, placed, ..
        }) => assert!(placed < requested),
        other => panic!("expected Placement, got {other:?}"),
    }
}

#[test]
fn bad_run_configs_are_rejected() {
    let mut c = SimConfig::new(ScenePreset::Sparse, 1, 1.0);
    c.scene.size = [10.0, 10.0];
    c.lidar = LidarConfig {
        columns: 0,
        ..LidarConfig::default()
    };
    assert!(matches!(
        Simulator::new(c.clone()),
        Err(ForestSimError::InvalidConfig {
            field: "lidar.columns",
            ..
        })
    ));
    c.lidar = LidarConfig::default();
    c.duration_s = -1.0;
    assert!(matches!(
        Simulator::new(c.clone()),
        Err(ForestSimError::InvalidConfig {
            field: "duration_s",
            ..
        })
    ));
    c.duration_s = 1.0;
    c.robot.robot_box[3] = -2.0;
    assert!(matches!(
        Simulator::new(c),
        Err(ForestSimError::InvalidConfig {
            field: "robot.robot_box",
            ..
        })
    ));
    assert!(Scene::generate(&SceneConfig::default()).is_ok());
}

#[test]
fn configs_round_trip_through_toml() {
    let c = SimConfig::new(ScenePreset::Indust, 9, 2.0);
    let text = toml::to_string(&c).unwrap();
    let back: SimConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, c);
    let partial: SimConfig = toml::from_str("seed = 4\n[scene]\npreset = \"sparse\"\n").unwrap();
    assert_eq!(partial.seed, 4);
    assert_eq!(partial.scene.preset, ScenePreset::Sparse);
    assert_eq!(partial.scene, SceneConfig::preset(ScenePreset::Sparse, 0));
    let bad = toml::from_str::<SimConfig>("[scene]\nsize = [1.0]\n");
    assert!(bad.is_err());
}
