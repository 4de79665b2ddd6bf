//! `node`: the online-adaptive pipeline as a live ROS 2 node over DDS (feature `ros2-node`;
//! docs/reference/node.md).
//!
//! The node subscribes to the cloud, `/tf`, `/tf_static` and the collision topic of
//! `[node]`, runs the online session (front end on this thread, learner in the background)
//! and publishes the costmap, the TE cloud and a status text at `node.publish_rate_hz`.
//! SIGINT or SIGTERM: the step in flight completes, the session finishes (the last graph
//! cycle closes), the final costmap is published, the graph (`OUT/graph.og`) and the newest
//! model (`OUT/model`) are saved, and the process exits 0.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, anyhow};
use clap::Args;
use trav_net::{Ensemble, Strategy, TravModel, default_cpu_device};
use trav_pipeline::OnlineSession;
use trav_pipeline::ros::dds::Node;

use crate::config::RunConfig;

/// `node`.
#[derive(Args, Debug, Clone)]
pub struct NodeArgs {
    /// Parameters (TOML, the run's: `[node]` for topics, frames, QoS and rates, the other
    /// sections for the map, graph, learner and costmap; docs/reference/config.md).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The DDS domain (default: `ROS_DOMAIN_ID` when set, else `node.domain_id`).
    #[arg(long)]
    domain_id: Option<u16>,
    /// A pre-trained model to start from (strategies bm1-*; without it they start from the
    /// built-in base model); the costmap is published from
    /// the first cycle with data, not only after the first training cycle.
    #[arg(long)]
    base_model: Option<PathBuf>,
    /// BM × CA strategy: bm0-ca0, bm0-ca1, bm1-ca0, bm1-ca1 (default bm1-ca1: from
    /// --base-model, else from the built-in base model when it fits the configuration's
    /// features, network and voxel size, else bm0-ca1).
    #[arg(long, value_parser = parse_strategy)]
    strategy: Option<Strategy>,
    /// Output directory: the graph and resume state after every graph cycle, the model after
    /// every published one, and both at shutdown.
    #[arg(long, default_value = "out-node")]
    out: PathBuf,
    /// No progress output (the status topic has everything).
    #[arg(long)]
    quiet: bool,
}

fn parse_strategy(s: &str) -> std::result::Result<Strategy, String> {
    s.parse::<Strategy>().map_err(|e| e.to_string())
}

/// The domain: the flag, else `ROS_DOMAIN_ID`, else the config's.
fn domain_id(flag: Option<u16>, env: Option<String>, config: u16) -> Result<u16> {
    if let Some(d) = flag {
        return Ok(d);
    }
    match env.as_deref().map(str::trim) {
        Some(v) if !v.is_empty() => v
            .parse()
            .map_err(|_| anyhow!("ROS_DOMAIN_ID `{v}` is not a domain id (0–232)")),
        _ => Ok(config),
    }
}

/// Runs `node`.
pub fn run(a: &NodeArgs) -> Result<()> {
    let mut config = RunConfig::load(a.config.as_deref())?;
    config.node.domain_id = domain_id(
        a.domain_id,
        std::env::var("ROS_DOMAIN_ID").ok(),
        config.node.domain_id,
    )?;
    config.node.validate().map_err(|e| anyhow!(e))?;
    super::check_output_dir(&a.out, "--out")?;
    if let Some(dir) = &a.base_model {
        super::check_input_dir(dir, "--base-model", "model directory")?;
    }
    let device = default_cpu_device();
    let super::LearnerStart {
        names,
        base,
        fallback,
        ..
    } = super::learner_start(&mut config, a.strategy, a.base_model.as_deref(), &device)?;
    let strategy = config.online.strategy;
    let say = super::open_output(&a.out, a.quiet)?;
    if let Some(why) = fallback {
        say(&format!("note: {why}"));
    }

    let boxes = config.node.robot.unwrap_or_default();
    let mut session_config = config.session(boxes)?;
    session_config.reorder_window_s = config.node.reorder_window_s;
    session_config.checkpoint_dir = Some(a.out.clone());
    session_config.graph_memory_budget = config.memory.graph_budget(&a.out);
    let base_copy = base.clone();
    let mut session = OnlineSession::new(session_config, base)?;

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the SIGINT / SIGTERM handler")?;
    }
    let n = &config.node;
    let mut node = Node::new(n.clone())?;
    say(&format!(
        "node {} in DDS domain {}: {} {} {} {} → {} {} {} every {:.2} s (strategy {strategy}); \
         Ctrl-C or SIGTERM stops it",
        n.node_name,
        n.domain_id,
        n.resolve(&n.points_topic),
        n.resolve(&n.tf_topic),
        n.resolve(&n.tf_static_topic),
        if n.collision_topic.is_empty() {
            "(no collision topic)".to_string()
        } else {
            n.resolve(&n.collision_topic)
        },
        n.resolve(&n.costmap_topic),
        if n.te_cloud_topic.is_empty() {
            String::new()
        } else {
            n.resolve(&n.te_cloud_topic)
        },
        if n.status_topic.is_empty() {
            String::new()
        } else {
            n.resolve(&n.status_topic)
        },
        1.0 / n.publish_rate_hz
    ));
    let wall = Instant::now();
    node.run(&mut session, &stop)?;

    say("stopping: finishing the session (the last graph cycle, the learner's submissions)");
    let out = node.finish(&mut session)?;
    let graph_path = a.out.join("graph.og");
    session
        .graph()
        .save(&graph_path)
        .with_context(|| format!("{}", graph_path.display()))?;
    let model = match (session.latest_model(), base_copy) {
        (Some(m), _) => m,
        (None, Some(b)) => Arc::new(Ensemble { members: vec![b] }),
        (None, None) => {
            say("warning: no training cycle published a model; saving the untrained one");
            Arc::new(Ensemble {
                members: vec![TravModel::untrained(
                    config.online.net.clone(),
                    names.clone(),
                    &device,
                )?],
            })
        }
    };
    let model_dir = a.out.join("model");
    model
        .save(&model_dir)
        .with_context(|| format!("{}", model_dir.display()))?;
    let status_path = a.out.join("node_status.json");
    crate::report::write_atomic(
        &status_path,
        serde_json::to_string_pretty(&out.status_json)?.as_bytes(),
    )?;
    let stats = node.core().stats().clone();
    let summary = session.shutdown()?;
    say(&format!(
        "stopped after {:.1} s: {} clouds ({} sweeps, {} points), {} poses, {} graph cycles, \
         {} training cycles, {} costmaps; saved {} and {}",
        wall.elapsed().as_secs_f64(),
        stats.clouds,
        stats.sweeps,
        stats.points,
        stats.poses,
        summary.graph_cycles.len(),
        summary.training_cycles.len(),
        stats.costmaps,
        graph_path.display(),
        model_dir.display()
    ));
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_flag_wins_over_the_environment_and_the_config() {
        assert_eq!(domain_id(Some(7), Some("3".into()), 1).unwrap(), 7);
        assert_eq!(domain_id(None, Some(" 3 ".into()), 1).unwrap(), 3);
        assert_eq!(domain_id(None, Some(String::new()), 1).unwrap(), 1);
        assert_eq!(domain_id(None, None, 1).unwrap(), 1);
        assert!(domain_id(None, Some("x".into()), 1).is_err());
    }
}
