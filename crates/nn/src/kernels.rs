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
//! of no allocation in forward/backward. All three products here go through one register-tiled
//! kernel, `C (+)= A B` with `A` column-major: a 16×4 tile of `C` (8×4 without AVX2) stays in
//! registers while the shared dimension streams through, so each load of `A` feeds four
//! multiply-adds. The input
//! gradient needs `Wᵀ` column-major, so it first transposes `W` into a caller-provided scratch
//! buffer (n_in·n_out floats, far cheaper than the product). They are tested against `nalgebra`'s
//! `gemm` on the same views.

use nalgebra::{DMatrixView, DMatrixViewMut};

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

/// `B[k, j]` lives at `data[k * row_stride + j * col_stride]`.
#[derive(Clone, Copy)]
struct Strided<'a> {
    data: &'a [f32],
    row_stride: usize,
    col_stride: usize,
}

/// `C (m×n, column-major) = A (m×kdim, column-major) · B (kdim×n)`, added to `C` when
/// `accumulate`, else overwriting it.
///
/// On x86-64 CPUs with AVX2 the same code runs compiled for AVX2 (8 f32 lanes instead of SSE's
/// 4), chosen at run time. Rust never contracts `a * b + c` into a fused multiply-add, and every
/// accumulator sees the same operations in the same order at any vector width, so both paths
/// give bit-identical results (tested below).
fn gemm(m: usize, n: usize, kdim: usize, a: &[f32], b: Strided, c: &mut [f32], accumulate: bool) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        unsafe { gemm_avx2(m, n, kdim, a, b, c, accumulate) };
        return;
    }
    gemm_portable(m, n, kdim, a, b, c, accumulate);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gemm_avx2(
    m: usize,
    n: usize,
    kdim: usize,
    a: &[f32],
    b: Strided,
    c: &mut [f32],
    accumulate: bool,
) {
    gemm_tiled::<16>(m, n, kdim, a, b, c, accumulate);
}

fn gemm_portable(
    m: usize,
    n: usize,
    kdim: usize,
    a: &[f32],
    b: Strided,
    c: &mut [f32],
    accumulate: bool,
) {
    gemm_tiled::<8>(m, n, kdim, a, b, c, accumulate);
}

