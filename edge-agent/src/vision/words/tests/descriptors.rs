//! Descriptors and attention windows: hand-checked components on tiny synthetic images, rotation
//! tolerance, saliency ordering and size errors.

use super::{put, textured_patch, uniform};
use crate::vision::words::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const EPS: f32 = 1e-5;

/// The single feature of a `size × size` image seen as one window, with no saliency floor.
fn single(img: &[u8], size: usize) -> Feature {
    let params = WordParams {
        window_px: size,
        stride_px: size,
        max_windows: 1,
        min_saliency: 0.0,
    };
    let mut ex = FeatureExtractor::new(size, size, params).unwrap();
    let mut out = Vec::new();
    ex.extract(img, &mut out).unwrap();
    assert_eq!(out.len(), 1);
    out[0]
}

fn distance(a: &[f32; DESCRIPTOR_DIM], b: &[f32; DESCRIPTOR_DIM]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f32>()
        .sqrt()
}

#[test]
fn uniform_image_has_zero_contrast_chroma_and_saliency() {
    let f = single(&uniform(16, 16, [128, 128, 128]), 16);
    let d = f.descriptor;
    assert!((d[0] - 128.0 / 255.0).abs() < EPS, "mean luma {}", d[0]);
    assert!(d[1].abs() < EPS, "contrast {}", d[1]);
    assert!((d[2] - 1.0 / 3.0).abs() < EPS && (d[3] - 1.0 / 3.0).abs() < EPS);
    assert!(d[4].abs() < EPS, "colour change {}", d[4]);
    assert!(
        d[HIST_START..HIST_START + ORIENTATION_BINS]
            .iter()
            .all(|&v| v == 0.0)
    );
    assert_eq!(
        (d[13], d[14], d[20], d[21], d[22], d[23]),
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    );
    assert!(d[15..19].iter().all(|&q| (q - d[0]).abs() < EPS) && d[19].abs() < EPS);
    assert!(f.saliency.abs() < EPS, "saliency {}", f.saliency);
}

#[test]
fn black_image_is_grey_and_dark() {
    let d = single(&uniform(8, 8, [0, 0, 0]), 8).descriptor;
    assert!((d[2] - 1.0 / 3.0).abs() < EPS && d[4] == 0.0);
    assert_eq!(d[21], 1.0, "every pixel is dark");
}

#[test]
fn vertical_edge_concentrates_orientation_in_one_bin() {
    let mut img = uniform(32, 32, [50, 50, 50]);
    for y in 0..32 {
        for x in 16..32 {
            put(&mut img, 32, x, y, [200, 200, 200]);
        }
    }
    let f = single(&img, 32);
    let d = f.descriptor;
    assert!(
        (d[HIST_START] - 1.0).abs() < EPS,
        "dominant bin {}",
        d[HIST_START]
    );
    let rest: f32 = d[HIST_START + 1..HIST_START + ORIENTATION_BINS]
        .iter()
        .sum();
    assert!(rest.abs() < EPS, "other bins {rest}");
    // After the [1, 2, 1]/4 smoothing, columns 14–17 have |∇| = (1/8, 3/8, 3/8, 1/8)·150/255,
    // all above the edge threshold: 128 of 1024 pixels are edge pixels.
    assert!(
        (d[13] - 128.0 / 1024.0).abs() < EPS,
        "edge density {}",
        d[13]
    );
    assert!(
        d[14].abs() < EPS,
        "one straight edge has no orientation dispersion"
    );
    // Half at 50 and half at 200 DN: σ = 75/255, contrast = 2σ.
    assert!((d[1] - 150.0 / 255.0).abs() < 1e-4, "contrast {}", d[1]);
    // The edge splits every ring in half: the radial layout is flat at the mean.
    let (hi, lo) = (200.0 / 255.0, 50.0 / 255.0);
    for r in &d[15..19] {
        assert!((r - 0.5 * (hi + lo)).abs() < 1e-4, "rings {:?}", &d[15..19]);
    }
    assert!(d[19].abs() < 1e-4 && (d[23] - (hi - lo)).abs() < 1e-4);
    // Saliency: contrast only (no colour, no orientation change).
    assert!(
        (f.saliency - d[1] / 3.0).abs() < EPS,
        "saliency {}",
        f.saliency
    );
}

