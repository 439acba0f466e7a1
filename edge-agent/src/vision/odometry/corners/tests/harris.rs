//! The Harris kernel: hand-computed responses, a direct evaluation, selection rules, the texture
//! mask and the errors.

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::detect;
use crate::vision::odometry::corners::*;

/// 9×9 image, 0 outside and 255 on the 3×3 square x, y ∈ 3..=5. On the 0/1 image the 3×3 Sobel
/// sums Sx (columns x = 2..=6) are 1 1 0 −1 −1 on rows 2 and 6, 3 3 0 −3 −3 on rows 3 and 5 and
/// 4 4 0 −4 −4 on row 4 (Sy is the transpose, with sign +above/−below). OpenCV's scale
/// 1/(4 · block · 255) makes Ix = Sx/12 on the 255 image, so R = R₀/12⁴ with R₀ from the sums.
/// - (3, 3), the square's corner, window x, y ∈ 2..=4: Σ Sx² = 2·(1+9+16) = 52, Σ Sy² = 52,
///   Σ SxSy = 1·1 + 1·3 + 3·1 + 3·3 = 16; det = 52² − 16² = 2448, trace 104,
///   R₀ = 2448 − 0.04 · 104² = 2015.36, R = 2015.36 / 20736 = 0.097191358.
/// - (4, 3), middle of the top edge: Σ Sx² = 2·(1+9+16) = 52, Σ Sy² = 2·(9+16+9) = 68, Σ SxSy = 0
///   (left/right cancel); det = 3536, trace 120, R₀ = 3536 − 576 = 2960, R = 0.142746914.
/// - (2, 2), diagonal outside the corner: Σ Sx² = Σ Sy² = 1+1+9+9 = 20, Σ SxSy = 16; det = 144,
///   trace 40, R₀ = 144 − 64 = 80, R = 0.003858025.
/// - (0, 0): no gradient, R = 0. (cv2.cornerHarris gives 0.09719138, 0.14274693, 0.003858026, 0.)
#[test]
fn hand_computed_response_of_a_bright_square() {
    let mut data = vec![0u8; 81];
    for y in 3..6 {
        data[y * 9 + 3..y * 9 + 6].fill(255);
    }
    let img = GrayView::new(&data, 9, 9).unwrap();
    let mut d = CornerDetector::new(9, 9).unwrap();
    let r = d.harris_response(&img, &HarrisParams::default()).unwrap();
    for (x, y, want) in [
        (3, 3, 0.097_191_36),
        (4, 3, 0.142_746_9),
        (2, 2, 0.003_858_025),
        (0, 0, 0.0),
    ] {
        let got = r[y * 9 + x];
        assert!((got - want).abs() <= 1e-6, "({x}, {y}): {got} vs {want}");
    }
    // The strongest local maximum is the square's centre (symmetric window: 68, 0, 68).
    let corners = detect(
        &img,
        None,
        &HarrisParams {
            min_distance_px: 0.0,
            ..HarrisParams::default()
        },
    );
    assert_eq!((corners[0].x, corners[0].y), (4.0, 4.0));
    assert!((corners[0].response - (68.0 * 68.0 - 0.04 * 136.0 * 136.0) / 20736.0).abs() < 1e-6);
}

#[test]
fn flat_and_edge_images_give_no_corners() {
    let flat = vec![117u8; 40 * 30];
    let img = GrayView::new(&flat, 40, 30).unwrap();
    let mut d = CornerDetector::new(40, 30).unwrap();
    assert!(
        d.harris_response(&img, &HarrisParams::default())
            .unwrap()
            .iter()
            .all(|&r| r == 0.0)
    );
    assert!(detect(&img, None, &HarrisParams::default()).is_empty());
    // A straight step edge: R = −k trace² ≤ 0 everywhere, so nothing exceeds the 0 maximum.
    let edge: Vec<u8> = (0..40 * 30)
        .map(|i| if i % 40 < 17 { 20 } else { 200 })
        .collect();
    let img = GrayView::new(&edge, 40, 30).unwrap();
    assert!(
        d.harris_response(&img, &HarrisParams::default())
            .unwrap()
            .iter()
            .all(|&r| r <= 0.0)
    );
    assert!(detect(&img, None, &HarrisParams::default()).is_empty());
}

