use std::sync::Arc;

use trav_net::burn::tensor::module::{conv_transpose3d, conv3d};
use trav_net::burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use trav_net::burn::tensor::{DType, Device, Tensor, TensorData};
use trav_net::{
    CoordSet, DeviceKernelMap, inverse_conv, sparse_batch_norm, strided_conv, strided_offsets,
    subm_offsets, submanifold_conv,
};

use crate::common::*;

fn device() -> Device {
    trav_net::default_cpu_device()
}

/// Dense `[1, C, side, side, side]` grid holding `x` at the active sites.
fn densify(coords: &[[i32; 4]], x: &[f64], c: usize, side: usize) -> Vec<f64> {
    let mut g = vec![0.0; c * side * side * side];
    for (r, co) in coords.iter().enumerate() {
        for ch in 0..c {
            let (i, j, k) = (co[1] as usize, co[2] as usize, co[3] as usize);
            g[((ch * side + i) * side + j) * side + k] = x[r * c + ch];
        }
    }
    g
}

/// Sparse weight `[K, cin, cout]` → dense `[cout, cin, ks, ks, ks]` (offset `d` at `d + shift`).
fn dense_weight(
    w: &[f64],
    offsets: &[[i32; 3]],
    cin: usize,
    cout: usize,
    ks: usize,
    shift: i32,
) -> Vec<f64> {
    let mut d = vec![0.0; cout * cin * ks * ks * ks];
    for (k, o) in offsets.iter().enumerate() {
        let (a, b, c) = (
            (o[0] + shift) as usize,
            (o[1] + shift) as usize,
            (o[2] + shift) as usize,
        );
        for ci in 0..cin {
            for co in 0..cout {
                d[(((co * cin + ci) * ks + a) * ks + b) * ks + c] = w[(k * cin + ci) * cout + co];
            }
        }
    }
    d
}

fn t5(v: Vec<f64>, shape: [usize; 5], device: &Device) -> Tensor<5> {
    Tensor::from_data(TensorData::new(v, shape), (device, DType::F32))
}

fn assert_close(a: &[f64], b: &[f64], tol: f64) {
    assert_eq!(a.len(), b.len());
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * (1.0 + y.abs()),
            "index {i}: {x} vs {y}"
        );
    }
}

#[test]
fn submanifold_conv_equals_dense_conv3d_at_active_sites() {
    let dev = device();
    let side = 6usize;
    let coords = random_coords(side as i32, 0.35, 1);
    let (cin, cout) = (3, 4);
    let n = coords.len();
    let x = random_vec(n * cin, 2);
    let w = random_vec(27 * cin * cout, 3);
    let set = Arc::new(CoordSet::new(coords.clone()).unwrap());
    let map = DeviceKernelMap::new(set.subm_map(), &dev);
    let sparse = to_vec(submanifold_conv(
        tensor2(&x, [n, cin], &dev, DType::F32),
        tensor3(&w, [27, cin, cout], &dev, DType::F32),
        &map,
    ));
    let dense = conv3d(
        t5(
            densify(&coords, &x, cin, side),
            [1, cin, side, side, side],
            &dev,
        ),
        t5(
            dense_weight(&w, &subm_offsets(), cin, cout, 3, 1),
            [cout, cin, 3, 3, 3],
            &dev,
        ),
        None,
        ConvOptions::new([1, 1, 1], [1, 1, 1], [1, 1, 1], 1),
    );
    let dense = to_vec(dense);
    let mut at_sites = Vec::new();
    for (r, co) in coords.iter().enumerate() {
        let _ = r;
        for ch in 0..cout {
            let (i, j, k) = (co[1] as usize, co[2] as usize, co[3] as usize);
            at_sites.push(dense[((ch * side + i) * side + j) * side + k]);
        }
    }
    assert_close(&sparse, &at_sites, 1e-4);
}

