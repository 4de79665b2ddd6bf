//! One VLP-16 sweep (28 800 rays) through a generated scene, per preset.
// criterion_group! generates an undocumented function.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use forest_sim::{ScenePreset, SimConfig, Simulator};

fn sweep(c: &mut Criterion) {
    for preset in ScenePreset::ALL {
        let mut sim = Simulator::new(SimConfig::new(preset, 1, 1.0)).expect("valid preset");
        c.bench_function(&format!("sweep_{}", preset.name()), |b| {
            b.iter(|| std::hint::black_box(sim.step().sweep.points.len()))
        });
    }
}

criterion_group!(benches, sweep);
criterion_main!(benches);
