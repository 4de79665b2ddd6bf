//! Sparse convolution layers on burn's backend-generic tensor ops.
//!
//! Every layer is a row gather, a dense `matmul` per kernel offset and a scatter-add, so burn's
//! autodiff differentiates it on any backend. The functional forms ([`submanifold_conv`],
//! [`strided_conv`], [`inverse_conv`]) take a [`DeviceKernelMap`]: the index tensors of one
//! [`KernelMap`] on one device, and the [`RowIndexing`] (which burn ops gather and scatter the
//! rows) that suits that device.

use std::sync::Arc;

use burn::module::{Module, Param};
use burn::nn::{BatchNorm, BatchNormConfig};
use burn::tensor::{Device, IndexingUpdateOp, Int, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::sparse::{KernelMap, STRIDED_KERNEL_VOLUME, SUBM_KERNEL_VOLUME};

/// Which burn ops gather and scatter-add the rows of a sparse feature matrix.
///
/// Both give the same result to float rounding (a unit test compares them on the CPU, the
/// `wgpu` tests compare the GPU form on wgpu with the CPU form on `flex`). The difference is
/// how burn's backends run them:
///
/// - On burn's cubecl backends (wgpu, CUDA) `select_assign` — the scatter-add of
///   [`RowIndexing::Select`], and the backward of every `select` — runs **one thread per
///   column**, each walking all the value rows serially (burn-cubecl 0.22
///   `select_assign_kernel`): correct with duplicate indices, but a layer of 16 channels and
///   10⁵ pairs gets 16 threads. `scatter_nd` (one thread per value, a plain read-modify-write)
///   is parallel but loses updates when two pairs share an output row, which every convolution
///   has. [`RowIndexing::GatherScatter`] uses the element-wise `gather` and `scatter`
///   ([`IndexingUpdateOp::Add`]) with the row index broadcast over the columns: burn-cubecl
///   runs `scatter` add as one thread per value with an atomic float add (where the device adds
///   f32 atomically, else with its serial kernel; lavapipe's Vulkan reports
///   `shaderBufferFloat32AtomicAdd`), and `gather`'s backward is that same scatter, so the forward and both
///   gradients run in parallel and sum duplicates exactly once each (in an unfixed order: the
///   rounding may differ between runs).
/// - On the CPU backends (`flex`, `ndarray`) `select` / `select_assign` are the fast form
///   (contiguous row copies), and the `flex` submanifold convolution usually takes the fast
///   CPU path anyway.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowIndexing {
    /// `select` gathers rows, `select_assign` (add) scatters them: the CPU form.
    Select,
    /// `gather` / `scatter` (add) with the row index broadcast over the columns: the GPU form.
    GatherScatter,
}

impl RowIndexing {
    /// The form for `device`: [`RowIndexing::Select`] on `flex` and `ndarray` (plain or
    /// autodiff), [`RowIndexing::GatherScatter`] on every other backend.
    pub fn for_device(device: &Device) -> Self {
        // `Device`'s equality compares the hardware and ignores the autodiff context.
        #[cfg(feature = "flex")]
        if *device == Device::flex() {
            return Self::Select;
        }
        // burn 0.22 deprecates NdArray in favour of Flex; it stays selectable by feature.
        #[cfg(feature = "ndarray")]
        #[allow(deprecated)]
        if *device == Device::ndarray() {
            return Self::Select;
        }
        #[cfg(not(any(feature = "flex", feature = "ndarray")))]
        let _ = device;
        Self::GatherScatter
    }

    /// Rows `rows` of `src`.
    ///
    /// # Shapes
    /// - `src`: `[N, C]`, `rows`: `[M]`
    /// - output: `[M, C]`
    pub fn select_rows(self, src: Tensor<2>, rows: Tensor<1, Int>) -> Tensor<2> {
        match self {
            Self::Select => src.select(0, rows),
            Self::GatherScatter => {
                let [_, c] = src.dims();
                let [m] = rows.dims();
                src.gather(0, rows.unsqueeze_dim::<2>(1).expand([m, c]))
            }
        }
    }

