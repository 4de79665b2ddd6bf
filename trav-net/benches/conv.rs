//! Submanifold conv forward+backward: generic burn path vs fast faer path.
#![allow(missing_docs, clippy::unwrap_used)]

use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use trav_net::burn::tensor::{Tensor, TensorData};
use trav_net::{
    CoordSet, DeviceKernelMap, Parallelism, fast_conv_backward, fast_conv_forward,
    fast_submanifold_conv, plane_coords, submanifold_conv,
};

fn bench(c: &mut Criterion) {
    let (n, cin, cout) = (5000, 16, 32);
    let set = Arc::new(CoordSet::new(plane_coords(n)).unwrap());
    let map = set.subm_map();
    let x: Vec<f32> = (0..n * cin)
        .map(|i| ((i % 17) as f32 - 8.0) * 0.1)
        .collect();
    let w: Vec<f32> = (0..27 * cin * cout)
        .map(|i| ((i % 13) as f32 - 6.0) * 0.01)
        .collect();
    let dy = vec![1.0f32; n * cout];
    let ad = trav_net::default_cpu_device().autodiff();
    let dmap = DeviceKernelMap::new(map.clone(), &ad);
    let mut g = c.benchmark_group("subm_conv_plane_5k_16_32_fwd_bwd");
    g.sample_size(10);
    g.bench_function("generic", |b| {
        b.iter(|| {
            let xa =
                Tensor::<2>::from_data(TensorData::new(x.clone(), [n, cin]), &ad).require_grad();
            let wa = Tensor::<3>::from_data(TensorData::new(w.clone(), [27, cin, cout]), &ad)
                .require_grad();
            let grads = submanifold_conv(xa.clone(), wa.clone(), &dmap)
                .sum()
                .backward();
            (
                xa.grad(&grads).map(|t| t.into_data()),
                wa.grad(&grads).map(|t| t.into_data()),
            )
        })
    });
    // The fast path through burn: tensors in, custom autodiff op, gradients out.
    g.bench_function("fast_burn_op", |b| {
        b.iter(|| {
            let xa =
                Tensor::<2>::from_data(TensorData::new(x.clone(), [n, cin]), &ad).require_grad();
            let wa = Tensor::<3>::from_data(TensorData::new(w.clone(), [27, cin, cout]), &ad)
                .require_grad();
            let grads = fast_submanifold_conv(xa.clone(), wa.clone(), &dmap)
                .sum()
                .backward();
            (
                xa.grad(&grads).map(|t| t.into_data()),
                wa.grad(&grads).map(|t| t.into_data()),
            )
        })
    });
    g.bench_function("fast", |b| {
        b.iter(|| {
            let y = fast_conv_forward(&map, &x, &w, cin, cout, Parallelism::Sequential).unwrap();
            (
                y,
                fast_conv_backward(&map, &x, &w, &dy, cin, cout, Parallelism::Sequential).unwrap(),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