#[test]
fn edge_crossing_has_orientation_dispersion() {
    let mut img = uniform(32, 32, [200, 200, 200]);
    for i in 0..32 {
        for t in 15..18 {
            put(&mut img, 32, i, t, [60, 60, 60]);
            put(&mut img, 32, t, i, [60, 60, 60]);
        }
    }
    let d = single(&img, 32).descriptor;
    assert!(
        d[14] > 0.8,
        "a cross's two orientations disperse: {}",
        d[14]
    );
    assert!(
        d[HIST_START] < 0.6 && d[HIST_START + 4] > 0.4,
        "{:?}",
        &d[5..13]
    );
}

#[test]
fn red_patch_has_high_chromaticity_r() {
    let d = single(&uniform(16, 16, [200, 30, 30]), 16).descriptor;
    assert!((d[2] - 200.0 / 260.0).abs() < EPS, "r {}", d[2]);
    assert!((d[3] - 30.0 / 260.0).abs() < EPS, "g {}", d[3]);
    assert!(d[4].abs() < EPS, "one colour: no colour change");
    // Half red, half grey of the same brightness sum: the chromaticity spreads.
    let mut img = uniform(16, 16, [87, 87, 86]);
    for y in 0..16 {
        for x in 0..8 {
            put(&mut img, 16, x, y, [200, 30, 30]);
        }
    }
    let f = single(&img, 16);
    // Equal weights (R+G+B = 260 and 260): r̄ = (200 + 87)/520, and √2·σ = √2·½·|Δ(r, g)|.
    let d = f.descriptor;
    assert!((d[2] - 287.0 / 520.0).abs() < 1e-4, "r {}", d[2]);
    assert!((d[4] - 0.3442).abs() < 1e-3, "colour change {}", d[4]);
}

#[test]
fn saturated_pixels_are_described_not_masked() {
    let mut img = uniform(16, 16, [40, 40, 40]);
    for y in 0..4 {
        for x in 0..16 {
            put(&mut img, 16, x, y, [255, 255, 255]);
        }
    }
    let d = single(&img, 16).descriptor;
    assert!((d[20] - 0.25).abs() < EPS, "saturated fraction {}", d[20]);
    assert!(
        d[0] > 0.35,
        "the lamp's pixels count in the mean luma: {}",
        d[0]
    );
}

#[test]
fn quarter_turns_give_the_same_descriptor() {
    for seed in 0..8 {
        let raw = textured_patch(seed);
        let d0 = single(&raw, 32).descriptor;
        let img = image::RgbImage::from_raw(32, 32, raw).unwrap();
        let turns = [
            image::imageops::rotate90(&img),
            image::imageops::rotate180(&img),
            image::imageops::rotate270(&img),
        ];
        for (k, t) in turns.iter().enumerate() {
            let d = single(t.as_raw(), 32).descriptor;
            // Exact up to the summation order of the window sums.
            assert!(
                distance(&d0, &d) < 1e-4,
                "seed {seed}, {}°: {}",
                90 * (k + 1),
                distance(&d0, &d)
            );
        }
    }
}

/// Renders a lamp bar, a vent and a disc turned by `angle` (rad) about the centre of a 32 × 32
/// patch, with 4 × 4 supersampling.
fn rendered_fixture(angle: f32) -> Vec<u8> {
    let mut img = Vec::with_capacity(32 * 32 * 3);
    let (s, c) = angle.sin_cos();
    for y in 0..32 {
        for x in 0..32 {
            let mut acc = [0.0f32; 3];
            for sub in 0..16 {
                let px = x as f32 + ((sub % 4) as f32 + 0.5) / 4.0 - 0.5 - 15.5;
                let py = y as f32 + ((sub / 4) as f32 + 0.5) / 4.0 - 0.5 - 15.5;
                // Back to the fixture's own frame.
                let (u, v) = (c * px + s * py, -s * px + c * py);
                let colour = if (-11.0..11.0).contains(&u) && (-9.0..-4.0).contains(&v) {
                    [255.0, 250.0, 230.0]
                } else if (-6.0..2.0).contains(&u) && (2.0..8.0).contains(&v) {
                    [20.0, 20.0, 22.0]
                } else if (u - 7.0).hypot(v - 5.0) < 3.5 {
                    [150.0, 120.0, 60.0]
                } else {
                    [100.0, 100.0, 104.0]
                };
                for (a, v) in acc.iter_mut().zip(colour) {
                    *a += v / 16.0;
                }
            }
            img.extend(acc.map(|v| v.round() as u8));
        }
    }
    img
}

