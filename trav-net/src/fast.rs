//! Fast CPU path of the submanifold convolution: gather + GEMM (faer) + scatter-add, forward
//! and backward (input gradient and weight gradient), on plain `f32` slices.
//!
//! The kernel map is the same cached [`KernelMap`] the generic burn path uses. Per offset `k`
//! with pairs `(i, o)`:
//! - forward: `G = X[in_k]` (gather), `Y[out_k] += G · W_k` (GEMM + scatter-add); the identity
//!   offset is one GEMM straight into `Y`;
//! - input gradient: `dX[in_k] += dY[out_k] · W_kᵀ`;
//! - weight gradient: `dW_k = X[in_k]ᵀ · dY[out_k]`.

use std::time::Instant;

use faer::{Accum, MatMut, MatRef, Par};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TravNetError};
use crate::sparse::{CoordSet, KernelMap};

fn check_shapes(
    map: &KernelMap,
    x: &[f32],
    n_rows: usize,
    w: &[f32],
    cin: usize,
    cout: usize,
) -> Result<()> {
    if x.len() != n_rows * cin {
        return Err(TravNetError::Length {
            what: "fast conv input",
            expected: n_rows * cin,
            actual: x.len(),
        });
    }
    let wl = map.kernel_volume() * cin * cout;
    if w.len() != wl {
        return Err(TravNetError::Length {
            what: "fast conv weight",
            expected: wl,
            actual: w.len(),
        });
    }
    Ok(())
}

fn gather(src: &[f32], width: usize, rows: &[u32], dst: &mut Vec<f32>) {
    dst.clear();
    dst.reserve(rows.len() * width);
    for &r in rows {
        let r = r as usize * width;
        dst.extend_from_slice(&src[r..r + width]);
    }
}

fn scatter_add(dst: &mut [f32], width: usize, rows: &[u32], src: &[f32]) {
    for (j, &r) in rows.iter().enumerate() {
        let d = &mut dst[r as usize * width..(r as usize + 1) * width];
        for (a, b) in d.iter_mut().zip(&src[j * width..(j + 1) * width]) {
            *a += *b;
        }
    }
}

fn gemm(
    dst: &mut [f32],
    m: usize,
    n: usize,
    accum: Accum,
    a: MatRef<'_, f32>,
    b: MatRef<'_, f32>,
    par: Par,
) {
    let dst = MatMut::from_row_major_slice_mut(dst, m, n);
    faer::linalg::matmul::matmul(dst, accum, a, b, 1.0f32, par);
}

/// Forward pass of a sparse convolution on `f32` slices (row-major).
///
/// # Shapes
/// - `x`: `[map.n_in, cin]`, `w`: `[K, cin, cout]`
/// - output: `[map.n_out, cout]`
///
/// # Errors
/// [`TravNetError::Length`] for buffers of the wrong size.
pub fn fast_conv_forward(
    map: &KernelMap,
    x: &[f32],
    w: &[f32],
    cin: usize,
    cout: usize,
    par: Par,
) -> Result<Vec<f32>> {
    check_shapes(map, x, map.n_in, w, cin, cout)?;
    let mut y = vec![0.0f32; map.n_out * cout];
    let (mut g, mut t) = (Vec::new(), Vec::new());
    for (k, p) in map.pairs.iter().enumerate() {
        if p.is_empty() {
            continue;
        }
        let wk = MatRef::from_row_major_slice(&w[k * cin * cout..(k + 1) * cin * cout], cin, cout);
        if map.identity_offset == Some(k) {
            let xm = MatRef::from_row_major_slice(x, map.n_in, cin);
            gemm(&mut y, map.n_out, cout, Accum::Add, xm, wk, par);
            continue;
        }
        gather(x, cin, &p.in_rows, &mut g);
        t.resize(p.len() * cout, 0.0);
        let gm = MatRef::from_row_major_slice(&g, p.len(), cin);
        gemm(&mut t, p.len(), cout, Accum::Replace, gm, wk, par);
        scatter_add(&mut y, cout, &p.out_rows, &t);
    }
    Ok(y)
}

/// Backward pass: `(dX, dW)` of a sparse convolution given the output gradient `dy`.
///
/// # Shapes
/// - `x`: `[map.n_in, cin]`, `w`: `[K, cin, cout]`, `dy`: `[map.n_out, cout]`
/// - output: `dX` `[map.n_in, cin]`, `dW` `[K, cin, cout]`
///
/// # Errors
/// [`TravNetError::Length`] for buffers of the wrong size.
pub fn fast_conv_backward(
    map: &KernelMap,
    x: &[f32],
    w: &[f32],
    dy: &[f32],
    cin: usize,
    cout: usize,
    par: Par,
) -> Result<(Vec<f32>, Vec<f32>)> {
    check_shapes(map, x, map.n_in, w, cin, cout)?;
    if dy.len() != map.n_out * cout {
        return Err(TravNetError::Length {
            what: "fast conv output gradient",
            expected: map.n_out * cout,
            actual: dy.len(),
        });
    }
    let mut dx = vec![0.0f32; map.n_in * cin];
    let mut dw = vec![0.0f32; w.len()];
    let (mut gx, mut gy, mut t) = (Vec::new(), Vec::new(), Vec::new());
    for (k, p) in map.pairs.iter().enumerate() {
        if p.is_empty() {
            continue;
        }
        let wk = MatRef::from_row_major_slice(&w[k * cin * cout..(k + 1) * cin * cout], cin, cout);
        let dwk = &mut dw[k * cin * cout..(k + 1) * cin * cout];
        if map.identity_offset == Some(k) {
            let xm = MatRef::from_row_major_slice(x, map.n_in, cin);
            let dym = MatRef::from_row_major_slice(dy, map.n_out, cout);
            gemm(&mut dx, map.n_in, cin, Accum::Add, dym, wk.transpose(), par);
            gemm(dwk, cin, cout, Accum::Replace, xm.transpose(), dym, par);
            continue;
        }
        gather(x, cin, &p.in_rows, &mut gx);
        gather(dy, cout, &p.out_rows, &mut gy);
        let gxm = MatRef::from_row_major_slice(&gx, p.len(), cin);
        let gym = MatRef::from_row_major_slice(&gy, p.len(), cout);
        gemm(dwk, cin, cout, Accum::Replace, gxm.transpose(), gym, par);
        t.resize(p.len() * cin, 0.0);
        gemm(
            &mut t,
            p.len(),
            cin,
            Accum::Replace,
            gym,
            wk.transpose(),
            par,
        );
        scatter_add(&mut dx, cin, &p.in_rows, &t);
    }
    Ok((dx, dw))
}

