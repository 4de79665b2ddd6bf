//! Statistics per preset: points per sweep, second returns, label balance, collisions per
//! minute of operator driving, and simulation speed.
//!
//! `cargo run --release -p forest-sim --example stats -- [SECONDS] [SEED]`

use std::time::Instant;

use forest_sim::{CollisionState, Scene, ScenePreset, SimConfig, Simulator};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seconds: f64 = args.next().map_or(Ok(120.0), |s| s.parse())?;
    let seed: u64 = args.next().map_or(Ok(1), |s| s.parse())?;
    println!(
        "| preset | objects | points/sweep | 2nd returns | TR voxels | NTR voxels | NTR share | collisions/min | bumps/min | sweeps/s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for preset in ScenePreset::ALL {
        let config = SimConfig::new(preset, seed, seconds / 60.0);
        let scene = Scene::generate(&config.scene)?;
        let truth = scene.ground_truth(config.label_resolution)?;
        let (tr, ntr) = truth.class_counts();
        let mut sim = Simulator::with_scene(config, std::sync::Arc::new(scene))?;
        let steps = (seconds * 10.0).round() as usize;
        let (mut points, mut second, mut events) = (0usize, 0usize, 0usize);
        let mut was = false;
        let start = Instant::now();
        for _ in 0..steps {
            let step = sim.step();
            points += step.sweep.points.len();
            second += step.sweep.second_returns();
            let now = step.pose.collision == CollisionState::Collision;
            if now && !was {
                events += 1;
            }
            was = now;
        }
        let elapsed = start.elapsed().as_secs_f64();
        let minutes = seconds / 60.0;
        println!(
            "| {} | {} | {:.0} | {:.1} % | {} | {} | {:.1} % | {:.2} | {:.2} | {:.1} |",
            preset.name(),
            sim.scene().objects().len(),
            points as f64 / steps as f64,
            100.0 * second as f64 / points.max(1) as f64,
            tr,
            ntr,
            100.0 * ntr as f64 / (tr + ntr).max(1) as f64,
            events as f64 / minutes,
            sim.operator_bumps() as f64 / minutes,
            steps as f64 / elapsed,
        );
    }
    Ok(())
}
