//! UNet training step on a batch of cubes and inference on a large map.
#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use trav_net::{
    AugmentConfig, Sample, StandardScaler, TrainConfig, Trainer, TravModel, TravNetConfig,
    default_cpu_device,
};

fn cube(seed: i32, side: i32) -> Sample {
    let mut coords = Vec::new();
    for x in 0..side {
        for y in 0..side {
            let z = ((x + seed) as f32 / 4.0).sin().round() as i32;
            coords.push([x, y, z]);
            coords.push([x, y, z + 1]);
        }
    }
    let n = coords.len();
    Sample {
        features: (0..n * 12)
            .map(|i| ((i * 7 + seed as usize) % 11) as f32)
            .collect(),
        n_features: 12,
        labels: (0..n).map(|i| (i % 2) as f32).collect(),
        mask: vec![true; n],
        coords,
    }
}

fn bench(c: &mut Criterion) {
    let device = default_cpu_device();
    let names: Vec<String> = (0..12).map(|i| format!("f{i}")).collect();
    let net_cfg = TravNetConfig::new();
    let samples: Vec<Sample> = (0..64).map(|i| cube(i, 16)).collect();
    let refs: Vec<&Sample> = samples.iter().collect();
    let scaler = StandardScaler::fit(refs.iter().copied(), 12).unwrap();
    let train = TrainConfig {
        augment: AugmentConfig::disabled(),
        ..TrainConfig::default()
    };
    let mut trainer = Trainer::new(
        net_cfg.try_init(&device).unwrap(),
        net_cfg.clone(),
        scaler,
        train,
        &device,
    )
    .unwrap();
    let mut g = c.benchmark_group("unet");
    g.sample_size(10);
    g.bench_function("train_step_64_cubes_512_voxels_c8", |b| {
        b.iter(|| trainer.step(&refs, 5e-4).unwrap())
    });
    let model = TravModel::untrained(net_cfg, names, &device).unwrap();
    let side = 224; // 2 layers of 224² ≈ 100k voxels
    let map = cube(0, side);
    g.bench_function("inference_100k_voxels_c8", |b| {
        b.iter(|| model.predict(&map.coords, &map.features).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
