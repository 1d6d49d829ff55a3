//! Direct convolution kernels (stride 1, no im2col, no GEMM packing), chosen at run time for
//! the CPU: AVX-512, AVX2 + FMA, or a portable fallback that every CPU runs.
//!
//! Why: with im2col + matrixmultiply, a 64x64 training step spent 26 % of its time in
//! matrixmultiply's packing (it repacks the whole im2col operand on every call, amortized over
//! only 32 output channels) and another ~10 % in im2col, transposes and copies. Here the
//! convolution reads a zero-padded copy of the image directly: the patch of output pixel `(oy,
//! ox)` at tap `(c, i, j)` is `xp[c, oy + i, ox + j]`, so 16 consecutive output pixels read 16
//! consecutive floats of one padded input row. One *register block* computes `NR` output
//! channels x `16 * V` pixels of one output row:
//!
//! ```text
//! for tap t = (c, i, j):                     (c_in * kh * kw taps)
//!     x[v]   = xp[c, oy + i, ox0 + j + 16 v ..][..16]          V vector loads
//!     acc[r][v] += w[t][r] * x[v]             NR broadcasts, NR * V fused multiply-adds
//! ```
//!
//! The weight gradient is a GEMM microkernel of our own instead (`dW = Σ_p dy[:, p] ⊗
//! patch[p]`, 16 taps along the lanes, the output gradient broadcast): the patches are packed
//! once into the panels it reads (`conv::Panels`), where im2col + matrixmultiply write them
//! and then repack them. A direct kernel of the forward's design (pixels as the reduction, 16
//! lanes summed at the end) reached only 15-28 GFLOP/s against the GEMM's 60-90, and one with
//! output channels along the lanes 0.5-0.9x the GEMM (`docs/performance.md`).
//!
//! The loops are written once, generic over a 16-lane vector type (`Simd`: one zmm register,
//! two ymm ones, or a plain array) and compiled inside a `#[target_feature]` function per
//! instruction set, with constant-bound index loops so that LLVM keeps every accumulator in a
//! register. The order of every sum is fixed by the loops (never by threads), so results are
//! deterministic for a given instruction set; AVX-512 and AVX2 fuse each multiply-add (one
//! rounding), the portable path rounds twice, so their results differ by float rounding (tests
//! compare every path with the GEMM path and burn's convolution).

use std::sync::OnceLock;

/// Lanes of one vector value: one AVX-512 register, two AVX2 ones.
pub const LANES: usize = 16;

/// Padded rows are a multiple of this many floats wide (plus the kernel's width), so a block's
/// vector loads never leave its row.
const ROW_ALIGN: usize = 2 * LANES;

/// The instruction set the direct kernels run on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// AVX-512F with FMA: 8 output channels x 32 pixels per register block.
    Avx512,
    /// AVX2 with FMA: 4 output channels x 16 pixels per register block.
    Avx2,
    /// Any CPU: the same loops without target features (unfused multiply-add).
    Portable,
}

impl Isa {
    /// The best instruction set this CPU supports.
    pub fn detect() -> Self {
        [Self::Avx512, Self::Avx2]
            .into_iter()
            .find(|isa| isa.supported())
            .unwrap_or(Self::Portable)
    }

    /// Whether this CPU can run `self`.
    pub fn supported(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Self::Avx512 | Self::Avx2 => false,
            Self::Portable => true,
        }
    }

    /// Every instruction set this CPU can run, best first.
    pub fn all_supported() -> Vec<Self> {
        [Self::Avx512, Self::Avx2, Self::Portable]
            .into_iter()
            .filter(|isa| isa.supported())
            .collect()
    }

    /// The instruction set the training and inference paths use: [`Isa::detect`], unless the
    /// environment variable `PHASEBENCH_KERNELS` (`avx512`, `avx2` or `portable`) names
    /// another one this CPU supports. Read once per process.
    pub fn current() -> Self {
        choice().unwrap_or_else(Self::detect)
    }

    /// The name `PHASEBENCH_KERNELS` takes.
    pub fn name(self) -> &'static str {
        match self {
            Self::Avx512 => "avx512",
            Self::Avx2 => "avx2",
            Self::Portable => "portable",
        }
    }
}

/// `PHASEBENCH_KERNELS`, read once: `Some(isa)`, `None` for `gemm` (no direct kernels) or
/// when unset (detect).
fn choice() -> Option<Isa> {
    settings().0
}

