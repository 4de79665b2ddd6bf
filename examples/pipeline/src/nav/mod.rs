//! Autonomous point-to-point navigation in the simulator (the paper's §V navigation
//! experiment, Table VII): the same robot, scene, start and goals, driven once with the
//! learned costmap and once with a purely geometric occupancy costmap (the rigid-world
//! baseline, the paper's NavStack), reporting success, time and distance per goal.
//!
//! # The two cost sources
//!
//! Both build a [`Costmap`] from the voxels with returns of the robot's own local map inside
//! the costmap window, through the same `costmap` pipeline (support surface, virtual cells,
//! cost `c(p̄)`, the same inflation) and the same A* planner; only p(TR) per voxel differs.
//!
//! - **Learned**: p(TR) of every voxel from the trained model ([`Estimator`]), multiplied by
//!   [`NavConfig::learned_band_factor`] in the columns the geometric baseline calls obstacles
//!   (below), so vegetation in the robot's body band stays passable but costs more than open
//!   ground and the planner goes around it where a detour is cheap.
//! - **Geometric** (rigid world): a voxel column is an obstacle when it holds an *occupied*
//!   voxel (returns and log-odds > 0, p_occ > 0.5) higher than
//!   [`RigidWorldConfig::step_height_m`] above the local ground and at most
//!   [`RigidWorldConfig::clearance_height_m`] above it (the local ground is the lowest voxel with
//!   returns in the column's `(2r+1)²` neighbourhood, r = [`RigidWorldConfig::ground_radius_cells`],
//!   so the ground hidden under a stem still counts). Every voxel of an obstacle column gets
//!   p = 0 (lethal), every other voxel p = 1. Grass, bushes and saplings are obstacles to it
//!   exactly as trunks are: the rigid-world assumption.
//!
//! # The loop
//!
//! Each cost source starts a fresh simulator on the same scene at the scene's start (no pose
//! drift by default, so the goals, given in the world frame, stay where they are) with an
//! empty local map (the run's `VoxMapConfig`) that every sweep is integrated into while the
//! robot drives. The robot stands for [`NavConfig::warmup_s`] to map its surroundings, then
//! per goal, every [`NavConfig::replan_period_s`] of sim time (and whenever the path follower
//! reached its path's end or stopped):
//!
//! 1. the costmap of the window around the robot (the run's `CostmapConfig`, 10 × 10 m), when
//!    the last is [`NavConfig::costmap_period_s`] old;
//! 2. its known cells are copied into the [`NavGrid`], a world-fixed grid over the operating
//!    area (the scene less [`NavConfig::geofence_margin_m`]) holding the newest cost of every
//!    cell the robot has seen, so the planner remembers what left the robot-centric window;
//! 3. A* on the grid to the goal: unknown cells cost [`NavConfig::unknown_cost`] (optimistic
//!    planning into unseen space); cells near a collision point ([`NavConfig::bump_memory`])
//!    are impassable; inscribed or collision cells within [`NavConfig::escape_radius_m`] of
//!    the robot stay passable at the highest cost, so a robot close to an obstacle can leave.
//!    When the goal cannot be reached (enclosed by lethal cells, or unknown cells made
//!    impassable) the **sub-goal** is the reachable cell nearest the goal;
//! 4. the simulator's path follower drives the path.
//!
//! A robot-centric window alone (planning to the window cell nearest a far goal) was tried
//! first: its sub-goal jumped as the window moved and the robot turned back and forth, so the
//! window feeds the grid instead. After a collision (the follower stops) the robot backs off
//! for [`NavConfig::recovery_s`] and replans; when the simulator refuses its motion without one
//! (the body's side or rear against an obstacle while turning) it creeps forward, the next
//! time backs off. A goal ends with success when the true base_link is within
//! [`NavConfig::goal_tolerance_m`] of it, or fails with a [`Failure`]: `timeout`
//! ([`NavConfig::goal_timeout_s`] of sim time), `stuck` (less than
//! [`NavConfig::stuck_distance_m`] driven in the last [`NavConfig::stuck_window_s`]),
//! `no_progress` (not [`NavConfig::progress_m`] closer to the goal within the last
//! [`NavConfig::progress_window_s`]) or `no_path` ([`NavConfig::no_path_limit`] replans in a
//! row found no cell closer to the goal than the robot's own). The robot then goes on to the
//! next goal from where it is, keeping its map. The simulator's physics stops the robot at
//! every rigid (NTR) object and lets it push through pliable vegetation, so a planner that
//! refuses to enter grass and one that pushes through it take different routes.

