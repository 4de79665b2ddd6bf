//! `run`: the online-adaptive pipeline end to end (docs/ARCHITECTURE.md).
//!
//! The main thread streams the data (simulator or recording) through the front end (local
//! map, collision-map log, snapshots, graph) and submits the graph's training cubes to the
//! online learner every cycle period δt; it never waits for training. The learner trains in
//! its own thread, time-budgeted, merging submissions that arrive while it is busy, and
//! publishes weights; an evaluator thread scores every published model on the held-out set
//! and saves it as the checkpoint. The graph and the resume state (collision-map log, local map)
//! are saved every cycle, every file atomically, so an interrupted run leaves the last complete
//! graph and checkpoint on disk and `--resume` continues them (docs/reference/outputs.md).

use std::ops::Range;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use costmap::{CellState, CostmapBuilder};
use forest_sim::{VoxelSource, WorldFamily};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Point3;
use ograph::VoxelFilter;
use serde_json::json;
use trav_net::{ConfusionMatrix, Ensemble, Sample, Strategy, TravModel};
use trav_pipeline::data::{
    LabelledVoxel, PREDICT_TILE_VOXELS, networks_context, read_labelled_csv, score,
    tile_with_context,
};
use trav_pipeline::estimator::write_te_cloud;
use trav_pipeline::frontend::{FrontEnd, Truth};
use trav_pipeline::recording::{Recording, read_labels};
use trav_pipeline::source::{ReplaySource, SimSource, Source};
use trav_pipeline::{Estimator, OnlineSession};
use voxmap::{FeatureSet, VoxelKey};

use crate::config::{RunConfig, SceneArg};
use crate::nav::{NavReport, NavSetup, Navigation, navigate};
use crate::report::{
    BaseModelInfo, CycleRow, MemorySummary, Metrics, Report, SceneMetrics, SourceErrors, TestInfo,
    html, top_view_png, write_atomic,
};

/// `run`.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// Training scene preset (simulator).
    #[arg(long, value_enum, default_value_t = SceneArg::Dense)]
    scene: SceneArg,
    /// Seed of the training scene and run.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Simulated minutes of operator-guided collection.
    #[arg(long, default_value_t = 8.0)]
    minutes: f64,
    /// Simulator world family: default, varied or untuned (default: `[sim] world`).
    #[arg(long, value_parser = parse_world)]
    world: Option<WorldFamily>,
    /// Seed of the world's draw (default: `[sim] world_seed`).
    #[arg(long)]
    world_seed: Option<u64>,
    /// Replay this recording (docs/reference/recording.md) instead of running the simulator.
    #[arg(long, conflicts_with = "bag")]
    recording: Option<PathBuf>,
    /// Replay this ROS 2 bag (a `.mcap` file or a rosbag2 directory; topics, frames and
    /// fields from the config's `[bag]`) instead of running the simulator
    /// (docs/reference/bags.md).
    #[arg(long)]
    bag: Option<PathBuf>,
    /// Also write the results as a ROS 2 bag (`.mcap`: a file, else a rosbag2 directory): the
    /// final costmap (nav_msgs/msg/OccupancyGrid), the TE cloud (sensor_msgs/msg/PointCloud2)
    /// and the robot's path (nav_msgs/msg/Path), docs/reference/bags.md.
    #[arg(long)]
    out_bag: Option<PathBuf>,
    /// A pre-trained model to start from (strategies bm1-*; without it they start from the
    /// built-in base model).
    #[arg(long)]
    pub(crate) base_model: Option<PathBuf>,
    /// BM × CA strategy: bm0-ca0, bm0-ca1, bm1-ca0, bm1-ca1 (default bm1-ca1: from
    /// --base-model, else from the built-in base model when it fits the configuration's
    /// features, network and voxel size, else bm0-ca1).
    #[arg(long, value_parser = parse_strategy)]
    pub(crate) strategy: Option<Strategy>,
    /// Held-out synthetic test scene preset (default: the training scene's).
    #[arg(long, value_enum, conflicts_with_all = ["test_recording", "test_csv"])]
    test_scene: Option<SceneArg>,
    /// Seed of the held-out synthetic test scene (default: the training seed + 1000).
    #[arg(long, conflicts_with_all = ["test_recording", "test_csv"])]
    test_seed: Option<u64>,
    /// Held-out synthetic scenes, seeds `test-seed`, `test-seed + 1`, …, scored together
    /// (default: `[test] scenes` of the config, 1).
    #[arg(long, conflicts_with_all = ["test_recording", "test_csv"])]
    test_scenes: Option<usize>,
    /// Score on this recording (it must have labels.csv) instead of a synthetic scene.
    #[arg(long, conflicts_with = "test_csv")]
    test_recording: Option<PathBuf>,
    /// Score on this labelled voxel CSV (docs/reference/voxel-csv.md) instead of a synthetic
    /// scene.
    #[arg(long)]
    test_csv: Option<PathBuf>,
    /// Score on nothing: no held-out set is built and report.json has no scores (for a real
    /// robot's recording without ground truth, where a synthetic scene says nothing).
    #[arg(long, conflicts_with_all = ["test_recording", "test_csv", "test_scene", "test_seed", "test_scenes"])]
    pub(crate) no_test: bool,
    /// Pace the input at sensor time.
    #[arg(long)]
    realtime: bool,
    /// No progress output, no warnings and no summary line (report.json has everything).
    #[arg(long)]
    pub(crate) quiet: bool,
    /// Resume an interrupted run: continue the graph `OUT/graph.og`, the collision-map log and
    /// the local map saved with it (`OUT/resume-CYCLE.state`) and the checkpoint `OUT/model`
    /// (as the base model, default strategy bm1-ca1), skipping the data handled before the
    /// last graph cycle saved.
    #[arg(long)]
    pub(crate) resume: bool,
    /// Parameters (TOML; `trav-pipeline config` prints every key with its default and unit,
    /// docs/reference/config.md); missing keys keep the defaults.
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Where the network trains and predicts: `cpu`, or `wgpu` / `cuda` in a build with that
    /// feature (report.json's `device` says which ran).
    #[arg(long, value_enum, default_value_t = super::DeviceArg::Cpu)]
    device: super::DeviceArg,
    /// Output directory.
    #[arg(long, default_value = "out")]
    pub(crate) out: PathBuf,
}