    /// `base` with row `rows[i]` of it increased by row `i` of `values`, duplicates summed.
    ///
    /// # Shapes
    /// - `base`: `[N, C]`, `rows`: `[M]`, `values`: `[M, C]`
    /// - output: `[N, C]`
    pub fn add_rows(self, base: Tensor<2>, rows: Tensor<1, Int>, values: Tensor<2>) -> Tensor<2> {
        match self {
            Self::Select => base.select_assign(0, rows, values, IndexingUpdateOp::Add),
            Self::GatherScatter => {
                let [m, c] = values.dims();
                let index = rows.unsqueeze_dim::<2>(1).expand([m, c]);
                base.scatter(0, index, values, IndexingUpdateOp::Add)
            }
        }
    }
}

/// Index tensors of a [`KernelMap`] on one device.
#[derive(Debug, Clone)]
pub struct DeviceKernelMap {
    /// The host map these tensors were built from.
    pub map: Arc<KernelMap>,
    /// Per offset: `(offset index, in rows, out rows)`, offsets without pairs and the identity
    /// offset left out.
    pub offsets: Vec<(usize, Tensor<1, Int>, Tensor<1, Int>)>,
    /// All `in rows` of `offsets`, concatenated in order.
    pub in_cat: Option<Tensor<1, Int>>,
    /// All `out rows` of `offsets`, concatenated in order.
    pub out_cat: Option<Tensor<1, Int>>,
    /// Whether [`SubmConv3d`] may use the fast CPU path (f32 `flex` tensors only).
    pub fast_cpu: bool,
    /// How the generic path gathers and scatters rows ([`RowIndexing::for_device`] by default).
    pub indexing: RowIndexing,
}

fn index_tensor(rows: &[u32], device: &Device) -> Tensor<1, Int> {
    let data: Vec<i64> = rows.iter().map(|&r| i64::from(r)).collect();
    let n = data.len();
    Tensor::from_data(TensorData::new(data, [n]), device)
}

impl DeviceKernelMap {
    /// Uploads the index lists of `map` to `device`, with the [`RowIndexing`] of `device`.
    pub fn new(map: Arc<KernelMap>, device: &Device) -> Self {
        let mut offsets = Vec::new();
        let mut all_in = Vec::new();
        let mut all_out = Vec::new();
        for (k, p) in map.pairs.iter().enumerate() {
            if p.is_empty() || map.identity_offset == Some(k) {
                continue;
            }
            all_in.extend_from_slice(&p.in_rows);
            all_out.extend_from_slice(&p.out_rows);
            offsets.push((
                k,
                index_tensor(&p.in_rows, device),
                index_tensor(&p.out_rows, device),
            ));
        }
        let (in_cat, out_cat) = if all_in.is_empty() {
            (None, None)
        } else {
            (
                Some(index_tensor(&all_in, device)),
                Some(index_tensor(&all_out, device)),
            )
        };
        Self {
            map,
            offsets,
            in_cat,
            out_cat,
            fast_cpu: false,
            indexing: RowIndexing::for_device(device),
        }
    }

    /// Sets the [`RowIndexing`] of the generic path (both forms run on every backend).
    pub fn with_indexing(mut self, indexing: RowIndexing) -> Self {
        self.indexing = indexing;
        self
    }

    /// Enables or disables the fast CPU path for this map.
    pub fn with_fast_cpu(mut self, fast_cpu: bool) -> Self {
        self.fast_cpu = fast_cpu;
        self
    }
}

/// Submanifold convolution through the fast CPU path when `map.fast_cpu` is set and the
/// `flex` feature is on, else the generic path.
pub(crate) fn submanifold_conv_auto(
    x: Tensor<2>,
    weight: Tensor<3>,
    map: &DeviceKernelMap,
) -> Tensor<2> {
    #[cfg(feature = "flex")]
    if map.fast_cpu {
        return crate::fast_autodiff::fast_submanifold_conv(x, weight, map);
    }
    submanifold_conv(x, weight, map)
}