/// 8-bit image of random 4×4 blocks (many corners), fixed seed.
fn blocks(w: usize, h: usize, seed: u64) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let vals: Vec<u8> = (0..w.div_ceil(4) * h.div_ceil(4))
        .map(|_| rng.random())
        .collect();
    (0..w * h)
        .map(|i| vals[(i / w / 4) * w.div_ceil(4) + (i % w) / 4])
        .collect()
}

#[test]
fn mask_removes_corners_and_sets_the_maximum() {
    let (w, h) = (96, 64);
    let data = blocks(w, h, 3);
    let img = GrayView::new(&data, w, h).unwrap();
    let all = detect(&img, None, &HarrisParams::default());
    assert!(all.iter().any(|c| c.x < 48.0) && all.iter().any(|c| c.x >= 48.0));
    let mask: Vec<u8> = (0..w * h).map(|i| if i % w < 48 { 0 } else { 1 }).collect();
    let right = detect(&img, Some(&mask), &HarrisParams::default());
    assert!(!right.is_empty() && right.iter().all(|c| c.x >= 48.0));
    let none = vec![0u8; w * h];
    assert!(detect(&img, Some(&none), &HarrisParams::default()).is_empty());
}

/// Property: kept corners are ≥ min_distance apart, at most max_corners, strongest first, and
/// off the 1-pixel border. Fixed-seed runner (ChaCha, constant seed), no failure files.
#[test]
fn min_distance_and_max_corners_hold() {
    let config = Config {
        cases: 48,
        failure_persistence: None,
        ..Config::default()
    };
    let rng = TestRng::from_seed(RngAlgorithm::ChaCha, &[42; 32]);
    let mut runner = TestRunner::new_with_rng(config, rng);
    let strategy = (
        any::<u64>(),
        0.0f32..25.0,
        0usize..60,
        20usize..90,
        20usize..70,
    );
    runner
        .run(&strategy, |(seed, min_d, max_n, w, h)| {
            let data = blocks(w, h, seed);
            let img = GrayView::new(&data, w, h).unwrap();
            let p = HarrisParams {
                min_distance_px: min_d,
                max_corners: max_n,
                ..HarrisParams::default()
            };
            let c = detect(&img, None, &p);
            prop_assert!(max_n == 0 || c.len() <= max_n);
            prop_assert!(c.windows(2).all(|p| p[0].response >= p[1].response));
            for (i, a) in c.iter().enumerate() {
                prop_assert!(
                    a.x >= 1.0 && a.y >= 1.0 && a.x < (w - 1) as f32 && a.y < (h - 1) as f32
                );
                for b in &c[..i] {
                    let d = (a.x - b.x).hypot(a.y - b.y);
                    prop_assert!(
                        min_d < 1.0 || d >= min_d - 1e-5,
                        "{a:?} {b:?} {d} < {min_d}"
                    );
                }
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn spread_grid_caps_corners_per_cell() {
    let (w, h) = (160, 120);
    // Strong texture on the left third, weak on the rest: without spread it takes the strong part.
    let mut data = blocks(w, h, 9);
    for (i, v) in data.iter_mut().enumerate() {
        if i % w >= 53 {
            *v = 100 + *v / 8;
        }
    }
    let img = GrayView::new(&data, w, h).unwrap();
    let base = HarrisParams {
        min_distance_px: 3.0,
        max_corners: 60,
        quality_level: 1e-4,
        ..HarrisParams::default()
    };
    let grid = SpreadGrid {
        cols: 4,
        rows: 3,
        max_per_cell: 5,
    };
    let spread = HarrisParams {
        spread: Some(grid),
        ..base
    };
    let cell = |c: &Corner| (c.y as usize * 3 / h) * 4 + c.x as usize * 4 / w;
    let count = |cs: &[Corner]| {
        let mut n = [0usize; 12];
        cs.iter().for_each(|c| n[cell(c)] += 1);
        n
    };
    let n_base = count(&detect(&img, None, &base));
    let n_spread = count(&detect(&img, None, &spread));
    assert!(n_base.iter().any(|&n| n > 5), "{n_base:?}");
    assert!(n_spread.iter().all(|&n| n <= 5), "{n_spread:?}");
    assert!(
        n_spread.iter().filter(|&&n| n > 0).count() > n_base.iter().filter(|&&n| n > 0).count()
    );
    // max_per_cell 0 is the OpenCV path.
    let off = HarrisParams {
        spread: Some(SpreadGrid {
            max_per_cell: 0,
            ..grid
        }),
        ..base
    };
    assert_eq!(detect(&img, None, &off), detect(&img, None, &base));
}

#[test]
fn texture_mask_dilates_saturated_pixels_exactly() {
    // 7×5, saturated (≥ 250) at (1, 1) and (6, 4); 249 is not saturated.
    let mut data = vec![10u8; 35];
    data[7 + 1] = 250;
    data[4 * 7 + 6] = 255;
    data[3] = 249;
    let img = GrayView::new(&data, 7, 5).unwrap();
    let mut out = vec![9u8; 35];
    texture_mask(&img, 250, 1, &mut out).unwrap();
    #[rustfmt::skip]
    let want: [u8; 35] = [
        0, 0, 0, 255, 255, 255, 255,
        0, 0, 0, 255, 255, 255, 255,
        0, 0, 0, 255, 255, 255, 255,
        255, 255, 255, 255, 255, 0, 0,
        255, 255, 255, 255, 255, 0, 0,
    ];
    assert_eq!(out, want);
    texture_mask(&img, 250, 0, &mut out).unwrap();
    let zeros: Vec<usize> = (0..35).filter(|&i| out[i] == 0).collect();
    assert_eq!(zeros, [8, 34]);
    texture_mask(&img, 250, 3, &mut out).unwrap();
    assert!(
        out[..5 * 7]
            .iter()
            .enumerate()
            .all(|(i, &v)| (v == 0) == (i % 7 <= 4 || i / 7 >= 1))
    );
}

#[test]
fn errors_name_the_field_and_the_rule() {
    let data = vec![0u8; 640 * 480];
    let img = GrayView::new(&data, 640, 480).unwrap();
    let mut d = CornerDetector::new(640, 480).unwrap();
    let mut out = Vec::new();
    let p = HarrisParams::default();
    let e = d
        .detect(&img, Some(&[0u8; 1000]), &p, &mut out)
        .unwrap_err();
    assert_eq!(e.to_string(), "mask: 1000 bytes, expected 307200 (640×480)");
    let e = GrayView::new(&data[..100], 640, 480).unwrap_err();
    assert_eq!(
        e.to_string(),
        "img.data: 100 bytes, expected 307200 (640×480)"
    );
    let small = GrayView::new(&data[..100], 10, 10).unwrap();
    let e = d.detect(&small, None, &p, &mut out).unwrap_err();
    assert_eq!(
        e.to_string(),
        "img: 10×10, expected 640×480 (the detector's size)"
    );
    let bad = HarrisParams { block_size: 0, ..p };
    let e = d.detect(&img, None, &bad, &mut out).unwrap_err();
    assert_eq!(e.to_string(), "params.block_size: 0, must be in 1..=31");
    let bad = HarrisParams {
        quality_level: 0.0,
        ..p
    };
    assert!(d.harris_response(&img, &bad).is_ok()); // the response ignores selection parameters
    let e = d.detect(&img, None, &bad, &mut out).unwrap_err();
    assert_eq!(
        e.to_string(),
        "params.quality_level: 0, must be finite and > 0"
    );
    let bad = HarrisParams {
        spread: Some(SpreadGrid {
            cols: 0,
            rows: 2,
            max_per_cell: 1,
        }),
        ..p
    };
    assert!(
        d.detect(&img, None, &bad, &mut out)
            .unwrap_err()
            .to_string()
            .starts_with("params.spread.cols: 0")
    );
    let e = texture_mask(&img, 250, 300, &mut vec![0; 640 * 480]).unwrap_err();
    assert_eq!(e.to_string(), "dilate_px: 300, must be ≤ 254");
    let e = texture_mask(&img, 250, 2, &mut [0; 7]).unwrap_err();
    assert_eq!(e.to_string(), "out: 7 bytes, expected 307200 (640×480)");
    let e = CornerDetector::new(0, 480).unwrap_err();
    assert_eq!(e.to_string(), "size: 0×480, width and height must be ≥ 1");
    let _: &dyn std::error::Error = &e;
}

#[test]
fn tiny_images_and_large_blocks_do_not_panic() {
    for (w, h) in [(1, 1), (2, 1), (1, 3), (3, 2), (5, 4), (40, 3)] {
        let data = blocks(w, h, 1);
        let img = GrayView::new(&data, w, h).unwrap();
        let mut d = CornerDetector::new(w, h).unwrap();
        for block_size in [1, 2, 3, 7, 31] {
            let p = HarrisParams {
                block_size,
                ..HarrisParams::default()
            };
            assert!(
                d.harris_response(&img, &p)
                    .unwrap()
                    .iter()
                    .all(|r| r.is_finite())
            );
            let mut out = Vec::new();
            d.detect(&img, None, &p, &mut out).unwrap();
            assert!(out.iter().all(|c| c.x >= 1.0 && c.y >= 1.0));
        }
    }
}

/// The detector is reusable: a second frame gives the same result as a fresh detector.
#[test]
fn reused_detector_matches_a_fresh_one() {
    let (w, h) = (64, 48);
    let (a, b) = (blocks(w, h, 5), blocks(w, h, 6));
    let mut d = CornerDetector::new(w, h).unwrap();
    let mut out = Vec::new();
    let p5 = HarrisParams {
        block_size: 5,
        ..HarrisParams::default()
    };
    d.detect(&GrayView::new(&a, w, h).unwrap(), None, &p5, &mut out)
        .unwrap();
    let img = GrayView::new(&b, w, h).unwrap();
    d.detect(&img, None, &HarrisParams::default(), &mut out)
        .unwrap();
    assert_eq!(out, detect(&img, None, &HarrisParams::default()));
}

/// Reference R by the definition, in f64: Sobel and box window with `BORDER_REFLECT_101` indices
/// (OpenCV's `borderInterpolate`), anchor `block / 2`. Checks the ring and the even/odd windows.
#[test]
fn response_matches_a_direct_evaluation_for_all_block_sizes() {
    let (w, h) = (23usize, 17usize);
    let data = blocks(w, h, 11);
    let img = GrayView::new(&data, w, h).unwrap();
    let refl = |p: isize, n: usize| {
        let n = n as isize;
        let mut p = p;
        while p < 0 || p >= n {
            p = if p < 0 { -p } else { 2 * (n - 1) - p };
        }
        p as usize
    };
    let px = |x: isize, y: isize| f64::from(data[refl(y, h) * w + refl(x, w)]);
    let grad = |x: isize, y: isize| {
        let gx =
            (-1..=1).map(|d: isize| (2 - d.abs()) as f64 * (px(x + 1, y + d) - px(x - 1, y + d)));
        let gy =
            (-1..=1).map(|d: isize| (2 - d.abs()) as f64 * (px(x + d, y + 1) - px(x + d, y - 1)));
        (gx.sum::<f64>(), gy.sum::<f64>())
    };
    let mut d = CornerDetector::new(w, h).unwrap();
    for block in [1usize, 2, 3, 4, 6, 7] {
        let p = HarrisParams {
            block_size: block,
            ..HarrisParams::default()
        };
        let r = d.harris_response(&img, &p).unwrap().to_vec();
        let s = 1.0 / (4.0 * block as f64 * 255.0);
        let a = (block / 2) as isize;
        let want: Vec<f64> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as isize, (i / w) as isize);
                let mut m = [0.0f64; 3];
                for j in 0..block as isize {
                    for k in 0..block as isize {
                        let (xx, yy) = (refl(x - a + k, w) as isize, refl(y - a + j, h) as isize);
                        let (gx, gy) = grad(xx, yy);
                        let (gx, gy) = (gx * s, gy * s);
                        m = [m[0] + gx * gx, m[1] + gx * gy, m[2] + gy * gy];
                    }
                }
                m[0] * m[2] - m[1] * m[1] - 0.04 * (m[0] + m[2]).powi(2)
            })
            .collect();
        let max = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (i, (&got, &want)) in r.iter().zip(&want).enumerate() {
            assert!(
                (f64::from(got) - want).abs() <= 1e-5 * max,
                "block {block} pixel {i}: {got} vs {want}"
            );
        }
    }
}