/// ` (world F seed S)` for a varied or untuned world, empty for today's worlds.
fn world_label(world: WorldFamily, seed: u64) -> String {
    match world {
        WorldFamily::Default => String::new(),
        w => format!(" (world {w} seed {seed})"),
    }
}

/// A world family on the command line.
pub fn parse_world(s: &str) -> std::result::Result<WorldFamily, String> {
    s.parse::<WorldFamily>().map_err(|e| e.to_string())
}

fn parse_strategy(s: &str) -> std::result::Result<Strategy, String> {
    s.parse::<Strategy>().map_err(|e| e.to_string())
}

/// The held-out set, as network samples.
struct TestSet {
    info: TestInfo,
    samples: Vec<Sample>,
    scenes: Vec<TestScene>,
}

impl TestSet {
    /// No held-out set (`--no-test`).
    fn none() -> Self {
        Self {
            info: TestInfo {
                kind: "none".into(),
                name: "none (--no-test)".into(),
                voxels: 0,
                traversable: 0,
                cubes: 0,
                build_s: 0.0,
            },
            samples: Vec::new(),
            scenes: Vec::new(),
        }
    }
}

/// One held-out scene (or recording, or CSV) of the test set.
struct TestScene {
    name: String,
    /// Its cubes in [`TestSet::samples`].
    cubes: Range<usize>,
    /// Simulator scenes: per cube, the source of each voxel in the cube's order (for the
    /// report by source).
    sources: Option<Vec<Vec<Option<&'static str>>>>,
}

/// The test voxels of a front end's graph: every voxel with lidar returns (what the
/// estimator sees in a live map) as network input, with its ground-truth label where it has
/// one (only those are scored).
fn graph_test_voxels(
    front: &FrontEnd,
    label: impl Fn(&VoxelKey) -> Option<u8>,
) -> Result<Vec<LabelledVoxel>> {
    Ok(front
        .graph
        .voxels()
        .context("the test scene's graph")?
        .into_iter()
        .filter(|(_, g)| VoxelFilter::WithReturns.keeps(&g.voxel))
        .map(|(k, g)| (k, g.voxel, label(&k)))
        .collect())
}