fn offset_weight(weight: &Tensor<3>, k: usize) -> Tensor<2> {
    let [_, cin, cout] = weight.dims();
    weight.clone().narrow(0, k, 1).reshape([cin, cout])
}

fn zeros_like_rows(rows: usize, cols: usize, like: &Tensor<2>) -> Tensor<2> {
    Tensor::zeros([rows, cols], (&like.device(), like.dtype()))
}

/// Submanifold 3×3×3 sparse convolution: outputs at exactly the input sites,
/// `out[o] = Σ_k Σ_{(i,o) ∈ map_k} x[i] · W[k]`, no bias.
///
/// # Shapes
/// - `x`: `[N, C_in]`
/// - `weight`: `[27, C_in, C_out]`
/// - output: `[N, C_out]`
pub fn submanifold_conv(x: Tensor<2>, weight: Tensor<3>, map: &DeviceKernelMap) -> Tensor<2> {
    let cout = weight.dims()[2];
    let base = match map.map.identity_offset {
        Some(c) => x.clone().matmul(offset_weight(&weight, c)),
        None => zeros_like_rows(map.map.n_out, cout, &x),
    };
    scatter_offsets(base, &x, &weight, map, false)
}

/// Gathers `src` rows per offset, multiplies by that offset's weight and scatter-adds into
/// `base`. `transpose` swaps the roles of in and out rows (the inverse convolution).
fn scatter_offsets(
    base: Tensor<2>,
    src: &Tensor<2>,
    weight: &Tensor<3>,
    map: &DeviceKernelMap,
    transpose: bool,
) -> Tensor<2> {
    let (Some(in_cat), Some(out_cat)) = (&map.in_cat, &map.out_cat) else {
        return base;
    };
    let parts: Vec<Tensor<2>> = map
        .offsets
        .iter()
        .map(|(k, in_rows, out_rows)| {
            let rows = if transpose { out_rows } else { in_rows };
            map.indexing
                .select_rows(src.clone(), rows.clone())
                .matmul(offset_weight(weight, *k))
        })
        .collect();
    let values = Tensor::cat(parts, 0);
    let target = if transpose { in_cat } else { out_cat };
    map.indexing.add_rows(base, target.clone(), values)
}

/// Strided sparse convolution, kernel 2, stride 2: `out[⌊c/2⌋] += x[c] · W[c − 2⌊c/2⌋]`.
///
/// # Shapes
/// - `x`: `[N_fine, C_in]`
/// - `weight`: `[8, C_in, C_out]`
/// - output: `[N_coarse, C_out]`
pub fn strided_conv(x: Tensor<2>, weight: Tensor<3>, map: &DeviceKernelMap) -> Tensor<2> {
    let cout = weight.dims()[2];
    let base = zeros_like_rows(map.map.n_out, cout, &x);
    scatter_offsets(base, &x, &weight, map, false)
}

/// Inverse (transposed) convolution of a stride-2 map: restores exactly the fine coordinates
/// of the encoder, `out[c] = x[⌊c/2⌋] · W[c − 2⌊c/2⌋]`.
///
/// # Shapes
/// - `x`: `[N_coarse, C_in]`
/// - `weight`: `[8, C_in, C_out]`
/// - output: `[N_fine, C_out]`
pub fn inverse_conv(x: Tensor<2>, weight: Tensor<3>, map: &DeviceKernelMap) -> Tensor<2> {
    let cout = weight.dims()[2];
    let base = zeros_like_rows(map.map.n_in, cout, &x);
    scatter_offsets(base, &x, &weight, map, true)
}

