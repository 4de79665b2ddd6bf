//! `trav-pipeline`: the online-adaptive traversability pipeline and its tools.
//!
//! The command line contract is docs/reference/cli.md. Every command exits 0 on success; on bad
//! input it prints one line `error: …` naming the file and the problem and exits 2.

mod cmd;
mod config;
mod nav;
mod report;

use std::process::ExitCode;

use anyhow::Result;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

/// The online-adaptive, lidar-only traversability pipeline.
///
/// Reference of every command, file format and config key: docs/reference/ in the repository
/// (cli.md, recording.md, bags.md, voxel-csv.md, outputs.md, config.md).
#[derive(Parser, Debug)]
#[command(name = "trav-pipeline", version, about)]
struct Cli {
    /// Worker threads of every parallel stage (mapping, ray casting, training); 0 = all cores.
    #[arg(long, global = true, default_value_t = 0)]
    threads: usize,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The online-adaptive pipeline: map, self-label, learn and evaluate while the robot drives.
    Run(Box<cmd::run::RunArgs>),
    /// Simulate operator-guided data collection and write a recording (docs/reference/recording.md).
    Simulate(cmd::simulate::SimulateArgs),
    /// Map a whole recording into one voxel feature CSV (docs/reference/voxel-csv.md).
    Map(cmd::map::MapArgs),
    /// Train a model offline from labelled voxel CSVs.
    Train(cmd::learn::TrainArgs),
    /// Train a base model for `run --base-model` on simulated worlds (`varied` by default;
    /// simulate, map with ground-truth labels, train: one command).
    BaseModel(cmd::base_model::BaseModelArgs),
    /// Score a model on a labelled voxel CSV; prints JSON {mcc, f1, f1_class, n, threshold,
    /// confusion}.
    Eval(cmd::learn::EvalArgs),
    /// p(TR) of every voxel of a map (voxel CSV or recording) from a model: a TE cloud.
    Predict(cmd::predict::PredictArgs),
    /// Build costmap files from a TE cloud CSV (x,y,z,prob).
    Costmap(cmd::costmap::CostmapArgs),
    /// Print the default configuration (TOML, commented, with units) of `run` / `simulate` /
    /// `base-model` / `bench strategies` (`config`) or of `costmap` (`config costmap`);
    /// docs/reference/config.md.
    Config(cmd::config::ConfigArgs),
    /// ROS 2 bags (MCAP): `bag info FILE` (docs/reference/bags.md).
    #[command(subcommand)]
    Bag(BagCommand),
    /// The pipeline as a live ROS 2 node over DDS: clouds, tf and collision flags in; costmap,
    /// TE cloud and status out; SIGINT / SIGTERM saves the graph and the model and exits 0
    /// (docs/reference/node.md; feature `ros2-node`).
    #[cfg(feature = "ros2-node")]
    Node(Box<cmd::node::NodeArgs>),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCommand),
}

#[derive(Subcommand, Debug)]
enum BagCommand {
    /// Topics, types, message counts, time span and tf tree of a ROS 2 bag, and what `run
    /// --bag` reads from it; exits 2 when a topic or frame the pipeline needs is missing.
    Info(cmd::bag::BagInfoArgs),
}

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// Integrate every sweep of a recording into one map and time the integration only.
    Map(cmd::map::BenchMapArgs),
    /// Time one submanifold 3×3×3 convolution, forward and forward + backward.
    Conv(cmd::bench_conv::BenchConvArgs),
    /// Time one UNet training step on a batch of cubes and one inference on a map, on the CPU
    /// or `--device`.
    Unet(cmd::bench_unet::BenchUnetArgs),
    /// The four online strategies (bm0/bm1 × ca0/ca1) on the same data over several seeds:
    /// the held-out MCC table (mean ± std), `OUT/strategies.json`.
    Strategies(Box<cmd::strategies::StrategiesArgs>),
    /// Navigation benchmark: a model (once loaded) and the geometric baseline drive the same
    /// goals on held-out scenes; success per ground-truth class of goal (vegetation-blocked,
    /// open) with 95 % intervals, one JSON line (`--out FILE`: every goal).
    Nav(Box<cmd::bench_nav::BenchNavArgs>),
}