mod config;
mod experiment;
mod report;
pub mod routes;

pub use config::NavConfig;
pub use experiment::{NavSetup, navigate, sample_goals};
pub use report::{Failure, GoalRow, NavReport, NavTotals, Navigation, SourceRun};

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::experiment::{CostSource, run_source, sample_goals};
    use super::report::Belief;
    use super::*;
    use costmap::{CostmapConfig, RigidWorldConfig};
    use forest_sim::{Material, ObjectKind, ObjectShape, SceneObject, Terrain, Traversability};
    use forest_sim::{Scene, SimConfig};
    use nalgebra::{Isometry2, Isometry3, Point2, Point3, Vector3};
    use std::sync::Arc;
    use trav_net::{Ensemble, TravModel, TravNetConfig, default_cpu_device};
    use trav_pipeline::Estimator;
    use voxmap::FeatureSet;
    use voxmap::VoxMapConfig;

    /// A flat 20 × 20 m scene around the origin, the robot at the origin facing +x.
    fn scene(objects: Vec<SceneObject>) -> Arc<Scene> {
        let terrain = Terrain::flat(
            Point2::new(-10.0, -10.0),
            Point2::new(10.0, 10.0),
            0.0,
            0.5,
            30f64.to_radians(),
        )
        .unwrap();
        Arc::new(Scene::from_parts(terrain, objects, Isometry2::identity()).unwrap())
    }

    /// An opaque, rigid axis-aligned box standing on the ground.
    fn wall(min: [f64; 2], max: [f64; 2], height: f64) -> SceneObject {
        SceneObject {
            kind: ObjectKind::Wall,
            shape: ObjectShape::Box {
                pose: Isometry3::translation(
                    0.5 * (min[0] + max[0]),
                    0.5 * (min[1] + max[1]),
                    0.5 * height,
                ),
                half_extents: Vector3::new(
                    0.5 * (max[0] - min[0]),
                    0.5 * (max[1] - min[1]),
                    0.5 * height,
                ),
            },
            material: Material::Concrete,
            label: Traversability::NonTraversable,
            extinction: None,
        }
    }

    fn trunk(x: f64, y: f64, radius: f64) -> SceneObject {
        SceneObject {
            kind: ObjectKind::Trunk,
            shape: ObjectShape::upright_cylinder(Point3::new(x, y, 0.0), radius, 3.0),
            material: Material::Bark,
            label: Traversability::NonTraversable,
            extinction: None,
        }
    }

    fn setup(scene: Arc<Scene>) -> NavSetup {
        NavSetup {
            sim: SimConfig::default(),
            scene,
            map: VoxMapConfig::default(),
            costmap: CostmapConfig::default(),
        }
    }

    /// A cheap config: few lidar columns, short timeouts.
    fn quick() -> NavConfig {
        NavConfig {
            lidar_columns: Some(240),
            goal_timeout_s: 40.0,
            ..NavConfig::default()
        }
    }

    fn straight(a: [f64; 2], b: [f64; 2]) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    /// A grass patch (TR, permeable) as an axis-aligned box on the ground.
    fn grass(min: [f64; 2], max: [f64; 2], height: f64) -> SceneObject {
        SceneObject {
            kind: ObjectKind::Grass,
            material: Material::Grass,
            label: Traversability::Traversable,
            extinction: Some(8.0),
            ..wall(min, max, height)
        }
    }

    fn truth(scene: &Scene) -> routes::TruthGrid {
        routes::TruthGrid::new(
            scene,
            routes::RouteParams {
                resolution: 0.1,
                robot_radius_m: 0.35,
                band_m: [0.15, 1.4],
                detour_ratio: 1.5,
            },
        )
    }

    #[test]
    fn ground_truth_routes_in_the_open_are_octile_distances() {
        let g = truth(&scene(vec![]));
        // Cell centres 10 m apart along x: 100 straight moves.
        let a = g
            .route_m(&Point2::new(-4.95, 0.05), &Point2::new(5.05, 0.05), true)
            .unwrap();
        assert!((a - 10.0).abs() < 1e-9, "{a}");
        // 60 diagonal moves and 40 straight ones: 60·√2·0.1 + 4 (the integer √2 ≈ 1.414).
        let b = g
            .route_m(&Point2::new(-4.95, -2.95), &Point2::new(5.05, 3.05), false)
            .unwrap();
        assert!((b - (6.0 * 1.414 + 4.0)).abs() < 1e-9, "{b}");
        let legs = g.classify(&Point2::new(0.0, 0.0), &Point2::new(6.0, 0.0));
        assert_eq!(legs.kind, routes::GoalKind::Open);
    }

    #[test]
    fn a_wall_of_grass_makes_a_goal_vegetation_blocked() {
        // Grass 0.5 m high across the whole scene between start and goal.
        let s = scene(vec![grass([2.0, -10.0], [3.0, 10.0], 0.5)]);
        let g = truth(&s);
        let legs = g.classify(&Point2::new(0.0, 0.0), &Point2::new(6.0, 0.0));
        assert_eq!(legs.kind, routes::GoalKind::VegetationBlocked, "{legs:?}");
        assert_eq!(legs.rigid_m, None);
        // In the grass: blocked for the rigid-world view only; 0.25 m in front of it (within
        // the 0.35 m robot radius) too, 0.55 m in front free.
        for (x, rigid) in [(2.5, true), (1.75, true), (1.45, false)] {
            assert_eq!(g.is_blocked(&Point2::new(x, 0.0), true), rigid, "x {x}");
            assert!(!g.is_blocked(&Point2::new(x, 0.0), false), "x {x}");
        }
        let t = legs.traversable_m.unwrap();
        assert!((t - 6.0).abs() < 0.11, "{t}");
        // Grass lower than the band is no obstacle to either view.
        let low = truth(&scene(vec![grass([2.0, -10.0], [3.0, 10.0], 0.1)]));
        let legs = low.classify(&Point2::new(0.0, 0.0), &Point2::new(6.0, 0.0));
        assert_eq!(legs.kind, routes::GoalKind::Open, "{legs:?}");
        // A gap at the far end: a route exists, but at more than 1.5 times the length.
        let far_gap = truth(&scene(vec![grass([2.0, -10.0], [3.0, 8.0], 0.5)]));
        let legs = far_gap.classify(&Point2::new(0.0, 0.0), &Point2::new(6.0, 0.0));
        assert_eq!(legs.kind, routes::GoalKind::VegetationBlocked, "{legs:?}");
        assert!(legs.rigid_m.unwrap() > 1.5 * legs.traversable_m.unwrap());
    }

    #[test]
    fn a_trunk_row_with_a_gap_is_open_and_a_ring_is_unreachable() {
        // Trunks every 0.6 m along x = 3 (radius 0.15: 0.3 m between them, narrower than the
        // 0.7 m robot), except a 1.5 m gap around y = 0.
        let row: Vec<SceneObject> = (-16..=16)
            .map(|i| f64::from(i) * 0.6)
            .filter(|y| y.abs() > 0.9)
            .map(|y| trunk(3.0, y, 0.15))
            .collect();
        let g = truth(&scene(row.clone()));
        let legs = g.classify(&Point2::new(0.0, 0.0), &Point2::new(6.0, 0.0));
        assert_eq!(legs.kind, routes::GoalKind::Open, "{legs:?}");
        let (r, t) = (legs.rigid_m.unwrap(), legs.traversable_m.unwrap());
        assert!((r - t).abs() < 1e-9 && (t - 6.0).abs() < 0.11, "{legs:?}");
        // Without the gap: no route in either view; the goal is unreachable.
        let mut closed = row;
        closed.extend([-0.6, 0.0, 0.6].map(|y| trunk(3.0, y, 0.15)));
        let legs = truth(&scene(closed)).classify(&Point2::new(0.0, 0.0), &Point2::new(6.0, 0.0));
        assert_eq!(legs.kind, routes::GoalKind::Unreachable, "{legs:?}");
    }

    #[test]
    fn geometric_source_reaches_a_goal_in_the_open() {
        let s = setup(scene(vec![]));
        let goal = [4.0, 1.5];
        let run = run_source(&s, CostSource::Geometric, &[goal], &quick()).unwrap();
        let row = &run.goals[0];
        assert!(row.success, "{row:?}");
        assert_eq!(row.failure, None);
        assert!(row.final_distance_m <= 0.5 + 1e-9);
        // Nearly straight: at least the straight line less the tolerance, at most 30 % more.
        let d = straight([0.0, 0.0], goal);
        assert!((d - 0.5..=1.3 * d).contains(&row.distance_m), "{row:?}");
        // 0.5 m/s cruise: the drive takes at least distance / speed.
        assert!(row.time_s >= (d - 0.5) / 0.5, "{row:?}");
        assert_eq!(row.collisions, 0);
        assert_eq!(run.totals.reached, 1);
        assert!(run.totals.estimate_s > 0.0);
    }

    #[test]
    fn geometric_source_goes_around_a_wall() {
        // A 4 m wall, 2 m high, across the straight line; the simulator stops the robot at it,
        // so reaching the goal means driving around an end (≥ 2 · hypot(2.2, 2.4) ≈ 6.5 m).
        let s = setup(scene(vec![wall([2.0, -2.0], [2.3, 2.0], 2.0)]));
        let goal = [4.5, 0.0];
        let run = run_source(&s, CostSource::Geometric, &[goal], &quick()).unwrap();
        let row = &run.goals[0];
        assert!(row.success, "{row:?}");
        assert!(row.distance_m > 6.0, "{row:?}");
    }

    /// A dense bush: an NTR permeable medium (it stops the robot; not a rigid object).
    fn bush_wall(min: [f64; 2], max: [f64; 2], height: f64) -> SceneObject {
        SceneObject {
            kind: ObjectKind::Bush,
            material: Material::Foliage,
            label: Traversability::NonTraversable,
            extinction: Some(20.0),
            ..wall(min, max, height)
        }
    }

    #[test]
    fn collisions_are_counted_with_what_stopped_the_robot_and_what_the_grid_held() {
        // A baseline blind below 2.5 m sees a 2 m obstacle as ground and drives into it.
        let blind = NavConfig {
            baseline: RigidWorldConfig {
                step_height_m: 2.5,
                clearance_height_m: 3.0,
                ..RigidWorldConfig::default()
            },
            goal_timeout_s: 12.0,
            ..quick()
        };
        for (obstacle, hit, rigid) in [
            (wall([2.0, -3.0], [2.3, 3.0], 2.0), "wall", true),
            (bush_wall([2.0, -3.0], [2.3, 3.0], 2.0), "bush", false),
        ] {
            let s = setup(scene(vec![obstacle]));
            let run = run_source(&s, CostSource::Geometric, &[[4.5, 0.0]], &blind).unwrap();
            let row = &run.goals[0];
            assert!(row.collisions >= 1, "{hit}: {row:?}");
            assert_eq!(row.collision_events.len(), row.collisions, "{row:?}");
            let first = &row.collision_events[0];
            assert_eq!((first.hit.as_str(), first.rigid), (hit, rigid), "{first:?}");
            // The grid held a finite cost there: the cost source rated it traversable.
            assert_eq!(first.belief, Belief::Traversable, "{first:?}");
            assert!(first.cost.is_some_and(f32::is_finite), "{first:?}");
            // The collision box's centre, 0.25 m ahead of base_link, at the face (x = 2).
            assert!((first.at[0] - 2.0).abs() < 0.25, "{first:?}");
            assert!(first.at[1].abs() < 0.5, "{first:?}");
            assert!(first.time_s > 0.0 && first.time_s <= row.time_s);
            let expected_rigid = if rigid { row.collisions } else { 0 };
            assert_eq!(row.rigid_collisions, expected_rigid, "{row:?}");
            // Each collision refuses the motion for at least one step (0.1 s).
            assert!(
                row.blocked_s >= 0.1 * row.collisions as f64 - 1e-9,
                "{row:?}"
            );
            assert_eq!(run.totals.collisions, row.collisions);
            assert_eq!(run.totals.rigid_collisions, row.rigid_collisions);
            // Later collisions near the first are inside its bump circle or elsewhere.
            for e in &row.collision_events[1..] {
                assert_eq!(e.hit, hit);
            }
        }
    }

    #[test]
    fn an_enclosed_goal_fails_with_a_reason() {
        // The goal sits inside a closed 2 m high box: unreachable by any route.
        let box_walls = vec![
            wall([3.0, -1.2], [5.0, -1.0], 2.0),
            wall([3.0, 1.0], [5.0, 1.2], 2.0),
            wall([3.0, -1.2], [3.2, 1.2], 2.0),
            wall([4.8, -1.2], [5.0, 1.2], 2.0),
        ];
        let s = setup(scene(box_walls));
        let config = NavConfig {
            goal_timeout_s: 30.0,
            ..quick()
        };
        let run = run_source(&s, CostSource::Geometric, &[[4.0, 0.0]], &config).unwrap();
        let row = &run.goals[0];
        assert!(!row.success, "{row:?}");
        assert!(row.failure.is_some(), "{row:?}");
        assert!(row.time_s <= 30.0 + 0.2, "{row:?}");
        assert!(row.final_distance_m > 0.9, "{row:?}");
        assert_eq!(run.totals.reached, 0);
    }

    #[test]
    fn goal_sampling_is_deterministic_and_keeps_clear_of_objects() {
        let mut objects = Vec::new();
        for i in -4..=4 {
            for j in -4..=4 {
                if (i, j) != (0, 0) {
                    objects.push(trunk(
                        2.0 * f64::from(i) + 0.3,
                        2.0 * f64::from(j) - 0.4,
                        0.2,
                    ));
                }
            }
        }
        let trunks: Vec<(f64, f64, f64)> = (-4..=4)
            .flat_map(|i| (-4..=4).map(move |j| (i, j)))
            .filter(|&ij| ij != (0, 0))
            .map(|(i, j)| (2.0 * f64::from(i) + 0.3, 2.0 * f64::from(j) - 0.4, 0.2))
            .collect();
        let sc = scene(objects);
        let config = NavConfig {
            goals: 5,
            goal_distance_m: [3.0, 6.0],
            goal_clearance_m: 0.5,
            goal_edge_margin_m: 1.0,
            ..NavConfig::default()
        };
        let a = sample_goals(&sc, &config, 1.3, 11).unwrap();
        assert_eq!(a, sample_goals(&sc, &config, 1.3, 11).unwrap());
        assert_ne!(a, sample_goals(&sc, &config, 1.3, 12).unwrap());
        assert_eq!(a.len(), 5);
        assert_eq!(a[4], [0.0, 0.0]);
        let mut prev = [0.0, 0.0];
        for g in &a[..4] {
            let d = straight(prev, *g);
            assert!((3.0 - 1e-9..=6.0 + 1e-9).contains(&d), "{d}");
            assert!(g.iter().all(|v| v.abs() <= 9.0 + 1e-9), "{g:?}");
            // The clearance square contains the disc of its half side: no trunk surface in it.
            for &(x, y, r) in &trunks {
                assert!(
                    (g[0] - x).hypot(g[1] - y) - r >= 0.5 - 1e-6,
                    "{g:?} near ({x}, {y})"
                );
            }
            prev = *g;
        }
        // Without the return to start every goal is sampled.
        let open = NavConfig {
            return_to_start: false,
            ..config.clone()
        };
        assert!(sample_goals(&sc, &open, 1.3, 11).unwrap()[4] != [0.0, 0.0]);
        // An impossible request fails with a message.
        let far = NavConfig {
            goal_distance_m: [40.0, 50.0],
            ..config
        };
        let e = sample_goals(&sc, &far, 1.3, 11).unwrap_err().to_string();
        assert!(e.contains("no free goal 0"), "{e}");
    }

    #[test]
    fn bad_configs_are_refused_with_the_field_name() {
        NavConfig::default().validate().unwrap();
        let cases: Vec<(NavConfig, &str)> = vec![
            (
                NavConfig {
                    goal_distance_m: [5.0, 2.0],
                    ..NavConfig::default()
                },
                "nav.goal_distance_m",
            ),
            (
                NavConfig {
                    replan_period_s: 0.0,
                    ..NavConfig::default()
                },
                "nav.replan_period_s",
            ),
            (
                NavConfig {
                    goal_tolerance_m: f64::NAN,
                    ..NavConfig::default()
                },
                "nav.goal_tolerance_m",
            ),
            (
                NavConfig {
                    unknown_cost: -1.0,
                    ..NavConfig::default()
                },
                "nav.unknown_cost",
            ),
            (
                NavConfig {
                    baseline: RigidWorldConfig {
                        clearance_height_m: 0.1,
                        ..RigidWorldConfig::default()
                    },
                    ..NavConfig::default()
                },
                "nav.baseline.clearance_height_m",
            ),
            (
                NavConfig {
                    no_path_limit: 0,
                    ..NavConfig::default()
                },
                "nav.no_path_limit",
            ),
        ];
        for (c, field) in cases {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.starts_with(field), "{e}");
        }
        assert!(toml::from_str::<NavConfig>("goals = 2\nbogus = 1\n").is_err());
        let c: NavConfig = toml::from_str("goals = 0\n[baseline]\nstep_height_m = 0.3\n").unwrap();
        assert_eq!(c.goals, 0);
        assert_eq!(c.baseline.step_height_m, 0.3);
        assert_eq!(c.replan_period_s, NavConfig::default().replan_period_s);
        let closed: NavConfig = toml::from_str("unknown_cost = inf\n").unwrap();
        assert!(closed.unknown_cost.is_infinite());
        closed.validate().unwrap();
    }

    #[test]
    fn html_table_has_a_row_per_goal_and_escapes_the_reason() {
        let row = |goal, success| GoalRow {
            goal,
            target: [1.0, 2.0],
            straight_m: 3.0,
            kind: Some(routes::GoalKind::Open),
            success,
            time_s: 4.0,
            distance_m: 5.0,
            final_distance_m: 0.1,
            collisions: 1,
            rigid_collisions: 1,
            collision_steps: 2,
            blocked_s: 0.2,
            replans: 3,
            recoveries: 0,
            failure: (!success).then_some(Failure::NoProgress),
            wall_s: 0.5,
            collision_events: vec![],
        };
        let nav = Navigation::Done(Box::new(NavReport {
            start: [0.0, 0.0],
            goals: vec![[1.0, 2.0], [0.0, 0.0]],
            legs: vec![],
            sources: vec![SourceRun {
                source: "geometric".into(),
                goals: vec![row(0, true), row(1, false)],
                totals: NavTotals::default(),
            }],
            config: NavConfig::default(),
        }));
        let h = nav.html();
        assert_eq!(h.matches("<tr><td>geometric</td>").count(), 2);
        assert!(h.contains("no_progress"));
        let v = serde_json::to_value(&nav).unwrap();
        assert_eq!(v["sources"][0]["goals"][1]["failure"], "no_progress");
        assert_eq!(v["goals"].as_array().unwrap().len(), 2);
        let skipped = Navigation::Skipped {
            skipped: "a <recording>".into(),
        };
        assert!(skipped.html().contains("a &lt;recording&gt;"));
        assert_eq!(
            serde_json::to_value(&skipped).unwrap()["skipped"],
            "a <recording>"
        );
    }

    #[test]
    fn learned_source_runs_the_same_loop() {
        let set = FeatureSet::ohm();
        let net = TravNetConfig::new()
            .with_in_features(set.len())
            .with_base_width(4)
            .with_levels(2);
        let model = Ensemble {
            members: vec![
                TravModel::untrained(
                    net,
                    trav_pipeline::data::feature_names(&set),
                    &default_cpu_device(),
                )
                .unwrap(),
            ],
        };
        let estimator = Estimator::new(std::sync::Arc::new(model), set).unwrap();
        let s = setup(scene(vec![]));
        let config = NavConfig {
            goal_timeout_s: 6.0,
            ..quick()
        };
        let run = run_source(&s, CostSource::Learned(&estimator), &[[2.0, 0.0]], &config).unwrap();
        assert_eq!(run.source, "learned");
        let row = &run.goals[0];
        assert!(row.replans >= 1, "{row:?}");
        assert!(row.time_s <= 6.0 + 0.2, "{row:?}");
        assert_eq!(row.success, row.failure.is_none());
        assert!(run.totals.estimate_s > 0.0);
    }
}

