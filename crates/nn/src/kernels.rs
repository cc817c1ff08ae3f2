//! The three matrix products of a linear layer, for the small shapes of cart-pole networks.
//!
//! With `x: (n_in, batch)`, `W: (n_out, n_in)`, `b: (n_out)`, `y: (n_out, batch)`, all column-major
//! (one sample per column, one weight column per input):
//!
//! ```text
//! forward        y  = W x + b 1ᵀ
//! weight grad    dW = dy xᵀ,  db = dy 1
//! input grad     dx = Wᵀ dy
//! ```
//!
//! Why not `nalgebra`'s `gemm`: for shapes above 5×5 it calls `matrixmultiply`, which allocates and
//! packs a buffer on every call; at 32×32×64 that overhead dominates and breaks the crate's promise
//! of no allocation in forward/backward. These loops keep the innermost loop on a contiguous column
//! (so the compiler vectorises it) and split reductions over several accumulators. They are tested
//! against `nalgebra`'s `gemm` on the same views.

use nalgebra::{DMatrixView, DMatrixViewMut};

/// Number of independent accumulators in a dot product (one SIMD register of f32 or two).
const LANES: usize = 8;

#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [0.0f32; LANES];
    let a_chunks = a.chunks_exact(LANES);
    let b_chunks = b.chunks_exact(LANES);
    let (a_rest, b_rest) = (a_chunks.remainder(), b_chunks.remainder());
    for (ca, cb) in a_chunks.zip(b_chunks) {
        for lane in 0..LANES {
            acc[lane] += ca[lane] * cb[lane];
        }
    }
    let mut sum = acc.iter().sum::<f32>();
    for (x, y) in a_rest.iter().zip(b_rest) {
        sum += x * y;
    }
    sum
}

#[inline]
fn axpy(y: &mut [f32], alpha: f32, x: &[f32]) {
    debug_assert_eq!(x.len(), y.len());
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// The contiguous column-major data of a view whose columns are packed (row stride 1, column
/// stride = rows), as every view this crate builds is.
fn packed<'a>(m: DMatrixView<'a, f32>) -> &'a [f32] {
    assert_eq!(
        m.strides(),
        (1, m.nrows()),
        "kernels need packed column-major views"
    );
    let len = m.nrows() * m.ncols();
    // SAFETY: a packed column-major view of nrows × ncols elements covers exactly `len` contiguous
    // elements starting at its data pointer, and lives for 'a.
    unsafe { std::slice::from_raw_parts(m.as_ptr(), len) }
}

fn packed_mut<'a>(mut m: DMatrixViewMut<'a, f32>) -> &'a mut [f32] {
    assert_eq!(
        m.strides(),
        (1, m.nrows()),
        "kernels need packed column-major views"
    );
    let len = m.nrows() * m.ncols();
    // SAFETY: as in `packed`; the view held the unique borrow of these elements for 'a and is
    // consumed here, so the slice is the only access left.
    unsafe { std::slice::from_raw_parts_mut(m.as_mut_ptr(), len) }
}

/// `y = W x + b 1ᵀ`.
pub fn affine(w: DMatrixView<f32>, b: &[f32], x: DMatrixView<f32>, y: DMatrixViewMut<f32>) {
    let (n_out, n_in) = w.shape();
    let batch = x.ncols();
    assert_eq!(
        x.nrows(),
        n_in,
        "affine: x has {} rows, W has {n_in} columns",
        x.nrows()
    );
    assert_eq!(y.shape(), (n_out, batch), "affine: y has the wrong shape");
    assert_eq!(b.len(), n_out, "affine: bias length");
    let (w, x, y) = (packed(w), packed(x), packed_mut(y));
    for (y_col, x_col) in y.chunks_exact_mut(n_out).zip(x.chunks_exact(n_in)) {
        y_col.copy_from_slice(b);
        for (w_col, &x_k) in w.chunks_exact(n_out).zip(x_col) {
            axpy(y_col, x_k, w_col);
        }
    }
}

