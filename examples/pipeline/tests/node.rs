//! The live node over DDS on this host (feature `ros2-node`): a publisher participant
//! replays a simulated bag's messages (`/points` in the lidar frame with per-point time,
//! `/tf` odom → base_link, `/tf_static` base_link → lidar, `/collision`), the node consumes
//! them, and subscriber participants check what it publishes.
//!
//! Each test runs in its own DDS domain derived from the process id, so parallel test
//! processes do not hear each other. Discovery works without loopback multicast: rustdds
//! also announces participants by unicast to 127.0.0.1 (docs/reference/node.md).
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use forest_sim::{ScenePreset, SimConfig};
use nalgebra::Point3;
use trav_net::{Strategy, TravModel, default_cpu_device};
use trav_pipeline::data::feature_names;
use trav_pipeline::recording::RobotBoxes;
use trav_pipeline::ros::dds::{self, Node, Reader, Writer};
use trav_pipeline::ros::msgs::{
    definitions, read_occupancy_grid, read_string, read_tf_message, write_occupancy_grid,
};
use trav_pipeline::ros::node::{Durability, QosConfig, Reliability};
use trav_pipeline::ros::results::occupancy_grid;
use trav_pipeline::ros::{Bag, BagConfig, NodeConfig, write_simulation_bag};
use trav_pipeline::{OnlineSession, SessionConfig};

/// A DDS domain for this process and `test` (0, 1, …), away from 0 (ROS' default).
fn domain(test: u16) -> u16 {
    10 + ((std::process::id() % 100) as u16) * 2 + test
}

/// 6 s of the industrial scene on 12 × 12 m with a sparse lidar.
fn sim() -> SimConfig {
    let mut c = SimConfig::new(ScenePreset::Indust, 3, 0.1);
    c.scene.size = nalgebra::Vector2::new(12.0, 12.0);
    c.lidar.columns = 90;
    c
}

fn reliable(durability: Durability, depth: u32) -> QosConfig {
    QosConfig {
        reliability: Reliability::Reliable,
        durability,
        depth,
    }
}

/// Waits until `ready` or `limit` passes.
fn wait_for(limit: Duration, mut ready: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if ready() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    ready()
}

/// The test's publishers of the node's four inputs.
struct Player {
    _participant: rustdds::DomainParticipant,
    points: Writer,
    tf: Writer,
    tf_static: Writer,
    collision: Writer,
}

use trav_pipeline::ros::dds::rustdds;

impl Player {
    fn new(domain_id: u16) -> Self {
        let p = dds::participant(domain_id).unwrap();
        let c = NodeConfig::default();
        let (cloud, _) = definitions::point_cloud2();
        let (tf, _) = definitions::tf_message();
        let (flag, _) = definitions::bool();
        Self {
            points: dds::writer(
                &p,
                "rt/points",
                cloud,
                &reliable(Durability::Volatile, 1000),
            )
            .unwrap(),
            tf: dds::writer(&p, "rt/tf", tf, &c.qos.tf).unwrap(),
            tf_static: dds::writer(&p, "rt/tf_static", tf, &c.qos.tf_static).unwrap(),
            collision: dds::writer(&p, "rt/collision", flag, &c.qos.collision).unwrap(),
            _participant: p,
        }
    }

    /// Waits until the node's readers match every writer (DDS discovery).
    fn wait_for_node(&self) {
        use rustdds::{DataWriterStatus, StatusEvented};
        let writers = [&self.points, &self.tf, &self.tf_static, &self.collision];
        let mut current = [0; 4];
        let matched = || {
            for (w, c) in writers.iter().zip(current.iter_mut()) {
                while let Some(status) = w.try_recv_status() {
                    if let DataWriterStatus::PublicationMatched { current: n, .. } = status {
                        *c = n.count();
                    }
                }
            }
            current.iter().all(|&c| c > 0)
        };
        assert!(
            wait_for(Duration::from_secs(20), matched),
            "the node's readers were not discovered within 20 s"
        );
    }

