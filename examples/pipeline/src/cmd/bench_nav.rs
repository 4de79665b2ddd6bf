//! `bench nav`: the navigation benchmark. A model (loaded once) and the geometric baseline drive
//! the same goals on held-out scenes; every goal's leg is classified by the simulator's ground
//! truth as vegetation-blocked or open (`nav::routes`), and the success rates are reported per
//! class with Wilson 95 % intervals.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use rayon::prelude::*;
use serde::Serialize;
use trav_net::{Ensemble, default_cpu_device};

use trav_pipeline::Estimator;
use trav_pipeline::data::feature_set_of;

use crate::config::{RunConfig, SceneArg};
use crate::nav::{NavReport, NavSetup, navigate, sample_goals};

/// `bench nav`.
#[derive(Args, Debug)]
pub struct BenchNavArgs {
    /// Trained model directory (`run`'s OUT/model); without it only the geometric baseline
    /// drives.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Scene presets, comma-separated (each with every seed).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "dense")]
    scenes: Vec<SceneArg>,
    /// Scene seeds, comma-separated. The defaults are held out (`run` trains on seed 0 and
    /// tests on 1000 and up): ten dense scenes of seven goals (seed 2004 does not hold seven
    /// and is skipped: 63 goals).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "2000,2001,2002,2003,2004,2005,2006,2007,2008,2009"
    )]
    seeds: Vec<u64>,
    /// Goals per scene (overrides `nav.goals`; each at least `nav.goal_distance_m[0]` from the
    /// others, so a 30 × 30 m scene holds about seven).
    #[arg(long, default_value_t = 7)]
    goals: usize,
    /// Simulator world family: default, varied or untuned (default: `[sim] world`).
    #[arg(long, value_parser = super::run::parse_world)]
    world: Option<forest_sim::WorldFamily>,
    /// Seed of the world's draw (default: `[sim] world_seed`).
    #[arg(long)]
    world_seed: Option<u64>,
    /// A run config (TOML, docs/reference/config.md): its `[nav]`, `[map]`, `[costmap]` and
    /// `[sim]` sections apply.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write the whole report (every scene's goals, routes and rows) as JSON to this file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress lines on stderr.
    #[arg(long)]
    quiet: bool,
}

/// Success of one cost source on one class of goals.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ClassScore {
    /// Goals of the class.
    pub goals: usize,
    /// Goals reached.
    pub reached: usize,
    /// `reached / goals` (0 without goals).
    pub rate: f64,
    /// Wilson score interval of the rate at 95 % (z = 1.96).
    pub ci95: [f64; 2],
    /// Collisions per goal (every contact that stopped the robot: rigid objects, dense NTR
    /// vegetation, slopes).
    pub collisions_per_goal: f64,
    /// Collisions with rigid (opaque) objects per goal.
    pub rigid_collisions_per_goal: f64,
    /// Sim time with the robot's motion refused per goal, seconds.
    pub blocked_s_per_goal: f64,
    /// Mean, over the reached goals whose leg the robot drove from its start (the scene's
    /// start or the previous goal, reached), of the distance driven over the ground truth's
    /// shortest traversable route of the leg (`null` when there is none).
    pub route_ratio: Option<f64>,
}

/// One cost source's collisions, counted two ways.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CollisionTally {
    /// By what stopped the robot (`trunk`, `bush`, …, `slope`).
    pub by_hit: std::collections::BTreeMap<String, usize>,
    /// By what the navigation grid held at the contact (`traversable`: the cost source rated
    /// it passable; `unknown`; `lethal`: known, driven into all the same; `bumped`).
    pub by_belief: std::collections::BTreeMap<String, usize>,
}

/// The benchmark's summary line.
#[derive(Clone, Debug, Serialize)]
pub struct NavBenchSummary {
    /// Scenes driven (preset and seed).
    pub scenes: Vec<String>,
    /// Scenes left out because they do not hold `--goals` goals under the nav config's
    /// spacing and clearance (with the reason).
    pub skipped: Vec<String>,
    /// Goals per class (`vegetation_blocked`, `open`, `unreachable`) and in all.
    pub goals: std::collections::BTreeMap<String, usize>,
    /// Per cost source (`learned`, `geometric`): per class and `all`.
    pub sources: std::collections::BTreeMap<String, std::collections::BTreeMap<String, ClassScore>>,
    /// Per cost source: its collisions counted by what stopped the robot and by what the
    /// navigation grid held there.
    pub collisions: std::collections::BTreeMap<String, CollisionTally>,
    /// Wall time, seconds.
    pub wall_s: f64,
}