#[test]
fn strided_and_inverse_conv_equal_dense_ops() {
    let dev = device();
    let side = 8usize;
    let coords = random_coords(side as i32, 0.3, 4);
    let (cin, cout) = (2, 3);
    let n = coords.len();
    let x = random_vec(n * cin, 5);
    let w = random_vec(8 * cin * cout, 6);
    let set = Arc::new(CoordSet::new(coords.clone()).unwrap());
    let (coarse, down) = set.downsample();
    let map = DeviceKernelMap::new(down, &dev);
    let y = to_vec(strided_conv(
        tensor2(&x, [n, cin], &dev, DType::F32),
        tensor3(&w, [8, cin, cout], &dev, DType::F32),
        &map,
    ));
    let dense = to_vec(conv3d(
        t5(
            densify(&coords, &x, cin, side),
            [1, cin, side, side, side],
            &dev,
        ),
        t5(
            dense_weight(&w, &strided_offsets(), cin, cout, 2, 0),
            [cout, cin, 2, 2, 2],
            &dev,
        ),
        None,
        ConvOptions::new([2, 2, 2], [0, 0, 0], [1, 1, 1], 1),
    ));
    let h = side / 2;
    let mut expected = Vec::new();
    for co in coarse.coords() {
        for ch in 0..cout {
            let (i, j, k) = (co[1] as usize, co[2] as usize, co[3] as usize);
            expected.push(dense[((ch * h + i) * h + j) * h + k]);
        }
    }
    assert_close(&y, &expected, 1e-4);

    // Inverse: coarse features back onto the fine sites == conv_transpose3d at the fine sites.
    let nc = coarse.len();
    let xc = random_vec(nc * cout, 7);
    let wi = random_vec(8 * cout * cin, 8);
    let up = to_vec(inverse_conv(
        tensor2(&xc, [nc, cout], &dev, DType::F32),
        tensor3(&wi, [8, cout, cin], &dev, DType::F32),
        &map,
    ));
    assert_eq!(
        up.len(),
        n * cin,
        "inverse conv restores the encoder's sites"
    );
    // conv_transpose weight layout: [C_in, C_out, k, k, k].
    let mut wt = vec![0.0; cout * cin * 8];
    for (k, o) in strided_offsets().iter().enumerate() {
        for a in 0..cout {
            for b in 0..cin {
                wt[(((a * cin + b) * 2 + o[0] as usize) * 2 + o[1] as usize) * 2 + o[2] as usize] =
                    wi[(k * cout + a) * cin + b];
            }
        }
    }
    let dense_up = to_vec(conv_transpose3d(
        t5(
            densify(coarse.coords(), &xc, cout, h),
            [1, cout, h, h, h],
            &dev,
        ),
        t5(wt, [cout, cin, 2, 2, 2], &dev),
        None,
        ConvTransposeOptions::new([2, 2, 2], [0, 0, 0], [0, 0, 0], [1, 1, 1], 1),
    ));
    let mut expected = Vec::new();
    for co in &coords {
        for ch in 0..cin {
            let (i, j, k) = (co[1] as usize, co[2] as usize, co[3] as usize);
            expected.push(dense_up[((ch * side + i) * side + j) * side + k]);
        }
    }
    assert_close(&up, &expected, 1e-4);
}

