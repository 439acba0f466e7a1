//! The fixed-point loops: hand-checked samples and sums, and the AVX2 loops against the scalar
//! ones on random planes (fixed seed), including extreme values that would overflow `i32` lanes.

use super::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A quarter and a half: `a = 0.25`, `b = 0.5` in units of 2⁻¹⁴.
const W: Weights = [6144, 2048, 6144, 2048];

#[test]
fn sample_image_by_hand() {
    // 2×2 plane [10 20; 30 40], padded to 17 columns so a 1×16 window has its 17 samples.
    let mut data = vec![0u8; 2 * 17];
    data[..2].copy_from_slice(&[10, 20]);
    data[17..19].copy_from_slice(&[30, 40]);
    let src = Src {
        data: &data,
        step: 17,
        start: 0,
    };
    let mut out = vec![0i16; 16];
    Scalar.sample_image(src, W, 1, 16, &mut out);
    // 0.375·10 + 0.125·20 + 0.375·30 + 0.125·40 = 22.5 DN = 720 × 1/32 DN; the next sample
    // (20, 0, 40, 0): 0.375·20 + 0.375·40 = 22.5 DN too.
    assert_eq!(&out[..3], &[720, 720, 0]);
}

#[test]
fn descale_rounds_half_up_like_opencv() {
    // (Σ + 2^13) >> 14: 1.5 → 2, −1.5 → −1 (arithmetic shift), 0.25 → 0.
    let p = |v: i32| [v, 0, 0, 0];
    let one = 1 << W_BITS;
    assert_eq!(interp(p(3), [one / 2, 0, 0, one / 2], W_BITS), 2);
    assert_eq!(interp(p(-3), [one / 2, 0, 0, one / 2], W_BITS), -1);
    assert_eq!(interp(p(1), [one / 4, 0, 0, 3 * one / 4], W_BITS), 0);
}

#[test]
fn mismatch_and_abs_diff_by_hand() {
    // Flat image of 10 DN (320 × 1/32 DN) against a template of 300: d = 20 everywhere.
    let (rows, stride, cols) = (2, 16, 3);
    let data = vec![10u8; (rows + 1) * (stride + 1)];
    let src = Src {
        data: &data,
        step: stride + 1,
        start: 0,
    };
    let tpl = vec![300i16; rows * stride];
    let mut gx = vec![0i16; rows * stride];
    let mut gy = vec![0i16; rows * stride];
    for y in 0..rows {
        gx[y * stride..][..cols].fill(2);
        gy[y * stride..][..cols].fill(-1);
    }
    let b = Scalar.mismatch(src, W, &tpl, &gx, &gy, rows, stride);
    assert_eq!(b, [20 * 2 * 6, -20 * 6]);
    assert_eq!(Scalar.abs_diff(src, W, &tpl, rows, cols, stride), 20 * 6);
    assert_eq!(Scalar.gram(&gx, &gy), [4 * 6, -2 * 6, 6]);
}

/// Random weights summing to 2¹⁴ from fractions as the tracker makes them.
fn weights(rng: &mut ChaCha8Rng) -> Weights {
    let (a, b): (f32, f32) = (rng.random(), rng.random());
    let q = |v: f32| (v * (1 << W_BITS) as f32).round_ties_even() as i32;
    let (w00, w01, w10) = (q((1.0 - a) * (1.0 - b)), q(a * (1.0 - b)), q((1.0 - a) * b));
    [w00, w01, w10, (1 << W_BITS) - w00 - w01 - w10]
}

/// Compares every AVX2 loop with the scalar one on one random window of side `win`; `extreme`
/// draws only the largest magnitudes (0/255 DN, ±4080 Scharr units).
#[cfg(target_arch = "x86_64")]
fn compare(rng: &mut ChaCha8Rng, win: usize, extreme: bool) {
    let Some(simd) = pulp::x86::V3::try_new() else {
        return;
    };
    let avx = avx2::Avx2(simd);
    let stride = win.div_ceil(LANES) * LANES;
    let (rows, step) = (win + 1, stride + 1 + rng.random_range(0..5));
    let n = rows * step;
    let image: Vec<u8> = (0..n)
        .map(|_| {
            if extreme {
                255 * rng.random_range(0..2u8)
            } else {
                rng.random()
            }
        })
        .collect();
    let deriv: Vec<i16> = (0..n)
        .map(|_| {
            if extreme {
                [-4080, 4080][rng.random_range(0..2)]
            } else {
                rng.random_range(-4080..=4080)
            }
        })
        .collect();
    let (w, start) = (weights(rng), 0);
    let (img, der) = (
        Src {
            data: &image,
            step,
            start,
        },
        Src {
            data: &deriv,
            step,
            start,
        },
    );
    let both = |f: &dyn Fn(&mut Vec<i16>, bool)| {
        let (mut a, mut b) = (vec![0i16; win * stride], vec![0i16; win * stride]);
        f(&mut a, false);
        f(&mut b, true);
        assert_eq!(a, b, "win {win}");
        a
    };
    let tpl = both(&|o, v| {
        if v {
            avx.sample_image(img, w, win, stride, o)
        } else {
            Scalar.sample_image(img, w, win, stride, o)
        }
    });
    let mut gx = both(&|o, v| {
        if v {
            avx.sample_deriv(der, w, win, stride, o)
        } else {
            Scalar.sample_deriv(der, w, win, stride, o)
        }
    });
    let mut gy: Vec<i16> = gx.iter().rev().copied().collect();
    for g in [&mut gx, &mut gy] {
        for row in g.chunks_exact_mut(stride) {
            row[win..].fill(0);
        }
    }
    // A template from elsewhere (its negation's extremes if `extreme`), so d is large.
    let tpl: Vec<i16> = tpl.iter().map(|&t| 8160 - t).collect();
    assert_eq!(avx.gram(&gx, &gy), Scalar.gram(&gx, &gy));
    let w2 = weights(rng);
    assert_eq!(
        avx.mismatch(img, w2, &tpl, &gx, &gy, win, stride),
        Scalar.mismatch(img, w2, &tpl, &gx, &gy, win, stride),
        "win {win}"
    );
    assert_eq!(
        avx.abs_diff(img, w2, &tpl, win, win, stride),
        Scalar.abs_diff(img, w2, &tpl, win, win, stride),
        "win {win}"
    );
}

#[cfg(target_arch = "x86_64")]
#[test]
fn avx2_equals_scalar() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for win in [3, 15, 16, 17, 21, 31, 33, 64, 255] {
        for extreme in [false, true] {
            for _ in 0..4 {
                compare(&mut rng, win, extreme);
            }
        }
    }
}