/// `dW = dy xᵀ` and `db = dy 1` (overwriting both).
pub fn weight_grad(
    dy: DMatrixView<f32>,
    x: DMatrixView<f32>,
    dw: DMatrixViewMut<f32>,
    db: &mut [f32],
) {
    let (n_out, batch) = dy.shape();
    let n_in = x.nrows();
    assert_eq!(x.ncols(), batch, "weight_grad: batch sizes differ");
    assert_eq!(
        dw.shape(),
        (n_out, n_in),
        "weight_grad: dW has the wrong shape"
    );
    assert_eq!(db.len(), n_out, "weight_grad: bias length");
    let (dy, x, dw) = (packed(dy), packed(x), packed_mut(dw));
    dw.fill(0.0);
    db.fill(0.0);
    for (dy_col, x_col) in dy.chunks_exact(n_out).zip(x.chunks_exact(n_in)) {
        axpy(db, 1.0, dy_col);
        for (dw_col, &x_k) in dw.chunks_exact_mut(n_out).zip(x_col) {
            axpy(dw_col, x_k, dy_col);
        }
    }
}

/// `dx = Wᵀ dy` (overwriting `dx`).
pub fn input_grad(w: DMatrixView<f32>, dy: DMatrixView<f32>, dx: DMatrixViewMut<f32>) {
    let (n_out, n_in) = w.shape();
    let batch = dy.ncols();
    assert_eq!(dy.nrows(), n_out, "input_grad: dy rows");
    assert_eq!(
        dx.shape(),
        (n_in, batch),
        "input_grad: dx has the wrong shape"
    );
    let (w, dy, dx) = (packed(w), packed(dy), packed_mut(dx));
    for (dx_col, dy_col) in dx.chunks_exact_mut(n_in).zip(dy.chunks_exact(n_out)) {
        for (dx_k, w_col) in dx_col.iter_mut().zip(w.chunks_exact(n_out)) {
            *dx_k = dot(w_col, dy_col);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    fn filled(rows: usize, cols: usize, seed: u32) -> DMatrix<f32> {
        // A cheap deterministic fill with values in [-1, 1).
        let mut state = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        DMatrix::from_fn(rows, cols, |_, _| {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            (state as f32 / u32::MAX as f32) * 2.0 - 1.0
        })
    }

    fn assert_close(a: &DMatrix<f32>, b: &DMatrix<f32>) {
        assert_eq!(a.shape(), b.shape());
        for (x, y) in a.iter().zip(b.iter()) {
            assert!((x - y).abs() <= 1e-4 * (1.0 + y.abs()), "{x} vs {y}");
        }
    }

    #[test]
    fn kernels_match_nalgebra_gemm() {
        // Shapes around the interesting boundaries: below and above 8 lanes and nalgebra's
        // 5×5 switch to matrixmultiply, batch of one.
        for &(n_out, n_in, batch) in &[(2, 4, 1), (3, 7, 5), (32, 4, 64), (24, 24, 9), (64, 64, 33)]
        {
            let w = filled(n_out, n_in, 1);
            let b = filled(n_out, 1, 2);
            let x = filled(n_in, batch, 3);
            let dy = filled(n_out, batch, 4);

            let mut y = DMatrix::zeros(n_out, batch);
            affine(w.as_view(), b.as_slice(), x.as_view(), y.as_view_mut());
            let mut expected = DMatrix::from_fn(n_out, batch, |r, _| b[r]);
            expected.gemm(1.0, &w, &x, 1.0);
            assert_close(&y, &expected);

            let mut dw = DMatrix::from_element(n_out, n_in, 7.0);
            let mut db = vec![7.0; n_out];
            weight_grad(dy.as_view(), x.as_view(), dw.as_view_mut(), &mut db);
            let mut expected_dw = DMatrix::zeros(n_out, n_in);
            expected_dw.gemm(1.0, &dy, &x.transpose(), 0.0);
            assert_close(&dw, &expected_dw);
            let expected_db = DMatrix::from_column_slice(n_out, 1, dy.column_sum().as_slice());
            assert_close(&DMatrix::from_column_slice(n_out, 1, &db), &expected_db);

            let mut dx = DMatrix::from_element(n_in, batch, 7.0);
            input_grad(w.as_view(), dy.as_view(), dx.as_view_mut());
            let mut expected_dx = DMatrix::zeros(n_in, batch);
            expected_dx.gemm_tr(1.0, &w, &dy, 0.0);
            assert_close(&dx, &expected_dx);
        }
    }
}
