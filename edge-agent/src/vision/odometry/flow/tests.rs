//! Tests of the pyramidal Lucas–Kanade tracker: exact synthetic motion, forward–backward and
//! border handling, OpenCV fixtures (`vision/odometry/testdata/opencv/lk_*.json`, made by
//! `tools/opencv/lk_fixtures.py`) and a property test of sub-pixel shifts.
//!
//! Tolerances:
//! - Synthetic motion on a smooth analytic texture (sum of sinusoids, sampled at the moved
//!   positions, quantised to 8 bits): median and max error < 0.05 px over a grid of points, all of
//!   which are well textured (every point's gradient matrix passes `min_eigen` by a wide margin).
//! - OpenCV fixtures: status agrees for ≥ 95 % of points, and ≥ 95 % of the points both trackers
//!   keep agree within 0.05 px (OpenCV's 14-bit fixed-point interpolation and its rounding of the
//!   template to 1/32 DN move single tracks by ~1e-3 px, but a few weakly textured or oscillating
//!   points can stop at a different iteration and differ by more).
//! - graf1 → graf3 (large viewpoint change): the fraction of points tracked within 1 px of H·p
//!   must be at least OpenCV's own fraction (stored in the fixture) minus one point.

use super::*;
use crate::vision::test_support::shared_data_dir;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use serde_json::Value;

/// FNV-1a 64 checksum (the generator computes the same).
fn fnv1a64(bytes: impl IntoIterator<Item = u8>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Grey image as `cv2.cvtColor(cv2.imread(p, IMREAD_COLOR), COLOR_BGR2GRAY)` computes it.
fn load_grey(rel: &str) -> (Vec<u8>, usize, usize) {
    let path = shared_data_dir().join(rel);
    let img = image::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let rgb = img.to_rgb8();
    let grey = rgb
        .pixels()
        .map(|p| {
            let [r, g, b] = p.0.map(u32::from);
            ((r * 4899 + g * 9617 + b * 1868 + 8192) >> 14) as u8
        })
        .collect();
    (grey, rgb.width() as usize, rgb.height() as usize)
}

fn fixture(name: &str) -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/src/vision/odometry/testdata/opencv/"
    );
    let text = std::fs::read_to_string(format!("{path}lk_{name}.json")).expect("fixture");
    serde_json::from_str(&text).expect("fixture JSON")
}

fn points(v: &Value) -> Vec<[f32; 2]> {
    let xy = |p: &Value| [p[0].as_f64().unwrap() as f32, p[1].as_f64().unwrap() as f32];
    v.as_array().expect("point list").iter().map(xy).collect()
}

