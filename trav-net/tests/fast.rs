use std::sync::Arc;

use trav_net::burn::tensor::{DType, Tensor, TensorData};
use trav_net::{
    CoordSet, DeviceKernelMap, KernelMap, OffsetPairs, Parallelism, fast_conv_backward,
    fast_conv_forward, submanifold_conv,
};

use crate::common::*;

fn rel_close(a: &[f32], b: &[f64], what: &str) {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (f64::from(*x) - y).abs() <= 1e-5 * scale,
            "{what}[{i}]: {x} vs {y}"
        );
    }
}

#[test]
fn fast_path_matches_generic_path_forward_and_backward() {
    let plain = trav_net::default_cpu_device();
    let ad = plain.clone().autodiff();
    let coords = random_coords(9, 0.3, 31);
    let set = Arc::new(CoordSet::new(coords).unwrap());
    let map = set.subm_map();
    let n = set.len();
    let (cin, cout) = (5, 7);
    let x = random_vec(n * cin, 32);
    let w = random_vec(27 * cin * cout, 33);
    let dy = random_vec(n * cout, 34);
    // Generic reference in f64.
    let dmap = DeviceKernelMap::new(map.clone(), &ad);
    let xt = tensor2(&x, [n, cin], &ad, DType::F64).require_grad();
    let wt = tensor3(&w, [27, cin, cout], &ad, DType::F64).require_grad();
    let y = submanifold_conv(xt.clone(), wt.clone(), &dmap);
    let dyt: Tensor<2> =
        Tensor::from_data(TensorData::new(dy.clone(), [n, cout]), (&ad, DType::F64));
    let g = (y.clone() * dyt).sum().backward();
    let y_ref = to_vec(y);
    let dx_ref = to_vec(xt.grad(&g).unwrap());
    let dw_ref = to_vec(wt.grad(&g).unwrap());

    let f = |v: &[f64]| v.iter().map(|&a| a as f32).collect::<Vec<f32>>();
    for par in [Parallelism::Sequential, Parallelism::Threads(2)] {
        let yf = fast_conv_forward(&map, &f(&x), &f(&w), cin, cout, par).unwrap();
        let (dxf, dwf) = fast_conv_backward(&map, &f(&x), &f(&w), &f(&dy), cin, cout, par).unwrap();
        rel_close(&yf, &y_ref, "y");
        rel_close(&dxf, &dx_ref, "dx");
        rel_close(&dwf, &dw_ref, "dw");
    }
    assert!(fast_conv_forward(&map, &[1.0], &f(&w), cin, cout, Parallelism::Sequential).is_err());
}

/// The definition, pair by pair, in f64: `(y, dx, dw)`.
fn brute_force(
    map: &KernelMap,
    x: &[f64],
    w: &[f64],
    dy: &[f64],
    cin: usize,
    cout: usize,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut y = vec![0.0; map.n_out * cout];
    let mut dx = vec![0.0; map.n_in * cin];
    let mut dw = vec![0.0; w.len()];
    for (k, p) in map.pairs.iter().enumerate() {
        for (&i, &o) in p.in_rows.iter().zip(&p.out_rows) {
            let (i, o) = (i as usize, o as usize);
            for c in 0..cin {
                for d in 0..cout {
                    let wi = (k * cin + c) * cout + d;
                    y[o * cout + d] += x[i * cin + c] * w[wi];
                    dx[i * cin + c] += dy[o * cout + d] * w[wi];
                    dw[wi] += x[i * cin + c] * dy[o * cout + d];
                }
            }
        }
    }
    (y, dx, dw)
}

fn check_against_brute_force(map: &KernelMap, cin: usize, cout: usize, seed: u64) {
    let x = random_vec(map.n_in * cin, seed);
    let w = random_vec(map.kernel_volume() * cin * cout, seed + 1);
    let dy = random_vec(map.n_out * cout, seed + 2);
    let (y_ref, dx_ref, dw_ref) = brute_force(map, &x, &w, &dy, cin, cout);
    let f = |v: &[f64]| v.iter().map(|&a| a as f32).collect::<Vec<f32>>();
    for par in [Parallelism::Sequential, Parallelism::Threads(2)] {
        let yf = fast_conv_forward(map, &f(&x), &f(&w), cin, cout, par).unwrap();
        let (dxf, dwf) = fast_conv_backward(map, &f(&x), &f(&w), &f(&dy), cin, cout, par).unwrap();
        rel_close(&yf, &y_ref, "y");
        rel_close(&dxf, &dx_ref, "dx");
        rel_close(&dwf, &dw_ref, "dw");
    }
}

