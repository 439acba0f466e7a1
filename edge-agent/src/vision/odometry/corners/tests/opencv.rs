//! Golden-fixture tests against OpenCV: `tools/opencv/harris_fixtures.py` wrote
//! `vision/odometry/testdata/opencv/*_harris.json` from the shared sample images; OpenCV is not
//! needed here.

use serde_json::Value;

use super::detect;
use crate::vision::odometry::corners::*;
use crate::vision::test_support::shared_data_dir;

const FIXTURES: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/src/vision/odometry/testdata/opencv/"
);
const IMAGES: [&str; 3] = ["rubberwhale1", "basketball1", "graf1"];

/// Grey conversion shared with the fixture generator: Y = (9798 R + 19235 G + 3735 B + 16384) >> 15
/// on the decoded 8-bit RGB (what OpenCV 5's cvtColor(BGR2GRAY) computes). `image`'s own
/// `to_luma8` uses other weights, and OpenCV's IMREAD_GRAYSCALE lets libpng convert, so neither is
/// used; the fixture's FNV-1a hash proves both sides see the same bytes.
fn load_gray(name: &str) -> (Vec<u8>, usize, usize) {
    let path = shared_data_dir()
        .join("opencv-samples")
        .join(format!("{name}.png"));
    let rgb = image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    let grey = rgb
        .pixels()
        .map(|p| {
            let [r, g, b] = p.0.map(u32::from);
            ((r * 9798 + g * 19235 + b * 3735 + 16384) >> 15) as u8
        })
        .collect();
    (grey, w, h)
}

fn fnv1a64(data: &[u8]) -> String {
    let h = data.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    });
    format!("{h:016x}")
}

fn fixture(name: &str) -> Value {
    let path = format!("{FIXTURES}{name}_harris.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap()
}

/// (x, y, value) triples of a fixture array.
fn triples(v: &Value) -> Vec<(usize, usize, f32)> {
    let t = |a: &Value, i: usize| a[i].as_f64().unwrap();
    v.as_array()
        .unwrap()
        .iter()
        .map(|a| (t(a, 0) as usize, t(a, 1) as usize, t(a, 2) as f32))
        .collect()
}

/// HarrisParams from a fixture's goodFeaturesToTrack parameters.
fn params_of(p: &Value) -> HarrisParams {
    HarrisParams {
        block_size: p["blockSize"].as_u64().unwrap() as usize,
        k: p["k"].as_f64().unwrap() as f32,
        quality_level: p["qualityLevel"].as_f64().unwrap(),
        min_distance_px: p["minDistance"].as_f64().unwrap() as f32,
        max_corners: p["maxCorners"].as_u64().unwrap() as usize,
        spread: None,
    }
}

#[test]
fn grey_images_are_bit_identical_to_the_generators() {
    for name in IMAGES {
        let (grey, w, h) = load_gray(name);
        let fx = fixture(name);
        assert_eq!(
            (w as u64, h as u64),
            (
                fx["width"].as_u64().unwrap(),
                fx["height"].as_u64().unwrap()
            )
        );
        assert_eq!(
            fnv1a64(&grey),
            fx["gray"]["fnv1a64"].as_str().unwrap(),
            "{name}"
        );
    }
}

/// Tolerance: |R − R_cv| ≤ 1e-4 × max R_cv at every sampled pixel (top 200 + 16×12 grid with the
/// borders). Both sides use f32; OpenCV folds the scale into its Sobel kernel and sums the box in
/// f64, so the last bits differ (observed error ≈ 1e-7 of the max).
#[test]
fn response_matches_opencv_corner_harris() {
    for name in IMAGES {
        let (grey, w, h) = load_gray(name);
        let img = GrayView::new(&grey, w, h).unwrap();
        let fx = fixture(name);
        let mut d = CornerDetector::new(w, h).unwrap();
        let mut cases = vec![(3usize, 0.04f32, &fx["harris"])];
        for e in fx["extra_harris"].as_array().unwrap() {
            cases.push((
                e["block_size"].as_u64().unwrap() as usize,
                e["k"].as_f64().unwrap() as f32,
                e,
            ));
        }
        for (block_size, k, case) in cases {
            let p = HarrisParams {
                block_size,
                k,
                ..HarrisParams::default()
            };
            let r = d.harris_response(&img, &p).unwrap();
            let max_cv = case["max"].as_f64().unwrap() as f32;
            let max = r.iter().fold(f32::MIN, |m, &v| m.max(v));
            let tol = 1e-4 * max_cv.abs();
            assert!(
                (max - max_cv).abs() <= tol,
                "{name} block {block_size}: max {max} vs {max_cv}"
            );
            let mut worst = 0.0f32;
            for (x, y, v) in triples(&case["samples"]) {
                let err = (r[y * w + x] - v).abs();
                assert!(
                    err <= tol,
                    "{name} block {block_size} ({x}, {y}): {} vs {v}",
                    r[y * w + x]
                );
                worst = worst.max(err / max_cv);
            }
            eprintln!("{name} block {block_size}: worst error {worst:.2e} of max R");
        }
    }
}

/// Tolerance: ≥ 95 % of OpenCV's corners have one of ours within 1 px, and the counts agree to
/// 5 %. Exact agreement is expected (and observed); what may differ is the order of near-ties,
/// because the last bits of R differ: two maxima whose R differ by less than the rounding can swap,
/// which changes the greedy min-distance choice or which corner falls past `max_corners`.
#[test]
fn corners_match_opencv_good_features_to_track() {
    for name in IMAGES {
        let (grey, w, h) = load_gray(name);
        let img = GrayView::new(&grey, w, h).unwrap();
        let fx = fixture(name);
        for case in ["gftt", "gftt_masked", "gftt_alt"] {
            let c = &fx[case];
            let mask = c.get("mask_zero_rect").map(|r| {
                let r: Vec<usize> = r
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_u64().unwrap() as usize)
                    .collect();
                let mut m = vec![255u8; w * h];
                for y in r[1]..r[3] {
                    m[y * w + r[0]..y * w + r[2]].fill(0);
                }
                m
            });
            let ours = detect(&img, mask.as_deref(), &params_of(&c["params"]));
            let cv = triples(&c["corners"]);
            let near = |&(x, y, _): &(usize, usize, f32)| {
                ours.iter()
                    .any(|o| (o.x - x as f32).hypot(o.y - y as f32) <= 1.0)
            };
            let matched = cv.iter().filter(|c| near(c)).count();
            let exact = cv
                .iter()
                .zip(&ours)
                .filter(|(c, o)| (c.0 as f32, c.1 as f32) == (o.x, o.y))
                .count();
            eprintln!(
                "{name} {case}: {} cv, {} ours, {matched} within 1 px, {exact} same rank",
                cv.len(),
                ours.len()
            );
            assert!(
                matched * 100 >= cv.len() * 95,
                "{name} {case}: {matched}/{}",
                cv.len()
            );
            assert!(
                ours.len().abs_diff(cv.len()) * 20 <= cv.len(),
                "{name} {case}: {}",
                ours.len()
            );
        }
    }
}
