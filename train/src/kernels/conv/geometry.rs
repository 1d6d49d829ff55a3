//! The geometry of a convolution and its slice math: im2col (per tile of output rows, or
//! pixel-major for the direct kernels), its adjoint col2im, and the tiling and per-image
//! splitting the passes share.

// Padding makes input offsets signed: they are computed in isize and cast back to usize only
// after the bounds checks next to each cast.
#![expect(
    clippy::cast_possible_wrap,
    clippy::cast_sign_loss,
    reason = "image sizes and indices are far below isize::MAX; offsets are bounds-checked before they index"
)]

use std::ops::Range;

use rayon::prelude::*;

use super::super::direct::PANEL;

/// The geometry of one convolution (stride 1, dilation 1, one group).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeometry {
    /// Images in the batch.
    pub batch: usize,
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel height and width.
    pub kernel: [usize; 2],
    /// Input height and width.
    pub input: [usize; 2],
    /// Zero padding before the first row and column (top, left).
    pub pad_begin: [usize; 2],
    /// Output height and width.
    pub output: [usize; 2],
}

impl ConvGeometry {
    /// Rows of the im2col matrix: `c_in * kh * kw`.
    pub fn patch(&self) -> usize {
        self.c_in * self.kernel[0] * self.kernel[1]
    }
    /// Output pixels per image: `ho * wo`.
    pub fn pixels(&self) -> usize {
        self.output[0] * self.output[1]
    }
    pub(crate) fn input_len(&self) -> usize {
        self.c_in * self.input[0] * self.input[1]
    }
    pub(crate) fn output_len(&self) -> usize {
        self.c_out * self.pixels()
    }
}

/// For kernel column `j`: the output columns `lo..hi` whose input column `ox + j - pad` lies
/// inside the image, and the shift `j - pad`.
fn column_span(g: &ConvGeometry, j: usize) -> (usize, usize, isize) {
    let (w, wo) = (g.input[1] as isize, g.output[1] as isize);
    let shift = j as isize - g.pad_begin[1] as isize;
    let lo = (-shift).clamp(0, wo);
    let hi = (w - shift).clamp(lo, wo);
    (lo as usize, hi as usize, shift)
}

/// `x`: `[c_in, h, w]` of one image -> `col`: `[c_in*kh*kw, rows.len()*wo]`, the patches of
/// output rows `rows` (all of them: `[c_in*kh*kw, ho*wo]`).
pub fn im2col(g: &ConvGeometry, x: &[f32], rows: Range<usize>, col: &mut [f32]) {
    let [h, w] = g.input;
    let [kh, kw] = g.kernel;
    let wo = g.output[1];
    let p = rows.len() * wo;
    for c in 0..g.c_in {
        let plane = &x[c * h * w..(c + 1) * h * w];
        for i in 0..kh {
            for j in 0..kw {
                let row = &mut col[((c * kh + i) * kw + j) * p..][..p];
                let (lo, hi, shift) = column_span(g, j);
                for (r, oy) in rows.clone().enumerate() {
                    let dst = &mut row[r * wo..(r + 1) * wo];
                    let iy = oy as isize + i as isize - g.pad_begin[0] as isize;
                    if iy < 0 || iy >= h as isize || lo == hi {
                        dst.fill(0.0);
                        continue;
                    }
                    let src = &plane[iy as usize * w..(iy as usize + 1) * w];
                    dst[..lo].fill(0.0);
                    dst[hi..].fill(0.0);
                    let (s0, s1) = (
                        (lo as isize + shift) as usize,
                        (hi as isize + shift) as usize,
                    );
                    dst[lo..hi].copy_from_slice(&src[s0..s1]);
                }
            }
        }
    }
}

/// The adjoint of [`im2col`]: `col` `[c_in*kh*kw, ho*wo]` summed back into `x` `[c_in, h, w]`
/// (which the caller zeroes).
pub(crate) fn col2im(g: &ConvGeometry, col: &[f32], x: &mut [f32]) {
    let [h, w] = g.input;
    let [kh, kw] = g.kernel;
    let [ho, wo] = g.output;
    let p = g.pixels();
    for c in 0..g.c_in {
        let plane = &mut x[c * h * w..(c + 1) * h * w];
        for i in 0..kh {
            for j in 0..kw {
                let row = &col[((c * kh + i) * kw + j) * p..][..p];
                let (lo, hi, shift) = column_span(g, j);
                if lo == hi {
                    continue;
                }
                for oy in 0..ho {
                    let iy = oy as isize + i as isize - g.pad_begin[0] as isize;
                    if iy < 0 || iy >= h as isize {
                        continue;
                    }
                    let src = &row[oy * wo + lo..oy * wo + hi];
                    let start = iy as usize * w + (lo as isize + shift) as usize;
                    for (d, s) in plane[start..start + (hi - lo)].iter_mut().zip(src) {
                        *d += s;
                    }
                }
            }
        }
    }
}

