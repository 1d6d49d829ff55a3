//! Hand-written CPU kernels that plug into burn's flex backend and its autodiff graph: the 2-D
//! convolution forward and backward ([`conv`]) and the 2x2 max-pool ([`pool`]), on top of one
//! GEMM (`gemm`, the crate's only `unsafe`) and the flex glue (`flex`). Other devices, dtypes
//! and shapes fall back to burn's own ops.

pub mod conv;
mod flex;
mod gemm;
pub mod pool;
