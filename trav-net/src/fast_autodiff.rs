//! The fast CPU convolution as a custom burn autodiff op on the `flex` backend.
//!
//! [`fast_submanifold_conv`] unwraps the dispatch tensors: when both inputs are f32 `flex`
//! tensors (plain or autodiff) it runs [`fast_conv_forward`] and, on an autodiff device,
//! registers a backward step (a [`Backward`] implementation) that calls
//! [`fast_conv_backward`] with the same cached [`KernelMap`]. Any other backend or dtype falls
//! back to the generic path, so callers can use it unconditionally.
//!
//! Both passes run on the current rayon pool (sequential GEMMs when it has one thread).
//! Contiguous f32 tensors are read in place (no copy): the backward state holds the `flex`
//! tensors themselves (reference-counted), and results are wrapped without copying.

use std::borrow::Cow;
use std::sync::Arc;

use burn::tensor::{DType, Tensor, TensorData, read_sync};
use burn_autodiff::checkpoint::base::Checkpointer;
use burn_autodiff::checkpoint::strategy::NoCheckpointing;
use burn_autodiff::grads::Gradients;
use burn_autodiff::ops::{Backward, Ops, OpsKind};
use burn_backend::ops::FloatTensorOps;
use burn_dispatch::{BackendTensor, DispatchTensor, DispatchTensorKind};
use burn_flex::{Flex, FlexDevice, FlexTensor};

use crate::fast::{Parallelism, fast_conv_backward, fast_conv_forward};
use crate::layers::{DeviceKernelMap, submanifold_conv};
use crate::sparse::KernelMap;

type FlexFloat = <Flex as burn_backend::BackendTypes>::FloatTensorPrimitive;

/// Faer parallelism following the current rayon pool (as `flex`'s own kernels do): parallel
/// blocks when the pool has more than one thread.
fn pool_par() -> Parallelism {
    if rayon::current_num_threads() > 1 {
        Parallelism::Threads(0)
    } else {
        Parallelism::Sequential
    }
}

/// The f32 values of a `flex` tensor: borrowed when contiguous, else copied out.
fn read_f32(t: &FlexTensor) -> Option<Cow<'_, [f32]>> {
    if t.dtype() != DType::F32 {
        return None;
    }
    if let Some(v) = t.as_slice::<f32>() {
        return Some(Cow::Borrowed(v));
    }
    let data = read_sync(<Flex as FloatTensorOps<Flex>>::float_into_data(t.clone())).ok()?;
    data.try_into_vec::<f32>().ok().map(Cow::Owned)
}

fn flex_tensor(values: Vec<f32>, shape: [usize; 2], device: &FlexDevice) -> FlexFloat {
    <Flex as FloatTensorOps<Flex>>::float_from_data(TensorData::new(values, shape), device)
}

fn flex_tensor3(values: Vec<f32>, shape: [usize; 3], device: &FlexDevice) -> FlexFloat {
    <Flex as FloatTensorOps<Flex>>::float_from_data(TensorData::new(values, shape), device)
}

#[derive(Debug)]
struct FastSubmBackward;

#[derive(Debug, Clone)]
struct FastSubmState {
    map: Arc<KernelMap>,
    x: FlexTensor,
    w: FlexTensor,
    cin: usize,
    cout: usize,
}

impl Backward<Flex, 2> for FastSubmBackward {
    type State = FastSubmState;

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let s = ops.state;
        let dy_t = grads.consume::<Flex>(&ops.node);
        let [px, pw] = ops.parents;
        let (Some(dy), Some(x), Some(w)) = (read_f32(&dy_t), read_f32(&s.x), read_f32(&s.w)) else {
            return;
        };
        let Ok((dx, dw)) = fast_conv_backward(&s.map, &x, &w, &dy, s.cin, s.cout, pool_par())
        else {
            return;
        };
        if let Some(node) = px {
            grads.register::<Flex>(node.id, flex_tensor(dx, [s.map.n_in, s.cin], &FlexDevice));
        }
        if let Some(node) = pw {
            grads.register::<Flex>(
                node.id,
                flex_tensor3(dw, [s.map.kernel_volume(), s.cin, s.cout], &FlexDevice),
            );
        }
    }
}

