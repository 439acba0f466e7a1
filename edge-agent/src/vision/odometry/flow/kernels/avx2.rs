//! AVX2 window loops (through `pulp`'s safe, run-time-dispatched intrinsics), 16 samples a step.
//!
//! A row's samples at `x` and `x + 1` are widened to `i16` and interleaved into (`p[x]`,
//! `p[x+1]`) pairs; one `pmaddwd` with the weight pair (`w00`, `w01`) and one with (`w10`,
//! `w11`) on the next row give the exact 32-bit bilinear sums, which are descaled and packed back
//! to `i16` (the unpack/pack pair keeps the samples in order). The window is walked column block by
//! column block, so each source row is loaded and interleaved once for the two rows that use it.
//! Products of `i16` are summed pairwise by `pmaddwd` into `i32` lanes and moved to `i64` every
//! [`FLUSH`] steps, before a lane could overflow: the sums are exact, as in [`super::Scalar`].

use core::arch::x86_64::__m256i;
use pulp::x86::V3;

use super::{IMAGE_SHIFT, Kernels, LANES, Src, W_BITS, Weights};

/// `pmaddwd` steps an `i32` lane takes before it is moved to `i64`: each step adds at most
/// 2 × 8161 × 4081 < 2³¹ / 32.
const FLUSH: usize = 16;

/// The AVX2 loops; only made from a detected [`V3`].
#[derive(Debug, Clone, Copy)]
pub(in crate::vision::odometry::flow) struct Avx2(pub V3);

#[inline(always)]
fn load_u8(s: &[u8], k: usize) -> core::arch::x86_64::__m128i {
    let a: [u8; 16] = s[k..k + 16].try_into().expect("16 samples");
    pulp::cast(a)
}

#[inline(always)]
fn load_i16(s: &[i16], k: usize) -> __m256i {
    let a: [i16; 16] = s[k..k + 16].try_into().expect("16 samples");
    pulp::cast(a)
}

/// The sum of the eight `i32` lanes.
#[inline(always)]
fn hsum(v: __m256i) -> i64 {
    let a: [i32; 8] = pulp::cast(v);
    a.iter().map(|&x| i64::from(x)).sum()
}

/// Two `i16` weights as the pair a `pmaddwd` lane multiplies (`lo` with the even sample).
#[inline(always)]
fn weight_pair(simd: V3, lo: i32, hi: i32) -> __m256i {
    simd.avx
        ._mm256_set1_epi32(((lo as u32 & 0xffff) | ((hi as u32) << 16)) as i32)
}

/// (`p[x]`, `p[x+1]`) pairs of samples `c..c + 16` of a row, as the low and high unpack halves.
#[inline(always)]
fn pairs(simd: V3, a: __m256i, b: __m256i) -> [__m256i; 2] {
    let av = simd.avx2;
    [
        av._mm256_unpacklo_epi16(a, b),
        av._mm256_unpackhi_epi16(a, b),
    ]
}

/// Calls `f(y, c, v)` with the 16 interpolated samples `v` (`i16`, descaled by `SHIFT`) of every
/// row `y < rows` and column block `c` (a multiple of [`LANES`] below `stride`); `row_pairs(r, c)`
/// gives the [`pairs`] of source row `r` at block `c`.
#[inline(always)]
fn walk<const SHIFT: i32>(
    simd: V3,
    row_pairs: impl Fn(usize, usize) -> [__m256i; 2],
    w: Weights,
    rows: usize,
    stride: usize,
    mut f: impl FnMut(usize, usize, __m256i),
) {
    let av = simd.avx2;
    let (w0, w1) = (weight_pair(simd, w[0], w[1]), weight_pair(simd, w[2], w[3]));
    let round = simd.avx._mm256_set1_epi32(1 << (SHIFT - 1));
    for c in (0..stride).step_by(LANES) {
        let mut top = row_pairs(0, c);
        for y in 0..rows {
            let bot = row_pairs(y + 1, c);
            let half = |k: usize| {
                let s = av._mm256_add_epi32(
                    av._mm256_madd_epi16(top[k], w0),
                    av._mm256_madd_epi16(bot[k], w1),
                );
                av._mm256_srai_epi32::<SHIFT>(av._mm256_add_epi32(s, round))
            };
            f(y, c, av._mm256_packs_epi32(half(0), half(1)));
            top = bot;
        }
    }
}