fn pyramid(data: &[u8], width: usize, height: usize) -> Pyramid {
    let mut p = Pyramid::new(width, height, 4).expect("pyramid");
    p.build(&GrayView {
        data,
        width,
        height,
    })
    .expect("build");
    p
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

/// Smooth analytic texture (DN): six sinusoids, periods 7–97 px, several orientations.
fn texture(x: f64, y: f64, phase: f64) -> f64 {
    const WAVES: [(f64, f64, f64); 6] = [
        (7.0, 0.3, 0.0),
        (11.0, 1.9, 1.0),
        (17.0, 0.9, 2.0),
        (29.0, 2.6, 0.5),
        (53.0, 0.1, 1.5),
        (97.0, 1.2, 2.5),
    ];
    let s: f64 = WAVES
        .iter()
        .map(|&(period, angle, p): &(f64, f64, f64)| {
            let u = x * angle.cos() + y * angle.sin();
            18.0 * (std::f64::consts::TAU * u / period + p + phase).sin()
        })
        .sum();
    128.0 + s
}

/// Renders `width × height` samples of `texture` at `map(x, y)`, rounded to 8 bits.
fn render(width: usize, height: usize, map: impl Fn(f64, f64) -> f64) -> Vec<u8> {
    (0..width * height)
        .map(|i| {
            map((i % width) as f64, (i / width) as f64)
                .round()
                .clamp(0.0, 255.0) as u8
        })
        .collect()
}

/// Grid of points at least `margin` px from the border.
fn grid(width: usize, height: usize, margin: usize, step: usize) -> Vec<[f32; 2]> {
    let ys = (margin..height - margin).step_by(step);
    ys.flat_map(|y| {
        (margin..width - margin)
            .step_by(step)
            .map(move |x| [x as f32, y as f32])
    })
    .collect()
}

/// Tracks `pts` from `a` to `b` and returns (median, max) error against `truth` over all points,
/// requiring all of them to be tracked.
fn synthetic_errors(
    a: &[u8],
    b: &[u8],
    w: usize,
    h: usize,
    pts: &[[f32; 2]],
    truth: impl Fn([f32; 2]) -> [f32; 2],
) -> (f32, f32) {
    let (pa, pb) = (pyramid(a, w, h), pyramid(b, w, h));
    let mut tracker = LkTracker::new(LkParams::default()).unwrap();
    let mut out = Vec::new();
    tracker.track(&pa, &pb, pts, None, &mut out).unwrap();
    let errs: Vec<f32> = out
        .iter()
        .zip(pts)
        .map(|(t, &p)| {
            assert_eq!(t.status, TrackStatus::Tracked, "point {p:?}: {t:?}");
            dist(t.point, truth(p))
        })
        .collect();
    let max = errs.iter().copied().fold(0.0, f32::max);
    (median(errs), max)
}

fn check_shift(dx: f64, dy: f64) {
    let (w, h) = (320, 240);
    let a = render(w, h, |x, y| texture(x, y, 0.0));
    let b = render(w, h, |x, y| texture(x - dx, y - dy, 0.0));
    let pts = grid(w, h, 30, 20);
    let (med, max) = synthetic_errors(&a, &b, w, h, &pts, |p| [p[0] + dx as f32, p[1] + dy as f32]);
    println!(
        "shift ({dx}, {dy}): median {med:.4} px, max {max:.4} px over {} points",
        pts.len()
    );
    assert!(med < 0.05 && max < 0.05, "median {med}, max {max}");
}

#[test]
fn integer_shift_is_recovered() {
    check_shift(3.0, -2.0);
}

#[test]
fn subpixel_shift_is_recovered() {
    check_shift(0.37, 1.61);
}

#[test]
fn small_rotation_is_recovered() {
    let (w, h) = (320, 240);
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let (s, c) = 1.0f64.to_radians().sin_cos();
    let a = render(w, h, |x, y| texture(x, y, 0.0));
    // b(q) = a(R⁻¹(q − c) + c), so a point p of `a` moves to R(p − c) + c.
    let b = render(w, h, |x, y| {
        let (u, v) = (x - cx, y - cy);
        texture(c * u + s * v + cx, -s * u + c * v + cy, 0.0)
    });
    let rot = |p: [f32; 2]| {
        let (u, v) = (f64::from(p[0]) - cx, f64::from(p[1]) - cy);
        [(c * u - s * v + cx) as f32, (s * u + c * v + cy) as f32]
    };
    let pts = grid(w, h, 30, 20);
    let (med, max) = synthetic_errors(&a, &b, w, h, &pts, rot);
    println!(
        "rotation 1°: median {med:.4} px, max {max:.4} px over {} points",
        pts.len()
    );
    assert!(med < 0.05 && max < 0.05, "median {med}, max {max}");
}

#[test]
fn forward_backward_flags_occluded_point() {
    let (w, h) = (320, 240);
    let a = render(w, h, |x, y| texture(x, y, 0.0));
    // Shifted by (2, 1), with a 60×60 square replaced by the texture turned by 90° (an occluder).
    let occluded = |x: f64, y: f64| (130.0..190.0).contains(&x) && (90.0..150.0).contains(&y);
    let b = render(w, h, |x, y| {
        if occluded(x, y) {
            texture(y * 1.3, -x * 0.8, 1.3)
        } else {
            texture(x - 2.0, y - 1.0, 0.0)
        }
    });
    let (pa, pb) = (pyramid(&a, w, h), pyramid(&b, w, h));
    let mut tracker = LkTracker::new(LkParams::default()).unwrap();
    let pts = [[158.0, 119.0], [60.0, 60.0], [260.0, 190.0]];
    let mut out = Vec::new();
    tracker
        .track_checked(&pa, &pb, &pts, None, &mut out)
        .unwrap();
    assert_eq!(
        out[0].status,
        TrackStatus::LostForwardBackward,
        "{:?}",
        out[0]
    );
    for (t, p) in out[1..].iter().zip(&pts[1..]) {
        assert_eq!(t.status, TrackStatus::Tracked, "{t:?}");
        assert!(t.fb_distance_px.unwrap() < 0.05, "{t:?}");
        assert!(dist(t.point, [p[0] + 2.0, p[1] + 1.0]) < 0.05, "{t:?}");
    }
}

#[test]
fn points_leaving_the_image_are_lost_outside() {
    let (w, h) = (320, 240);
    let a = render(w, h, |x, y| texture(x, y, 0.0));
    let b = render(w, h, |x, y| texture(x - 25.0, y, 0.0));
    let (pa, pb) = (pyramid(&a, w, h), pyramid(&b, w, h));
    let mut tracker = LkTracker::new(LkParams::default()).unwrap();
    let mut out = Vec::new();
    // Moves from x = 309 to x = 334 (outside); an input point outside; a guess far outside.
    let pts = [[309.0, 120.0], [-3.0, 50.0], [100.0, 100.0]];
    let guesses = [[334.0, 120.0], [-3.0, 50.0], [100.0, 900.0]];
    tracker
        .track(&pa, &pb, &pts, Some(&guesses), &mut out)
        .unwrap();
    for t in &out {
        assert_eq!(t.status, TrackStatus::LostOutside, "{t:?}");
    }
    // Without a guess the first point may land anywhere but must not be reported as tracked
    // at a wrong place inside the image.
    tracker.track(&pa, &pb, &pts[..1], None, &mut out).unwrap();
    assert_ne!(out[0].status, TrackStatus::Tracked, "{:?}", out[0]);
}

#[test]
fn sizes_are_checked_before_work() {
    assert!(Pyramid::new(0, 10, 4).is_err());
    assert!(Pyramid::new(10, 10, 0).is_err());
    let mut p = Pyramid::new(64, 48, 3).unwrap();
    let data = vec![0u8; 64 * 48];
    let err = p
        .build(&GrayView {
            data: &data,
            width: 64,
            height: 40,
        })
        .unwrap_err();
    assert!(err.to_string().contains("image"), "{err}");
    let err = p
        .build(&GrayView {
            data: &data[1..],
            width: 64,
            height: 48,
        })
        .unwrap_err();
    assert!(err.to_string().contains("image.data"), "{err}");
    let mut t = LkTracker::new(LkParams::default()).unwrap();
    let mut out = Vec::new();
    let unbuilt = Pyramid::new(64, 48, 3).unwrap();
    assert!(
        t.track(&unbuilt, &unbuilt, &[[1.0, 1.0]], None, &mut out)
            .is_err()
    );
    p.build(&GrayView {
        data: &data,
        width: 64,
        height: 48,
    })
    .unwrap();
    let err = t
        .track(&p, &p, &[[1.0, 1.0]], Some(&[]), &mut out)
        .unwrap_err();
    assert!(err.to_string().contains("guesses"), "{err}");
    let mut q = Pyramid::new(32, 48, 3).unwrap();
    q.build(&GrayView {
        data: &data[..32 * 48],
        width: 32,
        height: 48,
    })
    .unwrap();
    assert!(t.track(&p, &q, &[[1.0, 1.0]], None, &mut out).is_err());
    let bad = LkParams {
        window_px: 2,
        ..LkParams::default()
    };
    let err = LkTracker::new(bad).unwrap_err();
    assert!(err.to_string().contains("window_px"), "{err}");
    let bad = LkParams {
        epsilon_px: f32::NAN,
        ..LkParams::default()
    };
    assert!(LkTracker::new(bad).is_err());
}

#[test]
fn pyramid_matches_opencv_bit_for_bit() {
    let fx = fixture("rubberwhale");
    let (grey, w, h) = load_grey(fx["prev"].as_str().unwrap());
    let p = pyramid(&grey, w, h);
    let levels = fx["prev_pyramid"].as_array().unwrap();
    assert_eq!(levels.len(), p.levels().len());
    for (i, (want, got)) in levels.iter().zip(p.levels()).enumerate() {
        assert_eq!(
            want["width"].as_u64().unwrap() as usize,
            got.width(),
            "level {i}"
        );
        assert_eq!(
            want["height"].as_u64().unwrap() as usize,
            got.height(),
            "level {i}"
        );
        let le = |v: &[i16]| v.iter().flat_map(|d| d.to_le_bytes()).collect::<Vec<u8>>();
        assert_eq!(
            want["image_fnv1a64"],
            fnv1a64(got.image().iter().copied()),
            "level {i} image"
        );
        assert_eq!(want["dx_fnv1a64"], fnv1a64(le(got.dx())), "level {i} dx");
        assert_eq!(want["dy_fnv1a64"], fnv1a64(le(got.dy())), "level {i} dy");
    }
}

/// Loads a fixture's images (asserting the grey checksums) and tracks its points.
fn track_fixture(fx: &Value) -> (Vec<[f32; 2]>, Vec<Track>) {
    let (a, w, h) = load_grey(fx["prev"].as_str().unwrap());
    let (b, _, _) = load_grey(fx["next"].as_str().unwrap());
    assert_eq!(
        fx["prev_grey_fnv1a64"],
        fnv1a64(a.iter().copied()),
        "grey conversion"
    );
    assert_eq!(
        fx["next_grey_fnv1a64"],
        fnv1a64(b.iter().copied()),
        "grey conversion"
    );
    let (pa, pb) = (pyramid(&a, w, h), pyramid(&b, w, h));
    let pts = points(&fx["points"]);
    let mut tracker = LkTracker::new(LkParams::default()).unwrap();
    let mut out = Vec::new();
    tracker.track(&pa, &pb, &pts, None, &mut out).unwrap();
    (pts, out)
}

fn check_against_opencv(name: &str) {
    let fx = fixture(name);
    let (_, out) = track_fixture(&fx);
    let cv_pts = points(&fx["next_points"]);
    let cv_status: Vec<bool> = fx["status"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s == 1)
        .collect();
    let cv_err: Vec<f64> = fx["err"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_f64().unwrap())
        .collect();
    let n = out.len();
    let same_status = out
        .iter()
        .zip(&cv_status)
        .filter(|(t, s)| (t.status == TrackStatus::Tracked) == **s)
        .count();
    let (mut both, mut close, mut err_close, mut diffs) = (0, 0, 0, Vec::new());
    for (k, t) in out.iter().enumerate() {
        if t.status == TrackStatus::Tracked && cv_status[k] {
            both += 1;
            let d = dist(t.point, cv_pts[k]);
            close += usize::from(d < 0.05);
            err_close += usize::from((f64::from(t.error) - cv_err[k]).abs() < 0.1);
            diffs.push(d);
        }
    }
    println!(
        "{name}: status agrees {same_status}/{n}; of {both} tracked by both, {close} within 0.05 px \
         (median {:.4} px), error within 0.1 DN for {err_close}",
        median(diffs.clone())
    );
    assert!(
        same_status as f64 >= 0.95 * n as f64,
        "status agreement {same_status}/{n}"
    );
    assert!(
        close as f64 >= 0.95 * both as f64,
        "position agreement {close}/{both}"
    );
    assert!(
        err_close as f64 >= 0.95 * both as f64,
        "error agreement {err_close}/{both}"
    );
}

#[test]
fn rubberwhale_matches_opencv() {
    check_against_opencv("rubberwhale");
}

#[test]
fn basketball_matches_opencv() {
    check_against_opencv("basketball");
}

/// Parses the 3×3 matrix of an OpenCV FileStorage XML file (`<data>` holds 9 numbers).
fn parse_opencv_xml_matrix(text: &str) -> [[f64; 3]; 3] {
    let start = text.find("<data>").expect("<data>") + "<data>".len();
    let end = text.find("</data>").expect("</data>");
    let v: Vec<f64> = text[start..end]
        .split_whitespace()
        .map(|s| s.parse().expect("number"))
        .collect();
    assert_eq!(v.len(), 9, "3×3 matrix");
    [[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]]
}

#[test]
fn graf_homography_fraction_matches_opencv() {
    let fx = fixture("graf");
    let xml = std::fs::read_to_string(shared_data_dir().join("opencv-samples/H1to3p.xml")).unwrap();
    let hm = parse_opencv_xml_matrix(&xml);
    let (pts, out) = track_fixture(&fx);
    let tol = fx["homography_tol_px"].as_f64().unwrap();
    let good = pts
        .iter()
        .zip(&out)
        .filter(|(p, t)| {
            let (x, y) = (f64::from(p[0]), f64::from(p[1]));
            let r = |i: usize| hm[i][0] * x + hm[i][1] * y + hm[i][2];
            let hp = [(r(0) / r(2)) as f32, (r(1) / r(2)) as f32];
            t.status == TrackStatus::Tracked && f64::from(dist(t.point, hp)) < tol
        })
        .count();
    let ours = good as f64 / pts.len() as f64;
    let theirs = fx["opencv_fraction_within_tol"].as_f64().unwrap();
    println!("graf1→graf3: {ours:.4} of points within {tol} px of H·p (OpenCV {theirs:.4})");
    assert!(
        ours + 1.0 / pts.len() as f64 >= theirs,
        "ours {ours}, OpenCV {theirs}"
    );
}

#[test]
fn random_subpixel_shifts_are_recovered() {
    let config = Config {
        cases: 24,
        failure_persistence: None,
        ..Config::default()
    };
    let rng = TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]);
    let mut runner = TestRunner::new_with_rng(config, rng);
    let (w, h) = (160, 120);
    let a = render(w, h, |x, y| texture(x, y, 0.0));
    let pts = grid(w, h, 28, 26);
    let strategy = (-3.0f64..3.0, -3.0f64..3.0);
    runner
        .run(&strategy, |(dx, dy)| {
            let b = render(w, h, |x, y| texture(x - dx, y - dy, 0.0));
            let truth = |p: [f32; 2]| [p[0] + dx as f32, p[1] + dy as f32];
            let (med, max) = synthetic_errors(&a, &b, w, h, &pts, truth);
            proptest::prop_assert!(
                med < 0.05 && max < 0.05,
                "({dx}, {dy}): median {med}, max {max}"
            );
            Ok(())
        })
        .unwrap();
}

#[test]
fn error_messages_name_the_field() {
    let cases = [
        (
            FlowError::InvalidParam {
                field: "window_px",
                rule: "must be odd and at least 3",
            },
            "invalid window_px: must be odd and at least 3",
        ),
        (
            FlowError::BufferSize {
                field: "image.data",
                expected: 12,
                actual: 10,
            },
            "image.data has length 10, expected 12",
        ),
        (
            FlowError::ImageSize {
                field: "next",
                expected: (640, 480),
                actual: (320, 240),
            },
            "next is 320x240 px, expected 640x480 px",
        ),
        (
            FlowError::Pyramid {
                field: "prev",
                rule: "not built",
            },
            "pyramid prev: not built",
        ),
    ];
    for (e, text) in cases {
        assert_eq!(e.to_string(), text);
        let _: &dyn std::error::Error = &e;
    }
}