fn settings() -> (Option<Isa>, bool) {
    static SETTINGS: OnceLock<(Option<Isa>, bool)> = OnceLock::new();
    *SETTINGS.get_or_init(read_choice)
}

fn read_choice() -> (Option<Isa>, bool) {
    let Ok(wanted) = std::env::var("PHASEBENCH_KERNELS") else {
        return (None, true);
    };
    if wanted == "gemm" {
        return (None, false);
    }
    match wanted.parse::<Isa>() {
        Ok(isa) if isa.supported() => (Some(isa), true),
        Ok(isa) => panic!("PHASEBENCH_KERNELS={isa}: this CPU cannot run it"),
        Err(e) => panic!("{e}"),
    }
}

/// Whether the training and inference paths may take the direct kernels at all: false when
/// `PHASEBENCH_KERNELS=gemm` (every convolution pass on im2col + GEMM, for A/B measurements).
pub fn enabled() -> bool {
    settings().1
}

/// Whether the direct kernels should run on `isa` where a layer suits them: always when
/// `PHASEBENCH_KERNELS` names an instruction set, else on AVX-512, and on AVX2 where the CPU
/// has no AVX-512. The GEMM they compete with is matrixmultiply's, which has its own kernels
/// for the best instruction set the CPU has, so the question is per CPU
/// (`examples/conv_kernels.rs`, batch 48):
/// - On this project's Intel AVX-512 machines the AVX2 kernels reached 75-83 GFLOP/s against
///   the GEMM's AVX-512 84-100: there AVX2 is not preferred.
/// - On an AMD EPYC with AVX2 and no AVX-512 (2026-12-18, 64x64 input, two threads) the AVX2
///   kernels beat the GEMM's AVX2 kernel on every forward and input-gradient pass they can
///   take, 121-141 GFLOP/s against 98-124 (`docs/performance.md`): there they are.
/// - The portable kernels (20-26 GFLOP/s) never are: matrixmultiply has SIMD kernels for every
///   CPU.
pub fn preferred(isa: Isa) -> bool {
    enabled()
        && (choice().is_some()
            || isa == Isa::Avx512
            || (isa == Isa::Avx2 && !Isa::Avx512.supported()))
}

/// Whether the weight gradient should run on `isa`'s microkernel over packed panels
/// (`conv::Algorithm::weight_grad`): when `PHASEBENCH_KERNELS` names an instruction set, and on
/// AVX2 where the CPU has no AVX-512 (measured there: 1.13-1.34x matrixmultiply's AVX2 GEMM
/// over the six layers' weight gradients at 64 px, `conv::Algorithm::weight_grad`). On AVX-512
/// matrixmultiply's AVX-512 GEMM stays: measured on an Intel Xeon (2026-12-20,
/// `conv_kernels`, GEMM time over the panels') the panels won on the first layer (1.2-1.3x at
/// 64 px and 96 px) and lost on the 8- and 4-pixel ones (0.6-0.8x, 0.3-0.7x), but whole
/// training steps with the panels on every layer, or on the layers of at least 16x16 pixels,
/// moved 0.97-1.06x at 64 and 96 px in alternated rounds (`train_bench`): within that
/// machine's noise, not worth changing the bits of every AVX-512 run for
/// (`docs/performance.md`). The portable loops (no SIMD) never beat matrixmultiply's SIMD
/// kernels.
pub fn weight_grad_preferred(isa: Isa) -> bool {
    enabled() && (choice().is_some() || (isa == Isa::Avx2 && !Isa::Avx512.supported()))
}

/// Whether the direct kernels take output rows `width` pixels wide on `isa`: at least one
/// register block's pixels (32 on AVX-512, where 16-pixel rows ran at 0.6-0.9x the GEMM with
/// half the lanes idle; 24-pixel rows, the 96 px step's fourth layer, ran at 1.08-1.29x on an
/// Intel Xeon, but taking them moved whole 96 px steps by less than that machine's noise, so
/// the bits of AVX-512 runs stay as they are), and on AVX2 a whole number of its 16-pixel blocks (16, 32, 48 and 64
/// ran at 1.0-1.3x the GEMM; 24, half its second block idle, at 0.7-0.9x).
pub fn takes_width(isa: Isa, width: usize) -> bool {
    match isa {
        Isa::Avx512 => width >= 2 * LANES,
        Isa::Avx2 | Isa::Portable => width >= LANES && width.is_multiple_of(LANES),
    }
}