/// `C (+)= A B` in tiles of at most `MAX_ROWS` rows × 4 columns. AVX2's sixteen 8-lane registers
/// hold a 16×4 tile's accumulators (8 registers) with room for the loads: 11–20 % faster DQN
/// updates and forwards than 8×4 tiles (`cargo bench -p rl`, docs/results.md). SSE's sixteen 4-lane
/// registers would spill a 16×4 tile, so the portable path stays at 8×4. Every element of `C`
/// sums the same products in the same order whatever the tile, so the results are bit-identical.
#[inline(always)]
fn gemm_tiled<const MAX_ROWS: usize>(
    m: usize,
    n: usize,
    kdim: usize,
    a: &[f32],
    b: Strided,
    c: &mut [f32],
    accumulate: bool,
) {
    debug_assert_eq!(a.len(), m * kdim);
    debug_assert_eq!(c.len(), m * n);
    let mut r0 = 0;
    while MAX_ROWS >= 16 && r0 + 16 <= m {
        tile_columns::<16>(m, n, kdim, a, r0, b, c, accumulate);
        r0 += 16;
    }
    while r0 + 8 <= m {
        tile_columns::<8>(m, n, kdim, a, r0, b, c, accumulate);
        r0 += 8;
    }
    while r0 + 4 <= m {
        tile_columns::<4>(m, n, kdim, a, r0, b, c, accumulate);
        r0 += 4;
    }
    while r0 + 2 <= m {
        tile_columns::<2>(m, n, kdim, a, r0, b, c, accumulate);
        r0 += 2;
    }
    while r0 < m {
        tile_columns::<1>(m, n, kdim, a, r0, b, c, accumulate);
        r0 += 1;
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn tile_columns<const MR: usize>(
    m: usize,
    n: usize,
    kdim: usize,
    a: &[f32],
    r0: usize,
    b: Strided,
    c: &mut [f32],
    accumulate: bool,
) {
    let mut c0 = 0;
    while c0 + 4 <= n {
        tile::<MR, 4>(m, kdim, a, r0, b, c0, c, accumulate);
        c0 += 4;
    }
    while c0 < n {
        tile::<MR, 1>(m, kdim, a, r0, b, c0, c, accumulate);
        c0 += 1;
    }
}

/// One `MR × NR` tile of `C` at rows `r0..`, columns `c0..`, accumulated in registers. `B` is
/// read either by contiguous columns (row stride 1) or by contiguous rows (column stride 1), the
/// two layouts the layer products use, so the inner loop needs no per-element index arithmetic.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn tile<const MR: usize, const NR: usize>(
    m: usize,
    kdim: usize,
    a: &[f32],
    r0: usize,
    b: Strided,
    c0: usize,
    c: &mut [f32],
    accumulate: bool,
) {
    let mut acc = [[0.0f32; MR]; NR];
    let a_columns = a.chunks_exact(m).take(kdim);
    if b.row_stride == 1 {
        let b_columns: [&[f32]; NR] = std::array::from_fn(|col| {
            let start = (c0 + col) * b.col_stride;
            &b.data[start..start + kdim]
        });
        for (k, a_column) in a_columns.enumerate() {
            let a_tile: &[f32; MR] = a_column[r0..r0 + MR].try_into().expect("tile inside A");
            for (acc_col, b_column) in acc.iter_mut().zip(&b_columns) {
                let b_kj = b_column[k];
                for r in 0..MR {
                    acc_col[r] += a_tile[r] * b_kj;
                }
            }
        }
    } else {
        debug_assert_eq!(b.col_stride, 1, "B needs a unit stride in one direction");
        for (k, a_column) in a_columns.enumerate() {
            let a_tile: &[f32; MR] = a_column[r0..r0 + MR].try_into().expect("tile inside A");
            let start = k * b.row_stride + c0;
            let b_row: &[f32; NR] = b.data[start..start + NR].try_into().expect("tile inside B");
            for (acc_col, &b_kj) in acc.iter_mut().zip(b_row) {
                for r in 0..MR {
                    acc_col[r] += a_tile[r] * b_kj;
                }
            }
        }
    }
    for (col, acc_col) in acc.iter().enumerate() {
        let start = (c0 + col) * m + r0;
        let c_col: &mut [f32; MR] = (&mut c[start..start + MR])
            .try_into()
            .expect("tile inside C");
        for r in 0..MR {
            c_col[r] = if accumulate {
                c_col[r] + acc_col[r]
            } else {
                acc_col[r]
            };
        }
    }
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
    for y_col in y.chunks_exact_mut(n_out) {
        y_col.copy_from_slice(b);
    }
    let x = Strided {
        data: x,
        row_stride: 1,
        col_stride: n_in,
    };
    gemm(n_out, batch, n_in, w, x, y, true);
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
    db.fill(0.0);
    for dy_col in dy.chunks_exact(n_out) {
        for (d, g) in db.iter_mut().zip(dy_col) {
            *d += g;
        }
    }
    // xᵀ[j, k] = x[k, j] = x[k + j n_in]
    let x_t = Strided {
        data: x,
        row_stride: n_in,
        col_stride: 1,
    };
    gemm(n_out, n_in, batch, dy, x_t, dw, false);
}

/// `dx = Wᵀ dy` (overwriting `dx`); `scratch` needs room for `n_in · n_out` floats.
pub fn input_grad(
    w: DMatrixView<f32>,
    dy: DMatrixView<f32>,
    dx: DMatrixViewMut<f32>,
    scratch: &mut [f32],
) {
    let (n_out, n_in) = w.shape();
    let batch = dy.ncols();
    assert_eq!(dy.nrows(), n_out, "input_grad: dy rows");
    assert_eq!(
        dx.shape(),
        (n_in, batch),
        "input_grad: dx has the wrong shape"
    );
    assert!(
        scratch.len() >= n_in * n_out,
        "input_grad: scratch too small"
    );
    let (w, dy, dx) = (packed(w), packed(dy), packed_mut(dx));
    // Wᵀ column-major (n_in × n_out): column o is row o of W.
    let w_t = &mut scratch[..n_in * n_out];
    for (k, w_col) in w.chunks_exact(n_out).enumerate() {
        for (o, &v) in w_col.iter().enumerate() {
            w_t[o * n_in + k] = v;
        }
    }
    let dy = Strided {
        data: dy,
        row_stride: 1,
        col_stride: n_out,
    };
    gemm(n_in, batch, n_out, w_t, dy, dx, false);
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

    /// `C (+)= A B` by the textbook loop: each element sums its products in `k` order from zero,
    /// then is added to `C` (the order every tile keeps).
    fn gemm_naive(
        m: usize,
        n: usize,
        kdim: usize,
        a: &[f32],
        b: Strided,
        c: &mut [f32],
        acc: bool,
    ) {
        for j in 0..n {
            for i in 0..m {
                let mut sum = 0.0f32;
                for k in 0..kdim {
                    sum += a[i + k * m] * b.data[k * b.row_stride + j * b.col_stride];
                }
                let c_ij = &mut c[i + j * m];
                *c_ij = if acc { *c_ij + sum } else { sum };
            }
        }
    }

    #[test]
    fn every_tiled_path_is_bit_identical_to_a_naive_loop() {
        // Rows around the tile heights (16, 8, 4, 2, 1 and their sums), both layouts of B, with
        // and without accumulation. The portable path is always checked; the AVX2 path where the
        // CPU has it (then the dispatcher must pick it). Each is compared with the naive loop,
        // not with the other, so neither can pass by comparing with itself.
        let shapes = [
            (32, 64, 32),
            (2, 64, 32),
            (33, 7, 19),
            (64, 64, 64),
            (24, 9, 24),
            (31, 5, 3),
        ];
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for &(m, n, kdim) in &shapes {
            let a = filled(m, kdim, 11);
            let bm = filled(kdim, n, 12);
            let by_columns = Strided {
                data: bm.as_slice(),
                row_stride: 1,
                col_stride: kdim,
            };
            let bt = bm.transpose();
            let by_rows = Strided {
                data: bt.as_slice(),
                row_stride: n,
                col_stride: 1,
            };
            for (b, accumulate) in [(by_columns, true), (by_rows, true), (by_columns, false)] {
                let start = vec![0.5f32; m * n];
                let mut naive = start.clone();
                gemm_naive(m, n, kdim, a.as_slice(), b, &mut naive, accumulate);
                let mut portable = start.clone();
                gemm_portable(m, n, kdim, a.as_slice(), b, &mut portable, accumulate);
                assert_eq!(bits(&portable), bits(&naive), "portable {m}x{n}x{kdim}");
                let mut dispatched = start.clone();
                gemm(m, n, kdim, a.as_slice(), b, &mut dispatched, accumulate);
                assert_eq!(bits(&dispatched), bits(&naive), "dispatched {m}x{n}x{kdim}");
                #[cfg(target_arch = "x86_64")]
                if std::arch::is_x86_feature_detected!("avx2") {
                    let mut avx2 = start.clone();
                    // SAFETY: the CPU supports AVX2, checked just above.
                    unsafe { gemm_avx2(m, n, kdim, a.as_slice(), b, &mut avx2, accumulate) };
                    assert_eq!(bits(&avx2), bits(&naive), "avx2 {m}x{n}x{kdim}");
                }
            }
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
            let mut scratch = vec![0.0; n_in * n_out + 3];
            input_grad(w.as_view(), dy.as_view(), dx.as_view_mut(), &mut scratch);
            let mut expected_dx = DMatrix::zeros(n_in, batch);
            expected_dx.gemm_tr(1.0, &w, &dy, 0.0);
            assert_close(&dx, &expected_dx);
        }
    }
}