/// The command tree, with negative numbers accepted as values everywhere (`--minutes -1` is an
/// error about the value, not an unknown flag).
fn command() -> clap::Command {
    fn negatives(c: clap::Command) -> clap::Command {
        c.allow_negative_numbers(true).mut_subcommands(negatives)
    }
    negatives(Cli::command())
}

fn parse() -> std::result::Result<Cli, clap::Error> {
    let mut matches = command().try_get_matches()?;
    Cli::from_arg_matches_mut(&mut matches)
}

/// clap's error as one line: its message and hints (valid values, "a similar argument
/// exists"), without the usage block.
fn one_line_clap_error(e: &clap::Error) -> String {
    let text = e.to_string();
    let parts: Vec<&str> = text
        .lines()
        .map(str::trim)
        .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
        .filter(|l| !l.is_empty())
        .collect();
    let mut joined = String::new();
    for p in parts {
        if !joined.is_empty() {
            joined.push_str(if joined.ends_with(':') { " " } else { "; " });
        }
        joined.push_str(p);
    }
    let joined = joined.trim_start_matches("error: ");
    if joined.is_empty() {
        "invalid arguments".to_string()
    } else {
        joined.to_string()
    }
}

/// An error and its causes on one line, each cause once: a cause whose text an outer message
/// already contains (a path's I/O error repeated by its context) is not printed again, and a
/// cause that repeats the whole message so far (a context naming a path its cause names
/// too) replaces it.
fn one_line_error(e: &anyhow::Error) -> String {
    let mut msg = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        let text = text.trim();
        if text.is_empty() || msg.contains(text) {
            continue;
        }
        if !msg.is_empty() && text.starts_with(msg.as_str()) {
            msg = text.to_string();
            continue;
        }
        if !msg.is_empty() {
            msg.push_str(": ");
        }
        msg.push_str(text);
    }
    msg.replace('\n', " ")
}

fn main() -> ExitCode {
    let cli = match parse() {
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
            eprintln!("error: {} (see --help)", one_line_clap_error(&e));
            return ExitCode::from(2);
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line_error(&e));
            ExitCode::from(2)
        }
    }
}

/// Sizes rayon's global pool, which every parallel stage uses (the map's integration with
/// `threads = 0`, the simulator's ray casting, the network's kernels).
fn set_threads(threads: usize) -> Result<()> {
    if threads > 0 {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .map_err(|e| {
                anyhow::anyhow!("--threads {threads}: cannot build the thread pool: {e}")
            })?;
    }
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    set_threads(cli.threads)?;
    match cli.command {
        Command::Run(a) => cmd::run::cmd_run(&a),
        Command::Simulate(a) => cmd::simulate::cmd_simulate(&a),
        Command::Map(a) => cmd::map::cmd_map(&a),
        Command::Train(a) => cmd::learn::cmd_train(&a),
        Command::BaseModel(a) => cmd::base_model::cmd_base_model(&a),
        Command::Eval(a) => cmd::learn::cmd_eval(&a),
        Command::Predict(a) => cmd::predict::cmd_predict(&a),
        Command::Costmap(a) => cmd::costmap::cmd_costmap(&a),
        Command::Config(a) => cmd::config::cmd_config(&a),
        Command::Bag(BagCommand::Info(a)) => cmd::bag::cmd_bag_info(&a),
        #[cfg(feature = "ros2-node")]
        Command::Node(a) => cmd::node::run(&a),
        Command::Bench(BenchCommand::Map(a)) => cmd::map::cmd_bench_map(&a, cli.threads),
        Command::Bench(BenchCommand::Conv(a)) => cmd::bench_conv::cmd_bench_conv(&a, cli.threads),
        Command::Bench(BenchCommand::Unet(a)) => cmd::bench_unet::cmd_bench_unet(&a),
        Command::Bench(BenchCommand::Strategies(a)) => cmd::strategies::cmd_strategies(&a),
        Command::Bench(BenchCommand::Nav(a)) => cmd::bench_nav::cmd_bench_nav(&a),
    }
}
