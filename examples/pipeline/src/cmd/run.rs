//! `run`: the online-adaptive pipeline of DESIGN.md §3 end to end.
//!
//! The main thread streams the data (simulator or recording) through the front end (local
//! map, collision-map log, snapshots, graph) and submits the graph's training cubes to the
//! online learner every cycle period δt; it never waits for training. The learner trains in
//! its own thread, time-budgeted, merging submissions that arrive while it is busy, and
//! publishes weights; an evaluator thread scores every published model on the held-out set
//! and saves it as the checkpoint. The graph is saved every cycle, so an interrupted run
//! leaves the last complete graph and checkpoint on disk.

use std::collections::HashMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use costmap::{CellState, Costmap, TeVoxel};
use forest_sim::VoxelSource;
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Point3;
use ograph::VoxelFilter;
use serde_json::json;
use trav_net::{
    ConfusionMatrix, CycleMode, CycleReport, Ensemble, InitSource, OnlineLearner, OnlineSample,
    Sample, Strategy, TravModel, default_cpu_device,
};
use voxmap::{FeatureSet, VoxelKey};

use crate::config::{RunConfig, SceneArg};
use crate::data::{
    CUBE_VOXELS, LabelledVoxel, feature_names, from_graph_sample, predict_voxels,
    read_labelled_csv, score, tile_indexed,
};
use crate::frontend::{FrontEnd, GraphCycle, LabelQuality, Prequential, Truth};
use crate::nav::{NavReport, NavSetup, Navigation, navigate};
use crate::ply::{PlyColumn, PlyType, write_ply};
use crate::recording::{Recording, read_labels};
use crate::report::{
    CycleRow, Metrics, Report, SceneMetrics, SourceErrors, TestInfo, html, prob_color,
    top_view_png, write_atomic,
};
use crate::source::{ReplaySource, SimSource, Source};

