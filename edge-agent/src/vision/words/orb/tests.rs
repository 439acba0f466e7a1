//! Tests of the binary features: the pattern, the box sums and the orientation by hand, and the
//! descriptor's invariance to a quarter turn and to exposure on a synthetic ceiling.

use super::describe::{Integral, orientation, pattern};
use super::{BORDER_PX, OrbExtractor, OrbParams, levels_for};
use crate::vision::gray::GrayView;
use crate::vision::words::WordsError;
use asterism_model::vocab::hamming;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A 320 × 240 grey "ceiling": a mid-grey background with 80 seeded rectangles of other greys.
fn scene() -> (Vec<u8>, usize, usize) {
    let (w, h) = (320, 240);
    let mut img = vec![90u8; w * h];
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..80 {
        let (x0, y0) = (rng.random_range(0..w - 30), rng.random_range(0..h - 30));
        let (rw, rh) = (rng.random_range(8..40), rng.random_range(8..40));
        let v: u8 = rng.random_range(0..=255);
        for y in y0..(y0 + rh).min(h) {
            img[y * w + x0..(x0 + rw).min(w) + y * w - x0 + x0].fill(v);
        }
    }
    (img, w, h)
}

/// The image turned by +90° (from +x towards +y): (x, y) moves to (h − 1 − y, x).
fn quarter_turn(img: &[u8], w: usize, h: usize) -> Vec<u8> {
    let mut out = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            out[x * h + (h - 1 - y)] = img[y * w + x];
        }
    }
    out
}

#[test]
fn the_pattern_is_fixed_and_inside_the_patch() {
    let p = pattern();
    assert_eq!(p.pairs.len(), 256);
    assert_eq!(p, pattern(), "the pattern is part of the descriptor");
    for q in &p.pairs {
        assert!(q[0].hypot(q[1]) <= 12.0 && q[2].hypot(q[3]) <= 12.0);
        assert!((q[0] - q[2]).hypot(q[1] - q[3]) >= 2.0);
    }
    // Rotated by any angle and rounded, a point plus its box stays inside the border.
    assert!(12.5 + 2.0 < BORDER_PX as f32);
}

#[test]
fn box_sums_by_hand() {
    // 6 × 6 image with value x + 10·y: the 5 × 5 box centred on (2, 2) sums
    // Σx (0..5) · 5 + 10 · Σy (0..5) · 5 = 10·5 + 10·10·5 = 550.
    let data: Vec<u8> = (0..36).map(|i| (i % 6 + 10 * (i / 6)) as u8).collect();
    let img = GrayView {
        data: &data,
        width: 6,
        height: 6,
    };
    let mut integral = Integral::new(6, 6);
    integral.fill(&img);
    assert_eq!(integral.box_sum(2, 2), 550);
    // Centred on (3, 3): every value one more in x and 10 more in y → 550 + 25 + 250.
    assert_eq!(integral.box_sum(3, 3), 825);
}

#[test]
fn orientation_points_at_the_bright_side() {
    let (w, h) = (40, 40);
    let half = |bright: &dyn Fn(usize, usize) -> bool| -> Vec<u8> {
        (0..w * h)
            .map(|i| if bright(i % w, i / w) { 200 } else { 20 })
            .collect()
    };
    let angle = |data: &[u8]| {
        let img = GrayView {
            data,
            width: w,
            height: h,
        };
        orientation(&img, 20, 20)
    };
    assert!(
        angle(&half(&|x, _| x > 20)).abs() < 1e-6,
        "bright to +x: θ = 0"
    );
    let down = angle(&half(&|_, y| y > 20));
    assert!(
        (down - std::f32::consts::FRAC_PI_2).abs() < 1e-6,
        "bright to +y: θ = π/2, {down}"
    );
    assert_eq!(angle(&vec![77; w * h]), 0.0, "flat");
}

fn extract(img: &[u8], w: usize, h: usize, params: OrbParams) -> Vec<super::BinaryFeature> {
    let mut ex = OrbExtractor::new(w, h, params).unwrap();
    let mut out = Vec::new();
    ex.extract_gray(img, &mut out).unwrap();
    out
}

/// For each level-0 feature of `a` mapped by `map`, the Hamming distance to the feature of `b`
/// within 1.5 px of the mapped position, if any.
fn matched(
    a: &[super::BinaryFeature],
    b: &[super::BinaryFeature],
    map: impl Fn(f32, f32) -> (f32, f32),
) -> Vec<u32> {
    a.iter()
        .filter(|f| f.level == 0)
        .filter_map(|f| {
            let (x, y) = map(f.x_px, f.y_px);
            b.iter()
                .filter(|g| g.level == 0 && (g.x_px - x).hypot(g.y_px - y) <= 1.5)
                .map(|g| hamming(&f.descriptor, &g.descriptor))
                .min()
        })
        .collect()
}

fn median(mut v: Vec<u32>) -> u32 {
    v.sort_unstable();
    v[v.len() / 2]
}

#[test]
fn a_quarter_turn_keeps_the_corners_and_their_descriptors() {
    let (img, w, h) = scene();
    let a = extract(&img, w, h, OrbParams::default());
    let turned = quarter_turn(&img, w, h);
    let b = extract(&turned, h, w, OrbParams::default());
    assert!(a.len() > 150, "{} features", a.len());
    let d = matched(&a, &b, |x, y| (h as f32 - 1.0 - y, x));
    let level0 = a.iter().filter(|f| f.level == 0).count();
    assert!(d.len() * 2 > level0, "{} of {level0} re-found", d.len());
    assert!(
        median(d.clone()) <= 25,
        "median Hamming {} of 256",
        median(d)
    );
    // Unrelated corners differ in about half their bits.
    let far: Vec<u32> = a
        .iter()
        .zip(b.iter().rev())
        .map(|(f, g)| hamming(&f.descriptor, &g.descriptor))
        .collect();
    assert!(median(far) > 80);
}

