//! `bench conv`: one submanifold 3×3×3 convolution, trav-net's generic burn path (on the CPU or
//! the `--device`) against its fast faer path (CPU), forward and forward + backward.

use std::time::Instant;

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use trav_net::burn::tensor::{Tensor, TensorData};
use trav_net::{
    CoordSet, DeviceKernelMap, Parallelism, dense_coords, fast_conv_backward, fast_conv_forward,
    plane_coords, submanifold_conv,
};

use super::{DeviceArg, open_device};

/// Timed repetitions per measure (the median is reported, after one warm-up).
const REPS: usize = 7;

/// The coordinates of a benchmark case.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BenchCase {
    /// A 2.5D surface ([`trav_net::plane_coords`]).
    Plane,
    /// A dense cube ([`trav_net::dense_coords`]).
    Dense,
}

/// `bench conv`.
#[derive(Args, Debug)]
pub struct BenchConvArgs {
    /// Coordinates: `plane` (a 2.5D surface) or `dense` (a cube).
    #[arg(long, value_enum)]
    case: BenchCase,
    /// Active sites.
    #[arg(long, default_value_t = 20000)]
    n: usize,
    /// Input channels.
    #[arg(long, default_value_t = 16)]
    cin: usize,
    /// Output channels.
    #[arg(long, default_value_t = 32)]
    cout: usize,
    /// Where the generic path runs: `cpu`, or `wgpu` / `cuda` in a build with that feature
    /// (the fast path is CPU-only and always runs on the CPU).
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
}

/// The JSON line of `bench conv` (median milliseconds).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConvBenchReport {
    /// `plane` or `dense`.
    pub case: BenchCase,
    /// Active sites.
    pub n: usize,
    /// Kernel-map pairs (over all 27 offsets).
    pub pairs: usize,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Threads: the fast path's pool and rayon's global pool, which the generic path's kernels
    /// use too (`--threads`, 0 = all cores).
    pub threads: usize,
    /// The device of the generic path (`cpu (flex)`, `wgpu (ADAPTER)`).
    pub device: String,
    /// How the generic path gathers and scatters rows on that device (`Select` on the CPU,
    /// `GatherScatter` on a GPU: trav-net's `RowIndexing`).
    pub indexing: String,
    /// Generic burn path, forward.
    pub generic_fwd_ms: f64,
    /// Generic burn path, forward + backward (input and weight gradients).
    pub generic_fwd_bwd_ms: f64,
    /// Fast faer path, forward.
    pub fast_fwd_ms: f64,
    /// Fast faer path, forward + backward.
    pub fast_fwd_bwd_ms: f64,
}

fn median_ms(mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..REPS)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// Times one 3×3×3 submanifold layer on `n` sites of `case` (random inputs and weights, seed
/// 0): the generic burn path on `device` against the fast path on `threads` threads. Every
/// generic measure reads its result back to the host, so a GPU's time includes finishing its
/// queue (and the read-back of `[n, cout]` floats).
///
/// # Errors
/// `n`, `cin`, `cout` or `threads` of 0; a device this build or machine lacks; a thread pool
/// that cannot be built.
pub fn bench_conv(
    case: BenchCase,
    n: usize,
    cin: usize,
    cout: usize,
    threads: usize,
    device: DeviceArg,
) -> Result<ConvBenchReport> {
    if n == 0 || cin == 0 || cout == 0 || threads == 0 {
        bail!(
            "bench conv: --n, --cin, --cout and --threads must be positive (got {n}, {cin}, {cout}, {threads})"
        );
    }
    let (device, device_name) = open_device(device)?;
    let coords = match case {
        BenchCase::Plane => plane_coords(n),
        BenchCase::Dense => dense_coords(n),
    };
    let map = CoordSet::new(coords)?.subm_map();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let x: Vec<f32> = (0..n * cin).map(|_| rng.random_range(-1.0..1.0)).collect();
    let w: Vec<f32> = (0..27 * cin * cout)
        .map(|_| rng.random_range(-0.1..0.1))
        .collect();
    let dy = vec![1.0f32; n * cout];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| anyhow::anyhow!("bench conv: cannot build a {threads}-thread pool: {e}"))?;
    let par = if threads == 1 {
        Parallelism::Sequential
    } else {
        Parallelism::Threads(threads)
    };
    Ok(pool.install(|| {
        let ad = device.clone().autodiff();
        let dmap = DeviceKernelMap::new(map.clone(), &device);
        let admap = DeviceKernelMap::new(map.clone(), &ad);
        let xt = Tensor::<2>::from_data(TensorData::new(x.clone(), [n, cin]), &device);
        let wt = Tensor::<3>::from_data(TensorData::new(w.clone(), [27, cin, cout]), &device);
        let generic_fwd_ms = median_ms(|| {
            let _ = submanifold_conv(xt.clone(), wt.clone(), &dmap).into_data();
        });
        let generic_fwd_bwd_ms = median_ms(|| {
            let xa =
                Tensor::<2>::from_data(TensorData::new(x.clone(), [n, cin]), &ad).require_grad();
            let wa = Tensor::<3>::from_data(TensorData::new(w.clone(), [27, cin, cout]), &ad)
                .require_grad();
            let g = submanifold_conv(xa.clone(), wa.clone(), &admap)
                .sum()
                .backward();
            let _ = xa.grad(&g).map(|t| t.into_data());
            let _ = wa.grad(&g).map(|t| t.into_data());
        });
        let fast_fwd_ms = median_ms(|| {
            let _ = fast_conv_forward(&map, &x, &w, cin, cout, par);
        });
        let fast_fwd_bwd_ms = median_ms(|| {
            let _ = fast_conv_forward(&map, &x, &w, cin, cout, par);
            let _ = fast_conv_backward(&map, &x, &w, &dy, cin, cout, par);
        });
        ConvBenchReport {
            case,
            n,
            pairs: map.num_pairs(),
            cin,
            cout,
            threads,
            device: device_name,
            indexing: format!("{:?}", dmap.indexing),
            generic_fwd_ms,
            generic_fwd_bwd_ms,
            fast_fwd_ms,
            fast_fwd_bwd_ms,
        }
    }))
}

/// Runs `bench conv` with the fast path on `threads` threads (the global `--threads`; 0 = all
/// cores): prints the report as one JSON line.
pub fn cmd_bench_conv(a: &BenchConvArgs, threads: usize) -> Result<()> {
    let threads = if threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        threads
    };
    let report = bench_conv(a.case, a.n, a.cin, a.cout, threads, a.device)?;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
