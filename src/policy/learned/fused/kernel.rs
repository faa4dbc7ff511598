//! The kernels of the fused training step: a checked matrix product over row-major slices
//! (the `gemm` crate, which candle's CPU matmul also calls), GELU and tanh that keep what
//! their derivative needs, and column sums in a fixed order.

use super::super::gelu::{CUBIC, SQRT_TWO_OVER_PI};

/// A matrix view over a row-major buffer of `rows × cols`, or its transpose.
#[derive(Debug, Clone, Copy)]
pub(super) struct Mat<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    transposed: bool,
}

impl<'a> Mat<'a> {
    /// The `rows × cols` row-major matrix at the start of `data`.
    pub(super) fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            transposed: false,
        }
    }

    /// The transpose (no copy).
    pub(super) fn t(self) -> Self {
        Self {
            transposed: !self.transposed,
            ..self
        }
    }

    /// Logical `(rows, cols)`.
    fn dims(&self) -> (usize, usize) {
        if self.transposed {
            (self.cols, self.rows)
        } else {
            (self.rows, self.cols)
        }
    }

    /// Logical `(row stride, column stride)` in elements.
    fn strides(&self) -> (isize, isize) {
        let c = self.cols as isize;
        if self.transposed { (1, c) } else { (c, 1) }
    }
}

/// How a product may use threads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Threads {
    /// On the calling thread.
    One,
    /// On up to this many threads of rayon's pool.
    Pool(usize),
}

/// `dst = a · b`, or `dst += a · b` with `accumulate`; `dst` is the row-major `m × n` result.
/// The shapes are checked; an error names them.
pub(super) fn matmul(
    dst: &mut [f32],
    a: Mat<'_>,
    b: Mat<'_>,
    accumulate: bool,
    threads: Threads,
) -> Result<(), String> {
    let (m, k) = a.dims();
    let (k2, n) = b.dims();
    if k != k2 || dst.len() != m * n {
        return Err(format!(
            "matmul of {m}×{k} by {k2}×{n} into {} values",
            dst.len()
        ));
    }
    for (what, mat) in [("left", &a), ("right", &b)] {
        if mat.data.len() < mat.rows * mat.cols {
            return Err(format!(
                "matmul: the {what} operand has {} values for {}×{}",
                mat.data.len(),
                mat.rows,
                mat.cols
            ));
        }
    }
    if m == 0 || n == 0 {
        return Ok(());
    }
    if k == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return Ok(());
    }
    let (a_rs, a_cs) = a.strides();
    let (b_rs, b_cs) = b.strides();
    let parallelism = match threads {
        Threads::One => gemm::Parallelism::None,
        Threads::Pool(n) if n <= 1 => gemm::Parallelism::None,
        Threads::Pool(n) => gemm::Parallelism::Rayon(n),
    };
    // SAFETY: `gemm` reads `a` at `i·a_rs + p·a_cs` for i < m, p < k and `b` at
    // `p·b_rs + j·b_cs` for p < k, j < n, and writes `dst` at `i·n + j`; the checks above give
    // `a.data.len() ≥ m·k`, `b.data.len() ≥ k·n` (their stored rows × cols) and
    // `dst.len() = m·n`, and the strides are those of the stored row-major layouts. `dst` is
    // a unique borrow, so it aliases neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a_cs,
            a_rs,
            b.data.as_ptr(),
            b_cs,
            b_rs,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            parallelism,
        );
    }
    Ok(())
}

/// `dst = a · w + bias`, `a` being `rows × (w.len() / bias.len())`.
pub(super) fn linear(
    dst: &mut [f32],
    a: &[f32],
    rows: usize,
    w: &[f32],
    bias: &[f32],
    threads: Threads,
) -> Result<(), String> {
    let cols = bias.len();
    let inner = w.len() / cols.max(1);
    matmul(
        dst,
        Mat::new(a, rows, inner),
        Mat::new(w, inner, cols),
        false,
        threads,
    )?;
    add_rows(dst, bias);
    Ok(())
}