/// `run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// Training scene preset (simulator).
    #[arg(long, value_enum, default_value_t = SceneArg::Dense)]
    scene: SceneArg,
    /// Seed of the training scene and run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Simulated minutes of operator-guided collection.
    #[arg(long, default_value_t = 8.0)]
    minutes: f64,
    /// Replay this recording (DESIGN.md §5) instead of running the simulator.
    #[arg(long)]
    recording: Option<PathBuf>,
    /// A pre-trained model to start from (strategies bm1-*).
    #[arg(long)]
    base_model: Option<PathBuf>,
    /// BM × CA strategy: bm0-ca0, bm0-ca1, bm1-ca0, bm1-ca1 (default bm1-ca1 with
    /// --base-model, else bm0-ca1).
    #[arg(long, value_parser = parse_strategy)]
    strategy: Option<Strategy>,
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
    /// Score on this labelled voxel CSV (DESIGN.md §6) instead of a synthetic scene.
    #[arg(long)]
    test_csv: Option<PathBuf>,
    /// Pace the input at sensor time.
    #[arg(long)]
    realtime: bool,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
    /// Resume an interrupted run: continue the graph `OUT/graph.og` and the checkpoint
    /// `OUT/model` (as the base model, default strategy bm1-ca1), skipping the data up to the
    /// graph's newest pose (the collision-map log and the local map start empty).
    #[arg(long)]
    resume: bool,
    /// Parameters (TOML, see `RunConfig`); missing keys keep the defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out")]
    out: PathBuf,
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
) -> Vec<LabelledVoxel> {
    front
        .graph
        .voxels()
        .into_iter()
        .filter(|(_, g)| VoxelFilter::WithReturns.keeps(&g.voxel))
        .map(|(k, g)| (k, g.voxel, label(&k)))
        .collect()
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
    say: &dyn Fn(&str),
) -> Result<TestSet> {
    let t = Instant::now();
    let res = config.map.resolution;
    // (name, voxels, sources) per scene.
    let mut parts = Vec::new();
    if let Some(csv) = &a.test_csv {
        say(&format!("reading the test set {}", csv.display()));
        let voxels = read_labelled_csv(csv, set, res)?;
        parts.push((format!("csv {}", csv.display()), voxels, None));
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
        let mut front = FrontEnd::new(&config.front_end(), src.robot_boxes())?;
        let bar = spinner(a.quiet, "mapping the held-out set");
        front.run_to_end(&mut src)?;
        bar.finish_and_clear();
        let voxels = graph_test_voxels(&front, |k| gt.get(k).copied());
        parts.push((format!("recording {}", dir.display()), voxels, None));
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
            let mut front = FrontEnd::new(&config.front_end(), src.robot_boxes())?;
            let bar = spinner(a.quiet, "mapping the held-out set");
            front.run_to_end(&mut src)?;
            bar.finish_and_clear();
            let name = format!(
                "synthetic {} seed {seed}, {:.0} x {:.0} m, {} min",
                sim_cfg.scene.preset.name(),
                sim_cfg.scene.size[0],
                sim_cfg.scene.size[1],
                config.test.minutes
            );
            let voxels = graph_test_voxels(&front, |k| gt.get(k).map(|l| l.label()));
            let sources: Vec<_> = voxels.iter().map(|(k, _, _)| gt.source(k)).collect();
            parts.push((name, voxels, Some(sources)));
        }
    }
    let mut samples = Vec::new();
    let mut scenes = Vec::with_capacity(parts.len());
    let mut traversable = 0;
    for (name, voxels, sources) in parts {
        // Tiled per scene: scenes share coordinates.
        let tiles = tile_indexed(&voxels, set, CUBE_VOXELS, 0, true);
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
/// and by scene (empty for a single scene: the pooled scores are its). One prediction per cube.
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

/// A published model to score.
struct EvalJob {
    report: CycleReport,
    model: Arc<Ensemble>,
    t_s: f64,
    nodes: usize,
}

/// What the main thread submitted to the learner.
struct Submission {
    t_s: f64,
    nodes: usize,
}

fn metrics(s: &trav_net::Scores) -> Metrics {
    Metrics {
        mcc: s.mcc,
        f1: s.f1,
        n: s.n,
        confusion: s.confusion,
    }
}

/// Runs `run`.
pub fn cmd_run(a: &RunArgs) -> Result<()> {
    let wall = Instant::now();
    if !(a.minutes.is_finite() && a.minutes > 0.0) {
        bail!("--minutes {}: must be a positive number", a.minutes);
    }
    let mut config = RunConfig::load(a.config.as_deref())?;
    config.nav.validate().with_context(|| {
        a.config
            .as_ref()
            .map_or_else(|| "[nav]".to_string(), |p| p.display().to_string())
    })?;
    if a.test_scenes.unwrap_or(config.test.scenes) == 0 {
        bail!("--test-scenes / test.scenes 0: must be at least 1");
    }
    let resumed = if a.resume {
        let path = a.out.join("graph.og");
        if !path.exists() {
            bail!(
                "{}: --resume needs the graph of an earlier run",
                path.display()
            );
        }
        Some(ograph::OGraph::load(&path).with_context(|| format!("--resume {}", path.display()))?)
    } else {
        None
    };
    let saved_model = a.out.join("model");
    let base_model = match (&a.base_model, a.resume) {
        (Some(dir), _) => Some(dir.clone()),
        (None, true) if saved_model.is_dir() => Some(saved_model),
        _ => None,
    };
    let strategy = a.strategy.unwrap_or(if base_model.is_some() {
        Strategy::default()
    } else {
        Strategy {
            init: InitSource::Random,
            mode: CycleMode::Continue,
        }
    });
    if strategy.init == InitSource::Base && base_model.is_none() {
        bail!("--strategy {strategy}: needs --base-model DIR");
    }
    config.online.strategy = strategy;
    let set = FeatureSet::parse(&config.features)
        .with_context(|| format!("features `{}`", config.features))?;
    let names = feature_names(&set);
    config.online.net = config.online_net().with_in_features(set.len());
    let device = default_cpu_device();
    let base = match (&base_model, strategy.init) {
        (Some(dir), InitSource::Base) => Some(
            TravModel::load_for_features(dir, &device, &names)
                .with_context(|| format!("--base-model {}", dir.display()))?,
        ),
        _ => None,
    };
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create the output directory", a.out.display()))?;
    let quiet = a.quiet;
    let say = move |m: &str| {
        if !quiet {
            eprintln!("{m}");
        }
    };

    // The data source (opened first: a bad recording fails before any work).
    // Ground truth of the training data, when it has one: only to report how good the
    // self-supervised labels are (never seen by training).
    let res = config.map.resolution;
    let (mut source, truth): (Box<dyn Source>, Option<Truth>) = match &a.recording {
        Some(dir) => {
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
        None => {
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
    let source_name = match &a.recording {
        Some(dir) => format!("recording {}", dir.display()),
        None => {
            let c = config.training_sim(a.scene, a.seed, a.minutes);
            format!(
                "synthetic {} seed {}, {:.0} x {:.0} m, {} min operator-guided",
                c.scene.preset.name(),
                a.seed,
                c.scene.size[0],
                c.scene.size[1],
                a.minutes
            )
        }
    };

    // The held-out set, mapped once up front, and the random model's score.
    let test = build_test_set(a, &config, &set, &say)?;
    say(&format!(
        "test set: {} ({} labelled voxels, {} cubes, {:.1} s)",
        test.info.name, test.info.voxels, test.info.cubes, test.info.build_s
    ));
    let random = Ensemble {
        members: vec![TravModel::untrained(
            config.online.net.clone(),
            names.clone(),
            &device,
        )?],
    };
    let random_scores = score(&random, &test.samples, config.threshold)?;

    // The learner and the evaluator.
    let learner = OnlineLearner::spawn(config.online.clone(), names.clone(), base, &device)?;
    let model_dir = a.out.join("model");
    let test_samples = Arc::new(test.samples);
    let test_scenes = Arc::new(test.scenes);
    let (job_tx, job_rx) = mpsc::channel::<EvalJob>();
    let evaluator = {
        let samples = test_samples.clone();
        let scenes = test_scenes.clone();
        let model_dir = model_dir.clone();
        let threshold = config.threshold;
        std::thread::Builder::new().name("evaluator".into()).spawn(
            move || -> Result<(Vec<CycleRow>, f64)> {
                let mut rows = Vec::new();
                let mut eval_s = 0.0;
                for job in job_rx {
                    let t = Instant::now();
                    let e = evaluate(&job.model, &samples, &scenes, threshold)?;
                    if let Some(m) = job.model.members.first() {
                        m.save(&model_dir)?;
                    }
                    eval_s += t.elapsed().as_secs_f64();
                    let mut row = CycleRow::new(
                        &job.report,
                        job.t_s,
                        job.nodes,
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

    // The online loop.
    let (t0, duration) = source.span();
    let mut front = FrontEnd::new(&config.front_end(), source.robot_boxes())?;
    let mut skip_until = None;
    if let Some(mut g) = resumed {
        skip_until = g.last_time();
        g.set_sample_filter(config.graph.sample_filter);
        g.set_ntr_growth(
            config.graph.ntr_growth_m,
            config.graph.ntr_growth_max_permeability,
        )
        .context("graph.ntr_growth_m")?;
        front.graph = g;
        front.set_start(t0);
        say(&format!(
            "resuming: {} nodes, data after t = {:.1} s",
            front.graph.nodes().len(),
            skip_until.map_or(0.0, |t| t - t0)
        ));
    }
    let graph_path = a.out.join("graph.og");
    let progress = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(duration.max(1.0).round() as u64)
    };
    progress.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} s data  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut graph_cycles: Vec<GraphCycle> = Vec::new();
    let mut submissions: Vec<Submission> = Vec::new();
    let mut submitted_cycle: HashMap<u32, u64> = HashMap::new();
    let mut consumed = 0usize;
    let mut failed_rows: Vec<CycleRow> = Vec::new();
    let mut samples_s = 0.0;
    let mut save_s = 0.0;
    // The training cycle whose model the learner published last (for online validation).
    let published = std::cell::Cell::new(None::<usize>);
    let mut on_reports = |reports: Vec<CycleReport>,
                          consumed: &mut usize,
                          submissions: &[Submission]|
     -> Result<()> {
        for r in reports {
            *consumed += r.merged_submissions;
            let last = submissions.get(consumed.saturating_sub(1));
            let (t_s, nodes) = last.map_or((0.0, 0), |s| (s.t_s, s.nodes));
            match (&r.error, learner.latest()) {
                (None, Some(model)) => {
                    published.set(Some(r.cycle));
                    job_tx
                        .send(EvalJob {
                            report: r,
                            model,
                            t_s,
                            nodes,
                        })
                        .map_err(|_| anyhow::anyhow!("the evaluator thread stopped"))?;
                }
                _ => {
                    say(&format!(
                        "warning: training cycle {} failed: {}",
                        r.cycle,
                        r.error.as_deref().unwrap_or("no model")
                    ));
                    failed_rows.push(CycleRow::new(
                        &r,
                        t_s,
                        nodes,
                        None,
                        wall.elapsed().as_secs_f64(),
                    ));
                }
            }
        }
        Ok(())
    };
    let mut submit = |front: &mut FrontEnd,
                      mut gc: GraphCycle,
                      submissions: &mut Vec<Submission>,
                      samples_s: &mut f64,
                      save_s: &mut f64|
     -> Result<usize> {
        let t = Instant::now();
        let training = front.graph.samples(&set);
        let n = training.samples.len();
        let mut new_nodes = Vec::new();
        let batch: Vec<OnlineSample> = training
            .samples
            .into_iter()
            .map(|s| {
                let changed = submitted_cycle.get(&s.node_id) != Some(&s.updated_cycle);
                let new = !submitted_cycle.contains_key(&s.node_id);
                submitted_cycle.insert(s.node_id, s.updated_cycle);
                let id = u64::from(s.node_id);
                let sample = from_graph_sample(s, set.len());
                if new {
                    new_nodes.push(sample.clone());
                }
                OnlineSample {
                    id,
                    sample,
                    changed,
                }
            })
            .collect();
        // Test, then train: the newest model on the new nodes' self-supervised labels.
        if let (Some(model), Some(model_cycle)) = (learner.latest(), published.get())
            && !new_nodes.is_empty()
        {
            let s = score(&model, &new_nodes, config.threshold)?;
            gc.prequential = Some(Prequential {
                model_cycle,
                cubes: new_nodes.len(),
                n: s.n,
                mcc: s.mcc,
                f1: s.f1,
            });
        }
        if !batch.is_empty() {
            learner.submit(batch)?;
            submissions.push(Submission {
                t_s: gc.t_s,
                nodes: gc.nodes,
            });
        }
        *samples_s += t.elapsed().as_secs_f64();
        gc.label_quality = truth.as_ref().map(|t| LabelQuality::of(&front.graph, t));
        let t = Instant::now();
        front
            .graph
            .save(&graph_path)
            .with_context(|| format!("{}", graph_path.display()))?;
        *save_s += t.elapsed().as_secs_f64();
        graph_cycles.push(gc);
        Ok(n)
    };
    say(&format!(
        "learning online from {source_name} (strategy {strategy}, δt = {} s)",
        front.cycle_period()
    ));
    let loop_start = Instant::now();
    loop {
        let t = Instant::now();
        let Some(event) = source.next_event()? else {
            break;
        };
        front.times.input_s += t.elapsed().as_secs_f64();
        if skip_until.is_some_and(|t| event.time() <= t) {
            continue;
        }
        let data_t = event.time() - t0;
        if a.realtime {
            let ahead = data_t - loop_start.elapsed().as_secs_f64();
            if ahead > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(ahead));
            }
        }
        if let Some(gc) = front.handle(event)? {
            let msg = format!("cycle {} at {:.0} s: {} nodes", gc.cycle, gc.t_s, gc.nodes);
            let n = submit(
                &mut front,
                gc,
                &mut submissions,
                &mut samples_s,
                &mut save_s,
            )?;
            progress.set_message(format!("{msg}, {n} cubes"));
        }
        on_reports(learner.poll(), &mut consumed, &submissions)?;
        progress.set_position(data_t.max(0.0).round() as u64);
    }
    if let Some(gc) = front.finish()? {
        submit(
            &mut front,
            gc,
            &mut submissions,
            &mut samples_s,
            &mut save_s,
        )?;
    }
    progress.finish_and_clear();
    let data_s = wall.elapsed().as_secs_f64();

    // Let the learner take in the last submissions (it runs once it holds enough samples).
    let distinct = submitted_cycle.len();
    if distinct >= config.online.min_samples.max(1) && consumed < submissions.len() {
        let bar = spinner(quiet, "waiting for the last training cycle");
        let limit = Instant::now()
            + Duration::from_secs_f64(
                3.0 * config.online.cycle_period_s * config.online.ensemble_size as f64 + 120.0,
            );
        while consumed < submissions.len() && Instant::now() < limit {
            std::thread::sleep(Duration::from_millis(20));
            on_reports(learner.poll(), &mut consumed, &submissions)?;
        }
        bar.finish_and_clear();
    }
    let latest = learner.latest();
    learner.shutdown()?;
    drop(job_tx);
    let (mut rows, eval_s) = evaluator
        .join()
        .map_err(|_| anyhow::anyhow!("the evaluator thread panicked"))??;
    rows.extend(failed_rows);
    rows.sort_by_key(|r| r.cycle);

    // The final model: the newest published one (or the untrained one when no cycle ran).
    let t_out = Instant::now();
    let final_model = match latest {
        Some(m) => m,
        None => {
            say("warning: no training cycle ran (too few training cubes); the model is untrained");
            Arc::new(random)
        }
    };
    let final_eval = evaluate(&final_model, &test_samples, &test_scenes, config.threshold)?;
    if let Some(m) = final_model.members.first() {
        m.save(&model_dir)?;
    }
    let pose = front.pose.context("the input has no pose sample")?;
    let robot = Point3::from(pose.translation.vector);
    let te = te_map(
        &front,
        &final_model,
        &set,
        &robot,
        config.te_cloud_half_extent_m,
    )?;
    write_te_cloud(&a.out.join("te_cloud.ply"), &te, res)?;
    let te_voxels: Vec<TeVoxel> = te.iter().map(|(k, p)| TeVoxel::new(*k, *p)).collect();
    let costmap = Costmap::build(&te_voxels, &robot, &config.costmap)
        .context("costmap around the final robot pose")?;
    let files = costmap.write_all(&a.out)?;
    let costmap_png =
        std::fs::read(&files.png).with_context(|| format!("{}", files.png.display()))?;
    let top = top_view_png(&te, VoxelKey::from_point(&robot, res), 2)?;
    let outputs_s = t_out.elapsed().as_secs_f64();
    let t_nav = Instant::now();
    let navigation = navigation(a, &config, &final_model, &set, &say);
    let navigation_s = t_nav.elapsed().as_secs_f64();

    let times = &front.times;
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
        "samples_s": samples_s,
        "graph_save_s": save_s,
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
        strategy: strategy.to_string(),
        features: names,
        test: test.info,
        random_model: metrics(&random_scores),
        cycles: rows,
        graph_cycles,
        final_: metrics(&final_eval.scores),
        final_by_source: final_eval.by_source,
        final_by_scene: final_eval.by_scene,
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
    say(&format!(
        "{}: {} training cycles over {} graph cycles, final MCC {:.3}, F1 {:.3} (random model MCC {:.3}), {:.0} s",
        a.out.display(),
        report.cycles.len(),
        report.graph_cycles.len(),
        report.final_.mcc,
        report.final_.f1,
        report.random_model.mcc,
        wall_s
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
    model: &Ensemble,
    set: &FeatureSet,
    say: &dyn Fn(&str),
) -> Option<Navigation> {
    let nav = &config.nav;
    if !nav.enabled || nav.goals == 0 {
        return None;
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
            Some((model, set)),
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

/// p(TR) of the local map's voxels with returns around the robot (half extent `h` metres).
fn te_map(
    front: &FrontEnd,
    model: &Ensemble,
    set: &FeatureSet,
    robot: &Point3<f64>,
    h: f64,
) -> Result<Vec<(VoxelKey, f32)>> {
    let min = robot - nalgebra::Vector3::new(h, h, h);
    let max = robot + nalgebra::Vector3::new(h, h, h);
    let mut voxels = front.map.voxels_in_aabb(&min, &max);
    voxels.retain(|(_, v)| VoxelFilter::WithReturns.keeps(v));
    let p = predict_voxels(model, &voxels, set, 2 * CUBE_VOXELS)?;
    Ok(voxels.into_iter().map(|(k, _)| k).zip(p).collect())
}

/// `te_cloud.ply`: voxel centres, p(TR) and its colour.
fn write_te_cloud(path: &Path, te: &[(VoxelKey, f32)], res: f64) -> Result<()> {
    let cols = [
        PlyColumn {
            name: "x",
            ty: PlyType::F32,
        },
        PlyColumn {
            name: "y",
            ty: PlyType::F32,
        },
        PlyColumn {
            name: "z",
            ty: PlyType::F32,
        },
        PlyColumn {
            name: "prob",
            ty: PlyType::F32,
        },
        PlyColumn {
            name: "red",
            ty: PlyType::U8,
        },
        PlyColumn {
            name: "green",
            ty: PlyType::U8,
        },
        PlyColumn {
            name: "blue",
            ty: PlyType::U8,
        },
    ];
    write_ply(path, &cols, te.len(), |r, j| {
        let (k, p) = te[r];
        let c = k.center(res);
        match j {
            0 => c.x,
            1 => c.y,
            2 => c.z,
            3 => f64::from(p),
            _ => f64::from(prob_color(p)[j - 4]),
        }
    })
}