/// Submanifold convolution through the fast CPU path where possible (f32 `flex` tensors,
/// plain or autodiff), else through [`submanifold_conv`]. Same result to float rounding.
///
/// # Shapes
/// - `x`: `[N, C_in]`, `weight`: `[27, C_in, C_out]`
/// - output: `[N, C_out]`
pub fn fast_submanifold_conv(x: Tensor<2>, weight: Tensor<3>, map: &DeviceKernelMap) -> Tensor<2> {
    try_fast_submanifold_conv(&x, &weight, map).unwrap_or_else(|| submanifold_conv(x, weight, map))
}

/// The fast CPU path of [`fast_submanifold_conv`] alone: `None` when it does not apply (not
/// f32, not `flex`, an autodiff tensor mixed with a plain one, or shapes that do not fit the
/// map), so a caller can tell which path ran.
///
/// # Shapes
/// - `x`: `[N, C_in]`, `weight`: `[K, C_in, C_out]`
/// - output: `[N_out, C_out]`
pub fn try_fast_submanifold_conv(
    x: &Tensor<2>,
    weight: &Tensor<3>,
    map: &DeviceKernelMap,
) -> Option<Tensor<2>> {
    if x.dtype() != DType::F32 || weight.dtype() != DType::F32 {
        return None;
    }
    let [n, cin] = x.dims();
    let [k, wcin, cout] = weight.dims();
    if n != map.map.n_in || k != map.map.kernel_volume() || wcin != cin {
        return None;
    }
    let DispatchTensor {
        kind: xk,
        autodiff: xctx,
    } = x.clone().into_dispatch();
    let DispatchTensor {
        kind: wk,
        autodiff: wctx,
    } = weight.clone().into_dispatch();
    let ctx = xctx.merge(wctx);
    let shape = [map.map.n_out, cout];
    let kind = match (xk, wk) {
        // Autodiff tensors are `Autodiff(Flex(BackendTensor::Autodiff(_)))`.
        (DispatchTensorKind::Autodiff(xi), DispatchTensorKind::Autodiff(wi)) => {
            let (
                DispatchTensorKind::Flex(BackendTensor::Autodiff(xa)),
                DispatchTensorKind::Flex(BackendTensor::Autodiff(wa)),
            ) = (*xi, *wi)
            else {
                return None;
            };
            let y = {
                let (xv, wv) = (read_f32(xa.primitive())?, read_f32(wa.primitive())?);
                fast_conv_forward(&map.map, &xv, &wv, cin, cout, pool_par()).ok()?
            };
            let out = flex_tensor(y, shape, &FlexDevice);
            let ad = match FastSubmBackward
                .prepare::<NoCheckpointing>([xa.node(), wa.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(prep) => prep.finish(
                    FastSubmState {
                        map: map.map.clone(),
                        x: xa.primitive().clone(),
                        w: wa.primitive().clone(),
                        cin,
                        cout,
                    },
                    out,
                ),
                OpsKind::UnTracked(prep) => prep.finish(out),
            };
            DispatchTensorKind::Autodiff(Box::new(DispatchTensorKind::Flex(
                BackendTensor::Autodiff(ad),
            )))
        }
        (
            DispatchTensorKind::Flex(BackendTensor::Float(xp)),
            DispatchTensorKind::Flex(BackendTensor::Float(wp)),
        ) => {
            let (xv, wv) = (read_f32(&xp)?, read_f32(&wp)?);
            let y = fast_conv_forward(&map.map, &xv, &wv, cin, cout, pool_par()).ok()?;
            DispatchTensorKind::Flex(BackendTensor::Float(flex_tensor(y, shape, &FlexDevice)))
        }
        _ => return None,
    };
    Some(Tensor::from_dispatch(DispatchTensor {
        kind,
        autodiff: ctx,
    }))
}
