//! `bench unet`: one UNet training step on a batch of cubes and one inference on a map, on the
//! CPU or the `--device`: the figures to put beside the CPU's when a GPU is at hand.

use std::time::Instant;

use anyhow::{Result, bail};
use clap::Args;
use serde::Serialize;
use trav_net::{
    AugmentConfig, Sample, StandardScaler, TrainConfig, Trainer, TravModel, TravNetConfig,
};

use super::{DeviceArg, open_device};

/// Input features of the benchmarked network (the `ohm` set's width).
const FEATURES: usize = 12;

/// `bench unet`.
#[derive(Args, Debug)]
pub struct BenchUnetArgs {
    /// Cubes in the training batch.
    #[arg(long, default_value_t = 64)]
    cubes: usize,
    /// Side of a cube's two-layer ground sheet, voxels (a cube holds 2·side² voxels).
    #[arg(long, default_value_t = 16)]
    side: usize,
    /// Side of the inference map's two-layer sheet, voxels (2·side² voxels).
    #[arg(long, default_value_t = 224)]
    map_side: usize,
    /// Base width C of the UNet (8 online, 16 offline).
    #[arg(long, default_value_t = 8)]
    base_width: usize,
    /// Timed repetitions of each measure (the median is reported, after one warm-up).
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// Where the network runs: `cpu`, or `wgpu` / `cuda` in a build with that feature.
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
}

/// The JSON line of `bench unet` (median milliseconds).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UnetBenchReport {
    /// Where the network ran (`cpu (flex)`, `wgpu (ADAPTER)`).
    pub device: String,
    /// Base width C.
    pub base_width: usize,
    /// Cubes in the training batch.
    pub cubes: usize,
    /// Voxels in the training batch.
    pub train_voxels: usize,
    /// One training step (forward, backward, Adam) on the batch, loss read back.
    pub train_step_ms: f64,
    /// Voxels of the inference map.
    pub map_voxels: usize,
    /// p(TR) of every voxel of the map, read back.
    pub inference_ms: f64,
}

/// A two-layer sheet of `side`² columns over a sine ground, `FEATURES` deterministic features
/// per voxel, every voxel labelled (alternating classes).
fn sheet(seed: usize, side: usize) -> Sample {
    let mut coords = Vec::with_capacity(2 * side * side);
    let side = i32::try_from(side).unwrap_or(i32::MAX);
    let phase = i32::try_from(seed % 1024).unwrap_or(0);
    for x in 0..side {
        for y in 0..side {
            let z = ((x + phase) as f32 / 4.0).sin().round() as i32;
            coords.push([x, y, z]);
            coords.push([x, y, z + 1]);
        }
    }
    let n = coords.len();
    Sample {
        features: (0..n * FEATURES)
            .map(|i| ((i * 7 + seed) % 11) as f32)
            .collect(),
        n_features: FEATURES,
        labels: (0..n).map(|i| (i % 2) as f32).collect(),
        mask: vec![true; n],
        coords,
    }
}

fn median_ms(reps: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?;
    let mut t = Vec::with_capacity(reps);
    for _ in 0..reps {
        let s = Instant::now();
        f()?;
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(f64::total_cmp);
    Ok(t[t.len() / 2])
}

/// Times a training step of the UNet of width `a.base_width` on `a.cubes` cubes and its
/// inference on one map, on `a.device`.
///
/// # Errors
/// A count of 0; a device this build or machine lacks; the network's own errors.
pub fn bench_unet(a: &BenchUnetArgs) -> Result<UnetBenchReport> {
    if a.cubes == 0 || a.side == 0 || a.map_side == 0 || a.base_width == 0 || a.reps == 0 {
        bail!(
            "bench unet: --cubes, --side, --map-side, --base-width and --reps must be positive (got {}, {}, {}, {}, {})",
            a.cubes,
            a.side,
            a.map_side,
            a.base_width,
            a.reps
        );
    }
    let (device, device_name) = open_device(a.device)?;
    let net = TravNetConfig::new()
        .with_in_features(FEATURES)
        .with_base_width(a.base_width);
    let samples: Vec<Sample> = (0..a.cubes).map(|i| sheet(i, a.side)).collect();
    let refs: Vec<&Sample> = samples.iter().collect();
    let scaler = StandardScaler::fit(refs.iter().copied(), FEATURES)?;
    let train = TrainConfig {
        augment: AugmentConfig::disabled(),
        ..TrainConfig::default()
    };
    let lr = train.lr;
    let mut trainer = Trainer::new(net.try_init(&device)?, net.clone(), scaler, train, &device)?;
    let train_step_ms = median_ms(a.reps, || {
        trainer.step(&refs, lr)?;
        Ok(())
    })?;
    let names: Vec<String> = (0..FEATURES).map(|i| format!("f{i}")).collect();
    let model = TravModel::untrained(net, names, &device)?;
    let map = sheet(0, a.map_side);
    let inference_ms = median_ms(a.reps, || {
        model.predict(&map.coords, &map.features)?;
        Ok(())
    })?;
    Ok(UnetBenchReport {
        device: device_name,
        base_width: a.base_width,
        cubes: a.cubes,
        train_voxels: samples.iter().map(Sample::len).sum(),
        train_step_ms,
        map_voxels: map.len(),
        inference_ms,
    })
}

/// Runs `bench unet`: prints the report as one JSON line.
pub fn cmd_bench_unet(a: &BenchUnetArgs) -> Result<()> {
    println!("{}", serde_json::to_string(&bench_unet(a)?)?);
    Ok(())
}
