//! Hand-written CPU kernels that plug into burn's flex backend and its autodiff graph: the 2-D
//! convolution forward and backward ([`conv`], with a fused ReLU) and the 2x2 max-pool
//! ([`pool`], also with a fused ReLU), on top of the direct convolution kernels ([`direct`]:
//! AVX-512, AVX2 + FMA or portable, chosen at run time), one GEMM (`gemm`, matrixmultiply) and
//! the flex glue (`flex`) and the fused ReLU (`relu`). The crate's `unsafe` is in `gemm` (one call), `direct` (the SIMD
//! intrinsics and the calls into `#[target_feature]` functions after CPU detection) and `alloc`
//! (glibc's `mallopt`, large buffers kept between steps). Other
//! devices, dtypes and shapes fall back to burn's own ops.

pub mod alloc;
pub mod conv;
pub mod direct;
mod flex;
mod gemm;
pub mod norm;
pub mod pool;
mod relu;