/// What the convolutions run on, for reports: the direct kernels' instruction set, or `gemm`.
pub fn describe() -> &'static str {
    let isa = Isa::current();
    if preferred(isa) { isa.name() } else { "gemm" }
}

impl std::fmt::Display for Isa {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Isa {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [Self::Avx512, Self::Avx2, Self::Portable]
            .into_iter()
            .find(|isa| isa.name() == s)
            .ok_or_else(|| {
                format!("PHASEBENCH_KERNELS={s}: expected one of avx512, avx2, portable, gemm")
            })
    }
}

/// The shape the direct kernels see: a convolution's geometry, one image at a time (its
/// `batch` is not read).
pub(crate) use super::conv::ConvGeometry as Shape;

impl Shape {
    /// Padded rows: the output height plus the kernel's.
    fn padded_rows(&self) -> usize {
        self.output[0] + self.kernel[0] - 1
    }
    /// Floats per padded row: room for the widest block's loads past the last output pixel.
    fn row_stride(&self) -> usize {
        self.output[1].next_multiple_of(ROW_ALIGN) + self.kernel[1] - 1
    }
    /// Floats of the padded image `[c_in, padded_rows, row_stride]`.
    pub fn padded_len(&self) -> usize {
        self.c_in * self.padded_rows() * self.row_stride()
    }
    /// Offsets of every tap `(c, i, j)` in the padded image, in weight order.
    fn tap_offsets(&self) -> Vec<usize> {
        let (rows, rs) = (self.padded_rows(), self.row_stride());
        let [kh, kw] = self.kernel;
        let mut offsets = Vec::with_capacity(self.patch());
        for c in 0..self.c_in {
            for i in 0..kh {
                for j in 0..kw {
                    offsets.push((c * rows + i) * rs + j);
                }
            }
        }
        offsets
    }
}

/// `x` `[c_in, h, w]` (one image) -> `xp` `[c_in, padded_rows, row_stride]`: `xp[c, r, s] =
/// x[c, r - pad_top, s - pad_left]`, zero outside the image. `xp` has [`Shape::padded_len`]
/// floats.
pub(crate) fn pad_image(s: &Shape, x: &[f32], xp: &mut [f32]) {
    let [h, w] = s.input;
    let (rows, rs) = (s.padded_rows(), s.row_stride());
    let [top, left] = s.pad_begin;
    xp.fill(0.0);
    for c in 0..s.c_in {
        for r in top..(top + h).min(rows) {
            let src = &x[(c * h + r - top) * w..][..w];
            let dst = &mut xp[(c * rows + r) * rs..][..rs];
            // Columns past the padded row (a kernel narrower than the padding) are dropped.
            let n = w.min(rs.saturating_sub(left));
            dst[left..left + n].copy_from_slice(&src[..n]);
        }
    }
}

