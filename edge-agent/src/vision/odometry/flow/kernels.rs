//! The window loops of the Lucas–Kanade tracker in OpenCV's fixed point (`LKTrackerInvoker`):
//! bilinear weights in units of 2⁻¹⁴ (`W_BITS = 14`), the template sampled once per level as
//! 32 × DN (`(Σ + 2⁸) >> 9`) and its Scharr gradients in whole Scharr units (`(Σ + 2¹³) >> 14`),
//! all `i16`; the per-iteration mismatch `Σ d·g` in exact integers.
//!
//! [`Scalar`] is the portable reference; [`avx2::Avx2`] (x86-64 with AVX2, chosen at run time)
//! does 16 samples per step with `pmaddwd` and gives the same integers (unit tests compare them).
//!
//! Layout shared by both: a window of `rows` rows and `stride` columns (`stride` a multiple of
//! [`LANES`]) is sampled from a [`Src`] that has `rows + 1` rows of at least `stride + 1` readable
//! samples each; results are row-major with row length `stride`.

#[cfg(target_arch = "x86_64")]
pub(super) mod avx2;

/// Samples per vector step; window rows are padded to a multiple of this.
pub(super) const LANES: usize = 16;

/// Fraction bits of the bilinear weights (OpenCV `W_BITS`).
pub(super) const W_BITS: u32 = 14;

/// Shift that turns an interpolated intensity sum into 32 × DN (OpenCV `W_BITS1 - 5`).
pub(super) const IMAGE_SHIFT: u32 = W_BITS - 5;

/// Rows of a plane: sample `(r, c)` is `data[start + r * step + c]`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Src<'a, T> {
    /// The samples.
    pub data: &'a [T],
    /// Distance between rows, samples.
    pub step: usize,
    /// Index of sample `(0, 0)`.
    pub start: usize,
}

impl<'a, T> Src<'a, T> {
    /// `len` samples of row `r`.
    #[inline(always)]
    pub fn row(&self, r: usize, len: usize) -> &'a [T] {
        &self.data[self.start + r * self.step..][..len]
    }
}

/// Bilinear weights `[w00, w01, w10, w11]` in units of 2⁻¹⁴, summing to 2¹⁴.
pub(super) type Weights = [i32; 4];

/// The window loops. Every implementation returns the same integers.
pub(super) trait Kernels: Copy {
    /// Bilinear samples of the 8-bit plane `src` as 32 × DN: `rows × stride` values into `out`.
    fn sample_image(
        self,
        src: Src<'_, u8>,
        w: Weights,
        rows: usize,
        stride: usize,
        out: &mut [i16],
    );

    /// Bilinear samples of the derivative plane `src` in Scharr units into `out`.
    fn sample_deriv(
        self,
        src: Src<'_, i16>,
        w: Weights,
        rows: usize,
        stride: usize,
        out: &mut [i16],
    );

    /// `[Σ gx², Σ gx·gy, Σ gy²]` over two planes of equal length (Scharr units²).
    fn gram(self, gx: &[i16], gy: &[i16]) -> [i64; 3];

    /// `[Σ d·gx, Σ d·gy]` with `d` = the 32 × DN samples of `src` at `w` minus `tpl`, over
    /// `rows × stride` (32 × DN × Scharr units). Padding columns must have zero gradients.
    #[allow(clippy::too_many_arguments)]
    fn mismatch(
        self,
        src: Src<'_, u8>,
        w: Weights,
        tpl: &[i16],
        gx: &[i16],
        gy: &[i16],
        rows: usize,
        stride: usize,
    ) -> [i64; 2];

    /// `Σ |d|` (32 × DN) over the first `cols` columns of `rows × stride`, `d` as in `mismatch`.
    fn abs_diff(
        self,
        src: Src<'_, u8>,
        w: Weights,
        tpl: &[i16],
        rows: usize,
        cols: usize,
        stride: usize,
    ) -> i64;
}

