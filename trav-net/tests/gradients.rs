//! Finite-difference checks of every layer's gradients, in f64 on the CPU backend.

use std::sync::Arc;

use trav_net::burn::tensor::activation::relu;
use trav_net::burn::tensor::module::batch_norm_train;
use trav_net::burn::tensor::{DType, Device, Tensor, TensorData};
use trav_net::{
    CoordSet, DeviceKernelMap, inverse_conv, masked_bce_loss, strided_conv, submanifold_conv,
};

use crate::common::*;

const EPS: f64 = 1e-6;

/// Checks d loss / d x and d loss / d w of `loss = Σ R ⊙ f(x, w)` against central differences.
fn check(
    name: &str,
    x: &[f64],
    xs: [usize; 2],
    w: &[f64],
    ws: [usize; 3],
    f: &dyn Fn(Tensor<2>, Tensor<3>) -> Tensor<2>,
) {
    let plain = trav_net::default_cpu_device();
    let ad = plain.clone().autodiff();
    let dt = DType::F64;
    let eval = |x: &[f64], w: &[f64]| -> Vec<f64> {
        to_vec(f(tensor2(x, xs, &plain, dt), tensor3(w, ws, &plain, dt)))
    };
    let out0 = eval(x, w);
    let r = random_vec(out0.len(), 99);
    let loss =
        |x: &[f64], w: &[f64]| -> f64 { eval(x, w).iter().zip(&r).map(|(a, b)| a * b).sum() };

    let xt = tensor2(x, xs, &ad, dt).require_grad();
    let wt = tensor3(w, ws, &ad, dt).require_grad();
    let out = f(xt.clone(), wt.clone());
    let rt: Tensor<2> = Tensor::from_data(TensorData::new(r.clone(), out.dims()), (&ad, dt));
    let grads = (out * rt).sum().backward();
    let gx = to_vec(xt.grad(&grads).expect("x grad"));
    let gw = to_vec(wt.grad(&grads).expect("w grad"));

    let stride_x = (x.len() / 12).max(1);
    for i in (0..x.len()).step_by(stride_x) {
        let (mut p, mut m) = (x.to_vec(), x.to_vec());
        p[i] += EPS;
        m[i] -= EPS;
        let fd = (loss(&p, w) - loss(&m, w)) / (2.0 * EPS);
        assert!(
            (fd - gx[i]).abs() <= 1e-5 * (1.0 + fd.abs()),
            "{name}: dx[{i}] fd {fd} vs {}",
            gx[i]
        );
    }
    let stride_w = (w.len() / 12).max(1);
    for i in (0..w.len()).step_by(stride_w) {
        let (mut p, mut m) = (w.to_vec(), w.to_vec());
        p[i] += EPS;
        m[i] -= EPS;
        let fd = (loss(x, &p) - loss(x, &m)) / (2.0 * EPS);
        assert!(
            (fd - gw[i]).abs() <= 1e-5 * (1.0 + fd.abs()),
            "{name}: dw[{i}] fd {fd} vs {}",
            gw[i]
        );
    }
}

fn maps(device: &Device) -> (usize, DeviceKernelMap, usize, DeviceKernelMap) {
    let coords = random_coords(5, 0.4, 21);
    let set = Arc::new(CoordSet::new(coords).unwrap());
    let (coarse, down) = set.downsample();
    (
        set.len(),
        DeviceKernelMap::new(set.subm_map(), device),
        coarse.len(),
        DeviceKernelMap::new(down, device),
    )
}

#[test]
fn submanifold_conv_gradients() {
    let dev = trav_net::default_cpu_device();
    let (n, subm, _, _) = maps(&dev);
    let (cin, cout) = (3, 2);
    check(
        "subm",
        &random_vec(n * cin, 1),
        [n, cin],
        &random_vec(27 * cin * cout, 2),
        [27, cin, cout],
        &|x, w| submanifold_conv(x, w, &subm),
    );
    // With a ReLU after it (kinks are measure-zero for random inputs).
    check(
        "subm+relu",
        &random_vec(n * cin, 3),
        [n, cin],
        &random_vec(27 * cin * cout, 4),
        [27, cin, cout],
        &|x, w| relu(submanifold_conv(x, w, &subm)),
    );
}

#[test]
fn strided_and_inverse_conv_gradients() {
    let dev = trav_net::default_cpu_device();
    let (n, _, nc, down) = maps(&dev);
    let (cin, cout) = (2, 3);
    check(
        "strided",
        &random_vec(n * cin, 5),
        [n, cin],
        &random_vec(8 * cin * cout, 6),
        [8, cin, cout],
        &|x, w| strided_conv(x, w, &down),
    );
    check(
        "inverse",
        &random_vec(nc * cout, 7),
        [nc, cout],
        &random_vec(8 * cout * cin, 8),
        [8, cout, cin],
        &|x, w| inverse_conv(x, w, &down),
    );
}

#[test]
fn batch_norm_gradients() {
    let (n, c) = (19, 3);
    // `w` carries gamma (first row) and beta (second row) as a [2, 1, c] tensor.
    check(
        "batchnorm",
        &random_vec(n * c, 9),
        [n, c],
        &random_vec(2 * c, 10),
        [2, 1, c],
        &|x, w| {
            let gamma = w.clone().narrow(0, 0, 1).reshape([c]);
            let beta = w.narrow(0, 1, 1).reshape([c]);
            batch_norm_train(x, gamma, beta, 1e-5).output
        },
    );
}

#[test]
fn masked_bce_gradients() {
    let n = 11;
    let labels: Vec<f32> = (0..n).map(|i| (i % 2) as f32).collect();
    let mask: Vec<bool> = (0..n).map(|i| i % 3 != 0).collect();
    // `x` are logits [n, 1]; `w` is unused but checked (zero gradient).
    check(
        "bce",
        &random_vec(n, 11)
            .iter()
            .map(|v| v * 4.0)
            .collect::<Vec<_>>(),
        [n, 1],
        &[0.5],
        [1, 1, 1],
        &|x, w| {
            let l = masked_bce_loss(x, &labels, &mask, 2.0, 0.5).unwrap();
            l.reshape([1, 1]) + w.reshape([1, 1]).mul_scalar(0.0)
        },
    );
}

#[test]
fn masked_bce_value_matches_formula() {
    let dev = trav_net::default_cpu_device();
    let z = [0.3f64, -1.2, 2.5, 0.0];
    let y = [1.0f32, 0.0, 0.0, 1.0];
    let mask = [true, true, true, false];
    let l = masked_bce_loss(tensor2(&z, [4, 1], &dev, DType::F64), &y, &mask, 2.0, 0.5).unwrap();
    let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
    let expected =
        (0.5 * -(sig(0.3)).ln() + 2.0 * -(1.0 - sig(-1.2)).ln() + 2.0 * -(1.0 - sig(2.5)).ln())
            / 3.0;
    let got = to_vec(l)[0];
    assert!((got - expected).abs() < 1e-9, "{got} vs {expected}");
}