    /// Publishes every message of `bag` in log-time order, paced at `speed` × data time;
    /// returns the last base_link position of `/tf` and the wall times clouds went out.
    fn play(&self, bag: &Path, speed: f64) -> (Point3<f64>, Vec<Instant>) {
        let bag = Bag::open(bag, &BagConfig::default()).unwrap();
        let start = Instant::now();
        let mut t0 = None;
        let mut last = Point3::origin();
        let mut clouds = Vec::new();
        for m in bag.messages() {
            let m = m.unwrap();
            let t = m.log_time as f64 * 1e-9;
            let t0 = *t0.get_or_insert(t);
            let due = Duration::from_secs_f64(((t - t0) / speed).max(0.0));
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
            let w = match m.topic.as_str() {
                "/points" => {
                    clouds.push(Instant::now());
                    &self.points
                }
                "/tf" => {
                    let tf = read_tf_message(&m.data).unwrap();
                    last = Point3::from(tf[0].transform.translation.vector);
                    &self.tf
                }
                "/tf_static" => &self.tf_static,
                "/collision" => &self.collision,
                other => panic!("unexpected topic {other}"),
            };
            dds::publish(w, m.data).unwrap();
        }
        (last, clouds)
    }
}

/// Takes every sample that arrived on `reader`.
fn take_all(reader: &mut Reader) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    while let Ok(Some(s)) = reader.take_next_sample() {
        out.push(s.into_value().0);
    }
    out
}

/// What the node thread hands back once it has finished.
struct Finished {
    /// The final costmap it published (serialised).
    published: Option<Vec<u8>>,
    /// The costmap the library builds from the session after finishing, serialised the same
    /// way.
    library: Option<Vec<u8>>,
    stats: trav_pipeline::ros::NodeStats,
}

