//! `OnlineSession` driven from the simulator's streaming API, as a robot stack would drive it:
//! its own conversion of sweeps and poses, flags as separate messages, callbacks out of order.
#![allow(clippy::unwrap_used)]

use forest_sim::{CollisionState, ScenePreset, SimConfig, Simulator};
use trav_pipeline::{LidarReturn, LidarSweep, OnlineSession, SessionConfig};
use voxmap::na::Point3;

/// A small scene, a sparse lidar, 10 s graph cycles, 16-voxel cubes, a 4 s training budget and
/// a 2-level UNet of width 4 (as the CLI tests' tiny config).
fn tiny_sim(seed: u64, minutes: f64) -> SimConfig {
    let mut c = SimConfig::new(ScenePreset::Dense, seed, minutes);
    c.scene.size = nalgebra::Vector2::new(12.0, 12.0);
    c.lidar.columns = 240;
    c
}

fn tiny_session(sim: &SimConfig) -> SessionConfig {
    let mut c = SessionConfig::default();
    let boxes = trav_pipeline::recording::RobotBoxes::of_simulation(&sim.robot);
    c.colmap.robot_box = boxes.robot_box;
    c.colmap.collision_box = boxes.collision_box;
    c.graph.cycle_period_s = 10.0;
    c.graph.cube_voxels = 16;
    c.graph.min_cube_voxels = 20;
    c.graph.min_cubes_per_cycle = 2;
    c.online.cycle_period_s = 4.0;
    c.online.min_samples = 2;
    c.online.net = c
        .online
        .net
        .clone()
        .with_base_width(4)
        .with_levels(2)
        .with_convs_per_level(1);
    c
}

/// One driver message.
enum Msg {
    Sweep(LidarSweep),
    Pose(f64, voxmap::na::Isometry3<f64>),
    Flag(f64, bool),
}

/// The simulator's stream as driver messages, handed to `emit` as they happen: per step the
/// sweep, then the flag whenever it changes (and once at the start), then the pose at the
/// step's end.
fn for_each_message(config: SimConfig, mut emit: impl FnMut(Msg)) {
    let steps = (config.duration_s / config.lidar.sweep_period()).round() as usize;
    let mut sim = Simulator::new(config).unwrap();
    let first = sim.pose().clone();
    emit(Msg::Pose(first.time, first.estimated));
    emit(Msg::Flag(first.time, false));
    let mut flag = false;
    for _ in 0..steps {
        let step = sim.step();
        let points = step
            .sweep
            .points
            .iter()
            .map(|p| LidarReturn {
                time: p.time,
                origin: p.origin,
                position: p.position,
                intensity: p.intensity,
                return_number: p.return_number,
            })
            .collect();
        emit(Msg::Sweep(LidarSweep { points }));
        let collided = step.pose.collision == CollisionState::Collision;
        if collided != flag {
            flag = collided;
            emit(Msg::Flag(step.pose.time, flag));
        }
        emit(Msg::Pose(step.pose.time, step.pose.estimated));
    }
}

/// The whole stream as a list.
fn messages(config: SimConfig) -> Vec<Msg> {
    let mut out = Vec::new();
    for_each_message(config, |m| out.push(m));
    out
}

fn push(session: &mut OnlineSession, m: &Msg) {
    match m {
        Msg::Sweep(s) => session.push_sweep(s).unwrap(),
        Msg::Pose(t, p) => session.push_pose(*t, *p).unwrap(),
        Msg::Flag(t, f) => session.push_collision(*t, *f).unwrap(),
    }
}

