//! Integrates a generated VLP-16-like sweep of a synthetic forest and prints what it built.
//!
//! `cargo run --release -p voxmap --example integrate_sweep [-- occupancy|all [THREADS [SWEEPS]]]`

use std::time::Instant;

use voxmap::na::Point3;
use voxmap::{FeatureSet, LayerConfig, VoxMapConfig, VoxelMap};

#[path = "../tests/fixtures/sweep.rs"]
mod sweep;

fn main() -> Result<(), voxmap::VoxMapError> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let layers = match args.first().map(String::as_str) {
        Some("occupancy") => LayerConfig::occupancy_only(),
        _ => LayerConfig::all(),
    };
    let threads = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let n_sweeps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let trunks = sweep::trunks(7);
    let sweeps: Vec<_> = (0..n_sweeps)
        .map(|i| {
            sweep::sweep(
                Point3::new(0.3 * i as f64, 0.1 * i as f64, 0.8),
                0.4 * i as f64,
                &trunks,
            )
        })
        .collect();
    let mut map = VoxelMap::new(VoxMapConfig {
        layers,
        threads,
        ..VoxMapConfig::default()
    })?;
    map.set_center(&Point3::new(0.0, 0.0, 0.8));
    let t = Instant::now();
    let mut stats = voxmap::IntegrationStats::default();
    for rays in &sweeps {
        let s = map.integrate(rays);
        stats.rays += s.rays;
        stats.integrated += s.integrated;
        stats.truncated += s.truncated;
        stats.secondary += s.secondary;
        stats.voxel_updates += s.voxel_updates;
        stats.skipped_non_finite += s.skipped();
    }
    let secs = t.elapsed().as_secs_f64();
    let mem = map.memory();
    println!(
        "rays: {} (first returns {}, truncated at 10 m {}, secondary {}, skipped {})",
        stats.rays,
        stats.integrated,
        stats.truncated,
        stats.secondary,
        stats.skipped()
    );
    println!(
        "voxel updates: {} in {:.1} ms ({:.0} rays/s, {} threads)",
        stats.voxel_updates,
        secs * 1e3,
        stats.rays as f64 / secs,
        map.threads()
    );
    println!(
        "voxels: {}, chunks: {}, bytes: {} ({} layer bytes per voxel)",
        mem.voxels, mem.chunks, mem.bytes, mem.bytes_per_voxel
    );
    let occupied = map
        .voxels()
        .iter()
        .filter(|(_, v)| v.log_odds > 0.0)
        .count();
    println!("occupied voxels: {occupied}");
    let features = map.export_features(
        &Point3::new(-2.0, -2.0, -0.5),
        &Point3::new(2.0, 2.0, 1.0),
        &FeatureSet::occ_int_hm_mr(),
    );
    println!(
        "features around the sensor: {} voxels × {} ({})",
        features.rows(),
        features.features.len(),
        features.features.column_names().join(", ")
    );
    Ok(())
}