/// A spinner for a long stage without a known length (hidden with `--quiet`).
fn spinner(quiet: bool, message: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let p = ProgressBar::new_spinner();
    p.set_style(
        ProgressStyle::with_template("{elapsed_precise} {spinner} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    p.set_message(message.to_string());
    p.enable_steady_tick(Duration::from_millis(200));
    p
}

fn build_test_set(
    a: &RunArgs,
    config: &RunConfig,
    set: &FeatureSet,
    (context, stride): (i32, i32),
    say: &dyn Fn(&str),
) -> Result<TestSet> {
    let t = Instant::now();
    let res = config.map.resolution;
    // (name, voxels, sources) per scene.
    let mut parts = Vec::new();
    let mut kind = "synthetic";
    if let Some(csv) = &a.test_csv {
        say(&format!("reading the test set {}", csv.display()));
        let voxels = read_labelled_csv(csv, set, res)?;
        parts.push((format!("csv {}", csv.display()), voxels, None));
        kind = "csv";
    } else if let Some(dir) = &a.test_recording {
        say(&format!("mapping the test recording {}", dir.display()));
        let rec = Recording::open(dir)?;
        let labels_path = rec.dir.join("labels.csv");
        if !labels_path.exists() {
            bail!(
                "{}: --test-recording needs ground-truth labels",
                labels_path.display()
            );
        }
        let gt = read_labels(&labels_path, res)?;
        let mut src = ReplaySource::new(rec);
        let mut front = FrontEnd::new(config.front_end().with_robot_boxes(src.robot_boxes()))?;
        let bar = spinner(a.quiet, "mapping the held-out set");
        front.run_to_end(&mut src)?;
        bar.finish_and_clear();
        let voxels = graph_test_voxels(&front, |k| gt.get(k).copied())?;
        parts.push((format!("recording {}", dir.display()), voxels, None));
        kind = "recording";
    } else {
        let scene = a.test_scene.or(config.test.scene).unwrap_or(a.scene);
        let first = a
            .test_seed
            .unwrap_or(a.seed.wrapping_add(config.test.seed_offset));
        let count = a.test_scenes.unwrap_or(config.test.scenes);
        for seed in (0..count as u64).map(|i| first.wrapping_add(i)) {
            let sim_cfg = config.test_sim(scene, seed);
            say(&format!(
                "mapping the held-out test scene ({} seed {seed}, {} min)",
                sim_cfg.scene.preset.name(),
                config.test.minutes
            ));
            let mut src = SimSource::new(sim_cfg.clone())?;
            let gt = src
                .simulator()
                .scene()
                .ground_truth(res)
                .context("test scene ground truth")?;
            let mut front = FrontEnd::new(config.front_end().with_robot_boxes(src.robot_boxes()))?;
            let bar = spinner(a.quiet, "mapping the held-out set");
            front.run_to_end(&mut src)?;
            bar.finish_and_clear();
            let name = format!(
                "synthetic {} seed {seed}{}, {:.0} x {:.0} m, {} min",
                sim_cfg.scene.preset.name(),
                world_label(
                    config.test.world.unwrap_or(config.sim.world),
                    config.test.world_seed.unwrap_or(config.sim.world_seed)
                ),
                sim_cfg.scene.size.x,
                sim_cfg.scene.size.y,
                config.test.minutes
            );
            let voxels = graph_test_voxels(&front, |k| gt.get(k).map(|l| l.label()))?;
            let sources: Vec<_> = voxels.iter().map(|(k, _, _)| gt.source(k)).collect();
            parts.push((name, voxels, Some(sources)));
        }
    }
    let mut samples = Vec::new();
    let mut scenes = Vec::with_capacity(parts.len());
    let mut traversable = 0;
    for (name, voxels, sources) in parts {
        // Tiled per scene (scenes share coordinates), each tile with the network's receptive
        // radius of context: a voxel is scored as from one pass over its whole scene.
        let tiles: Vec<(Sample, Vec<usize>)> =
            tile_with_context(&voxels, set, PREDICT_TILE_VOXELS, context, stride, true)
                .into_iter()
                .map(|t| (t.sample, t.rows))
                .collect();
        if tiles.iter().map(|(s, _)| s.labelled()).sum::<usize>() == 0 {
            bail!("the held-out test set ({name}) has no labelled voxel");
        }
        traversable += voxels.iter().filter(|v| v.2 == Some(1)).count();
        let cubes = samples.len()..samples.len() + tiles.len();
        let sources = sources.map(|of: Vec<Option<VoxelSource>>| {
            tiles
                .iter()
                .map(|(_, rows)| rows.iter().map(|&i| of[i].map(|s| s.name())).collect())
                .collect()
        });
        samples.extend(tiles.into_iter().map(|(s, _)| s));
        scenes.push(TestScene {
            name,
            cubes,
            sources,
        });
    }
    let labelled: usize = samples.iter().map(Sample::labelled).sum();
    let names: Vec<&str> = scenes.iter().map(|s| s.name.as_str()).collect();
    Ok(TestSet {
        info: TestInfo {
            kind: kind.into(),
            name: names.join("; "),
            voxels: labelled,
            traversable,
            cubes: samples.len(),
            build_s: t.elapsed().as_secs_f64(),
        },
        samples,
        scenes,
    })
}

/// A model's scores on the held-out set: over all of it, by voxel source (simulator scenes),
/// and by scene (empty for a single scene: the pooled scores are its). One prediction per tile.
struct Evaluation {
    scores: trav_net::Scores,
    by_source: Vec<SourceErrors>,
    by_scene: Vec<SceneMetrics>,
}

fn evaluate(
    model: &Ensemble,
    samples: &[Sample],
    scenes: &[TestScene],
    threshold: f32,
) -> Result<Evaluation> {
    let mut total = ConfusionMatrix::default();
    let mut rows = Vec::new();
    let mut by_scene = Vec::with_capacity(scenes.len());
    for scene in scenes {
        let mut cm = ConfusionMatrix::default();
        for (j, s) in samples[scene.cubes.clone()].iter().enumerate() {
            let p = model.predict(&s.coords, &s.features)?.mean;
            cm = cm.merge(&ConfusionMatrix::from_predictions(
                &p, &s.labels, &s.mask, threshold,
            )?);
            if let Some(of) = &scene.sources {
                let of = &of[j];
                rows.extend((0..p.len()).filter_map(|i| {
                    let source = of[i].filter(|_| s.mask[i])?;
                    Some((source, u8::from(s.labels[i] >= 0.5), p[i] >= threshold))
                }));
            }
        }
        total = total.merge(&cm);
        by_scene.push(SceneMetrics {
            scene: scene.name.clone(),
            metrics: metrics(&cm.into()),
        });
    }
    if by_scene.len() < 2 {
        by_scene.clear();
    }
    Ok(Evaluation {
        scores: total.into(),
        by_source: SourceErrors::tally(rows),
        by_scene,
    })
}

fn metrics(s: &trav_net::Scores) -> Metrics {
    Metrics {
        mcc: s.mcc,
        f1: s.f1,
        n: s.n,
        confusion: s.confusion,
    }
}

/// `1 training cycle`, `2 training cycles`.
pub fn plural(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

/// Runs `run`.
pub fn cmd_run(a: &RunArgs) -> Result<()> {
    let wall = Instant::now();
    let provenance_start = crate::report::Provenance::start();
    if !(a.minutes.is_finite() && a.minutes > 0.0) {
        bail!("--minutes {}: must be a positive number", a.minutes);
    }
    let mut config = RunConfig::load(a.config.as_deref())?;
    if let Some(w) = a.world {
        config.sim.world = w;
    }
    if let Some(s) = a.world_seed {
        config.sim.world_seed = s;
    }
    config.nav.validate().with_context(|| {
        a.config
            .as_ref()
            .map_or_else(|| "[nav]".to_string(), |p| p.display().to_string())
    })?;
    if a.test_scenes.unwrap_or(config.test.scenes) == 0 {
        match (a.test_scenes, &a.config) {
            (None, Some(file)) => bail!("{}: test.scenes 0: must be at least 1", file.display()),
            _ => bail!("--test-scenes / test.scenes 0: must be at least 1"),
        }
    }
    super::check_output_dir(&a.out, "--out")?;
    let resumed = if a.resume {
        let path = a.out.join("graph.og");
        if !path.exists() {
            bail!(
                "{}: --resume needs the graph of an earlier run",
                path.display()
            );
        }
        // Loaded within the graph's memory budget (a long mission's graph may exceed it).
        let budget = config.memory.graph_budget(&a.out);
        Some(
            ograph::OGraph::load_within(&path, budget.as_ref())
                .with_context(|| format!("--resume {}", path.display()))?,
        )
    } else {
        None
    };
    if let Some(dir) = &a.base_model {
        super::check_input_dir(dir, "--base-model", "model directory")?;
    }
    let saved_model = a.out.join("model");
    if a.resume {
        // A save killed between its renames leaves the previous model aside: put it back.
        trav_net::recover_interrupted_save(&saved_model)
            .with_context(|| format!("--resume {}", saved_model.display()))?;
    }
    let base_model = match (&a.base_model, a.resume) {
        (Some(dir), _) => Some(dir.clone()),
        (None, true) if saved_model.is_dir() => Some(saved_model),
        _ => None,
    };
    // The configuration as run: strategy and network shape settled (and provenance with it).
    let (device, device_name) = super::open_device(a.device)?;
    let super::LearnerStart {
        set,
        names,
        base,
        base_source,
        fallback,
    } = super::learner_start(&mut config, a.strategy, base_model.as_deref(), &device)?;
    let strategy = config.online.strategy;
    let provenance = provenance_start.with_config(&config);
    let quiet = a.quiet;
    let say = super::open_output(&a.out, quiet)?;
    if let Some(why) = fallback {
        say(&format!("note: {why}"));
    }

    // The data source (opened first: a bad recording fails before any work).
    // Ground truth of the training data, when it has one: only to report how good the
    // self-supervised labels are (never seen by training).
    let res = config.map.resolution;
    let (mut source, truth): (Box<dyn Source>, Option<Truth>) = match (&a.recording, &a.bag) {
        (_, Some(bag)) => (Box::new(super::bag::open_source(bag, &config.bag)?), None),
        (Some(dir), None) => {
            let rec = Recording::open(dir)?;
            let labels = rec.dir.join("labels.csv");
            let truth = if labels.exists() {
                let l = read_labels(&labels, res)?;
                Some(l.into_iter().map(|(k, l)| (k, (l, None))).collect())
            } else {
                None
            };
            (Box::new(ReplaySource::new(rec)), truth)
        }
        (None, None) => {
            let src = SimSource::new(config.training_sim(a.scene, a.seed, a.minutes))?;
            let gt = src
                .simulator()
                .scene()
                .ground_truth(res)
                .context("training scene ground truth")?;
            let truth = gt
                .iter()
                .map(|(k, l)| (*k, (l.label(), gt.source(k))))
                .collect();
            (Box::new(src), Some(truth))
        }
    };
    let source_name = match (&a.recording, &a.bag) {
        (_, Some(bag)) => format!("bag {}", bag.display()),
        (Some(dir), None) => format!("recording {}", dir.display()),
        (None, None) => {
            let c = config.training_sim(a.scene, a.seed, a.minutes);
            format!(
                "synthetic {} seed {}{}, {:.0} x {:.0} m, {} min operator-guided",
                c.scene.preset.name(),
                a.seed,
                world_label(config.sim.world, config.sim.world_seed),
                c.scene.size.x,
                c.scene.size.y,
                a.minutes
            )
        }
    };

    // The held-out set, mapped once up front, and the random model's score.
    let test = if a.no_test {
        say("--no-test: no held-out set; the report has no scores");
        TestSet::none()
    } else {
        let context = networks_context(base.iter().map(|m| &m.config).chain([&config.online.net]));
        let test = build_test_set(a, &config, &set, context, &say)?;
        say(&format!(
            "test set: {} ({} labelled voxels, {} cubes, {:.1} s)",
            test.info.name, test.info.voxels, test.info.cubes, test.info.build_s
        ));
        test
    };
    let random = Ensemble {
        members: vec![TravModel::untrained(
            config.online.net.clone(),
            names.clone(),
            &device,
        )?],
    };
    let random_scores = if test.scenes.is_empty() {
        None
    } else {
        Some(score(&random, &test.samples, config.threshold)?)
    };
    let base_info = match (&base, base_source) {
        (Some(b), Some(source)) => Some(BaseModelInfo {
            source,
            scores: if test.scenes.is_empty() {
                None
            } else {
                let alone = Ensemble {
                    members: vec![b.clone()],
                };
                Some(metrics(&score(&alone, &test.samples, config.threshold)?))
            },
        }),
        _ => None,
    };

    // The session (front end and background learner) and the evaluator, which scores every
    // published model on the held-out set.
    let (t0, duration) = source.span();
    let mut session_config = config.session(source.robot_boxes())?;
    session_config.checkpoint_dir = Some(a.out.clone());
    session_config.graph_memory_budget = config.memory.graph_budget(&a.out);
    session_config.device = device.clone();
    let base_model_copy = base.clone();
    let mut session = OnlineSession::new(session_config, base)?;
    if let Some(g) = resumed {
        let full = session.continue_checkpoint(&a.out, g)?;
        session.set_stream_start(t0);
        say(&format!(
            "resuming: {} nodes, data after t = {:.1} s{}",
            session.graph().nodes().len(),
            session.graph().last_time().map_or(0.0, |t| t - t0),
            if full {
                ", with the collision-map log and the local map"
            } else {
                " (no resume state of this graph cycle: the collision-map log and the local map start empty)"
            }
        ));
    }
    if let Some(t) = truth {
        session.set_label_truth(t);
    }
    let model_dir = a.out.join("model");
    let graph_path = a.out.join("graph.og");
    let test_samples = Arc::new(test.samples);
    let test_scenes = Arc::new(test.scenes);
    let events = session.subscribe();
    let evaluator = {
        let samples = test_samples.clone();
        let scenes = test_scenes.clone();
        let threshold = config.threshold;
        std::thread::Builder::new().name("evaluator".into()).spawn(
            move || -> Result<(Vec<CycleRow>, f64)> {
                let mut rows = Vec::new();
                let mut eval_s = 0.0;
                for event in events {
                    let c = &event.cycle;
                    let Some(model) = &event.model else {
                        if !quiet {
                            eprintln!(
                                "warning: training cycle {} failed: {}",
                                c.report.cycle,
                                c.report.error.as_deref().unwrap_or("no model")
                            );
                        }
                        rows.push(CycleRow::new(
                            &c.report,
                            c.t_s,
                            c.nodes,
                            None,
                            wall.elapsed().as_secs_f64(),
                        ));
                        continue;
                    };
                    if scenes.is_empty() {
                        rows.push(CycleRow::new(
                            &c.report,
                            c.t_s,
                            c.nodes,
                            None,
                            wall.elapsed().as_secs_f64(),
                        ));
                        continue;
                    }
                    let t = Instant::now();
                    let e = evaluate(model, &samples, &scenes, threshold)?;
                    eval_s += t.elapsed().as_secs_f64();
                    let mut row = CycleRow::new(
                        &c.report,
                        c.t_s,
                        c.nodes,
                        Some(&e.scores),
                        wall.elapsed().as_secs_f64(),
                    );
                    row.by_source = e.by_source;
                    rows.push(row);
                }
                Ok((rows, eval_s))
            },
        )?
    };

    // The online loop: the data streams through the session; it never waits for training.
    let progress = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(duration.max(1.0).round() as u64)
    };
    progress.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} s data  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    say(&format!(
        "learning online from {source_name} (strategy {strategy}, δt = {} s)",
        config.graph.cycle_period_s
    ));
    let loop_start = Instant::now();
    let mut shown_cycles = 0;
    let mut source = super::out_bag::PoseTap::new(&mut *source, a.out_bag.is_some());
    session.run_source(&mut source, |s, data_t| {
        if a.realtime {
            let ahead = data_t - loop_start.elapsed().as_secs_f64();
            if ahead > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(ahead));
            }
        }
        if let Some(gc) = s.graph_cycles().last()
            && s.graph_cycles().len() != shown_cycles
        {
            shown_cycles = s.graph_cycles().len();
            progress.set_message(format!(
                "cycle {} at {:.0} s: {} nodes, {} voxels",
                gc.cycle, gc.t_s, gc.nodes, gc.voxels
            ));
        }
        progress.set_position(data_t.max(0.0).round() as u64);
    })?;
    progress.finish_and_clear();
    let data_s = wall.elapsed().as_secs_f64();

    // The final model: the newest published one (or the untrained one when no cycle ran).
    let t_out = Instant::now();
    let final_model = match (session.latest_model(), base_model_copy) {
        (Some(m), _) => m,
        (None, Some(b)) => {
            say(
                "warning: no training cycle ran (too few training cubes); the model is the base model",
            );
            Arc::new(Ensemble { members: vec![b] })
        }
        (None, None) => {
            say("warning: no training cycle ran (too few training cubes); the model is untrained");
            Arc::new(random)
        }
    };
    let final_eval = if test_scenes.is_empty() {
        None
    } else {
        Some(evaluate(
            &final_model,
            &test_samples,
            &test_scenes,
            config.threshold,
        )?)
    };
    final_model.save(&model_dir)?;
    let pose = session.pose().context("the input has no pose sample")?;
    let robot = Point3::from(pose.translation.vector);
    let estimator = Estimator::new(final_model.clone(), set.clone())?;
    let te_voxels =
        estimator.te_around(session.local_map(), &robot, config.te_cloud_half_extent_m)?;
    let summary = session.shutdown()?;
    let (mut rows, eval_s) = evaluator
        .join()
        .map_err(|_| anyhow::anyhow!("the evaluator thread panicked"))??;
    rows.sort_by_key(|r| r.cycle);
    let te: Vec<(VoxelKey, f32)> = te_voxels.iter().map(|v| (v.key, v.prob)).collect();
    write_te_cloud(&a.out.join("te_cloud.ply"), &te_voxels, res)?;
    let costmap = CostmapBuilder::new(config.costmap.clone())
        .and_then(|mut builder| builder.build(&te_voxels, &robot))
        .context("costmap around the final robot pose")?;
    let files = costmap.write_all(&a.out)?;
    let costmap_png =
        std::fs::read(&files.png).with_context(|| format!("{}", files.png.display()))?;
    if let Some(path) = &a.out_bag {
        let frame = match a.bag {
            Some(_) => config.bag.fixed_frame.as_str(),
            None => "odom",
        };
        super::out_bag::write_run_bag(path, frame, source.poses(), &te, res, &costmap)?;
    }
    let top = top_view_png(&te, VoxelKey::from_point(&robot, res), 2)?;
    let outputs_s = t_out.elapsed().as_secs_f64();
    let t_nav = Instant::now();
    let navigation = navigation(a, &config, &estimator, &say);
    let navigation_s = t_nav.elapsed().as_secs_f64();

    let stats = &summary.stats;
    let times = &stats.stages;
    let graph_cycles = summary.graph_cycles;
    let wall_s = wall.elapsed().as_secs_f64();
    let timing = json!({
        "wall_s": wall_s,
        "test_set_s": test.info.build_s,
        "data_loop_s": data_s - test.info.build_s,
        "data_s": duration,
        "realtime": a.realtime,
        "speed_vs_sensor_time": duration / (data_s - test.info.build_s).max(1e-9),
        "input_s": times.input_s,
        "integrate_s": times.integrate_s,
        "rays": times.rays,
        "sweeps": times.sweeps,
        "rays_per_s": times.rays as f64 / times.integrate_s.max(1e-9),
        "colmap_s": times.colmap_s,
        "snapshot_s": times.snapshot_s,
        "graph_s": times.graph_s,
        "samples_s": stats.samples_s,
        "graph_save_s": stats.graph_save_s,
        "model_save_s": stats.model_save_s,
        "train_s": rows.iter().map(|r| r.train_s).sum::<f64>(),
        "train_budget_s": config.online.cycle_period_s,
        "max_cycle_train_s": rows.iter().map(|r| r.train_s).fold(0.0, f64::max),
        "eval_s": eval_s,
        "outputs_s": outputs_s,
        "navigation_s": navigation_s,
    });
    let report = Report {
        navigation,
        source: source_name,
        device: device_name,
        strategy: strategy.to_string(),
        features: names,
        test: test.info,
        random_model: random_scores.as_ref().map(metrics),
        base_model: base_info,
        cycles: rows,
        memory: MemorySummary::at_end(&summary.graph, &graph_cycles),
        graph_cycles,
        final_: final_eval.as_ref().map(|e| metrics(&e.scores)),
        final_by_source: final_eval
            .as_ref()
            .map(|e| e.by_source.clone())
            .unwrap_or_default(),
        final_by_scene: final_eval.map(|e| e.by_scene).unwrap_or_default(),
        provenance,
        timing,
        outputs: json!({
            "model": model_dir,
            "graph": graph_path,
            "te_cloud_voxels": te.len(),
            "costmap": {"cols": costmap.cols(), "rows": costmap.rows(), "observed": costmap.count(CellState::Observed), "virtual": costmap.count(CellState::Virtual), "unknown": costmap.count(CellState::Unknown)},
            "robot": [robot.x, robot.y, robot.z],
        }),
    };
    report.write_json(&a.out.join("report.json"))?;
    write_atomic(
        &a.out.join("report.html"),
        html(&report, &costmap_png, &top).as_bytes(),
    )?;
    let scores = match (&report.final_, &report.random_model) {
        (Some(f), Some(r)) => format!(
            "final MCC {:.3}, F1 {:.3} (random model MCC {:.3})",
            f.mcc, f.f1, r.mcc
        ),
        _ => "not scored (--no-test)".to_string(),
    };
    say(&format!(
        "{}: {} over {}, {scores}, {wall_s:.0} s on {}",
        a.out.display(),
        plural(report.cycles.len(), "training cycle"),
        plural(report.graph_cycles.len(), "graph cycle"),
        report.device,
    ));
    Ok(())
}