#[test]
fn a_session_driven_out_of_order_builds_the_same_graph_learns_and_answers_queries() {
    let sim = tiny_sim(3, 0.4);
    let msgs = messages(sim.clone());

    // In time order, no reorder window: the reference front end.
    let mut reference_config = tiny_session(&sim);
    reference_config.reorder_window_s = 0.0;
    reference_config.online.min_samples = usize::MAX; // mapping only
    let mut reference = OnlineSession::new(reference_config, None).unwrap();
    for m in &msgs {
        push(&mut reference, m);
    }
    reference.finish().unwrap();

    // As a driver's callbacks deliver them: each pose and flag before the sweep that precedes
    // it, in a 0.25 s reorder window.
    let dir = tempfile::tempdir().unwrap();
    let mut config = tiny_session(&sim);
    config.checkpoint_dir = Some(dir.path().to_path_buf());
    let mut session = OnlineSession::new(config.clone(), None).unwrap();
    let events = session.subscribe();
    let mut i = 0;
    while i < msgs.len() {
        if matches!(msgs[i], Msg::Sweep(_)) && i + 1 < msgs.len() {
            let mut j = i + 1;
            while j < msgs.len() && !matches!(msgs[j], Msg::Sweep(_)) {
                push(&mut session, &msgs[j]);
                j += 1;
            }
            push(&mut session, &msgs[i]);
            i = j;
        } else {
            push(&mut session, &msgs[i]);
            i += 1;
        }
    }
    // A message older than the window is dropped and counted, never integrated.
    session.push_collision(0.0, true).unwrap();
    assert_eq!(session.stats().late, 1);
    session.finish().unwrap();
    assert!(session.push_pose(1e9, Default::default()).is_err());

    // The same graph as the in-order stream: the reorder window only delays.
    let (a, b) = (reference.graph(), session.graph());
    assert_eq!(a.nodes().len(), b.nodes().len());
    assert!(!a.nodes().is_empty());
    assert_eq!(a.voxels().unwrap().len(), b.voxels().unwrap().len());
    assert_eq!(reference.graph_cycles().len(), session.graph_cycles().len());
    assert_eq!(
        session.graph_cycles().len(),
        3,
        "24 s of data in 10 s cycles"
    );

    // It learned: cycles ran and published, subscribers got each one with its model.
    let cycles = session.training_cycles().to_vec();
    assert!(!cycles.is_empty());
    assert!(cycles.iter().any(|c| c.published));
    let received: Vec<_> = events.try_iter().collect();
    assert_eq!(received.len(), cycles.len());
    assert!(
        received
            .iter()
            .all(|e| e.model.is_some() == e.cycle.published)
    );
    assert_eq!(session.pending_submissions(), 0);

    // Queries around the final pose.
    let pose = session.pose().unwrap();
    let robot = Point3::from(pose.translation.vector);
    let te = session.traversability_around(&robot, 3.0).unwrap().unwrap();
    assert!(!te.is_empty());
    assert!(te.iter().all(|v| (0.0..=1.0).contains(&v.prob)));
    let h = 3.0 + 0.1;
    assert!(te.iter().all(|v| {
        let c = v.key.center(0.1);
        (c - robot).abs().max() <= h
    }));
    let costmap = session.costmap_around(&robot).unwrap().unwrap();
    assert!(costmap.cols() > 0 && costmap.rows() > 0);

    // The checkpoint: the graph of the last cycle and the newest model, and a resumed session
    // continues that graph and skips what it holds.
    let nodes = session.graph().nodes().len();
    let summary = session.shutdown().unwrap();
    assert_eq!(summary.graph.nodes().len(), nodes);
    assert!(dir.path().join("graph.og").exists());
    assert!(dir.path().join("model").is_dir());
    let mut resumed = OnlineSession::resume(config, dir.path()).unwrap();
    assert_eq!(resumed.graph().nodes().len(), nodes);
    for m in &msgs {
        push(&mut resumed, m);
    }
    resumed.finish().unwrap();
    let stats = resumed.stats();
    assert!(stats.skipped > 0);
    assert_eq!(
        resumed.graph().nodes().len(),
        nodes,
        "nothing new after the graph's end"
    );
    resumed.shutdown().unwrap();
}

#[test]
fn bad_inputs_are_errors_that_name_the_problem() {
    let sim = tiny_sim(0, 0.1);
    let mut session = OnlineSession::new(tiny_session(&sim), None).unwrap();
    let e = session.push_pose(f64::NAN, Default::default()).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
    let mut pose = voxmap::na::Isometry3::identity();
    pose.translation.x = f64::INFINITY;
    let e = session.push_pose(0.0, pose).unwrap_err();
    assert!(e.to_string().contains("non-finite"), "{e}");
    let bad = LidarSweep {
        points: vec![LidarReturn::new(
            0.1,
            Point3::origin(),
            Point3::new(f64::NAN, 0.0, 0.0),
            1.0,
        )],
    };
    let e = session.push_sweep(&bad).unwrap_err();
    assert!(e.to_string().contains("sweep point 0"), "{e}");
    // Nothing was stored by the refused inputs.
    assert_eq!(session.stats().events, 0);
    let mut config = tiny_session(&sim);
    config.reorder_window_s = -1.0;
    let e = OnlineSession::new(config, None).err().unwrap();
    assert!(e.to_string().contains("reorder_window_s"), "{e}");
    let mut config = tiny_session(&sim);
    config.online.strategy = trav_net::Strategy::default();
    let e = OnlineSession::new(config, None).err().unwrap();
    assert!(e.to_string().contains("base model"), "{e}");
    // The map owns the voxel size: a consumer on another grid is refused, naming it.
    for field in [
        "colmap.resolution",
        "graph.resolution",
        "costmap.resolution",
    ] {
        let mut config = tiny_session(&sim);
        match field {
            "colmap.resolution" => config.colmap.resolution = 0.2,
            "graph.resolution" => config.graph.resolution = 0.2,
            _ => config.costmap.resolution = 0.2,
        }
        let e = format!("{:#}", OnlineSession::new(config, None).err().unwrap());
        assert!(
            e.contains(field) && e.contains("map.resolution"),
            "{field}: {e}"
        );
    }
}