#[test]
fn stride_inverse_round_trip_of_coordinates() {
    let coords: Vec<[i32; 4]> = random_coords(9, 0.2, 9)
        .into_iter()
        .map(|c| [c[0], c[1] - 4, c[2] - 3, c[3] - 5])
        .chain([[1, -7, 3, 2], [1, -8, 3, 2]])
        .collect();
    let set = Arc::new(CoordSet::new(coords.clone()).unwrap());
    let (sets, maps) = set.hierarchy(4);
    assert_eq!(sets.len(), 4);
    for (l, m) in maps.iter().enumerate() {
        let fine = &sets[l];
        let coarse = &sets[l + 1];
        assert_eq!(coarse.stride(), fine.stride() * 2);
        // Every fine site maps to exactly one coarse site, the floor of half its coordinate.
        let mut seen = vec![0usize; fine.len()];
        for (k, p) in m.pairs.iter().enumerate() {
            let d = strided_offsets()[k];
            for (&i, &o) in p.in_rows.iter().zip(&p.out_rows) {
                seen[i as usize] += 1;
                let f = fine.coords()[i as usize];
                let c = coarse.coords()[o as usize];
                assert_eq!(
                    c,
                    [
                        f[0],
                        f[1].div_euclid(2),
                        f[2].div_euclid(2),
                        f[3].div_euclid(2)
                    ]
                );
                assert_eq!([f[1] - 2 * c[1], f[2] - 2 * c[2], f[3] - 2 * c[3]], d);
            }
        }
        assert!(seen.iter().all(|&s| s == 1));
        // The inverse (transposed) map reproduces the fine coordinate list exactly.
        let mut rebuilt = vec![None; fine.len()];
        for (k, p) in m.pairs.iter().enumerate() {
            let d = strided_offsets()[k];
            for (&i, &o) in p.in_rows.iter().zip(&p.out_rows) {
                let c = coarse.coords()[o as usize];
                rebuilt[i as usize] =
                    Some([c[0], 2 * c[1] + d[0], 2 * c[2] + d[1], 2 * c[3] + d[2]]);
            }
        }
        let rebuilt: Vec<[i32; 4]> = rebuilt.into_iter().map(Option::unwrap).collect();
        assert_eq!(rebuilt.as_slice(), fine.coords());
    }
    // Deterministic: rebuilding gives the same order.
    let again = Arc::new(CoordSet::new(coords).unwrap());
    assert_eq!(again.hierarchy(4).0[3].coords(), sets[3].coords());
}

#[test]
fn batch_norm_matches_formula_train_and_eval() {
    use trav_net::burn::nn::BatchNormConfig;
    let dev = device().autodiff();
    let (n, c) = (37, 3);
    let x = random_vec(n * c, 10);
    let bn = BatchNormConfig::new(c).init(&dev);
    let y = to_vec(sparse_batch_norm(
        &bn,
        tensor2(&x, [n, c], &dev, DType::F32),
    ));
    let mut mean = vec![0.0; c];
    let mut var = vec![0.0; c];
    for r in 0..n {
        for ch in 0..c {
            mean[ch] += x[r * c + ch] / n as f64;
        }
    }
    for r in 0..n {
        for ch in 0..c {
            var[ch] += (x[r * c + ch] - mean[ch]).powi(2) / n as f64;
        }
    }
    let expected: Vec<f64> = (0..n * c)
        .map(|i| (x[i] - mean[i % c]) / (var[i % c] + 1e-5).sqrt())
        .collect();
    assert_close(&y, &expected, 1e-4);
    // Running statistics: momentum 0.1 from (0, 1); burn stores the unbiased variance.
    let rm = to_vec(bn.running_mean.value_sync());
    let rv = to_vec(bn.running_var.value_sync());
    for ch in 0..c {
        assert!(
            (rm[ch] - 0.1 * mean[ch]).abs() < 1e-5,
            "running mean {} vs {}",
            rm[ch],
            mean[ch]
        );
        let unbiased = var[ch] * n as f64 / (n as f64 - 1.0);
        let biased_ok = (rv[ch] - (0.9 + 0.1 * var[ch])).abs() < 1e-5;
        let unbiased_ok = (rv[ch] - (0.9 + 0.1 * unbiased)).abs() < 1e-5;
        assert!(
            biased_ok || unbiased_ok,
            "running var {} vs {}",
            rv[ch],
            var[ch]
        );
    }
    // Eval mode uses the running statistics.
    let eval = trav_net::burn::module::Module::valid(&bn);
    let plain = device();
    let ye = to_vec(sparse_batch_norm(
        &eval,
        tensor2(&x, [n, c], &plain, DType::F32),
    ));
    let expected: Vec<f64> = (0..n * c)
        .map(|i| (x[i] - rm[i % c]) / (rv[i % c] + 1e-5).sqrt())
        .collect();
    assert_close(&ye, &expected, 1e-4);
}
