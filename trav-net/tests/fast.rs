use std::sync::Arc;

use trav_net::burn::tensor::{DType, Tensor, TensorData};
use trav_net::{
    CoordSet, DeviceKernelMap, Par, fast_conv_backward, fast_conv_forward, submanifold_conv,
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
    for par in [Par::Seq, Par::rayon(2)] {
        let yf = fast_conv_forward(&map, &f(&x), &f(&w), cin, cout, par).unwrap();
        let (dxf, dwf) = fast_conv_backward(&map, &f(&x), &f(&w), &f(&dy), cin, cout, par).unwrap();
        rel_close(&yf, &y_ref, "y");
        rel_close(&dxf, &dx_ref, "dx");
        rel_close(&dwf, &dw_ref, "dw");
    }
    assert!(fast_conv_forward(&map, &[1.0], &f(&w), cin, cout, Par::Seq).is_err());
}

#[test]
fn bench_conv_reports_every_field() {
    let r = trav_net::bench_conv(trav_net::BenchCase::Dense, 300, 4, 8, 1).unwrap();
    assert_eq!(r.n, 300);
    assert!(r.pairs > 300 && r.pairs <= 300 * 27);
    let j = serde_json::to_value(&r).unwrap();
    for k in [
        "case",
        "n",
        "pairs",
        "cin",
        "cout",
        "threads",
        "generic_fwd_ms",
        "generic_fwd_bwd_ms",
        "fast_fwd_ms",
        "fast_fwd_bwd_ms",
    ] {
        assert!(j.get(k).is_some(), "{k}");
    }
    assert_eq!(j["case"], "dense");
    assert!(trav_net::bench_conv(trav_net::BenchCase::Plane, 0, 4, 8, 1).is_err());
}

#[cfg(feature = "flex")]
#[test]
fn fast_autodiff_op_matches_generic_gradients() {
    use trav_net::fast_submanifold_conv;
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
            fast_submanifold_conv(xt.clone(), wt.clone(), &dmap)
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
    let yp = to_vec(fast_submanifold_conv(
        tensor2(&x, [n, cin], &plain, DType::F32),
        tensor3(&w, [27, cin, cout], &plain, DType::F32),
        &pmap,
    ));
    rel_close(&f32s(&yp), &yg, "y plain");
}