/// Kaiming-uniform weights `[k, cin, cout]`, bound `sqrt(6 / (k·cin))`, from a seeded RNG.
pub(crate) fn kaiming_weight(
    k: usize,
    cin: usize,
    cout: usize,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Tensor<3> {
    let bound = (6.0 / (k * cin) as f64).sqrt() as f32;
    let data: Vec<f32> = (0..k * cin * cout)
        .map(|_| rng.random_range(-bound..bound))
        .collect();
    Tensor::from_data(TensorData::new(data, [k, cin, cout]), device)
}

/// Submanifold 3×3×3 convolution module (no bias).
#[derive(Module, Debug)]
pub struct SubmConv3d {
    /// Weight `[27, C_in, C_out]`.
    pub weight: Param<Tensor<3>>,
}

impl SubmConv3d {
    /// A layer with Kaiming-uniform weights drawn from `rng`.
    pub fn init(cin: usize, cout: usize, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        Self {
            weight: Param::from_tensor(kaiming_weight(SUBM_KERNEL_VOLUME, cin, cout, rng, device)),
        }
    }

    /// See [`submanifold_conv`]; uses the fast CPU path when `map.fast_cpu` is set.
    ///
    /// # Shapes
    /// `[N, C_in]` → `[N, C_out]`
    pub fn forward(&self, x: Tensor<2>, map: &DeviceKernelMap) -> Tensor<2> {
        submanifold_conv_auto(x, self.weight.val(), map)
    }
}

/// Strided (2×2×2, stride 2) sparse convolution module (no bias).
#[derive(Module, Debug)]
pub struct StridedConv3d {
    /// Weight `[8, C_in, C_out]`.
    pub weight: Param<Tensor<3>>,
}

impl StridedConv3d {
    /// A layer with Kaiming-uniform weights drawn from `rng`.
    pub fn init(cin: usize, cout: usize, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        Self {
            weight: Param::from_tensor(kaiming_weight(
                STRIDED_KERNEL_VOLUME,
                cin,
                cout,
                rng,
                device,
            )),
        }
    }

    /// See [`strided_conv`].
    ///
    /// # Shapes
    /// `[N_fine, C_in]` → `[N_coarse, C_out]`
    pub fn forward(&self, x: Tensor<2>, map: &DeviceKernelMap) -> Tensor<2> {
        strided_conv(x, self.weight.val(), map)
    }
}

/// Inverse convolution module reusing an encoder stride-2 map (no bias).
#[derive(Module, Debug)]
pub struct InverseConv3d {
    /// Weight `[8, C_in, C_out]`.
    pub weight: Param<Tensor<3>>,
}

impl InverseConv3d {
    /// A layer with Kaiming-uniform weights drawn from `rng`.
    pub fn init(cin: usize, cout: usize, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        Self {
            weight: Param::from_tensor(kaiming_weight(
                STRIDED_KERNEL_VOLUME,
                cin,
                cout,
                rng,
                device,
            )),
        }
    }

    /// See [`inverse_conv`].
    ///
    /// # Shapes
    /// `[N_coarse, C_in]` → `[N_fine, C_out]`
    pub fn forward(&self, x: Tensor<2>, map: &DeviceKernelMap) -> Tensor<2> {
        inverse_conv(x, self.weight.val(), map)
    }
}

/// BatchNorm over the active sites (rows) of a sparse feature matrix.
///
/// Training (an autodiff device and a module in training mode) normalises with the batch mean
/// and biased variance of each channel over all active sites and updates the running
/// statistics with `momentum`; evaluation uses the running statistics.
///
/// # Shapes
/// `[N, C]` → `[N, C]`
pub fn sparse_batch_norm(bn: &BatchNorm, x: Tensor<2>) -> Tensor<2> {
    bn.forward(x)
}

/// A BatchNorm layer for `channels` channels.
pub(crate) fn batch_norm(
    channels: usize,
    epsilon: f64,
    momentum: f64,
    device: &Device,
) -> BatchNorm {
    BatchNormConfig::new(channels)
        .with_epsilon(epsilon)
        .with_momentum(momentum)
        .init(device)
}

/// Concatenates the channels of two feature matrices on the same sites (a UNet skip).
///
/// # Shapes
/// `[N, C_a]`, `[N, C_b]` → `[N, C_a + C_b]`
pub fn concat_skip(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    Tensor::cat(vec![a, b], 1)
}