/// A 16-lane f32 vector on one instruction set: the few operations the kernels need.
trait Simd: Copy {
    /// One 16-lane value (one zmm register, two ymm ones, or an array).
    type V: Copy;
    fn splat(self, v: f32) -> Self::V;
    fn load(self, x: &[f32; LANES]) -> Self::V;
    /// `a * b + c`, per lane.
    fn mul_add(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    fn store(self, v: Self::V, out: &mut [f32; LANES]);
}

/// Any CPU: arrays, unfused multiply-add (a fused one without the instruction is a libm call).
#[derive(Clone, Copy)]
struct Scalar;
impl Simd for Scalar {
    type V = [f32; LANES];
    #[inline(always)]
    fn splat(self, v: f32) -> Self::V {
        [v; LANES]
    }
    #[inline(always)]
    fn load(self, x: &[f32; LANES]) -> Self::V {
        *x
    }
    #[inline(always)]
    fn mul_add(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        std::array::from_fn(|l| a[l] * b[l] + c[l])
    }
    #[inline(always)]
    fn store(self, v: Self::V, out: &mut [f32; LANES]) {
        *out = v;
    }
}

/// AVX-512F + FMA. Only constructed after [`Isa::supported`] said yes; its methods are inlined
/// into `#[target_feature(enable = "avx512f,fma")]` functions.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Avx512(());
#[cfg(target_arch = "x86_64")]
#[expect(
    unsafe_code,
    reason = "AVX-512 intrinsics: the token proves the CPU has them; loads and stores go through fixed-size references"
)]
impl Simd for Avx512 {
    type V = std::arch::x86_64::__m512;
    #[inline(always)]
    fn splat(self, v: f32) -> Self::V {
        // SAFETY: the token exists only where the CPU supports AVX-512F.
        unsafe { std::arch::x86_64::_mm512_set1_ps(v) }
    }
    #[inline(always)]
    fn load(self, x: &[f32; LANES]) -> Self::V {
        // SAFETY: AVX-512F is present (the token); `x` holds the 16 floats read.
        unsafe { std::arch::x86_64::_mm512_loadu_ps(x.as_ptr()) }
    }
    #[inline(always)]
    fn mul_add(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        // SAFETY: AVX-512F is present (the token).
        unsafe { std::arch::x86_64::_mm512_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    fn store(self, v: Self::V, out: &mut [f32; LANES]) {
        // SAFETY: AVX-512F is present (the token); `out` holds the 16 floats written.
        unsafe { std::arch::x86_64::_mm512_storeu_ps(out.as_mut_ptr(), v) }
    }
}

/// AVX2 + FMA: a 16-lane value is two ymm registers. Only constructed after
/// [`Isa::supported`] said yes.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Avx2(());
#[cfg(target_arch = "x86_64")]
#[expect(
    unsafe_code,
    reason = "AVX2/FMA intrinsics: the token proves the CPU has them; loads and stores go through fixed-size references"
)]
impl Simd for Avx2 {
    type V = [std::arch::x86_64::__m256; 2];
    #[inline(always)]
    fn splat(self, v: f32) -> Self::V {
        // SAFETY: the token exists only where the CPU supports AVX2 and FMA.
        let h = unsafe { std::arch::x86_64::_mm256_set1_ps(v) };
        [h, h]
    }
    #[inline(always)]
    fn load(self, x: &[f32; LANES]) -> Self::V {
        // SAFETY: AVX is present (the token); `x` holds the 2 x 8 floats read.
        unsafe {
            [
                std::arch::x86_64::_mm256_loadu_ps(x.as_ptr()),
                std::arch::x86_64::_mm256_loadu_ps(x.as_ptr().add(8)),
            ]
        }
    }
    #[inline(always)]
    fn mul_add(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        // SAFETY: FMA is present (the token).
        unsafe {
            [
                std::arch::x86_64::_mm256_fmadd_ps(a[0], b[0], c[0]),
                std::arch::x86_64::_mm256_fmadd_ps(a[1], b[1], c[1]),
            ]
        }
    }
    #[inline(always)]
    fn store(self, v: Self::V, out: &mut [f32; LANES]) {
        // SAFETY: AVX is present (the token); `out` holds the 2 x 8 floats written.
        unsafe {
            std::arch::x86_64::_mm256_storeu_ps(out.as_mut_ptr(), v[0]);
            std::arch::x86_64::_mm256_storeu_ps(out.as_mut_ptr().add(8), v[1]);
        }
    }
}

/// Runs a kernel on `isa`: `$avx512(args)` / `$avx2(args)` (the `#[target_feature]`
/// functions, called after checking that the CPU has the feature) or the portable expression.
macro_rules! on_isa {
    ($isa:expr, $args:ident, $avx512:ident, $avx2:ident, $portable:expr) => {
        match $isa {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                assert!($isa.supported(), "AVX-512 kernels on a CPU without AVX-512");
                // SAFETY: the CPU supports AVX-512F and FMA (checked just above).
                #[expect(
                    unsafe_code,
                    reason = "calling a target-feature function after detection"
                )]
                unsafe {
                    $avx512($args);
                }
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                assert!(
                    $isa.supported(),
                    "AVX2 kernels on a CPU without AVX2 and FMA"
                );
                // SAFETY: the CPU supports AVX2 and FMA (checked just above).
                #[expect(
                    unsafe_code,
                    reason = "calling a target-feature function after detection"
                )]
                unsafe {
                    $avx2($args);
                }
            }
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx512 | Isa::Avx2 => unreachable!("x86 kernels on another architecture"),
            Isa::Portable => $portable,
        }
    };
}