/// Point-to-point navigation on the training scene with the final model's costmap and the
/// geometric baseline (`crate::nav`); `None` when `[nav]` is off. Simulator input only: for a
/// recording, and when the experiment cannot run (e.g. no free goal on a small scene), the
/// report says it was skipped and why.
fn navigation(
    a: &RunArgs,
    config: &RunConfig,
    estimator: &Estimator,
    say: &dyn Fn(&str),
) -> Option<Navigation> {
    let nav = &config.nav;
    if !nav.enabled || nav.goals == 0 {
        return None;
    }
    if let Some(bag) = &a.bag {
        return Some(Navigation::Skipped {
            skipped: format!(
                "the input is a bag ({}): there is no simulator to drive",
                bag.display()
            ),
        });
    }
    if let Some(dir) = &a.recording {
        return Some(Navigation::Skipped {
            skipped: format!(
                "the input is a recording ({}): there is no simulator to drive",
                dir.display()
            ),
        });
    }
    let experiment = || -> Result<NavReport> {
        let sim = config.training_sim(a.scene, a.seed, a.minutes);
        let scene = Arc::new(forest_sim::Scene::generate(&sim.scene).context("navigation scene")?);
        let setup = NavSetup {
            sim,
            scene,
            map: config.map.clone(),
            costmap: config.costmap.clone(),
        };
        navigate(
            &setup,
            Some(estimator),
            nav,
            nav.seed.wrapping_add(a.seed),
            say,
        )
    };
    Some(match experiment() {
        Ok(r) => Navigation::Done(Box::new(r)),
        Err(e) => {
            say(&format!("warning: navigation skipped: {e:#}"));
            Navigation::Skipped {
                skipped: format!("{e:#}"),
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::plural;

    #[test]
    fn counts_read_as_english() {
        assert_eq!(plural(0, "training cycle"), "0 training cycles");
        assert_eq!(plural(1, "training cycle"), "1 training cycle");
        assert_eq!(plural(12, "graph cycle"), "12 graph cycles");
    }
}