#[test]
fn halving_the_exposure_keeps_the_descriptors() {
    let (img, w, h) = scene();
    let dark: Vec<u8> = img.iter().map(|&v| v / 2).collect();
    let a = extract(&img, w, h, OrbParams::default());
    let b = extract(&dark, w, h, OrbParams::default());
    let d = matched(&a, &b, |x, y| (x, y));
    let level0 = a.iter().filter(|f| f.level == 0).count();
    assert!(
        d.len() * 10 > level0 * 7,
        "{} of {level0} re-found",
        d.len()
    );
    assert!(median(d.clone()) <= 8, "median Hamming {}", median(d));
}

#[test]
fn features_respect_the_quota_and_the_border() {
    let (img, w, h) = scene();
    let params = OrbParams {
        max_features: 100,
        ..OrbParams::default()
    };
    let f = extract(&img, w, h, params);
    assert!(f.len() <= 100 && f.len() > 50, "{}", f.len());
    for g in &f {
        let s = (1u32 << g.level) as f32;
        let b = BORDER_PX as f32 * s;
        assert!(
            g.x_px >= b && g.y_px >= b && g.x_px < w as f32 - b + s && g.y_px < h as f32 - b + s
        );
    }
}

#[test]
fn bad_parameters_and_buffers_name_their_field() {
    let field = |r: Result<OrbExtractor, WordsError>| match r {
        Err(WordsError::InvalidParam { field, .. }) => field,
        other => panic!("{other:?}"),
    };
    let p = OrbParams::default();
    assert_eq!(
        field(OrbExtractor::new(
            320,
            240,
            OrbParams {
                max_features: 0,
                ..p
            }
        )),
        "max_features"
    );
    assert_eq!(
        field(OrbExtractor::new(320, 240, OrbParams { levels: 5, ..p })),
        "levels"
    );
    assert_eq!(
        field(OrbExtractor::new(
            320,
            240,
            OrbParams {
                quality_level: 0.0,
                ..p
            }
        )),
        "quality_level"
    );
    assert_eq!(
        field(OrbExtractor::new(
            320,
            240,
            OrbParams {
                min_distance_px: f32::NAN,
                ..p
            }
        )),
        "min_distance_px"
    );
    assert_eq!(field(OrbExtractor::new(47, 100, p)), "width");
    let mut ex = OrbExtractor::new(320, 240, p).unwrap();
    let mut out = Vec::new();
    match ex.extract(&[0; 10], &mut out) {
        Err(WordsError::BufferSize { field, .. }) => assert_eq!(field, "rgb"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn levels_are_as_many_as_the_frame_holds() {
    // The coarsest level must be at least 3 · 16 = 48 px on a side.
    assert_eq!(levels_for(320, 240, 3), Some(3));
    assert_eq!(levels_for(160, 120, 3), Some(2));
    assert_eq!(levels_for(191, 95, 3), Some(1));
    assert_eq!(levels_for(48, 48, 3), Some(1));
    assert_eq!(levels_for(640, 480, 4), Some(4));
    assert_eq!(levels_for(640, 480, 1), Some(1));
    assert_eq!(levels_for(47, 100, 3), None);
    let ex = OrbExtractor::new(160, 120, OrbParams::default()).unwrap();
    assert_eq!(ex.params().levels, 2);
    let (img, w, h) = scene();
    let small: Vec<u8> = (0..120)
        .flat_map(|y| (0..160).map(move |x| (y, x)))
        .map(|(y, x)| img[(2 * y) * w + 2 * x])
        .collect();
    assert!(h >= 240);
    let f = extract(&small, 160, 120, OrbParams::default());
    assert!(f.len() > 30 && f.iter().all(|g| g.level < 2), "{}", f.len());
}

#[test]
fn a_fisheye_border_gives_no_corners() {
    // The scene inside a disc of radius 110 px around the centre, black outside.
    let (mut img, w, h) = scene();
    let (cx, cy, r) = (159.5f32, 119.5f32, 110.0f32);
    for y in 0..h {
        for x in 0..w {
            if (x as f32 - cx).hypot(y as f32 - cy) > r {
                img[y * w + x] = 0;
            }
        }
    }
    let radius = |g: &super::BinaryFeature| (g.x_px - cx).hypot(g.y_px - cy);
    let masked = extract(&img, w, h, OrbParams::default());
    assert!(masked.len() > 100, "{}", masked.len());
    // A kept corner's level pixel is more than 5 level px from the black: at level l its
    // full-frame position is inside the disc by more than 5 · 2^l − 2^l (the pixel's own size).
    for g in &masked {
        let s = (1u32 << g.level) as f32;
        assert!(radius(g) < r - 4.0 * s, "{g:?} at radius {}", radius(g));
    }
    let unmasked = extract(
        &img,
        w,
        h,
        OrbParams {
            mask_border: false,
            ..OrbParams::default()
        },
    );
    assert!(
        unmasked.iter().any(|g| radius(g) >= r - 4.0),
        "the rim gives corners unmasked"
    );
}
