//! 8-bit grey frames: a borrowed view, and the RGB → grey conversion the corner and flow kernels use.

/// A borrowed 8-bit grey image, row-major with stride `width`. Pixel convention as in
/// [`crate::vision`]: origin at the centre of the top-left pixel, x right, y down.
#[derive(Debug, Clone, Copy)]
pub struct GrayView<'a> {
    /// `width × height` intensities, DN.
    pub data: &'a [u8],
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
}

/// Converts interleaved 8-bit RGB to grey with OpenCV's fixed-point BT.601 weights
/// (`Y = (9798 R + 19235 G + 3735 B + 16384) >> 15`, as `cv::cvtColor(…, COLOR_RGB2GRAY)` in
/// OpenCV 5), so grey frames are bit-identical to the ones OpenCV's kernels see (the fixtures'
/// generators check this by hash). `out` is resized to `rgb.len() / 3`.
///
/// On x86-64 CPUs with AVX2 (checked at run time) 32 pixels are converted at a time with the
/// same integer arithmetic ([`simd`]); elsewhere, and for the last pixels, one at a time.
pub fn rgb_to_gray(rgb: &[u8], out: &mut Vec<u8>) {
    out.resize(rgb.len() / 3, 0);
    let done = simd::rgb_to_gray(rgb, out);
    rgb_to_gray_scalar(&rgb[3 * done..], &mut out[done..]);
}

/// The per-pixel conversion: `out[i]` from `rgb[3i..3i + 3]`.
fn rgb_to_gray_scalar(rgb: &[u8], out: &mut [u8]) {
    for (y, p) in out.iter_mut().zip(rgb.chunks_exact(3)) {
        let v = 9798 * u32::from(p[0]) + 19235 * u32::from(p[1]) + 3735 * u32::from(p[2]) + 16384;
        *y = (v >> 15) as u8;
    }
}

#[cfg(target_arch = "x86_64")]
mod simd {
    //! AVX2 grey conversion (through `pulp`'s safe, run-time-dispatched intrinsics): per 128-bit
    //! lane four pixels are shuffled into 16-bit (R, G) and (B, 1) pairs; two `pmaddwd` with the
    //! weight pairs (9798, 19235) and (3735, 16384) give the exact 32-bit sums, shifted by 15 and
    //! packed back to bytes.
    use core::arch::x86_64::{__m128i, __m256i};
    use pulp::x86::V3;

    /// Pixels per step.
    const STEP: usize = 32;

    /// Shuffle masks for one lane of four pixels starting at byte `o`: (R, G) as u16 pairs and
    /// (B, 0) pairs (0x80 zeroes a byte).
    const fn masks(o: u8) -> ([u8; 16], [u8; 16]) {
        let (mut rg, mut b) = ([0x80; 16], [0x80; 16]);
        let mut p = 0;
        while p < 4 {
            rg[4 * p] = 3 * p as u8 + o;
            rg[4 * p + 2] = 3 * p as u8 + 1 + o;
            b[4 * p] = 3 * p as u8 + 2 + o;
            p += 1;
        }
        (rg, b)
    }

    fn join(lo: [u8; 16], hi: [u8; 16]) -> __m256i {
        let mut a = [0u8; 32];
        a[..16].copy_from_slice(&lo);
        a[16..].copy_from_slice(&hi);
        pulp::cast(a)
    }

    fn pairs(a: i16, b: i16) -> __m256i {
        pulp::cast([[a, b]; 8])
    }

    /// The masks and weights, made once per call.
    #[derive(Clone, Copy)]
    struct Consts {
        /// Masks of vector A (pixels 0–3 and 8–11 of 16, loads at bytes 0 and 24).
        rg_a: __m256i,
        b_a: __m256i,
        /// Masks of vector B (pixels 4–7 and 12–15: loads at 12 and 32, the latter 4 bytes early
        /// so no load reads past the 48 bytes).
        rg_b: __m256i,
        b_b: __m256i,
        w_rg: __m256i,
        w_b: __m256i,
        /// The rounding 16384 in the second pair's zero slot.
        one: __m256i,
    }

    impl Consts {
        fn new() -> Self {
            let ((rg0, b0), (rg4, b4)) = (masks(0), masks(4));
            Self {
                rg_a: join(rg0, rg0),
                b_a: join(b0, b0),
                rg_b: join(rg0, rg4),
                b_b: join(b0, b4),
                w_rg: pairs(9798, 19235),
                w_b: pairs(3735, 16384),
                one: pairs(0, 1),
            }
        }
    }

    #[inline(always)]
    fn load16(s: &[u8]) -> __m128i {
        let a: [u8; 16] = s[..16].try_into().expect("16 bytes");
        pulp::cast(a)
    }

    /// Eight pixels' grey values as i32 lanes, from their shuffled bytes `v`.
    #[inline(always)]
    fn eight(simd: V3, c: &Consts, v: __m256i, m_rg: __m256i, m_b: __m256i) -> __m256i {
        let av = simd.avx2;
        let rg = av._mm256_shuffle_epi8(v, m_rg);
        let b1 = av._mm256_or_si256(av._mm256_shuffle_epi8(v, m_b), c.one);
        let s = av._mm256_add_epi32(
            av._mm256_madd_epi16(rg, c.w_rg),
            av._mm256_madd_epi16(b1, c.w_b),
        );
        av._mm256_srli_epi32::<15>(s)
    }

