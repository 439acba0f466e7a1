//! Synthetic motion on an analytic texture, forward–backward and border handling, size checks,
//! the error messages and a property test of sub-pixel shifts.

use super::{dist, median, pyramid};
use crate::vision::odometry::flow::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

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