/// Streams the simulator's run `config` into `session` as a driver would, step by step (the
/// whole run is never held in memory).
fn stream(session: &mut OnlineSession, config: SimConfig) {
    for_each_message(config, |m| push(session, &m));
}

/// The default session on the default run's data (8 minutes of the dense forest, seed 0)
/// reaches the held-out MCC of `trav-pipeline run` within the run-to-run spread (training is
/// wall-clock budgeted: ±0.05 per run), scored on the same held-out scene (dense seed 1000,
/// 20 × 20 m, 1 minute, no drift), which another session maps. Only the library's public API
/// and the simulator's streaming API: no pipeline internals.
#[test]
#[ignore = "two 8-minute online runs: about 10 minutes of wall time"]
fn the_default_session_learns_as_well_as_run() {
    // The held-out set: a mapping-only session over the test scene, its graph's voxels with
    // returns, scored where the ground truth labels them.
    let mut test_sim = SimConfig::new(ScenePreset::Dense, 1000, 1.0);
    test_sim.scene.size = nalgebra::Vector2::new(20.0, 20.0);
    test_sim.drift = forest_sim::DriftConfig::none();
    let truth = Simulator::new(test_sim.clone())
        .unwrap()
        .scene()
        .ground_truth(0.1)
        .unwrap();
    let boxes = trav_pipeline::recording::RobotBoxes::of_simulation(&test_sim.robot);
    let mut mapping = SessionConfig::default();
    mapping.colmap.robot_box = boxes.robot_box;
    mapping.colmap.collision_box = boxes.collision_box;
    mapping.online.min_samples = usize::MAX;
    let features = mapping.features.clone();
    let mut held_out = OnlineSession::new(mapping, None).unwrap();
    stream(&mut held_out, test_sim);
    held_out.finish().unwrap();
    let voxels: Vec<trav_pipeline::data::LabelledVoxel> = held_out
        .graph()
        .voxels()
        .unwrap()
        .into_iter()
        .filter(|(_, g)| ograph::VoxelFilter::WithReturns.keeps(&g.voxel))
        .map(|(k, g)| (k, g.voxel, truth.get(&k).map(|l| l.label())))
        .collect();
    // Scored as `run` scores its held-out scene: tiles with the network's context.
    let net = SessionConfig::default().online.net;
    let samples: Vec<trav_net::Sample> = trav_pipeline::data::tile_with_context(
        &voxels,
        &features,
        trav_pipeline::data::PREDICT_TILE_VOXELS,
        net.receptive_radius(),
        net.coarsest_stride(),
        true,
    )
    .into_iter()
    .map(|t| t.sample)
    .collect();

    // The default session on the default run's data.
    let train_sim = SimConfig::new(ScenePreset::Dense, 0, 8.0);
    let boxes = trav_pipeline::recording::RobotBoxes::of_simulation(&train_sim.robot);
    let mut config = SessionConfig::default();
    config.colmap.robot_box = boxes.robot_box;
    config.colmap.collision_box = boxes.collision_box;
    let mut session = OnlineSession::new(config, None).unwrap();
    stream(&mut session, train_sim);
    session.finish().unwrap();
    let model = session.latest_model().expect("a trained model");
    let ours = trav_pipeline::data::score(&model, &samples, 0.5).unwrap();
    session.shutdown().unwrap();

    // `trav-pipeline run` with its defaults, after ours (one at a time: both train against
    // the clock).
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_trav-pipeline"))
        .args(["run", "--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let theirs = report["final"]["mcc"].as_f64().unwrap();
    let n = report["final"]["n"].as_u64().unwrap();
    eprintln!(
        "session MCC {:.3} on {} voxels, run MCC {theirs:.3} on {n}",
        ours.mcc, ours.n
    );
    // The same held-out voxels, mapped the same way.
    assert_eq!(ours.n, n, "held-out voxels scored");
    assert!(ours.mcc >= 0.6, "session MCC {:.3}", ours.mcc);
    assert!(
        (ours.mcc - theirs).abs() <= 0.1,
        "session {:.3} vs run {theirs:.3}",
        ours.mcc
    );
}

/// The local map's voxels in a box that holds the whole tiny scene, sorted by key.
fn local_voxels(session: &OnlineSession) -> Vec<(voxmap::VoxelKey, voxmap::Voxel)> {
    let mut v = session.local_map().voxels_in_aabb(
        &Point3::new(-20.0, -20.0, -5.0),
        &Point3::new(20.0, 20.0, 10.0),
    );
    v.sort_by_key(|(k, _)| *k);
    v
}

/// Copies the files of `from` into `to`.
fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.path().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

#[test]
fn a_session_resumed_at_a_graph_cycle_continues_the_collision_log_and_the_local_map() {
    let sim = tiny_sim(5, 0.6);
    let msgs = messages(sim.clone());
    let mut config = tiny_session(&sim);
    config.online.min_samples = usize::MAX; // mapping only: the front end is under test
    let dir = tempfile::tempdir().unwrap();
    config.checkpoint_dir = Some(dir.path().to_path_buf());

    // Uninterrupted. Right after graph cycle 1 is saved, the checkpoint directory is copied
    // aside: what a process killed at that moment leaves.
    let mut whole = OnlineSession::new(config.clone(), None).unwrap();
    let killed = tempfile::tempdir().unwrap();
    let graph_only = tempfile::tempdir().unwrap();
    let mut copied_at = None;
    for (i, m) in msgs.iter().enumerate() {
        push(&mut whole, m);
        if copied_at.is_none() && whole.graph_cycles().len() == 2 {
            copy_dir(dir.path(), killed.path());
            copy_dir(dir.path(), graph_only.path());
            copied_at = Some(i);
        }
    }
    whole.finish().unwrap();
    assert!(
        copied_at.is_some_and(|i| i + 50 < msgs.len()),
        "the copy is mid-stream"
    );
    let states = trav_pipeline::resume::state_files(killed.path());
    assert_eq!(
        states.len(),
        1,
        "one resume state beside the graph: {states:?}"
    );
    let saved = trav_pipeline::resume::ResumeState::load(&states[0].1).unwrap();
    assert_eq!(saved.graph_cycle, 2);
    assert!(
        saved.front.log.len() > 10,
        "the log holds the states of two cycles"
    );

    // Resumed from the copy, fed the whole stream again (what it handled is skipped).
    let mut resumed_config = config.clone();
    resumed_config.checkpoint_dir = Some(killed.path().to_path_buf());
    let mut resumed = OnlineSession::resume(resumed_config.clone(), killed.path()).unwrap();
    let restored = voxmap::VoxelMap::from_bytes(&saved.front.local_map, &states[0].1).unwrap();
    let restored = restored
        .voxels_in_aabb(
            &Point3::new(-20.0, -20.0, -5.0),
            &Point3::new(20.0, 20.0, 10.0),
        )
        .len();
    assert!(restored > 0);
    assert_eq!(local_voxels(&resumed).len(), restored);
    for m in &msgs {
        push(&mut resumed, m);
    }
    resumed.finish().unwrap();
    assert!(resumed.stats().skipped > 0);

    // Against the uninterrupted run: the same collision-map states, the same local map, the
    // same graph, byte for byte.
    let end_state = |d: &std::path::Path| {
        let f = trav_pipeline::resume::state_files(d);
        assert_eq!(f.len(), 1);
        trav_pipeline::resume::ResumeState::load(&f[0].1).unwrap()
    };
    let (a, b) = (end_state(dir.path()), end_state(killed.path()));
    assert_eq!(a.graph_cycle, b.graph_cycle);
    assert_eq!(a.front.log.states(), b.front.log.states());
    assert!(a.front.log.len() > saved.front.log.len());
    let (va, vb) = (local_voxels(&whole), local_voxels(&resumed));
    assert!(!va.is_empty());
    assert_eq!(va.len(), vb.len());
    for ((ka, x), (kb, y)) in va.iter().zip(&vb) {
        assert_eq!(ka, kb);
        assert!((x.log_odds - y.log_odds).abs() < 1e-5, "{ka:?}");
        assert_eq!(x.sample_count, y.sample_count, "{ka:?}");
        assert!((x.mean - y.mean).norm() < 1e-9, "{ka:?}");
    }
    assert_eq!(
        whole.graph().to_bytes().unwrap(),
        resumed.graph().to_bytes().unwrap()
    );
    assert_eq!(whole.graph_cycles().len(), 4, "36 s of data in 10 s cycles");
    assert_eq!(
        resumed.graph_cycles().len(),
        2,
        "the cycles after the resume"
    );

    // Without the resume state (a checkpoint of an older version) the log starts empty: the
    // resumed log then lacks the states of the first two cycles.
    let copied = trav_pipeline::resume::state_files(graph_only.path());
    assert_eq!(copied.len(), 1);
    std::fs::remove_file(&copied[0].1).unwrap();
    let mut partial_config = config;
    partial_config.checkpoint_dir = Some(graph_only.path().to_path_buf());
    let mut partial = OnlineSession::resume(partial_config, graph_only.path()).unwrap();
    assert!(local_voxels(&partial).is_empty());
    for m in &msgs {
        push(&mut partial, m);
    }
    partial.finish().unwrap();
    let c = end_state(graph_only.path());
    assert!(c.front.log.len() < a.front.log.len());
    whole.shutdown().unwrap();
    resumed.shutdown().unwrap();
    partial.shutdown().unwrap();
}
