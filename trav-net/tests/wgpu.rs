//! trav-net on burn's wgpu backend, each result equal to the CPU (`flex`) backend's on the same
//! weights and coordinates: the submanifold, strided and inverse convolutions forward and
//! backward, a UNet training step, inference, a checkpoint moved between the devices, and one
//! online-learning cycle.
//!
//! Run with `cargo test -p trav-net --features wgpu --test wgpu`. The tests need a wgpu adapter
//! and fail without one (CI installs Mesa's lavapipe, `mesa-vulkan-drivers`, a Vulkan driver on
//! the CPU); they are small (a few hundred voxels, widths of 4–8), so they run in seconds on
//! lavapipe.
//!
//! Tolerances, all `|gpu − cpu| ≤ tol · (1 + |cpu|)` in f32: [`LAYER_TOL`] for one layer and its
//! gradients (sums of ≤ 27·8 products, summed in another order on the GPU: atomic adds),
//! [`NET_TOL`] for the whole network (batch normalisation divides by small batch deviations and
//! the Adam step by the root of small second moments, which amplify the rounding).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

#[allow(dead_code)]
mod common;

use std::sync::Arc;
use std::time::Duration;

use trav_net::burn::module::{Module, ModuleVisitor, Param};
use trav_net::burn::tensor::{DType, Device, Tensor, TensorData};
use trav_net::{
    ComputeDevice, CoordSet, DeviceKernelMap, OnlineConfig, OnlineLearner, OnlineSample,
    RowIndexing, Sample, StandardScaler, TrainConfig, Trainer, TravModel, TravNetConfig,
    default_cpu_device, inverse_conv, strided_conv, submanifold_conv,
};

use crate::common::{random_coords, random_vec, synthetic_sample, tensor2, tensor3, to_vec};

/// One layer, forward and gradients.
const LAYER_TOL: f64 = 1e-5;
/// The network: predictions, losses and predictions after training steps.
const NET_TOL: f64 = 1e-4;

fn gpu() -> Device {
    match ComputeDevice::Wgpu.device() {
        Ok(device) => device,
        Err(e) => panic!("{e} (these tests need a wgpu adapter; CI installs lavapipe)"),
    }
}

/// Every float parameter of a module, in visiting order, as bits.
fn weights<M: Module>(module: &M) -> Vec<u32> {
    struct Collect(Vec<u32>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let data = param.val().into_data().convert::<f32>();
            let values = data.try_into_vec::<f32>().unwrap();
            self.0.extend(values.iter().map(|v| v.to_bits()));
        }
    }
    let mut collect = Collect(Vec::new());
    module.visit(&mut collect);
    collect.0
}

fn assert_close(what: &str, gpu: &[f64], cpu: &[f64], tol: f64) {
    assert_eq!(gpu.len(), cpu.len(), "{what}: lengths");
    let mut worst = 0.0f64;
    for (i, (g, c)) in gpu.iter().zip(cpu).enumerate() {
        let err = (g - c).abs() / (1.0 + c.abs());
        assert!(err <= tol, "{what}[{i}]: wgpu {g} vs cpu {c}");
        worst = worst.max(err);
    }
    eprintln!(
        "{what}: {} values, worst relative error {worst:.2e}",
        cpu.len()
    );
}

fn f32s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

/// Output, dx and dw of `Σ R ⊙ f(x, w)` on `device` (autodiff), with a map built on it.
fn forward_backward(
    device: &Device,
    x: &[f64],
    xs: [usize; 2],
    w: &[f64],
    ws: [usize; 3],
    f: &dyn Fn(Tensor<2>, Tensor<3>, &Device) -> Tensor<2>,
) -> [Vec<f64>; 3] {
    let ad = device.clone().autodiff();
    let xt = tensor2(x, xs, &ad, DType::F32).require_grad();
    let wt = tensor3(w, ws, &ad, DType::F32).require_grad();
    let out = f(xt.clone(), wt.clone(), device);
    let dims = out.dims();
    let r = random_vec(dims[0] * dims[1], 99);
    let rt: Tensor<2> = Tensor::from_data(TensorData::new(r, dims), (&ad, DType::F32));
    let grads = (out.clone() * rt).sum().backward();
    [
        to_vec(out),
        to_vec(xt.grad(&grads).expect("x grad")),
        to_vec(wt.grad(&grads).expect("w grad")),
    ]
}

