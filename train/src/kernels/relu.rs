//! The ReLU the convolution and max-pool fuse into their output pass, and its gradient mask.

use rayon::prelude::*;

/// Floats per task of the ReLU passes.
pub(crate) const RELU_CHUNK: usize = 1 << 16;

/// `y = max(y, 0)` in place (NaN stays NaN, as burn's `relu`).
pub(crate) fn relu_in_place(y: &mut [f32]) {
    y.par_chunks_mut(RELU_CHUNK).for_each(|y| {
        for v in y {
            if *v <= 0.0 {
                *v = 0.0;
            }
        }
    });
}

/// [`relu_in_place`], also returning the mask `y > 0` its gradient passes through.
pub(crate) fn relu_in_place_with_mask(y: &mut [f32]) -> Vec<bool> {
    let mut mask = vec![false; y.len()];
    y.par_chunks_mut(RELU_CHUNK)
        .zip(mask.par_chunks_mut(RELU_CHUNK))
        .for_each(|(y, m)| {
            for (v, keep) in y.iter_mut().zip(m) {
                if *v <= 0.0 {
                    *v = 0.0;
                }
                *keep = *v > 0.0;
            }
        });
    mask
}

/// The fused ReLU's backward: zeroes the gradient `dy` wherever `mask` (the forward output was
/// positive) is false.
pub(crate) fn mask_in_place(dy: &mut [f32], mask: &[bool]) {
    dy.par_chunks_mut(RELU_CHUNK)
        .zip(mask.par_chunks(RELU_CHUNK))
        .for_each(|(d, m)| {
            for (d, &keep) in d.iter_mut().zip(m) {
                if !keep {
                    *d = 0.0;
                }
            }
        });
}