/// Weights `[c_out, c_in, kh, kw]` -> `[c_out / nr blocks, taps, nr]`, zero past `c_out`.
pub(crate) fn pack_weights(s: &Shape, weight: &[f32], nr: usize) -> Vec<f32> {
    let taps = s.patch();
    let blocks = s.c_out.div_ceil(nr);
    let mut packed = vec![0.0f32; blocks * taps * nr];
    for co in 0..s.c_out {
        let (b, r) = (co / nr, co % nr);
        for t in 0..taps {
            packed[(b * taps + t) * nr + r] = weight[co * taps + t];
        }
    }
    packed
}

/// Output channels per register block of the forward kernel on `isa`.
pub(crate) fn forward_block(isa: Isa) -> usize {
    match isa {
        Isa::Avx512 => 8,
        Isa::Avx2 | Isa::Portable => 4,
    }
}

/// One image's forward, output channels from `first_block * nr` on (`nr` =
/// [`forward_block`]): `y` `[channels, ho, wo]` (as many channels as it holds) = the
/// convolution of the padded image `xp` with weights packed by [`pack_weights`], plus `bias`
/// `[c_out]`.
pub(crate) fn forward_image(
    isa: Isa,
    s: &Shape,
    xp: &[f32],
    packed: &[f32],
    bias: Option<&[f32]>,
    first_block: usize,
    y: &mut [f32],
) {
    let taps = s.tap_offsets();
    let args = ForwardArgs {
        s,
        xp,
        taps: &taps,
        packed,
        bias,
        first_block,
        y,
    };
    on_isa!(
        isa,
        args,
        forward_avx512,
        forward_avx2,
        forward_rows::<_, 4, 1>(Scalar, args)
    );
}

struct ForwardArgs<'a> {
    s: &'a Shape,
    xp: &'a [f32],
    taps: &'a [usize],
    packed: &'a [f32],
    bias: Option<&'a [f32]>,
    first_block: usize,
    y: &'a mut [f32],
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn forward_avx512(args: ForwardArgs<'_>) {
    forward_rows::<_, 8, 2>(Avx512(()), args);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn forward_avx2(args: ForwardArgs<'_>) {
    forward_rows::<_, 4, 1>(Avx2(()), args);
}

/// The forward loops: `NR` output channels x `V` vectors of pixels per register block.
#[inline(always)]
#[expect(
    clippy::needless_range_loop,
    reason = "constant-bound index loops keep the accumulators in registers; iterators over them spilled"
)]
fn forward_rows<S: Simd, const NR: usize, const V: usize>(simd: S, a: ForwardArgs<'_>) {
    let ForwardArgs {
        s,
        xp,
        taps,
        packed,
        bias,
        first_block,
        y,
    } = a;
    let [ho, wo] = s.output;
    let (p, rs, nt) = (ho * wo, s.row_stride(), taps.len());
    let width = LANES * V;
    let channels = y.len() / p;
    let first = first_block * NR;
    let end = (first + channels).min(s.c_out);
    for block in first_block..end.div_ceil(NR) {
        let wb = &packed[block * nt * NR..][..nt * NR];
        let mut init = [0.0f32; NR];
        if let Some(bias) = bias {
            for (r, v) in init.iter_mut().enumerate() {
                *v = bias.get(block * NR + r).copied().unwrap_or(0.0);
            }
        }
        // Index loops with constant bounds only (no iterators over `acc`): LLVM unrolls them
        // and keeps every accumulator in a register.
        for oy in 0..ho {
            for ox0 in (0..wo).step_by(width) {
                let base = oy * rs + ox0;
                let mut acc = [[simd.splat(0.0); V]; NR];
                for r in 0..NR {
                    for v in 0..V {
                        acc[r][v] = simd.splat(init[r]);
                    }
                }
                for (t, &off) in taps.iter().enumerate() {
                    let src = &xp[base + off..base + off + width];
                    let w: &[f32; NR] = wb[t * NR..(t + 1) * NR].try_into().expect("NR");
                    let mut x = [simd.splat(0.0); V];
                    for v in 0..V {
                        x[v] =
                            simd.load(src[v * LANES..(v + 1) * LANES].try_into().expect("LANES"));
                    }
                    for r in 0..NR {
                        let wr = simd.splat(w[r]);
                        for v in 0..V {
                            acc[r][v] = simd.mul_add(wr, x[v], acc[r][v]);
                        }
                    }
                }
                let n = width.min(wo - ox0);
                let mut lanes = [[0.0f32; LANES]; V];
                for r in 0..NR {
                    let co = block * NR + r;
                    if co < end {
                        for v in 0..V {
                            simd.store(acc[r][v], &mut lanes[v]);
                        }
                        y[(co - first) * p + oy * wo + ox0..][..n]
                            .copy_from_slice(&lanes.as_flattened()[..n]);
                    }
                }
            }
        }
    }
}