#[test]
fn fast_path_matches_brute_force_on_large_groups_strided_and_irregular_maps() {
    // A dense 12³ cube: 1000 interior rows share the full mask, more than one im2col block.
    let set = Arc::new(CoordSet::new(trav_net::dense_coords(1728)).unwrap());
    check_against_brute_force(&set.subm_map(), 5, 7, 50);
    // The stride-2 map (8 offsets, fewer outputs than inputs).
    let (_, down) = set.downsample();
    check_against_brute_force(&down, 3, 4, 60);
    // A map that pairs one output row twice under one offset takes the per-offset path.
    let pairs = vec![
        OffsetPairs {
            in_rows: vec![0, 1, 2],
            out_rows: vec![1, 1, 0],
        },
        OffsetPairs {
            in_rows: vec![2],
            out_rows: vec![2],
        },
    ];
    let map = KernelMap::new(vec![[0, 0, 0], [1, 0, 0]], pairs, 3, 3, None);
    check_against_brute_force(&map, 2, 3, 70);
    // Rows without any pair (a whole group of them) get zeros.
    let pairs = vec![OffsetPairs {
        in_rows: vec![3, 7],
        out_rows: vec![5, 90],
    }];
    let map = KernelMap::new(vec![[0, 0, 0]], pairs, 10, 100, None);
    check_against_brute_force(&map, 2, 3, 80);
    // A row out of range is an error, not a panic.
    let bad = KernelMap::new(
        vec![[0, 0, 0]],
        vec![OffsetPairs {
            in_rows: vec![5],
            out_rows: vec![0],
        }],
        3,
        3,
        None,
    );
    assert!(fast_conv_forward(&bad, &[0.0; 3], &[0.0; 1], 1, 1, Parallelism::Sequential).is_err());
    assert!(
        fast_conv_backward(
            &bad,
            &[0.0; 3],
            &[0.0; 1],
            &[0.0; 3],
            1,
            1,
            Parallelism::Sequential
        )
        .is_err()
    );
}

#[test]
fn fast_path_matches_brute_force_on_the_bench_inputs() {
    // The coordinates `bench conv` times (a 2.5D surface and a dense blob), smaller: the
    // figures it reports are only worth having if the fast path computes the same layer.
    for (coords, seed) in [
        (trav_net::plane_coords(3000), 90),
        (trav_net::dense_coords(1500), 100),
    ] {
        let set = Arc::new(CoordSet::new(coords).unwrap());
        let map = set.subm_map();
        assert!(map.num_pairs() > set.len(), "neighbours exist");
        check_against_brute_force(&map, 4, 8, seed);
    }
}

#[cfg(feature = "flex")]
#[test]
fn fast_autodiff_op_matches_generic_gradients() {
    use trav_net::{fast_submanifold_conv, try_fast_submanifold_conv};
    let ad = trav_net::burn::tensor::Device::flex().autodiff();
    let set = Arc::new(CoordSet::new(random_coords(8, 0.35, 41)).unwrap());
    let n = set.len();
    let (cin, cout) = (4, 6);
    let x = random_vec(n * cin, 42);
    let w = random_vec(27 * cin * cout, 43);
    let r = random_vec(n * cout, 44);
    let dmap = DeviceKernelMap::new(set.subm_map(), &ad);
    let run = |fast: bool| {
        let xt = tensor2(&x, [n, cin], &ad, DType::F32).require_grad();
        let wt = tensor3(&w, [27, cin, cout], &ad, DType::F32).require_grad();
        let y = if fast {
            // The fast path itself must run (not the generic fallback).
            try_fast_submanifold_conv(&xt, &wt, &dmap).expect("fast path on flex autodiff")
        } else {
            submanifold_conv(xt.clone(), wt.clone(), &dmap)
        };
        // A non-linear consumer so the upstream gradient is not constant.
        let rt = tensor2(&r, [n, cout], &ad, DType::F32);
        let g = (y.clone() * y.clone() * rt).sum().backward();
        (
            to_vec(y),
            to_vec(xt.grad(&g).unwrap()),
            to_vec(wt.grad(&g).unwrap()),
        )
    };
    let (yf, dxf, dwf) = run(true);
    let (yg, dxg, dwg) = run(false);
    let f32s = |v: &[f64]| v.iter().map(|&a| a as f32).collect::<Vec<f32>>();
    rel_close(&f32s(&yf), &yg, "y");
    rel_close(&f32s(&dxf), &dxg, "dx");
    rel_close(&f32s(&dwf), &dwg, "dw");
    // Plain (inference) tensors take the fast path too.
    let plain = trav_net::burn::tensor::Device::flex();
    let pmap = DeviceKernelMap::new(set.subm_map(), &plain);
    let (xp, wp) = (
        tensor2(&x, [n, cin], &plain, DType::F32),
        tensor3(&w, [27, cin, cout], &plain, DType::F32),
    );
    let yp = to_vec(try_fast_submanifold_conv(&xp, &wp, &pmap).expect("fast path on flex"));
    rel_close(&f32s(&yp), &yg, "y plain");
    let yp = to_vec(fast_submanifold_conv(xp, wp, &pmap));
    rel_close(&f32s(&yp), &yg, "y plain (public entry)");
    // f64 tensors are not for the fast path; the public entry falls back to the generic one.
    let (xd, wd) = (
        tensor2(&x, [n, cin], &plain, DType::F64),
        tensor3(&w, [27, cin, cout], &plain, DType::F64),
    );
    assert!(try_fast_submanifold_conv(&xd, &wd, &pmap).is_none());
    rel_close(
        &f32s(&to_vec(fast_submanifold_conv(xd, wd, &pmap))),
        &yg,
        "y f64",
    );
}