/// `xt`: `[h, w, c_in]` (one image, channels last) -> `col`: `[rows.len()*wo, kh*kw*c_in]`,
/// the patches of output rows `rows`, each pixel's contiguous in (row, column, channel) order:
/// per pixel and kernel row one copy of `kw * c_in` contiguous floats.
pub(crate) fn im2col_pixel_major(
    g: &ConvGeometry,
    xt: &[f32],
    rows: Range<usize>,
    col: &mut [f32],
) {
    let [h, w] = g.input;
    let [kh, kw] = g.kernel;
    let wo = g.output[1];
    let (c, kk) = (g.c_in, g.patch());
    for (r, oy) in rows.enumerate() {
        for ox in 0..wo {
            let patch = &mut col[(r * wo + ox) * kk..][..kk];
            let x0 = ox as isize - g.pad_begin[1] as isize;
            // Kernel columns j with 0 <= x0 + j < w.
            let j_lo = (-x0).clamp(0, kw as isize) as usize;
            let j_hi = (w as isize - x0).clamp(j_lo as isize, kw as isize) as usize;
            for i in 0..kh {
                let dst = &mut patch[i * kw * c..(i + 1) * kw * c];
                let iy = oy as isize + i as isize - g.pad_begin[0] as isize;
                if iy < 0 || iy >= h as isize || j_lo == j_hi {
                    dst.fill(0.0);
                    continue;
                }
                dst[..j_lo * c].fill(0.0);
                dst[j_hi * c..].fill(0.0);
                let start = ((iy as usize * w) as isize + x0 + j_lo as isize) as usize * c;
                dst[j_lo * c..j_hi * c].copy_from_slice(&xt[start..start + (j_hi - j_lo) * c]);
            }
        }
    }
}

/// The weight gradient's patch layout ([`super::super::direct::WeightGradArgs`]): taps in
/// (kernel row, column, channel) order, each kernel row's `kw * c_in` taps padded to whole
/// panels of [`PANEL`] (the first layer's 30 to 32, the 3x3 layers' 96, 192 and 384 exactly),
/// so that a panel never spans two kernel rows and packing is whole-panel copies.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Panels {
    /// Taps per kernel row, padded: `kw * c_in` rounded up to a multiple of [`PANEL`].
    pub row_taps: usize,
    /// Panels per patch: `kh * row_taps / PANEL`.
    pub count: usize,
    /// Columns of the padded image: `wo + kw - 1`.
    width: usize,
    /// Rows of the padded image: `ho + kh - 1`.
    height: usize,
}

impl Panels {
    pub(crate) fn new(g: &ConvGeometry) -> Self {
        let [kh, kw] = g.kernel;
        let row_taps = (kw * g.c_in).next_multiple_of(PANEL);
        Self {
            row_taps,
            count: kh * row_taps / PANEL,
            width: g.output[1] + kw - 1,
            height: g.output[0] + kh - 1,
        }
    }

    /// Floats of the padded channels-last image [`Self::pad`] writes: `[height, width, c_in]`
    /// and one panel of slack (a kernel row's padded taps read past its last column).
    pub(crate) fn padded_len(&self, g: &ConvGeometry) -> usize {
        self.height * self.width * g.c_in + PANEL
    }

    /// Where tap `(i, j, c)` of a patch sits: panel `index / PANEL`, lane `index % PANEL`.
    pub(crate) fn tap(&self, g: &ConvGeometry, i: usize, j: usize, c: usize) -> usize {
        i * self.row_taps + j * g.c_in + c
    }

    /// Where output channel `co`'s gradient for tap `(i, j, c)` sits in a weight-gradient
    /// partial laid out `[count, c_out, PANEL]`.
    pub(crate) fn partial_index(
        &self,
        g: &ConvGeometry,
        co: usize,
        i: usize,
        j: usize,
        c: usize,
    ) -> usize {
        let t = self.tap(g, i, j, c);
        ((t / PANEL) * g.c_out + co) * PANEL + t % PANEL
    }