fn compare_layer(
    name: &str,
    x: &[f64],
    xs: [usize; 2],
    w: &[f64],
    ws: [usize; 3],
    f: &dyn Fn(Tensor<2>, Tensor<3>, &Device) -> Tensor<2>,
) {
    let cpu = forward_backward(&default_cpu_device(), x, xs, w, ws, f);
    let gpu = forward_backward(&gpu(), x, xs, w, ws, f);
    for (part, (g, c)) in ["forward", "dx", "dw"].iter().zip(gpu.iter().zip(&cpu)) {
        assert_close(&format!("{name} {part}"), g, c, LAYER_TOL);
    }
}

/// Random sites in an 8³ grid (about 150), dense enough that every output row has several
/// inputs: the scatter-adds see many duplicate rows.
fn coord_set() -> Arc<CoordSet> {
    Arc::new(CoordSet::new(random_coords(8, 0.3, 7)).unwrap())
}

#[test]
fn the_gpu_maps_use_the_gather_scatter_form() {
    eprintln!("adapter: {}", ComputeDevice::Wgpu.describe(&gpu()));
    let set = coord_set();
    let gpu_map = DeviceKernelMap::new(set.subm_map(), &gpu());
    assert_eq!(gpu_map.indexing, RowIndexing::GatherScatter);
    let cpu_map = DeviceKernelMap::new(set.subm_map(), &default_cpu_device());
    assert_eq!(cpu_map.indexing, RowIndexing::Select);
    // The autodiff device keeps the form of its device.
    let ad_map = DeviceKernelMap::new(set.subm_map(), &gpu().autodiff());
    assert_eq!(ad_map.indexing, RowIndexing::GatherScatter);
}

#[test]
fn submanifold_conv_forward_and_backward_match_cpu() {
    let set = coord_set();
    let n = set.len();
    let (cin, cout) = (3, 5);
    compare_layer(
        "submanifold",
        &random_vec(n * cin, 1),
        [n, cin],
        &random_vec(27 * cin * cout, 2),
        [27, cin, cout],
        &|x, w, device| submanifold_conv(x, w, &DeviceKernelMap::new(set.subm_map(), device)),
    );
}

#[test]
fn strided_and_inverse_conv_forward_and_backward_match_cpu() {
    let set = coord_set();
    let (coarse, down) = set.downsample();
    let (n, nc) = (set.len(), coarse.len());
    let (cin, cout) = (4, 6);
    compare_layer(
        "strided",
        &random_vec(n * cin, 3),
        [n, cin],
        &random_vec(8 * cin * cout, 4),
        [8, cin, cout],
        &|x, w, device| strided_conv(x, w, &DeviceKernelMap::new(down.clone(), device)),
    );
    compare_layer(
        "inverse",
        &random_vec(nc * cout, 5),
        [nc, cout],
        &random_vec(8 * cout * cin, 6),
        [8, cout, cin],
        &|x, w, device| inverse_conv(x, w, &DeviceKernelMap::new(down.clone(), device)),
    );
}

fn names() -> Vec<String> {
    vec!["indicator".into(), "noise".into()]
}

/// A small UNet: 3 levels of widths 4, 8, 16, one convolution a level.
fn net_config() -> TravNetConfig {
    TravNetConfig::new()
        .with_in_features(2)
        .with_base_width(4)
        .with_levels(3)
        .with_convs_per_level(1)
}

fn samples() -> Vec<Sample> {
    (0..4).map(|seed| synthetic_sample(seed, 8)).collect()
}

/// Losses of `steps` training steps on `device` and the predictions of the trained raw
/// weights on every sample, from the same initial weights and scaler.
fn train_steps(device: &Device, steps: usize) -> (Vec<f64>, Vec<f64>) {
    let samples = samples();
    let refs: Vec<&Sample> = samples.iter().collect();
    let scaler = StandardScaler::fit(refs.iter().copied(), 2).unwrap();
    let config = TrainConfig {
        batch_size: 4,
        ..TrainConfig::default()
    };
    let net = net_config().init(device);
    let mut trainer = Trainer::new(net, net_config(), scaler, config, device).unwrap();
    let mut losses = Vec::new();
    for _ in 0..steps {
        losses.push(trainer.step(&refs, 1e-3).unwrap().expect("labelled voxels"));
    }
    let model = trainer.model(names(), samples.len(), "wgpu test").unwrap();
    let mut predictions = Vec::new();
    for p in model.predict_samples(&refs).unwrap() {
        predictions.extend(f32s(&p));
    }
    (losses, predictions)
}

#[test]
fn a_unet_training_step_matches_cpu() {
    let (cpu_losses, cpu_p) = train_steps(&default_cpu_device(), 2);
    let (gpu_losses, gpu_p) = train_steps(&gpu(), 2);
    assert_close("training losses", &gpu_losses, &cpu_losses, NET_TOL);
    assert_close("predictions after 2 steps", &gpu_p, &cpu_p, NET_TOL);
}

