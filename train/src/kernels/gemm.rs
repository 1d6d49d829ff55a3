//! The one GEMM the kernels call: matrixmultiply's `sgemm` over strided views, behind one
//! `unsafe` block (the asserts before it keep every access in bounds).

/// A matrix view: a slice and its (row, column) strides in elements.
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    strides: (usize, usize),
}

impl<'a> View<'a> {
    /// `data` read as a `rows x cols` row-major matrix.
    pub(crate) fn rows(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            strides: (cols, 1),
        }
    }
    /// The transpose (no copy).
    pub(crate) fn t(self) -> Self {
        Self {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            strides: (self.strides.1, self.strides.0),
        }
    }
    fn reach(&self) -> usize {
        if self.rows == 0 || self.cols == 0 {
            0
        } else {
            (self.rows - 1) * self.strides.0 + (self.cols - 1) * self.strides.1 + 1
        }
    }
}

/// `dst (+)= lhs · rhs`, `dst` given as a `lhs.rows x rhs.cols` matrix with strides
/// `dst_strides`. One thread (the callers split images across threads).
#[expect(unsafe_code, reason = "matrixmultiply takes raw pointers and strides")]
#[expect(
    clippy::cast_possible_wrap,
    reason = "sizes and indices far below isize::MAX"
)]
pub(crate) fn matmul(
    dst: &mut [f32],
    dst_strides: (usize, usize),
    accumulate: bool,
    lhs: View<'_>,
    rhs: View<'_>,
) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    assert_eq!(rhs.rows, k, "matmul: inner dimensions");
    let reach = View {
        data: &[],
        rows: m,
        cols: n,
        strides: dst_strides,
    }
    .reach();
    assert!(dst.len() >= reach, "matmul: destination too small");
    assert!(lhs.data.len() >= lhs.reach() && rhs.data.len() >= rhs.reach());
    // This file's one unsafe call (the others in the crate: `direct.rs`'s intrinsics and
    // `alloc.rs`'s mallopt): matrixmultiply takes raw pointers and strides.
    // SAFETY: the asserts above keep every element the strides reach inside its slice, and
    // `dst` (a `&mut` borrow) cannot alias `lhs` or `rhs`.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            lhs.data.as_ptr(),
            lhs.strides.0 as isize,
            lhs.strides.1 as isize,
            rhs.data.as_ptr(),
            rhs.strides.0 as isize,
            rhs.strides.1 as isize,
            if accumulate { 1.0 } else { 0.0 },
            dst.as_mut_ptr(),
            dst_strides.0 as isize,
            dst_strides.1 as isize,
        );
    }
}