/// Taps per panel of the weight gradient's packed patches: one vector value.
pub const PANEL: usize = LANES;

/// One block of pixels of one image, the weight gradient's share of it:
/// `dw[n, co, l] += Σ_q dy[co * dy_stride + q] · panels[n, q, l]` for every panel `n`, output
/// channel `co < c_out` and pixel `q < pixels`, summed in pixel order (deterministic for an
/// instruction set).
pub(crate) struct WeightGradArgs<'a> {
    /// Output channels.
    pub c_out: usize,
    /// Pixels in the block.
    pub pixels: usize,
    /// The output gradient from the block's first pixel on: channel `co`'s `pixels` values at
    /// `co * dy_stride`.
    pub dy: &'a [f32],
    /// Floats between two channels' rows of `dy` (the image's pixel count).
    pub dy_stride: usize,
    /// The block's patches as `conv::Panels::pack` writes them: `[panels, pixels, PANEL]`.
    pub panels: &'a [f32],
    /// The gradient being accumulated: `[panels, c_out, PANEL]`.
    pub dw: &'a mut [f32],
}

/// [`WeightGradArgs`] on `isa`: one GEMM microkernel, a register block of `MR` output
/// channels x one panel of 16 taps (6 x 2 ymm accumulators on AVX2, with two more for the
/// panel's 16 floats and one broadcast: 15 of 16 registers; 8 zmm ones on AVX-512); per pixel
/// one vector load of the panel, `MR` broadcasts of the output gradient and `MR`
/// multiply-adds, reading the patches in the layout they were written in (nothing is packed
/// twice).
pub(crate) fn weight_grad_image(isa: Isa, args: WeightGradArgs<'_>) {
    let count = args.panels.len() / (args.pixels * PANEL).max(1);
    assert_eq!(count * args.pixels * PANEL, args.panels.len(), "panels");
    assert!(args.dw.len() >= count * args.c_out * PANEL, "dw");
    assert!(
        args.c_out == 0 || args.dy.len() >= (args.c_out - 1) * args.dy_stride + args.pixels,
        "dy"
    );
    on_isa!(
        isa,
        args,
        weight_grad_avx512,
        weight_grad_avx2,
        weight_grad_panels::<_, 4>(Scalar, args)
    );
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn weight_grad_avx512(args: WeightGradArgs<'_>) {
    weight_grad_panels::<_, 8>(Avx512(()), args);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn weight_grad_avx2(args: WeightGradArgs<'_>) {
    weight_grad_panels::<_, 6>(Avx2(()), args);
}

/// Every panel, every block of `MR` output channels, then the channels left over in one
/// smaller block.
#[inline(always)]
fn weight_grad_panels<S: Simd, const MR: usize>(simd: S, mut a: WeightGradArgs<'_>) {
    let c_out = a.c_out;
    let full = c_out / MR * MR;
    // The gradient apart from the inputs the register blocks read (`a.dw` left empty).
    let all = std::mem::take(&mut a.dw);
    let pixels = a.pixels;
    for (n, panel) in a.panels.chunks_exact(pixels * PANEL).enumerate() {
        let dw = &mut all[n * c_out * PANEL..][..c_out * PANEL];
        for co in (0..full).step_by(MR) {
            weight_grad_register_block::<S, MR>(simd, &a, panel, co, dw);
        }
        debug_assert!(c_out - full < 8, "MR <= 8");
        match c_out - full {
            0 => {}
            1 => weight_grad_register_block::<S, 1>(simd, &a, panel, full, dw),
            2 => weight_grad_register_block::<S, 2>(simd, &a, panel, full, dw),
            3 => weight_grad_register_block::<S, 3>(simd, &a, panel, full, dw),
            4 => weight_grad_register_block::<S, 4>(simd, &a, panel, full, dw),
            5 => weight_grad_register_block::<S, 5>(simd, &a, panel, full, dw),
            6 => weight_grad_register_block::<S, 6>(simd, &a, panel, full, dw),
            _ => weight_grad_register_block::<S, 7>(simd, &a, panel, full, dw),
        }
    }
}

/// `dw[co + r, l] += Σ_q dy[co + r, q] · panel[q, l]` for `r < MR`, the accumulators in
/// registers across the block's pixels (constant-bound index loops over them, as in the
/// forward kernel).
#[inline(always)]
fn weight_grad_register_block<S: Simd, const MR: usize>(
    simd: S,
    a: &WeightGradArgs<'_>,
    panel: &[f32],
    co: usize,
    dw: &mut [f32],
) {
    let rows: [&[f32]; MR] = std::array::from_fn(|r| &a.dy[(co + r) * a.dy_stride..][..a.pixels]);
    let out = &mut dw[co * PANEL..][..MR * PANEL];
    let mut acc = [simd.splat(0.0); MR];
    for r in 0..MR {
        acc[r] = simd.load(out[r * PANEL..][..PANEL].try_into().expect("PANEL"));
    }
    for (q, taps) in panel.chunks_exact(PANEL).enumerate() {
        let b = simd.load(taps.try_into().expect("PANEL"));
        for r in 0..MR {
            acc[r] = simd.mul_add(simd.splat(rows[r][q]), b, acc[r]);
        }
    }
    for r in 0..MR {
        simd.store(
            acc[r],
            (&mut out[r * PANEL..][..PANEL]).try_into().expect("PANEL"),
        );
    }
}

/// The multiply-add rate (GFLOP/s) of `isa` on every rayon thread with no memory traffic: the
/// forward kernel's register block applied to values already in registers. The ceiling the
/// convolution kernels are measured against (`examples/conv_kernels.rs`).
pub fn peak_gflops(isa: Isa) -> f64 {
    use rayon::prelude::*;
    const ITERS: usize = 2_000_000;
    let threads = rayon::current_num_threads();
    let start = std::time::Instant::now();
    let sink: f32 = (0..threads)
        .into_par_iter()
        .map(|t| {
            let seed = f32::from(u8::try_from(t % 200).unwrap_or(0)) * 1e-3;
            match isa {
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 if isa.supported() => {
                    // SAFETY: the CPU supports AVX-512F and FMA (the guard above).
                    #[expect(
                        unsafe_code,
                        reason = "calling a target-feature function after detection"
                    )]
                    unsafe {
                        peak_avx512(seed, ITERS)
                    }
                }
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 if isa.supported() => {
                    // SAFETY: the CPU supports AVX2 and FMA (the guard above).
                    #[expect(
                        unsafe_code,
                        reason = "calling a target-feature function after detection"
                    )]
                    unsafe {
                        peak_avx2(seed, ITERS)
                    }
                }
                _ => peak_loop::<_, 4, 1>(Scalar, seed, ITERS),
            }
        })
        .sum();
    let secs = start.elapsed().as_secs_f64();
    let (nr, v) = match isa {
        Isa::Avx512 => (8, 2),
        Isa::Avx2 | Isa::Portable => (4, 1),
    };
    #[expect(clippy::cast_precision_loss, reason = "flop counts far below 2^52")]
    let flops = (2 * nr * v * LANES * ITERS * threads) as f64;
    std::hint::black_box(sink);
    flops / secs / 1e9
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn peak_avx512(seed: f32, iters: usize) -> f32 {
    peak_loop::<_, 8, 2>(Avx512(()), seed, iters)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn peak_avx2(seed: f32, iters: usize) -> f32 {
    peak_loop::<_, 4, 1>(Avx2(()), seed, iters)
}

#[inline(always)]
#[expect(
    clippy::needless_range_loop,
    reason = "constant-bound index loops keep the accumulators in registers"
)]
fn peak_loop<S: Simd, const NR: usize, const V: usize>(simd: S, seed: f32, iters: usize) -> f32 {
    let mut acc: [[S::V; V]; NR] = [[simd.splat(seed); V]; NR];
    let x = simd.splat(std::hint::black_box(0.999));
    let w: [S::V; NR] = std::array::from_fn(|r| {
        simd.splat(std::hint::black_box(1e-3) + 1e-6 * f32::from(u8::try_from(r).unwrap_or(0)))
    });
    for _ in 0..iters {
        for r in 0..NR {
            for v in 0..V {
                acc[r][v] = simd.mul_add(w[r], x, acc[r][v]);
            }
        }
    }
    let mut sum = 0.0;
    let mut out = [0.0f32; LANES];
    for v in acc.as_flattened() {
        simd.store(*v, &mut out);
        sum += out.iter().sum::<f32>();
    }
    sum
}