/// The node in a thread on a session started from an untrained base model (so that a
/// costmap exists from the first data on), publisher and subscribers in this thread: the
/// costmap a late subscriber gets (transient local) is the node's last, equals the library's
/// costmap of the same session state, and lies around the robot's path.
#[test]
fn the_node_publishes_the_costmap_of_a_replayed_stream() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("sim.mcap");
    let sim = sim();
    write_simulation_bag(&sim, &bag).unwrap();
    let domain_id = domain(0);

    let mut session_config = SessionConfig::default();
    let boxes = RobotBoxes::of_simulation(&sim.robot);
    session_config.colmap.robot_box = boxes.robot_box;
    session_config.colmap.collision_box = boxes.collision_box;
    let names = feature_names(&session_config.features);
    session_config.online.strategy = Strategy::default();
    let net = session_config
        .online
        .net
        .clone()
        .with_in_features(session_config.features.len());
    let base = TravModel::untrained(net, names, &default_cpu_device()).unwrap();
    // The default points QoS is ROS's sensor-data profile (best effort, the newest 10): a node
    // that falls behind (the test binary's other tests load the machine) drops clouds by design.
    // The test counts every cloud, so its node reads them reliably and keeps them all.
    let node_config = NodeConfig {
        domain_id,
        publish_rate_hz: 5.0,
        qos: trav_pipeline::ros::node::NodeQos {
            points: reliable(Durability::Volatile, 1000),
            ..NodeConfig::default().qos
        },
        ..NodeConfig::default()
    };
    session_config.reorder_window_s = node_config.reorder_window_s;
    session_config.checkpoint_dir = Some(dir.path().join("out"));
    let costmap_config = session_config.costmap.clone();

    let stop = Arc::new(AtomicBool::new(false));
    let release = Arc::new(AtomicBool::new(false));
    let (tx, rx) = mpsc::channel();
    let node_thread = {
        let (stop, release, cfg) = (stop.clone(), release.clone(), node_config.clone());
        std::thread::spawn(move || {
            let mut session = OnlineSession::new(session_config, Some(base)).unwrap();
            let mut node = Node::new(cfg.clone()).unwrap();
            node.run(&mut session, &stop).unwrap();
            let out = node.finish(&mut session).unwrap();
            let robot = Point3::from(session.pose().unwrap().translation.vector);
            let stamp = read_occupancy_grid(out.costmap.as_ref().unwrap())
                .unwrap()
                .header
                .stamp;
            let library = session.costmap_around(&robot).unwrap().map(|c| {
                write_occupancy_grid(&occupancy_grid(&c, &cfg.fixed_frame, stamp)).unwrap()
            });
            tx.send(Finished {
                published: out.costmap,
                library,
                stats: node.core().stats().clone(),
            })
            .unwrap();
            // The node stays up (its costmap writer keeps the last grid for late joiners)
            // until the late subscriber has it.
            while !release.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(10));
            }
            session.shutdown().unwrap();
        })
    };

    // An early subscriber to the costmap and the status, in its own participant.
    let sub = dds::participant(domain_id).unwrap();
    let mut costmaps = dds::reader(
        &sub,
        "rt/trav/costmap",
        definitions::occupancy_grid().0,
        &node_config.qos.costmap,
    )
    .unwrap();
    let mut status = dds::reader(
        &sub,
        "rt/trav/status",
        definitions::string().0,
        &node_config.qos.status,
    )
    .unwrap();

    let player = Player::new(domain_id);
    player.wait_for_node();
    let played = Instant::now();
    let (last_position, cloud_times) = player.play(&bag, 2.0);
    let play_s = played.elapsed().as_secs_f64();
    // Let the node take in the tail (its status says how many clouds it has), then stop it.
    let mut early: Vec<Vec<u8>> = Vec::new();
    let mut statuses: Vec<serde_json::Value> = Vec::new();
    let clouds = cloud_times.len() as u64;
    wait_for(Duration::from_secs(60), || {
        early.extend(take_all(&mut costmaps));
        statuses.extend(
            take_all(&mut status)
                .iter()
                .map(|b| serde_json::from_str(&read_string(b).unwrap()).unwrap()),
        );
        early.len() >= 3
            && statuses
                .last()
                .is_some_and(|j| j["input"]["clouds"].as_u64() >= Some(clouds))
    });
    early.extend(take_all(&mut costmaps));
    stop.store(true, Ordering::SeqCst);
    let finished = rx.recv_timeout(Duration::from_secs(60)).unwrap();

    // A subscriber that joins after the last publication still gets it (transient local).
    let late = dds::participant(domain_id).unwrap();
    let mut late_costmaps = dds::reader(
        &late,
        "rt/trav/costmap",
        definitions::occupancy_grid().0,
        &reliable(Durability::TransientLocal, 1),
    )
    .unwrap();
    let mut got = Vec::new();
    assert!(
        wait_for(Duration::from_secs(20), || {
            got.extend(take_all(&mut late_costmaps));
            !got.is_empty()
        }),
        "a late subscriber got no costmap"
    );
    // Whatever else the writer's history holds arrives right after.
    std::thread::sleep(Duration::from_millis(500));
    got.extend(take_all(&mut late_costmaps));
    release.store(true, Ordering::SeqCst);
    node_thread.join().unwrap();

    // What the node saw.
    let s = &finished.stats;
    assert_eq!(s.malformed, Default::default(), "{:?}", s.last_errors);
    assert_eq!(s.clouds, cloud_times.len(), "every cloud arrived");
    assert!(s.sweeps >= s.clouds * 9 / 10, "{s:?}");
    assert!(s.poses > 50 && s.points > 1000, "{s:?}");
    assert!(
        !early.is_empty(),
        "no costmap while the data streamed ({:?})",
        statuses.last()
    );
    assert!(
        statuses
            .iter()
            .any(|j| j["input"]["clouds"].as_u64() > Some(0))
    );

    // The late subscriber's grid is the node's final one, and the library's.
    let published = finished.published.expect("a final costmap");
    assert!(
        got.last() == Some(&published),
        "the late subscriber's newest of {} costmaps is not the node's final one",
        got.len()
    );
    assert!(
        finished.library.as_ref() == Some(&published),
        "the published costmap differs from the library's of the same session state"
    );
    let grid = read_occupancy_grid(&published).unwrap();
    assert_eq!(grid.header.frame_id, "odom");
    let res = costmap_config.resolution;
    assert!((f64::from(grid.resolution) - res).abs() < 1e-6);
    let span = costmap_config.window_max - costmap_config.window_min;
    let (w, h) = ((span.x / res).round() as u32, (span.y / res).round() as u32);
    assert!(
        grid.width.abs_diff(w) <= 1 && grid.height.abs_diff(h) <= 1,
        "{} × {} cells, window {w} × {h}",
        grid.width,
        grid.height
    );
    assert!(grid.data.iter().all(|&c| c == -1 || (0..=100).contains(&c)));
    let known = grid.data.iter().filter(|&&c| c >= 0).count();
    assert!(known > 20, "{known} known cells");
    // The window is the config's around the last pose.
    let o = grid.origin.translation.vector;
    let expect = last_position + costmap_config.window_min;
    assert!(
        (o.x - expect.x).abs() <= res && (o.y - expect.y).abs() <= res,
        "origin {o:?}, last pose + window_min {expect:?}"
    );
    // The robot's cell is known (it stands on mapped ground).
    let (i, j) = (
        ((last_position.x - o.x) / res).floor() as usize,
        ((last_position.y - o.y) / res).floor() as usize,
    );
    let around = (i.saturating_sub(3)..=i + 3)
        .flat_map(|x| (j.saturating_sub(3)..=j + 3).map(move |y| (x, y)))
        .filter(|&(x, y)| x < grid.width as usize && y < grid.height as usize)
        .filter(|&(x, y)| grid.data[y * grid.width as usize + x] >= 0)
        .count();
    assert!(around > 0, "no known cell within 3 cells of the robot");
    let mut latency: Vec<f64> = statuses
        .iter()
        .filter_map(|j| j["input"]["cloud_to_costmap_s"].as_f64())
        .collect();
    latency.sort_by(f64::total_cmp);
    eprintln!(
        "node: {} clouds ({} points) in {play_s:.1} s ({:.0} clouds/s in), {} costmaps and {} \
         statuses to the early subscriber; newest cloud in → costmap built: median {:?} s, max \
         {:?} s over {} statuses; cloud decode + deskew + push {:.2} ms",
        s.clouds,
        s.points,
        s.clouds as f64 / play_s,
        early.len(),
        statuses.len(),
        latency.get(latency.len() / 2),
        latency.last(),
        latency.len(),
        s.cloud_processing_s * 1e3
    );
}