    /// `x` `[c_in, h, w]` (one image) -> `xp` `[height, width, c_in]` (channels last),
    /// `xp[r, s, c] = x[c, r - pad_top, s - pad_left]`, zero outside the image.
    pub(crate) fn pad(&self, g: &ConvGeometry, x: &[f32], xp: &mut [f32]) {
        let [h, w] = g.input;
        let [top, left] = g.pad_begin;
        let c_in = g.c_in;
        xp.fill(0.0);
        let (rows, cols) = (
            h.min(self.height.saturating_sub(top)),
            w.min(self.width.saturating_sub(left)),
        );
        for c in 0..c_in {
            for r in 0..rows {
                let src = &x[(c * h + r) * w..][..cols];
                let dst = &mut xp[((r + top) * self.width + left) * c_in + c..];
                for (s, &v) in src.iter().enumerate() {
                    dst[s * c_in] = v;
                }
            }
        }
    }

    /// `xp` (from [`Self::pad`]) -> `panels` `[count, pixels.len(), PANEL]`: the patches of
    /// output pixels `pixels` (indices into the image's `ho * wo` output pixels, row-major),
    /// tap [`Self::tap`] of pixel `q` at `panels[tap / PANEL, q, tap % PANEL]`. A kernel row
    /// of a pixel's patch is `kw * c_in` consecutive floats of `xp`, so packing is one 16-float
    /// copy per panel; the padded taps hold whatever follows the row (their gradient is never
    /// read). Reading the patches in place instead (no packing; the microkernel striding
    /// through `xp` by `c_in` floats per pixel) measured 0.55-1.2x this on the six layers.
    pub(crate) fn pack(
        &self,
        g: &ConvGeometry,
        xp: &[f32],
        pixels: Range<usize>,
        panels: &mut [f32],
    ) {
        let (wo, c_in, n) = (g.output[1], g.c_in, pixels.len());
        let chunks = self.row_taps / PANEL;
        assert_eq!(
            panels.len(),
            self.count * n * PANEL,
            "Panels::pack: buffer size"
        );
        for (q, pixel) in pixels.enumerate() {
            let (oy, ox) = (pixel / wo, pixel % wo);
            for i in 0..g.kernel[0] {
                let row = &xp[((oy + i) * self.width + ox) * c_in..][..self.row_taps];
                for (u, src) in row.chunks_exact(PANEL).enumerate() {
                    let panel = i * chunks + u;
                    panels[(panel * n + q) * PANEL..][..PANEL].copy_from_slice(src);
                }
            }
        }
    }
}

/// `src` `[rows, cols]` row-major -> `dst` `[cols, rows]`.
///
/// In 16 x 16 tiles: a whole tile is read row by row into a fixed-size block and written out
/// column by column (constant indices, no bounds checks inside the tile); the ragged edges
/// element by element.
pub(super) fn transpose(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    const T: usize = 16;
    let (src, dst) = (&src[..rows * cols], &mut dst[..rows * cols]);
    for r0 in (0..rows).step_by(T) {
        let r1 = (r0 + T).min(rows);
        for c0 in (0..cols).step_by(T) {
            let c1 = (c0 + T).min(cols);
            if r1 - r0 == T && c1 - c0 == T {
                let mut tile = [[0.0f32; T]; T];
                for (k, row) in tile.iter_mut().enumerate() {
                    row.copy_from_slice(&src[(r0 + k) * cols + c0..][..T]);
                }
                for c in 0..T {
                    let out = &mut dst[(c0 + c) * rows + r0..][..T];
                    for (o, row) in out.iter_mut().zip(&tile) {
                        *o = row[c];
                    }
                }
            } else {
                for r in r0..r1 {
                    for c in c0..c1 {
                        dst[c * rows + r] = src[r * cols + c];
                    }
                }
            }
        }
    }
}

/// Runs `one(scratch, (image, chunk))` for every image's chunk of `out`, images split across
/// rayon's threads, one zeroed scratch buffer of `scratch` floats per thread.
pub(super) fn per_image(
    out: &mut [f32],
    chunk: usize,
    scratch: usize,
    one: impl Fn(&mut Vec<f32>, (usize, &mut [f32])) + Sync + Send,
) {
    out.par_chunks_mut(chunk)
        .enumerate()
        .for_each_init(|| vec![0.0f32; scratch], one);
}

/// Output rows per im2col tile: about 1 MiB of patches, so that a tile is still in the core's
/// L2 cache when the GEMM reads it (instead of a whole image's im2col going through memory).
pub(super) fn tile_rows(g: &ConvGeometry) -> usize {
    const TILE_FLOATS: usize = 1 << 18;
    (TILE_FLOATS / (g.patch() * g.output[1]).max(1)).clamp(1, g.output[0].max(1))
}