#[test]
fn inference_matches_cpu_and_checkpoints_move_between_devices() {
    let samples = samples();
    let refs: Vec<&Sample> = samples.iter().collect();
    let cpu = default_cpu_device();
    let gpu = gpu();
    let model = TravModel::untrained(net_config(), names(), &cpu).unwrap();
    let dir = tempfile::tempdir().unwrap();
    model.save(dir.path().join("cpu")).unwrap();
    // A checkpoint written on the CPU loads on wgpu and predicts the same.
    let on_gpu = TravModel::load_for_features(dir.path().join("cpu"), &gpu, &names()).unwrap();
    let s = &samples[0];
    let cpu_p = f32s(&model.predict(&s.coords, &s.features).unwrap());
    let gpu_p = f32s(&on_gpu.predict(&s.coords, &s.features).unwrap());
    assert_close("inference", &gpu_p, &cpu_p, NET_TOL);

    // Trained on wgpu, saved there, loaded on the CPU: the same weights, the same predictions.
    let scaler = StandardScaler::fit(refs.iter().copied(), 2).unwrap();
    let mut trainer = Trainer::new(
        net_config().init(&gpu),
        net_config(),
        scaler,
        TrainConfig::default(),
        &gpu,
    )
    .unwrap();
    trainer.step(&refs, 1e-2).unwrap();
    let trained = trainer.model(names(), samples.len(), "wgpu").unwrap();
    trained.save(dir.path().join("gpu")).unwrap();
    let on_cpu = TravModel::load(dir.path().join("gpu"), &cpu).unwrap();
    let back = TravModel::load(dir.path().join("gpu"), &gpu).unwrap();
    // The weights round-trip bit-exactly through either device.
    let w = weights(&trained.net);
    assert!(w.len() > 1000, "{} parameters", w.len());
    assert!(
        weights(&back.net) == w,
        "a wgpu checkpoint reloaded on wgpu holds the same weights"
    );
    assert!(
        weights(&on_cpu.net) == w,
        "a wgpu checkpoint reloaded on the CPU holds the same weights"
    );
    // Predictions of the same weights on wgpu agree to rounding only: the scatter sums with
    // atomic adds, whose order varies from run to run.
    let gpu_p = f32s(&trained.predict(&s.coords, &s.features).unwrap());
    let again = f32s(&back.predict(&s.coords, &s.features).unwrap());
    assert_close(
        "a reloaded wgpu checkpoint on wgpu",
        &again,
        &gpu_p,
        LAYER_TOL,
    );
    let cpu_p = f32s(&on_cpu.predict(&s.coords, &s.features).unwrap());
    assert_close("inference of a wgpu-trained model", &gpu_p, &cpu_p, NET_TOL);
}

#[test]
fn one_online_learning_cycle_runs_on_wgpu() {
    let gpu = gpu();
    let config = OnlineConfig {
        n_adapt: 2,
        cycle_period_s: 60.0,
        min_samples: 4,
        strategy: "bm0-ca1".parse().unwrap(),
        net: net_config(),
        train: TrainConfig {
            lr: 1e-2,
            batch_size: 4,
            ..TrainConfig::default()
        },
        lr_warmup_steps: 0,
        ..OnlineConfig::default()
    };
    let learner = OnlineLearner::spawn(config, names(), None, &gpu).unwrap();
    let submission: Vec<OnlineSample> = (0..6)
        .map(|id| OnlineSample {
            id,
            sample: synthetic_sample(id, 6),
            changed: true,
        })
        .collect();
    learner.submit(submission).unwrap();
    assert!(
        learner.wait_for_cycles(1, Duration::from_secs(300)),
        "one cycle within 300 s"
    );
    let reports = learner.poll();
    let report = reports.first().expect("a cycle report");
    assert_eq!(report.error, None, "{report:?}");
    assert!(report.train_loss.is_some_and(f64::is_finite), "{report:?}");
    let published = learner.latest().expect("a published model");
    let model = &published.members[0];
    assert_eq!(model.device, gpu, "published on the learner's device");
    let s = synthetic_sample(1, 6);
    let p = model.predict(&s.coords, &s.features).unwrap();
    assert!(p.iter().all(|v| (0.0..=1.0).contains(v)), "{p:?}");
    // The published weights predict the same on the CPU.
    let dir = tempfile::tempdir().unwrap();
    model.save(dir.path().join("m")).unwrap();
    let on_cpu = TravModel::load(dir.path().join("m"), &default_cpu_device()).unwrap();
    let q = on_cpu.predict(&s.coords, &s.features).unwrap();
    assert_close("online model on cpu", &f32s(&p), &f32s(&q), NET_TOL);
    learner.shutdown().unwrap();
}