impl Avx2 {
    /// [`pairs`] of an 8-bit plane.
    #[inline(always)]
    fn image_pairs(self, src: Src<'_, u8>, stride: usize) -> impl Fn(usize, usize) -> [__m256i; 2] {
        let simd = self.0;
        move |r: usize, c: usize| {
            let row = src.row(r, stride + 1);
            let (a, b) = (load_u8(row, c), load_u8(row, c + 1));
            let av = simd.avx2;
            pairs(simd, av._mm256_cvtepu8_epi16(a), av._mm256_cvtepu8_epi16(b))
        }
    }
}

impl Kernels for Avx2 {
    #[inline(always)]
    fn sample_image(
        self,
        src: Src<'_, u8>,
        w: Weights,
        rows: usize,
        stride: usize,
        out: &mut [i16],
    ) {
        let store = |y: usize, c: usize, v: __m256i| {
            let a: [i16; 16] = pulp::cast(v);
            out[y * stride + c..][..LANES].copy_from_slice(&a);
        };
        walk::<{ IMAGE_SHIFT as i32 }>(
            self.0,
            self.image_pairs(src, stride),
            w,
            rows,
            stride,
            store,
        );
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
        let simd = self.0;
        let row_pairs = |r: usize, c: usize| {
            let row = src.row(r, stride + 1);
            pairs(simd, load_i16(row, c), load_i16(row, c + 1))
        };
        let store = |y: usize, c: usize, v: __m256i| {
            let a: [i16; 16] = pulp::cast(v);
            out[y * stride + c..][..LANES].copy_from_slice(&a);
        };
        walk::<{ W_BITS as i32 }>(simd, row_pairs, w, rows, stride, store);
    }

    #[inline(always)]
    fn gram(self, gx: &[i16], gy: &[i16]) -> [i64; 3] {
        let (av, zero) = (self.0.avx2, self.0.avx._mm256_setzero_si256());
        let (mut acc, mut sum) = ([zero; 3], [0i64; 3]);
        let n = gx.len().min(gy.len()) / LANES;
        for k in 0..n {
            let (x, y) = (load_i16(gx, k * LANES), load_i16(gy, k * LANES));
            let prods = [(x, x), (x, y), (y, y)];
            for (a, (p, q)) in acc.iter_mut().zip(prods) {
                *a = av._mm256_add_epi32(*a, av._mm256_madd_epi16(p, q));
            }
            if k % FLUSH == FLUSH - 1 || k + 1 == n {
                for (s, a) in sum.iter_mut().zip(&mut acc) {
                    *s += hsum(*a);
                    *a = zero;
                }
            }
        }
        sum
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
        let (av, zero) = (self.0.avx2, self.0.avx._mm256_setzero_si256());
        let (mut bx, mut by, mut sum) = (zero, zero, [0i64; 2]);
        let step = |y: usize, c: usize, v: __m256i| {
            let k = y * stride + c;
            let d = av._mm256_sub_epi16(v, load_i16(tpl, k));
            bx = av._mm256_add_epi32(bx, av._mm256_madd_epi16(d, load_i16(gx, k)));
            by = av._mm256_add_epi32(by, av._mm256_madd_epi16(d, load_i16(gy, k)));
            if y % FLUSH == FLUSH - 1 || y + 1 == rows {
                sum = [sum[0] + hsum(bx), sum[1] + hsum(by)];
                (bx, by) = (zero, zero);
            }
        };
        walk::<{ IMAGE_SHIFT as i32 }>(
            self.0,
            self.image_pairs(src, stride),
            w,
            rows,
            stride,
            step,
        );
        sum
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
        let (av, zero) = (self.0.avx2, self.0.avx._mm256_setzero_si256());
        let mut acc = zero;
        let step = |y: usize, c: usize, v: __m256i| {
            let mask: [i16; 16] = core::array::from_fn(|i| i16::from(c + i < cols));
            let d = av._mm256_abs_epi16(av._mm256_sub_epi16(v, load_i16(tpl, y * stride + c)));
            acc = av._mm256_add_epi32(acc, av._mm256_madd_epi16(d, pulp::cast(mask)));
        };
        walk::<{ IMAGE_SHIFT as i32 }>(
            self.0,
            self.image_pairs(src, stride),
            w,
            rows,
            stride,
            step,
        );
        hsum(acc)
    }
}
