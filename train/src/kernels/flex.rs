//! Glue between burn's flex backend (and its autodiff wrapper) and the kernels: borrow a flex
//! tensor's f32 data, build one from a `Vec`.

use burn::tensor::TensorData;
use burn_autodiff::Autodiff;
use burn_autodiff::checkpoint::strategy::NoCheckpointing;
use burn_flex::{Flex, FlexTensor};

/// The autodiff backend the training graph runs on.
pub(crate) type Ad = Autodiff<Flex, NoCheckpointing>;

/// Runs `f` on the tensor's f32 values (contiguous), or `None` for another dtype.
pub(crate) fn with_f32<R>(t: &FlexTensor, f: impl FnOnce(&[f32]) -> R) -> Option<R> {
    if t.dtype() != burn::tensor::DType::F32 {
        return None;
    }
    match t.as_slice::<f32>() {
        Some(s) => Some(f(s)),
        None => t.to_contiguous().as_slice::<f32>().map(f),
    }
}

/// A flex tensor of `shape` owning `data`.
pub(crate) fn flex_tensor<const D: usize>(data: Vec<f32>, shape: [usize; D]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(data, shape))
}
