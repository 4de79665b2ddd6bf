//! Rays per second of `VoxelMap::integrate` on VLP-16-like sweeps (28,800 columns × beams) of a
//! synthetic forest at 0.1 m, rays truncated at 10 m: occupancy only and all layers, 1 and 2
//! threads. Each iteration integrates 4 sweeps from different poses into a fresh map.

#![allow(missing_docs)] // criterion_group! generates undocumented functions.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use voxmap::na::Point3;
use voxmap::{LayerConfig, Ray, VoxMapConfig, VoxelMap};

#[path = "../tests/fixtures/sweep.rs"]
mod sweep;

fn sweeps() -> Vec<Vec<Ray>> {
    let trunks = sweep::trunks(7);
    (0..4)
        .map(|i| {
            sweep::sweep(
                Point3::new(0.3 * i as f64, 0.1 * i as f64, 0.8),
                0.4 * i as f64,
                &trunks,
            )
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let sweeps = sweeps();
    let rays: usize = sweeps.iter().map(Vec::len).sum();
    let mut group = c.benchmark_group("integrate");
    group.throughput(Throughput::Elements(rays as u64));
    group.sample_size(10);
    for (name, layers) in [
        ("occupancy", LayerConfig::occupancy_only()),
        ("all_layers", LayerConfig::all()),
    ] {
        for threads in [1, 2] {
            let config = VoxMapConfig {
                layers,
                threads,
                local_half_extents: None,
                ..VoxMapConfig::default()
            };
            group.bench_function(format!("{name}/threads_{threads}"), |b| {
                b.iter(|| {
                    let mut map = VoxelMap::new(config.clone()).expect("valid config");
                    for s in &sweeps {
                        map.integrate(s);
                    }
                    map
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