/// Measurement on the default run's scene (dense seed 0, 30 × 30 m) with a saved model, not a
/// unit test: `NAV_MODEL=out/model cargo test --release -p trav-pipeline --bin trav-pipeline
/// dense_scene -- --ignored --nocapture` (optional: `NAV_SEED` = the goals' seed, default 7 as
/// in the default run; `NAV_CONFIG` = a TOML file of [`NavConfig`] fields; `NAV_RUN_CONFIG` = a
/// `run --config` file, whose `[nav]` and `[costmap]` apply; without `NAV_MODEL` only the
/// geometric baseline runs).
#[cfg(test)]
mod measure {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::config::{RunConfig, SceneArg};
    use forest_sim::Scene;
    use std::sync::Arc;
    use std::time::Instant;
    use trav_net::Ensemble;
    use trav_pipeline::Estimator;
    use voxmap::FeatureSet;

    #[test]
    #[ignore = "a measurement on the default scene, minutes of wall time"]
    fn dense_scene() {
        let run = match std::env::var("NAV_RUN_CONFIG") {
            Ok(path) => RunConfig::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap(),
            Err(_) => RunConfig::default(),
        };
        let sim = run.training_sim(SceneArg::Dense, 0, 8.0);
        let scene = Arc::new(Scene::generate(&sim.scene).unwrap());
        let setup = NavSetup {
            sim,
            scene,
            map: run.map.clone(),
            costmap: run.costmap.clone(),
        };
        let config: NavConfig = match std::env::var("NAV_CONFIG") {
            Ok(path) => toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap(),
            Err(_) => run.nav.clone(),
        };
        let seed = std::env::var("NAV_SEED").map_or(config.seed, |v| v.parse().unwrap());
        let set = FeatureSet::parse(&run.features).unwrap();
        let estimator = std::env::var("NAV_MODEL").ok().map(|dir| {
            let m = trav_net::TravModel::load(&dir, &trav_net::default_cpu_device()).unwrap();
            Estimator::new(Arc::new(Ensemble { members: vec![m] }), set.clone()).unwrap()
        });
        let t = Instant::now();
        let report = navigate(&setup, estimator.as_ref(), &config, seed, &|m| {
            eprintln!("{m}")
        })
        .unwrap();
        for s in &report.sources {
            for g in &s.goals {
                eprintln!(
                    "{} goal {} {:?}: success {} {:.1} s {:.1} m (straight {:.1}) collisions {} replans {} {:?}",
                    s.source,
                    g.goal,
                    g.target,
                    g.success,
                    g.time_s,
                    g.distance_m,
                    g.straight_m,
                    g.collisions,
                    g.replans,
                    g.failure
                );
            }
            eprintln!("{} {:?}", s.source, s.totals);
        }
        eprintln!(
            "goals {:?}, wall {:.1} s",
            report.goals,
            t.elapsed().as_secs_f64()
        );
    }
}