/// The gradients of a linear layer `y = x · w + b` from `dy` (`rows × b.len()`):
/// `w.g = xᵀ·dy`, `b.g = Σ dy`.
pub(super) fn linear_grads(
    wg: &mut [f32],
    bg: &mut [f32],
    x: &[f32],
    dy: &[f32],
    rows: usize,
    threads: Threads,
) -> Result<(), String> {
    let cols = bg.len();
    column_sums(dy, bg);
    matmul(
        wg,
        Mat::new(x, rows, wg.len() / cols.max(1)).t(),
        Mat::new(dy, rows, cols),
        false,
        threads,
    )
}

/// The input gradient of a linear layer: `dx = dy · wᵀ` (`dx += …` with `accumulate`), `w`
/// being `(dx.len() / rows) × (dy.len() / rows)`.
pub(super) fn input_grad(
    dx: &mut [f32],
    dy: &[f32],
    w: &[f32],
    rows: usize,
    accumulate: bool,
    threads: Threads,
) -> Result<(), String> {
    let x_cols = dx.len() / rows.max(1);
    let y_cols = w.len() / x_cols.max(1);
    matmul(
        dx,
        Mat::new(dy, rows, y_cols),
        Mat::new(w, x_cols, y_cols).t(),
        accumulate,
        threads,
    )
}

/// Adds `bias` to every row of the row-major `dst` (`bias.len()` columns).
pub(super) fn add_rows(dst: &mut [f32], bias: &[f32]) {
    for row in dst.chunks_exact_mut(bias.len()) {
        for (v, b) in row.iter_mut().zip(bias) {
            *v += b;
        }
    }
}

/// `dst[j] = Σ_i src[i, j]` over the rows of the row-major `src` (`dst.len()` columns), the
/// rows summed in order (the same bits whatever the threads).
pub(super) fn column_sums(src: &[f32], dst: &mut [f32]) {
    dst.fill(0.0);
    for row in src.chunks_exact(dst.len()) {
        for (d, v) in dst.iter_mut().zip(row) {
            *d += v;
        }
    }
}

/// `e^x` for `|x| ≤ 80`, within 2 ulp; branch-free, so a loop over it vectorises (range
/// reduction by `ln 2` and Cephes' degree-6 polynomial).
#[inline(always)]
pub(super) fn exp(x: f32) -> f32 {
    const ROUND: f32 = 12_582_912.0; // 1.5·2²³: adding it rounds to an integer
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-80.0, 80.0);
    let shifted = x * std::f32::consts::LOG2_E + ROUND;
    let n = shifted - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let mut p = 1.987_569_1e-4_f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 0.166_666_65;
    p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    // The integer n sits in the low mantissa bits of `shifted`.
    let n_i = (shifted.to_bits() as i32).wrapping_sub(0x4B40_0000);
    // 2^n in two halves, so n down to −116 and up to 116 stays normal.
    let half = f32::from_bits(((n_i / 2 + 127) << 23) as u32);
    let rest = f32::from_bits(((n_i - n_i / 2 + 127) << 23) as u32);
    e * half * rest
}

/// `tanh(x)` within 3·10⁻⁷ absolute (branch-free, from [`exp`]).
#[inline(always)]
pub(super) fn tanh(x: f32) -> f32 {
    let x = x.clamp(-9.0, 9.0);
    let e = exp(2.0 * x);
    (e - 1.0) / (e + 1.0)
}

/// GELU (the tanh approximation, candle's expression) and the `tanh` it used.
#[inline(always)]
pub(super) fn gelu(x: f32) -> (f32, f32) {
    let t = tanh(SQRT_TWO_OVER_PI * x * (1.0 + CUBIC * x * x));
    (0.5 * x * (1.0 + t), t)
}

/// In place: `x ← gelu(x)`, the argument kept in `arg` and its `tanh` in `saved`.
pub(super) fn gelu_rows(x: &mut [f32], arg: &mut [f32], saved: &mut [f32]) {
    for ((v, a), t) in x.iter_mut().zip(arg.iter_mut()).zip(saved.iter_mut()) {
        *a = *v;
        let (g, th) = gelu(*v);
        *v = g;
        *t = th;
    }
}

