//! The fast CPU convolution as a custom burn autodiff op on the `flex` backend.
//!
//! [`fast_submanifold_conv`] unwraps the dispatch tensors: when both inputs are f32 `flex`
//! tensors (plain or autodiff) it runs [`fast_conv_forward`] and, on an autodiff device,
//! registers a backward step (a [`Backward`] implementation) that calls
//! [`fast_conv_backward`] with the same cached [`KernelMap`]. Any other backend or dtype falls
//! back to the generic path, so callers can use it unconditionally.

use std::sync::Arc;

use burn::tensor::{DType, Tensor, TensorData, read_sync};
use burn_autodiff::checkpoint::base::Checkpointer;
use burn_autodiff::checkpoint::strategy::NoCheckpointing;
use burn_autodiff::grads::Gradients;
use burn_autodiff::ops::{Backward, Ops, OpsKind};
use burn_backend::ops::FloatTensorOps;
use burn_dispatch::{BackendTensor, DispatchTensor, DispatchTensorKind};
use burn_flex::{Flex, FlexDevice};
use faer::Par;

use crate::fast::{fast_conv_backward, fast_conv_forward};
use crate::layers::{DeviceKernelMap, submanifold_conv};
use crate::sparse::KernelMap;

type FlexFloat = <Flex as burn_backend::BackendTypes>::FloatTensorPrimitive;

fn read_f32(t: &FlexFloat) -> Option<Vec<f32>> {
    let data = read_sync(<Flex as FloatTensorOps<Flex>>::float_into_data(t.clone())).ok()?;
    if data.dtype() != DType::F32 {
        return None;
    }
    data.try_to_vec::<f32>().ok()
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
    x: Arc<Vec<f32>>,
    w: Arc<Vec<f32>>,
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
        let Some(dy) = read_f32(&dy_t) else {
            return;
        };
        let Ok((dx, dw)) = fast_conv_backward(&s.map, &s.x, &s.w, &dy, s.cin, s.cout, Par::Seq)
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
    if x.dtype() != DType::F32 || weight.dtype() != DType::F32 {
        return submanifold_conv(x, weight, map);
    }
    let [n, cin] = x.dims();
    let [k, wcin, cout] = weight.dims();
    if n != map.map.n_in || k != map.map.kernel_volume() || wcin != cin {
        return submanifold_conv(x, weight, map);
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
    match (xk, wk) {
        (
            DispatchTensorKind::Flex(BackendTensor::Autodiff(xa)),
            DispatchTensorKind::Flex(BackendTensor::Autodiff(wa)),
        ) => {
            let device = FlexDevice;
            let (Some(xv), Some(wv)) = (read_f32(xa.primitive()), read_f32(wa.primitive())) else {
                return submanifold_conv(x, weight, map);
            };
            let Ok(y) = fast_conv_forward(&map.map, &xv, &wv, cin, cout, Par::Seq) else {
                return submanifold_conv(x, weight, map);
            };
            let out = flex_tensor(y, [map.map.n_out, cout], &device);
            let ad = match FastSubmBackward
                .prepare::<NoCheckpointing>([xa.node(), wa.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(prep) => prep.finish(
                    FastSubmState {
                        map: map.map.clone(),
                        x: Arc::new(xv),
                        w: Arc::new(wv),
                        cin,
                        cout,
                    },
                    out,
                ),
                OpsKind::UnTracked(prep) => prep.finish(out),
            };
            Tensor::from_dispatch(DispatchTensor {
                kind: DispatchTensorKind::Flex(BackendTensor::Autodiff(ad)),
                autodiff: ctx,
            })
        }
        (
            DispatchTensorKind::Flex(BackendTensor::Float(xp)),
            DispatchTensorKind::Flex(BackendTensor::Float(wp)),
        ) => {
            let device = FlexDevice;
            let (Some(xv), Some(wv)) = (read_f32(&xp), read_f32(&wp)) else {
                return submanifold_conv(x, weight, map);
            };
            let Ok(y) = fast_conv_forward(&map.map, &xv, &wv, cin, cout, Par::Seq) else {
                return submanifold_conv(x, weight, map);
            };
            Tensor::from_dispatch(DispatchTensor {
                kind: DispatchTensorKind::Flex(BackendTensor::Float(flex_tensor(
                    y,
                    [map.map.n_out, cout],
                    &device,
                ))),
                autodiff: ctx,
            })
        }
        _ => submanifold_conv(x, weight, map),
    }
}