/// The full report written by `--out`.
#[derive(Serialize)]
struct NavBenchReport<'a> {
    summary: &'a NavBenchSummary,
    runs: Vec<SceneRun>,
}

#[derive(Serialize)]
struct SceneRun {
    scene: String,
    report: NavReport,
}

/// The Wilson score interval of `k` successes in `n` trials at `z` standard deviations.
pub fn wilson(k: usize, n: usize, z: f64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// What one cost source did on one class of goals: goals, reached, collisions, and the route
/// ratios of the reached goals.
#[derive(Default)]
struct Tally {
    goals: usize,
    reached: usize,
    collisions: usize,
    rigid_collisions: usize,
    blocked_s: f64,
    ratios: Vec<f64>,
}

/// Scores per source and class over the reports.
fn summarise(runs: &[SceneRun], skipped: Vec<String>, wall_s: f64) -> NavBenchSummary {
    use std::collections::BTreeMap;
    let mut goals: BTreeMap<String, usize> = BTreeMap::new();
    let mut acc: BTreeMap<(String, String), Tally> = BTreeMap::new();
    let mut collisions: BTreeMap<String, CollisionTally> = BTreeMap::new();
    for run in runs {
        for leg in &run.report.legs {
            *goals.entry(leg.kind.name().into()).or_default() += 1;
            *goals.entry("all".into()).or_default() += 1;
        }
        for source in &run.report.sources {
            // The leg's route is the robot's only when it started where the leg starts: at the
            // scene's start or at the previous goal, reached.
            let mut on_leg = true;
            let tally = collisions.entry(source.source.clone()).or_default();
            for e in source.goals.iter().flat_map(|g| &g.collision_events) {
                *tally.by_hit.entry(e.hit.clone()).or_default() += 1;
                *tally.by_belief.entry(e.belief.name().into()).or_default() += 1;
            }
            for (row, leg) in source.goals.iter().zip(&run.report.legs) {
                for class in [leg.kind.name(), "all"] {
                    let e = acc
                        .entry((source.source.clone(), class.to_string()))
                        .or_default();
                    e.goals += 1;
                    e.reached += usize::from(row.success);
                    e.collisions += row.collisions;
                    e.rigid_collisions += row.rigid_collisions;
                    e.blocked_s += row.blocked_s;
                    if let (true, true, Some(t)) = (on_leg, row.success, leg.traversable_m) {
                        e.ratios.push(row.distance_m / t.max(1e-9));
                    }
                }
                on_leg = row.success;
            }
        }
    }
    let mut sources: BTreeMap<String, BTreeMap<String, ClassScore>> = BTreeMap::new();
    for ((source, class), t) in acc {
        let (n, k, ratios) = (t.goals, t.reached, t.ratios);
        let per_goal = |v: f64| if n > 0 { v / n as f64 } else { 0.0 };
        sources.entry(source).or_default().insert(
            class,
            ClassScore {
                goals: n,
                reached: k,
                rate: if n > 0 { k as f64 / n as f64 } else { 0.0 },
                ci95: wilson(k, n, 1.96),
                collisions_per_goal: per_goal(t.collisions as f64),
                rigid_collisions_per_goal: per_goal(t.rigid_collisions as f64),
                blocked_s_per_goal: per_goal(t.blocked_s),
                route_ratio: (!ratios.is_empty())
                    .then(|| ratios.iter().sum::<f64>() / ratios.len() as f64),
            },
        );
    }
    NavBenchSummary {
        scenes: runs.iter().map(|r| r.scene.clone()).collect(),
        skipped,
        goals,
        sources,
        collisions,
        wall_s,
    }
}

/// Runs `bench nav`.
pub fn cmd_bench_nav(a: &BenchNavArgs) -> Result<()> {
    let wall = Instant::now();
    if a.seeds.is_empty() || a.scenes.is_empty() {
        bail!("--scenes and --seeds: need at least one of each");
    }
    if a.goals == 0 {
        bail!("--goals 0: need at least one goal per scene");
    }
    if let Some(out) = &a.out
        && out.is_dir()
    {
        bail!(
            "--out {}: is a directory; expected a JSON file",
            out.display()
        );
    }
    let mut config = RunConfig::load(a.config.as_deref())?;
    if let Some(w) = a.world {
        config.sim.world = w;
    }
    if let Some(s) = a.world_seed {
        config.sim.world_seed = s;
    }
    let mut nav = config.nav.clone();
    nav.goals = a.goals;
    let estimator = match &a.model {
        Some(dir) => {
            super::check_input_dir(dir, "--model", "model directory")?;
            let model = Ensemble::load(dir, &default_cpu_device())
                .with_context(|| format!("--model {}", dir.display()))?;
            let names = model
                .members
                .first()
                .map(|m| m.feature_names.clone())
                .unwrap_or_default();
            let set = feature_set_of(&names, dir)?;
            Some(Estimator::new(Arc::new(model), set)?)
        }
        None => {
            nav.learned = false;
            None
        }
    };
    if !nav.geometric && estimator.is_none() {
        bail!("nothing to drive: no --model and nav.geometric = false");
    }
    nav.validate()?;
    let quiet = a.quiet;
    let say = |m: &str| {
        if !quiet {
            eprintln!("{m}");
        }
    };
    // The scenes that hold the goals, in order.
    let mut work = Vec::new();
    let mut skipped = Vec::new();
    for &scene in &a.scenes {
        for &seed in &a.seeds {
            let sim = config.training_sim(scene, seed, 1.0);
            let name = format!("{} seed {seed}", sim.scene.preset.name());
            let generated =
                forest_sim::Scene::generate(&sim.scene).with_context(|| format!("scene {name}"))?;
            let b = &sim.robot.robot_box;
            let height = b.max.z - b.min.z;
            if let Err(e) = sample_goals(&generated, &nav, height, nav.seed.wrapping_add(seed)) {
                say(&format!("scene {name} skipped: {e:#}"));
                skipped.push(format!("{name}: {e:#}"));
                continue;
            }
            let setup = NavSetup {
                sim,
                scene: Arc::new(generated),
                map: config.map.clone(),
                costmap: config.costmap.clone(),
            };
            work.push((name, seed, setup));
        }
    }
    // Scenes are independent: they run side by side on the thread pool (`--threads`), each
    // with its own simulator, map and grid, and come back in order, so the result does not
    // depend on which finishes first.
    let runs = work
        .into_par_iter()
        .map(|(name, seed, setup)| {
            let tagged = |m: &str| say(&format!("[{name}] {m}"));
            let report = navigate(
                &setup,
                estimator.as_ref(),
                &nav,
                nav.seed.wrapping_add(seed),
                &tagged,
            )
            .with_context(|| format!("scene {name}"))?;
            let kinds: Vec<&str> = report.legs.iter().map(|l| l.kind.name()).collect();
            tagged(&format!("goals: {}", kinds.join(", ")));
            Ok(SceneRun {
                scene: name,
                report,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    if runs.is_empty() {
        bail!(
            "no scene held --goals {} goals: {}",
            a.goals,
            skipped.join("; ")
        );
    }
    let summary = summarise(&runs, skipped, wall.elapsed().as_secs_f64());
    if let Some(out) = &a.out {
        let text = serde_json::to_string_pretty(&NavBenchReport {
            summary: &summary,
            runs,
        })?;
        trav_pipeline::durable::write_atomic(out, text.as_bytes())?;
    }
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::wilson;

    /// Against the closed form's known values (Wilson 1927; e.g. 0 of 10 → [0, 0.2775],
    /// 5 of 10 → [0.2366, 0.7634], 10 of 10 → [0.7225, 1]).
    #[test]
    fn wilson_intervals_match_published_values() {
        let close =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-4 && (a[1] - b[1]).abs() < 1e-4;
        assert!(
            close(wilson(0, 10, 1.96), [0.0, 0.2775]),
            "{:?}",
            wilson(0, 10, 1.96)
        );
        assert!(
            close(wilson(5, 10, 1.96), [0.2366, 0.7634]),
            "{:?}",
            wilson(5, 10, 1.96)
        );
        assert!(
            close(wilson(10, 10, 1.96), [0.7225, 1.0]),
            "{:?}",
            wilson(10, 10, 1.96)
        );
        assert_eq!(wilson(0, 0, 1.96), [0.0, 1.0]);
    }
}