/// In place: `grad ← grad · gelu'(arg)`, from the `tanh` the forward pass kept.
pub(super) fn gelu_backward(grad: &mut [f32], arg: &[f32], saved: &[f32]) {
    for ((g, &x), &t) in grad.iter_mut().zip(arg).zip(saved) {
        *g *= super::super::gelu::derivative(x, t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_and_tanh_are_within_their_bounds() {
        let mut worst_exp = 0.0f64;
        let mut worst_tanh = 0.0f64;
        for i in -200_000..=200_000 {
            let x = i as f32 * 4e-4;
            let want = f64::from(x).exp();
            worst_exp = worst_exp.max(((f64::from(exp(x)) - want) / want).abs());
            let want = f64::from(x).tanh();
            worst_tanh = worst_tanh.max((f64::from(tanh(x)) - want).abs());
        }
        assert!(worst_exp < 2.5e-7, "exp relative error {worst_exp}");
        assert!(worst_tanh < 3e-7, "tanh absolute error {worst_tanh}");
        assert!(exp(-200.0) >= 0.0 && exp(-200.0) < 1e-30);
        assert!(tanh(40.0) == 1.0 && tanh(-40.0) == -1.0);
    }

    #[test]
    fn matmul_matches_the_definition_in_every_transpose_and_refuses_bad_shapes() {
        let a: Vec<f32> = (0..12).map(|i| i as f32 * 0.5 - 2.0).collect(); // 3×4
        let b: Vec<f32> = (0..20).map(|i| (i % 7) as f32 - 3.0).collect(); // 4×5
        let naive = |a: &dyn Fn(usize, usize) -> f32,
                     b: &dyn Fn(usize, usize) -> f32,
                     m: usize,
                     k: usize,
                     n: usize| {
            let mut out = vec![0.0f32; m * n];
            for i in 0..m {
                for j in 0..n {
                    out[i * n + j] = (0..k).map(|p| a(i, p) * b(p, j)).sum();
                }
            }
            out
        };
        let mut dst = vec![0.0; 15];
        matmul(
            &mut dst,
            Mat::new(&a, 3, 4),
            Mat::new(&b, 4, 5),
            false,
            Threads::One,
        )
        .unwrap();
        assert_eq!(
            dst,
            naive(&|i, p| a[i * 4 + p], &|p, j| b[p * 5 + j], 3, 4, 5)
        );
        // aᵀ (4×3) · a (3×4), accumulated onto ones.
        let mut dst = vec![1.0; 16];
        matmul(
            &mut dst,
            Mat::new(&a, 3, 4).t(),
            Mat::new(&a, 3, 4),
            true,
            Threads::Pool(2),
        )
        .unwrap();
        let want: Vec<f32> = naive(&|i, p| a[p * 4 + i], &|p, j| a[p * 4 + j], 4, 3, 4)
            .into_iter()
            .map(|v| v + 1.0)
            .collect();
        assert_eq!(dst, want);
        // b (4×5) · bᵀ (5×4).
        let mut dst = vec![0.0; 16];
        matmul(
            &mut dst,
            Mat::new(&b, 4, 5),
            Mat::new(&b, 4, 5).t(),
            false,
            Threads::One,
        )
        .unwrap();
        assert_eq!(
            dst,
            naive(&|i, p| b[i * 5 + p], &|p, j| b[j * 5 + p], 4, 5, 4)
        );
        let err = matmul(
            &mut dst,
            Mat::new(&a, 3, 4),
            Mat::new(&a, 3, 4),
            false,
            Threads::One,
        )
        .unwrap_err();
        assert!(err.contains("3×4 by 3×4"), "{err}");
        let mut dst = vec![0.0; 12];
        let err = matmul(
            &mut dst,
            Mat::new(&a[..5], 3, 4),
            Mat::new(&b, 4, 4),
            false,
            Threads::One,
        )
        .unwrap_err();
        assert!(err.contains("left operand has 5 values"), "{err}");
    }

    #[test]
    fn column_sums_and_gelu_rows() {
        let src = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut dst = [9.0f32; 3];
        column_sums(&src, &mut dst);
        assert_eq!(dst, [5.0, 7.0, 9.0]);
        let mut x = [-1.0f32, 0.0, 0.5, 3.0];
        let (mut arg, mut t) = ([0.0f32; 4], [0.0f32; 4]);
        gelu_rows(&mut x, &mut arg, &mut t);
        assert_eq!(arg, [-1.0, 0.0, 0.5, 3.0]);
        for (g, a) in x.iter().zip(arg) {
            let want = 0.5 * a * (1.0 + (0.797_884_6 * a * (1.0 + 0.044715 * a * a)).tanh());
            assert!((g - want).abs() < 1e-6, "{g} {want}");
        }
    }
}
