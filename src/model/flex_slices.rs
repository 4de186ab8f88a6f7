//! Flex tensors as the plain `f32` slices our CPU kernels (conv3, group_norm, strided) read
//! and write: a contiguous `f32` tensor is read in place, and a kernel's output vector
//! becomes a tensor's storage, so no kernel call copies a volume on the way in or out.
//!
//! Why it matters: at 128³ a tensor of 8 channels is 64 MiB, and copying each input to a
//! `Vec` first made GroupNorm+LeakyReLU through burn 5× slower than its kernel alone.

use burn::backend::Flex;
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::tensor::{DType, Shape, TensorData};

/// `tensor` made contiguous (free when it already is) if it holds `f32`, else `None`.
pub(crate) fn contiguous_f32(tensor: &FloatTensor<Flex>) -> Option<FloatTensor<Flex>> {
    (tensor.dtype() == DType::F32)
        .then(|| tensor.to_contiguous())
        .filter(|t| t.as_slice::<f32>().is_some())
}

/// The values of a tensor that [`contiguous_f32`] returned.
pub(crate) fn values(tensor: &FloatTensor<Flex>) -> &[f32] {
    tensor
        .as_slice::<f32>()
        .expect("contiguous_f32 checked the layout")
}

/// A flex tensor of `values` (which become its storage) with `shape`.
pub(crate) fn flex_tensor(values: Vec<f32>, shape: impl Into<Shape>) -> FloatTensor<Flex> {
    FlexTensor::from_data(TensorData::new(values, shape.into()))
}
