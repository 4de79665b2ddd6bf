//! `bench strategies`: the paper's four strategies (BM0/BM1 × CA0/CA1) on the same data, over
//! several training seeds, as one table (the paper's Table of online strategies: mean and
//! spread of the held-out MCC).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use trav_net::{CycleMode, InitSource, Strategy};

use super::run::{RunArgs, cmd_run};

/// `bench strategies`.
#[derive(Args, Debug)]
pub struct StrategiesArgs {
    /// Training seeds, comma-separated (each seed's data is the same for every strategy).
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    seeds: Vec<u64>,
    /// The run's flags (scene, minutes, world, test set, config, …); bm1-* start from
    /// `--base-model`, else from the built-in base model; `--out` is the root of the runs
    /// (`OUT/seed-S/bmX-caY/`) and of `OUT/strategies.json`.
    #[command(flatten)]
    run: RunArgs,
}

/// One run of the table.
#[derive(Clone, Debug, Serialize)]
struct StrategyRun {
    strategy: String,
    seed: u64,
    mcc: f64,
    f1: f64,
    /// Held-out MCC of every scored training cycle.
    cycles: Vec<f64>,
    out: PathBuf,
}

/// One row of the table.
#[derive(Clone, Debug, Serialize)]
struct StrategyRow {
    strategy: String,
    runs: usize,
    mcc_mean: f64,
    /// Sample standard deviation over seeds (0 for one run).
    mcc_std: f64,
    mcc_min: f64,
    mcc_max: f64,
    f1_mean: f64,
}

/// Mean and sample standard deviation.
fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n.max(1.0);
    if v.len() < 2 {
        return (mean, 0.0);
    }
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// The four strategies, in the paper's order.
fn strategies() -> [Strategy; 4] {
    let s = |init, mode| Strategy { init, mode };
    [
        s(InitSource::Random, CycleMode::Restart),
        s(InitSource::Random, CycleMode::Continue),
        s(InitSource::Base, CycleMode::Restart),
        s(InitSource::Base, CycleMode::Continue),
    ]
}

/// Runs `bench strategies`.
pub fn cmd_strategies(a: &StrategiesArgs) -> Result<()> {
    if a.seeds.is_empty() {
        bail!("--seeds: give at least one seed");
    }
    if a.run.base_model.is_none() {
        // Before any run: bm1-* would fail after the bm0 runs.
        let config = crate::config::RunConfig::load(a.run.config.as_deref())?;
        if let Err(why) = super::builtin_fits(&config) {
            bail!(
                "the built-in base model does not fit this configuration ({why}); the bm1-* \
                 strategies need one: give it with --base-model DIR"
            );
        }
    }
    if a.run.strategy.is_some() || a.run.resume {
        bail!("--strategy / --resume: bench strategies runs every strategy from the start");
    }
    if a.run.seed != 0 {
        bail!(
            "--seed {}: bench strategies trains on every seed of --seeds",
            a.run.seed
        );
    }
    if a.run.no_test {
        bail!("--no-test: bench strategies compares the strategies' held-out scores");
    }
    let root = a.run.out.clone();
    std::fs::create_dir_all(&root)
        .with_context(|| format!("{}: cannot create the output directory", root.display()))?;
    let mut runs = Vec::new();
    for &seed in &a.seeds {
        for strategy in strategies() {
            let out = root.join(format!("seed-{seed}")).join(strategy.to_string());
            let mut run = a.run.clone();
            run.seed = seed;
            run.strategy = Some(strategy);
            run.out = out.clone();
            if !run.quiet {
                eprintln!("== {strategy}, seed {seed} -> {}", out.display());
            }
            cmd_run(&run).with_context(|| format!("{strategy} seed {seed}"))?;
            let path = out.join("report.json");
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            let v: serde_json::Value = serde_json::from_str(&text)
                .with_context(|| format!("{}: not JSON", path.display()))?;
            let number = |x: &serde_json::Value| x.as_f64().unwrap_or(f64::NAN);
            runs.push(StrategyRun {
                strategy: strategy.to_string(),
                seed,
                mcc: number(&v["final"]["mcc"]),
                f1: number(&v["final"]["f1"]),
                cycles: v["cycles"]
                    .as_array()
                    .map(|c| c.iter().filter_map(|c| c["mcc"].as_f64()).collect())
                    .unwrap_or_default(),
                out,
            });
        }
    }
    let rows: Vec<StrategyRow> = strategies()
        .iter()
        .map(|s| {
            let name = s.to_string();
            let of: Vec<&StrategyRun> = runs.iter().filter(|r| r.strategy == name).collect();
            let mcc: Vec<f64> = of.iter().map(|r| r.mcc).collect();
            let f1: Vec<f64> = of.iter().map(|r| r.f1).collect();
            let (mcc_mean, mcc_std) = mean_std(&mcc);
            StrategyRow {
                strategy: name,
                runs: of.len(),
                mcc_mean,
                mcc_std,
                mcc_min: mcc.iter().copied().fold(f64::INFINITY, f64::min),
                mcc_max: mcc.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                f1_mean: mean_std(&f1).0,
            }
        })
        .collect();
    let report = serde_json::json!({ "seeds": a.seeds, "rows": rows, "runs": runs });
    let path = root.join("strategies.json");
    std::fs::write(&path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("{}: cannot write", path.display()))?;
    println!("| strategy | runs | held-out MCC mean ± std | min | max | F1 mean |");
    println!("|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {:.3} ± {:.3} | {:.3} | {:.3} | {:.3} |",
            r.strategy, r.runs, r.mcc_mean, r.mcc_std, r.mcc_min, r.mcc_max, r.f1_mean
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sample_std_match_the_formula() {
        let (m, s) = mean_std(&[0.5, 0.7, 0.9]);
        assert!((m - 0.7).abs() < 1e-12);
        // sqrt(((0.2)^2 + 0 + (0.2)^2) / 2) = 0.2
        assert!((s - 0.2).abs() < 1e-12);
        assert_eq!(mean_std(&[0.4]), (0.4, 0.0));
    }

    #[test]
    fn the_four_strategies_in_the_papers_order() {
        let names: Vec<String> = strategies().iter().map(ToString::to_string).collect();
        assert_eq!(names, ["bm0-ca0", "bm0-ca1", "bm1-ca0", "bm1-ca1"]);
    }
}