    /// Sixteen pixels (48 bytes) as sixteen i16 lanes, in order.
    #[inline(always)]
    fn sixteen(simd: V3, c: &Consts, p: &[u8]) -> __m256i {
        let a = simd.avx._mm256_set_m128i(load16(&p[24..]), load16(&p[0..]));
        let b = simd
            .avx
            ._mm256_set_m128i(load16(&p[32..]), load16(&p[12..]));
        let (ya, yb) = (
            eight(simd, c, a, c.rg_a, c.b_a),
            eight(simd, c, b, c.rg_b, c.b_b),
        );
        simd.avx2._mm256_packs_epi32(ya, yb)
    }

    struct Op<'a> {
        simd: V3,
        rgb: &'a [u8],
        out: &'a mut [u8],
    }

    impl pulp::NullaryFnOnce for Op<'_> {
        type Output = usize;

        #[inline(always)]
        fn call(self) -> usize {
            let Op { simd, rgb, out } = self;
            let (c, av) = (Consts::new(), simd.avx2);
            let mut n = 0;
            for (o, p) in out.chunks_exact_mut(STEP).zip(rgb.chunks_exact(3 * STEP)) {
                let v = av
                    ._mm256_packus_epi16(sixteen(simd, &c, &p[..48]), sixteen(simd, &c, &p[48..]));
                let v: [u8; 32] = pulp::cast(av._mm256_permute4x64_epi64::<0b11_01_10_00>(v));
                o.copy_from_slice(&v);
                n += STEP;
            }
            n
        }
    }

    /// Converts the leading whole steps of `rgb` into `out` when the CPU has AVX2; returns the
    /// pixels done (0 without AVX2).
    pub(super) fn rgb_to_gray(rgb: &[u8], out: &mut [u8]) -> usize {
        V3::try_new().map_or(0, |simd| simd.vectorize(Op { simd, rgb, out }))
    }
}

#[cfg(not(target_arch = "x86_64"))]
mod simd {
    /// No vector path on this architecture: nothing done.
    pub(super) fn rgb_to_gray(_rgb: &[u8], _out: &mut [u8]) -> usize {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_by_hand() {
        let mut out = Vec::new();
        rgb_to_gray(
            &[255, 255, 255, 255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 20, 30],
            &mut out,
        );
        // white stays 255 ((32768·255 + 16384) >> 15); R: (9798·255 + 16384) >> 15 = 76;
        // G: 150; B: 29; (97980 + 384700 + 112050 + 16384) >> 15 = 18
        assert_eq!(out, vec![255, 76, 150, 29, 18]);
    }

    #[test]
    fn vector_steps_by_hand() {
        // 40 pixels: one 32-pixel step and 8 pixels one at a time; the hand-checked colours sit in
        // both halves of each 16-pixel block of the step and in the tail.
        let mut rgb = vec![0u8; 40 * 3];
        let put =
            |rgb: &mut Vec<u8>, i: usize, c: [u8; 3]| rgb[3 * i..3 * i + 3].copy_from_slice(&c);
        for (i, c) in [
            (0, [255, 255, 255]),
            (5, [255, 0, 0]),
            (11, [0, 255, 0]),
            (15, [0, 0, 255]),
            (16, [10, 20, 30]),
            (31, [128, 128, 128]),
            (39, [0x12, 0x34, 0x56]),
        ] {
            put(&mut rgb, i, c);
        }
        let mut out = Vec::new();
        rgb_to_gray(&rgb, &mut out);
        // 0x123456: (9798·18 + 19235·52 + 3735·86 + 16384) >> 15 = 1517918 >> 15 = 46
        let mut want = vec![0u8; 40];
        for (i, v) in [
            (0, 255),
            (5, 76),
            (11, 150),
            (15, 29),
            (16, 18),
            (31, 128),
            (39, 46),
        ] {
            want[i] = v;
        }
        assert_eq!(out, want);
    }

    /// Every 24-bit colour, pixel `i` = (i >> 16, (i >> 8) & 255, i & 255).
    fn all_colours() -> Vec<u8> {
        (0u32..1 << 24)
            .flat_map(|i| [(i >> 16) as u8, (i >> 8) as u8, i as u8])
            .collect()
    }

    #[test]
    fn every_colour_as_opencv() {
        let rgb = all_colours();
        let mut out = Vec::new();
        rgb_to_gray(&rgb, &mut out);
        let mut one_by_one = vec![0u8; out.len()];
        rgb_to_gray_scalar(&rgb, &mut one_by_one);
        assert!(out == one_by_one, "vector and per-pixel paths differ");
        // OpenCV 5.1.0's cvtColor(COLOR_RGB2GRAY) of the same 4096 × 4096 image: Σ grey and
        // Σ (i + 1)·grey (numpy, uint64).
        let sum: u64 = out.iter().map(|&g| u64::from(g)).sum();
        let weighted: u64 = (1u64..).zip(&out).map(|(i, &g)| i * u64::from(g)).sum();
        assert_eq!((sum, weighted), (2_139_096_404, 19_753_296_375_866_138));
    }

    #[test]
    fn any_length_matches_one_by_one() {
        let mut s = 7u32;
        let rgb: Vec<u8> = (0..3 * 200)
            .map(|_| {
                s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (s >> 24) as u8
            })
            .collect();
        for n in [0, 1, 31, 32, 33, 63, 64, 65, 100, 200] {
            let mut out = Vec::new();
            rgb_to_gray(&rgb[..3 * n], &mut out);
            let mut want = vec![0u8; n];
            rgb_to_gray_scalar(&rgb[..3 * n], &mut want);
            assert_eq!(out, want, "{n} pixels");
        }
    }
}