/// One interpolated value: `(Σ wᵢ·pᵢ + 2^(shift−1)) >> shift` (OpenCV `CV_DESCALE`).
#[inline(always)]
fn interp(p: [i32; 4], w: Weights, shift: u32) -> i32 {
    let s = p[0] * w[0] + p[1] * w[1] + p[2] * w[2] + p[3] * w[3];
    (s + (1 << (shift - 1))) >> shift
}

/// Samples `rows × stride` values of `src` with `shift` (both planes' scalar loop).
#[inline(always)]
fn sample<T: Copy + Into<i32>>(
    src: Src<'_, T>,
    w: Weights,
    rows: usize,
    stride: usize,
    shift: u32,
    out: &mut [i16],
) {
    for (y, row) in out.chunks_exact_mut(stride).take(rows).enumerate() {
        let (r0, r1) = (src.row(y, stride + 1), src.row(y + 1, stride + 1));
        for (x, o) in row.iter_mut().enumerate() {
            let p = [
                r0[x].into(),
                r0[x + 1].into(),
                r1[x].into(),
                r1[x + 1].into(),
            ];
            *o = interp(p, w, shift) as i16;
        }
    }
}

/// The portable loops, one sample at a time.
#[derive(Debug, Clone, Copy)]
pub(super) struct Scalar;

impl Kernels for Scalar {
    #[inline(always)]
    fn sample_image(
        self,
        src: Src<'_, u8>,
        w: Weights,
        rows: usize,
        stride: usize,
        out: &mut [i16],
    ) {
        sample(src, w, rows, stride, IMAGE_SHIFT, out);
    }

    #[inline(always)]
    fn sample_deriv(
        self,
        src: Src<'_, i16>,
        w: Weights,
        rows: usize,
        stride: usize,
        out: &mut [i16],
    ) {
        sample(src, w, rows, stride, W_BITS, out);
    }

    #[inline(always)]
    fn gram(self, gx: &[i16], gy: &[i16]) -> [i64; 3] {
        let mut a = [0i64; 3];
        for (&x, &y) in gx.iter().zip(gy) {
            let (x, y) = (i64::from(x), i64::from(y));
            a = [a[0] + x * x, a[1] + x * y, a[2] + y * y];
        }
        a
    }

    #[inline(always)]
    fn mismatch(
        self,
        src: Src<'_, u8>,
        w: Weights,
        tpl: &[i16],
        gx: &[i16],
        gy: &[i16],
        rows: usize,
        stride: usize,
    ) -> [i64; 2] {
        let mut b = [0i64; 2];
        for y in 0..rows {
            let (r0, r1) = (src.row(y, stride + 1), src.row(y + 1, stride + 1));
            let k = y * stride;
            let planes = tpl[k..k + stride].iter().zip(&gx[k..]).zip(&gy[k..]);
            for (x, ((&t, &dx), &dy)) in planes.enumerate() {
                let p = [r0[x], r0[x + 1], r1[x], r1[x + 1]].map(i32::from);
                let d = i64::from(interp(p, w, IMAGE_SHIFT) - i32::from(t));
                b = [b[0] + d * i64::from(dx), b[1] + d * i64::from(dy)];
            }
        }
        b
    }

    #[inline(always)]
    fn abs_diff(
        self,
        src: Src<'_, u8>,
        w: Weights,
        tpl: &[i16],
        rows: usize,
        cols: usize,
        stride: usize,
    ) -> i64 {
        let mut sum = 0i64;
        for y in 0..rows {
            let (r0, r1) = (src.row(y, cols + 1), src.row(y + 1, cols + 1));
            for (x, &t) in tpl[y * stride..][..cols].iter().enumerate() {
                let p = [r0[x], r0[x + 1], r1[x], r1[x + 1]].map(i32::from);
                sum += i64::from((interp(p, w, IMAGE_SHIFT) - i32::from(t)).abs());
            }
        }
        sum
    }
}

#[cfg(test)]
mod tests;
