//! Write a simulated recording (DESIGN.md §5), as `trav-pipeline simulate` does.
//!
//! `cargo run --release -p forest-sim --example record -- [SCENE] [SEED] [MINUTES] [OUT]`

use std::path::PathBuf;
use std::time::Instant;

use forest_sim::{ScenePreset, SimConfig, write_recording};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let preset: ScenePreset = args.next().as_deref().unwrap_or("dense").parse()?;
    let seed: u64 = args.next().map_or(Ok(1), |s| s.parse())?;
    let minutes: f64 = args.next().map_or(Ok(0.5), |s| s.parse())?;
    let out = PathBuf::from(args.next().unwrap_or_else(|| "rec".to_owned()));
    let start = Instant::now();
    let summary = write_recording(&SimConfig::new(preset, seed, minutes), &out)?;
    println!("{}", toml::to_string(&summary)?);
    println!(
        "wrote {} in {:.1} s",
        out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
