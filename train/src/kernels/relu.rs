//! The ReLU the convolution and max-pool fuse into their output pass, and its gradient mask.

use rayon::prelude::*;

/// Floats per task of the ReLU passes.
pub(crate) const RELU_CHUNK: usize = 1 << 16;

/// `max(v, 0)` as a select on the value (NaN stays NaN, as burn's `relu`; -0 gives +0), not a
/// conditional store: a data-dependent branch mispredicts on about half of a layer's
/// activations, a select vectorizes.
#[inline]
fn relu(v: f32) -> f32 {
    if v <= 0.0 { 0.0 } else { v }
}

/// `y = max(y, 0)` in place (NaN stays NaN, as burn's `relu`).
pub(crate) fn relu_in_place(y: &mut [f32]) {
    y.par_chunks_mut(RELU_CHUNK).for_each(|y| {
        for v in y {
            *v = relu(*v);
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
                let r = relu(*v);
                *v = r;
                *keep = r > 0.0;
            }
        });
    mask
}

/// The fused ReLU's backward: zeroes the gradient `dy` wherever `mask` (the forward output was
/// positive) is false (a select, as [`relu`]).
pub(crate) fn mask_in_place(dy: &mut [f32], mask: &[bool]) {
    dy.par_chunks_mut(RELU_CHUNK)
        .zip(mask.par_chunks(RELU_CHUNK))
        .for_each(|(d, m)| {
            for (d, &keep) in d.iter_mut().zip(m) {
                *d = if keep { *d } else { 0.0 };
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_relu_and_its_mask_keep_burns_values() {
        let cases = [
            -1.5f32,
            -0.0,
            0.0,
            2.0,
            f32::NAN,
            f32::MIN_POSITIVE,
            -f32::INFINITY,
        ];
        let mut y = cases.to_vec();
        let mask = relu_in_place_with_mask(&mut y);
        assert_eq!(y[..4], [0.0, 0.0, 0.0, 2.0]);
        assert!(y[1].is_sign_positive(), "-0 gives +0");
        assert!(y[4].is_nan(), "NaN stays NaN");
        assert_eq!(y[5..], [f32::MIN_POSITIVE, 0.0]);
        assert_eq!(mask, [false, false, false, true, false, true, false]);
        let mut z = cases.to_vec();
        relu_in_place(&mut z);
        let bits = |v: &[f32]| v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&z), bits(&y));
        let mut dy = vec![1.0f32; 7];
        mask_in_place(&mut dy, &mask);
        assert_eq!(dy, [0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0]);
    }
}
