//! `trav-pipeline`: the online-adaptive traversability pipeline and its tools.
//!
//! The command line is the contract of DESIGN.md §7. Every command exits 0 on success; on bad
//! input it prints one line `error: …` naming the file and the problem and exits 2.

mod cmd;
mod config;
mod nav;
mod report;

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// The online-adaptive, lidar-only traversability pipeline.
#[derive(Parser, Debug)]
#[command(name = "trav-pipeline", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The online-adaptive pipeline: map, self-label, learn and evaluate while the robot drives.
    Run(Box<cmd::run::RunArgs>),
    /// Simulate operator-guided data collection and write a recording (DESIGN.md §5).
    Simulate(cmd::simulate::SimulateArgs),
    /// Map a whole recording into one voxel feature CSV (DESIGN.md §6).
    Map(cmd::map::MapArgs),
    /// Train a model offline from labelled voxel CSVs.
    Train(cmd::learn::TrainArgs),
    /// Train a base model for `run --base-model` on simulated worlds of the `varied` family
    /// (simulate, map with ground-truth labels, train: one command).
    BaseModel(cmd::base_model::BaseModelArgs),
    /// Score a model on a labelled voxel CSV; prints JSON {mcc, f1, n}.
    Eval(cmd::learn::EvalArgs),
    /// p(TR) of every voxel of a map (voxel CSV or recording) from a model: a TE cloud.
    Predict(cmd::predict::PredictArgs),
    /// Build costmap files from a TE cloud CSV (x,y,z,prob).
    Costmap(cmd::costmap::CostmapArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCommand),
}

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// Integrate every sweep of a recording into one map and time the integration only.
    Map(cmd::map::BenchMapArgs),
    /// Time one submanifold 3×3×3 convolution, forward and forward + backward.
    Conv(cmd::bench_conv::BenchConvArgs),
    /// The four online strategies (bm0/bm1 × ca0/ca1) on the same data over several seeds:
    /// the held-out MCC table (mean ± std), `OUT/strategies.json`.
    Strategies(Box<cmd::strategies::StrategiesArgs>),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                e.exit();
            }
            // One line: clap's first line, without the usage block.
            let text = e.to_string();
            let first = text
                .lines()
                .next()
                .unwrap_or("invalid arguments")
                .trim_start_matches("error: ");
            eprintln!("error: {first} (see --help)");
            return ExitCode::from(2);
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let msg = format!("{e:#}").replace('\n', " ");
            eprintln!("error: {msg}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(a) => cmd::run::cmd_run(&a),
        Command::Simulate(a) => cmd::simulate::cmd_simulate(&a),
        Command::Map(a) => cmd::map::cmd_map(&a),
        Command::Train(a) => cmd::learn::cmd_train(&a),
        Command::BaseModel(a) => cmd::base_model::cmd_base_model(&a),
        Command::Eval(a) => cmd::learn::cmd_eval(&a),
        Command::Predict(a) => cmd::predict::cmd_predict(&a),
        Command::Costmap(a) => cmd::costmap::cmd_costmap(&a),
        Command::Bench(BenchCommand::Map(a)) => cmd::map::cmd_bench_map(&a),
        Command::Bench(BenchCommand::Conv(a)) => cmd::bench_conv::cmd_bench_conv(&a),
        Command::Bench(BenchCommand::Strategies(a)) => cmd::strategies::cmd_strategies(&a),
    }
}