#[test]
fn arbitrary_turns_stay_close() {
    // Documented bound: for turns off the 90° lattice the soft binning, the dominant-bin choice and
    // the pixel grid leave a residual; it must stay well below the distance to other content.
    let d0 = single(&rendered_fixture(0.0), 32).descriptor;
    let other = single(&textured_patch(3), 32).descriptor;
    for deg in [10.0f32, 30.0, 45.0, 60.0, 135.0] {
        let d = single(&rendered_fixture(deg.to_radians()), 32).descriptor;
        let (near, far) = (distance(&d0, &d), distance(&d0, &other));
        assert!(
            near < 0.2 && near < 0.35 * far,
            "{deg}°: {near} vs other {far}"
        );
    }
}

#[test]
fn textured_window_beats_flat() {
    // Left window flat grey, right window the textured patch.
    let patch = textured_patch(1);
    let mut img = uniform(64, 32, [90, 90, 95]);
    for y in 0..32 {
        img[3 * (y * 64 + 32)..3 * (y * 64 + 64)]
            .copy_from_slice(&patch[3 * 32 * y..3 * 32 * (y + 1)]);
    }
    let params = WordParams {
        stride_px: 32,
        ..WordParams::default()
    };
    let mut ex = FeatureExtractor::new(64, 32, params).unwrap();
    assert_eq!(ex.grid(), (2, 1));
    let mut out = Vec::new();
    ex.extract(&img, &mut out).unwrap();
    assert_eq!(out.len(), 1, "only the textured window passes min_saliency");
    assert_eq!((out[0].x_px, out[0].y_px), (47.5, 15.5));
    assert!(out[0].saliency > 0.1, "saliency {}", out[0].saliency);
    let all = WordParams {
        min_saliency: 0.0,
        ..params
    };
    let mut ex = FeatureExtractor::new(64, 32, all).unwrap();
    ex.extract(&img, &mut out).unwrap();
    assert_eq!(
        out.len(),
        1,
        "the flat window is suppressed by its salient neighbour"
    );
}

#[test]
fn features_are_sorted_capped_and_local_maxima() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let img: Vec<u8> = (0..128 * 96 * 3).map(|_| rng.random::<u8>()).collect();
    let params = WordParams {
        max_windows: 5,
        min_saliency: 0.0,
        ..WordParams::default()
    };
    let mut ex = FeatureExtractor::new(128, 96, params).unwrap();
    let mut out = vec![];
    ex.extract(&img, &mut out).unwrap();
    assert!(!out.is_empty() && out.len() <= 5);
    assert!(out.windows(2).all(|p| p[0].saliency >= p[1].saliency));
    for (i, a) in out.iter().enumerate() {
        assert!(
            a.descriptor
                .iter()
                .all(|v| (-1e-6..=1.0 + 1e-6).contains(v)),
            "{:?}",
            a.descriptor
        );
        for b in &out[i + 1..] {
            let apart = (a.x_px - b.x_px).abs().max((a.y_px - b.y_px).abs());
            assert!(apart > 16.0, "grid neighbours both kept: {a:?} {b:?}");
        }
    }
}

#[test]
fn size_and_parameter_errors_name_the_field() {
    let p = WordParams::default();
    let mut ex = FeatureExtractor::new(64, 48, p).unwrap();
    let mut out = vec![];
    let err = ex.extract(&[0u8; 64 * 48 * 3 - 1], &mut out).unwrap_err();
    assert_eq!(
        err,
        WordsError::BufferSize {
            field: "rgb",
            expected: 9216,
            got: 9215
        }
    );
    assert!(err.to_string().contains("`rgb`"));
    let field = |w, h, p| match FeatureExtractor::new(w, h, p) {
        Err(WordsError::InvalidParam { field, .. }) => field,
        other => panic!("expected InvalidParam, got {other:?}"),
    };
    assert_eq!(field(0, 48, p), "width");
    assert_eq!(field(64, 16, p), "window_px");
    assert_eq!(field(64, 48, WordParams { window_px: 3, ..p }), "window_px");
    assert_eq!(field(64, 48, WordParams { stride_px: 0, ..p }), "stride_px");
    assert_eq!(
        field(
            64,
            48,
            WordParams {
                max_windows: 0,
                ..p
            }
        ),
        "max_windows"
    );
    assert_eq!(
        field(
            64,
            48,
            WordParams {
                min_saliency: f32::NAN,
                ..p
            }
        ),
        "min_saliency"
    );
}