/// The binary: SIGTERM while data streams → exit 0, the graph and the model saved.
#[test]
fn sigterm_saves_the_graph_and_the_model_and_exits_0() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("sim.mcap");
    write_simulation_bag(&sim(), &bag).unwrap();
    let out = dir.path().join("out");
    let cfg = dir.path().join("node.toml");
    std::fs::write(&cfg, "[node]\npublish_rate_hz = 10.0\n").unwrap();
    let domain_id = domain(1);
    let mut child = crate::common::bin()
        .args(["node", "--quiet", "--domain-id"])
        .arg(domain_id.to_string())
        .arg("--out")
        .arg(&out)
        .arg("--config")
        .arg(&cfg)
        .spawn()
        .unwrap();
    let sub = dds::participant(domain_id).unwrap();
    let mut status = dds::reader(
        &sub,
        "rt/trav/status",
        definitions::string().0,
        &NodeConfig::default().qos.status,
    )
    .unwrap();
    let player = Player::new(domain_id);
    player.wait_for_node();
    player.play(&bag, 4.0);
    let mut last = serde_json::Value::Null;
    let seen = wait_for(Duration::from_secs(10), || {
        for b in take_all(&mut status) {
            last = serde_json::from_str(&read_string(&b).unwrap()).unwrap();
        }
        last["input"]["sweeps"].as_u64() > Some(0)
    });
    assert!(seen, "no status with sweeps: {last}");
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let end = Instant::now() + Duration::from_secs(60);
    let code = loop {
        if let Some(code) = child.try_wait().unwrap() {
            break code;
        }
        if Instant::now() > end {
            let _ = child.kill();
            panic!("the node did not exit within 60 s of SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(code.success(), "exit status {code:?}");
    let graph = ograph::OGraph::load(&out.join("graph.og")).unwrap();
    assert!(!graph.nodes().is_empty(), "the saved graph has no node");
    assert!(out.join("model").is_dir());
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("node_status.json")).unwrap())
            .unwrap();
    assert!(saved["input"]["sweeps"].as_u64() >= last["input"]["sweeps"].as_u64());
    assert!(saved["input"]["poses"].as_u64() > Some(10), "{saved}");
}

/// Bad flags and config values are one line on stderr and exit 2, before joining DDS.
#[test]
fn bad_node_settings_are_one_line_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    crate::common::assert_fails_with(
        &["node", "--domain-id", "300", "--out", out],
        "node.domain_id = 300",
    );
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[node]\npublish_rate_hz = -1.0\n").unwrap();
    let cfg = cfg.to_str().unwrap();
    crate::common::assert_fails_with(
        &["node", "--config", cfg, "--out", out],
        "node.publish_rate_hz",
    );
    let typo = dir.path().join("typo.toml");
    std::fs::write(&typo, "[node.qos.points]\nreliability = \"sometimes\"\n").unwrap();
    crate::common::assert_fails_with(
        &["node", "--config", typo.to_str().unwrap(), "--out", out],
        "reliability",
    );
    crate::common::assert_fails_with(
        &["node", "--base-model", "/nonexistent/model", "--out", out],
        "--base-model",
    );
}