/// The two coordinate cases of `trav-pipeline bench conv` (DESIGN.md §7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BenchCase {
    /// A 2.5D surface, see [`crate::plane_coords`].
    Plane,
    /// A dense blob, see [`crate::dense_coords`].
    Dense,
}

impl std::str::FromStr for BenchCase {
    type Err = TravNetError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "plane" => Ok(Self::Plane),
            "dense" => Ok(Self::Dense),
            other => Err(TravNetError::Config {
                reason: format!("unknown bench case {other:?} (expected plane or dense)"),
            }),
        }
    }
}

impl std::fmt::Display for BenchCase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Plane => "plane",
            Self::Dense => "dense",
        })
    }
}

/// The JSON line of `trav-pipeline bench conv` (median milliseconds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// Threads of the fast path (the generic path runs burn's own scheduling).
    pub threads: usize,
    /// Generic burn path, forward.
    pub generic_fwd_ms: f64,
    /// Generic burn path, forward + backward (input and weight gradients).
    pub generic_fwd_bwd_ms: f64,
    /// Fast faer path, forward.
    pub fast_fwd_ms: f64,
    /// Fast faer path, forward + backward.
    pub fast_fwd_bwd_ms: f64,
}

/// Number of timed repetitions of [`bench_conv`] (the median is reported).
pub const BENCH_REPS: usize = 7;

fn median_ms(mut f: impl FnMut()) -> f64 {
    f(); // warm-up
    let mut t: Vec<f64> = (0..BENCH_REPS)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// Times one submanifold 3×3×3 layer (generic burn path on the default CPU device vs the fast
/// faer path with `threads` threads), forward and forward + backward, median of
/// [`BENCH_REPS`] runs after one warm-up.
///
/// # Errors
/// [`TravNetError::Config`] for `n`, `cin`, `cout` or `threads` of 0 or a thread pool that
/// cannot be built.
pub fn bench_conv(
    case: BenchCase,
    n: usize,
    cin: usize,
    cout: usize,
    threads: usize,
) -> Result<ConvBenchReport> {
    use burn::tensor::{Tensor, TensorData};
    if n == 0 || cin == 0 || cout == 0 || threads == 0 {
        return Err(TravNetError::Config {
            reason: format!(
                "bench conv needs n, cin, cout, threads > 0 (got {n}, {cin}, {cout}, {threads})"
            ),
        });
    }
    let coords = match case {
        BenchCase::Plane => crate::sparse::plane_coords(n),
        BenchCase::Dense => crate::sparse::dense_coords(n),
    };
    let set = CoordSet::new(coords)?;
    let map = set.subm_map();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let x: Vec<f32> = (0..n * cin).map(|_| rng.random_range(-1.0..1.0)).collect();
    let w: Vec<f32> = (0..27 * cin * cout)
        .map(|_| rng.random_range(-0.1..0.1))
        .collect();
    let dy = vec![1.0f32; n * cout];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| TravNetError::Config {
            reason: format!("cannot build a {threads}-thread pool: {e}"),
        })?;
    pool.install(|| {
        let par = if threads == 1 {
            Par::Seq
        } else {
            Par::rayon(threads)
        };
        let device = crate::default_cpu_device();
        let ad = device.clone().autodiff();
        let dmap = crate::layers::DeviceKernelMap::new(map.clone(), &device);
        let admap = crate::layers::DeviceKernelMap::new(map.clone(), &ad);
        let xt = Tensor::<2>::from_data(TensorData::new(x.clone(), [n, cin]), &device);
        let wt = Tensor::<3>::from_data(TensorData::new(w.clone(), [27, cin, cout]), &device);
        let generic_fwd_ms = median_ms(|| {
            let y = crate::layers::submanifold_conv(xt.clone(), wt.clone(), &dmap);
            let _ = y.into_data();
        });
        let generic_fwd_bwd_ms = median_ms(|| {
            let xa =
                Tensor::<2>::from_data(TensorData::new(x.clone(), [n, cin]), &ad).require_grad();
            let wa = Tensor::<3>::from_data(TensorData::new(w.clone(), [27, cin, cout]), &ad)
                .require_grad();
            let y = crate::layers::submanifold_conv(xa.clone(), wa.clone(), &admap);
            let g = y.sum().backward();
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
        Ok(ConvBenchReport {
            case,
            n,
            pairs: map.num_pairs(),
            cin,
            cout,
            threads,
            generic_fwd_ms,
            generic_fwd_bwd_ms,
            fast_fwd_ms,
            fast_fwd_bwd_ms,
        })
    })
}
