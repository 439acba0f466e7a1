//! Tests of `motion`: hand-checked exact cases, seeded property tests (noise + outliers), covariance
//! consistency (NEES) and degenerate inputs. The three-ROI method is tested in `three_roi/tests.rs`.

use super::*;
use approx::assert_abs_diff_eq;
use nalgebra::Vector3;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::FRAC_PI_2;

fn runner(cases: u32) -> TestRunner {
    TestRunner::new_with_rng(
        Config::with_cases(cases),
        TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]),
    )
}

/// One standard normal sample (Box–Muller).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A synthetic frame pair: `n` ceiling points uniform in ±1.5 m, seen before and after `motion`,
/// with `noise_m` Gaussian noise per coordinate on both frames; a fraction `outliers` of the `dst`
/// points replaced by random points at least 5 cm from where they belong.
struct Scene {
    src: Vec<Point2>,
    dst: Vec<Point2>,
    outlier: Vec<bool>,
}

fn scene(seed: u64, motion: &RobotMotion, n: usize, noise_m: f64, outliers: f64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pt = motion.point_transform();
    let (mut src, mut dst, mut outlier) = (vec![], vec![], vec![]);
    for i in 0..n {
        let p = [rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5)];
        let q = pt.apply(p);
        let bad = (i as f64) < outliers * n as f64;
        let mut d = [
            q[0] + noise_m * gaussian(&mut rng),
            q[1] + noise_m * gaussian(&mut rng),
        ];
        while bad && ((d[0] - q[0]).hypot(d[1] - q[1]) < 0.05) {
            d = [rng.random_range(-1.8..1.8), rng.random_range(-1.8..1.8)];
        }
        src.push([
            p[0] + noise_m * gaussian(&mut rng),
            p[1] + noise_m * gaussian(&mut rng),
        ]);
        dst.push(d);
        outlier.push(bad);
    }
    Scene { src, dst, outlier }
}

fn motion(dx_m: f64, dy_m: f64, dtheta_rad: f64) -> RobotMotion {
    RobotMotion {
        dx_m,
        dy_m,
        dtheta_rad,
    }
}

fn params(min_inliers: usize) -> RansacParams {
    RansacParams {
        min_inliers,
        ..RansacParams::default()
    }
}

#[test]
fn fit_rigid_exact_quarter_turn_on_three_points() {
    // dst = R(90°) src + (1, 2): (0,0)→(1,2), (1,0)→(1,3), (0,1)→(0,2).
    let src = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
    let dst = [[1.0, 2.0], [1.0, 3.0], [0.0, 2.0]];
    let t = fit_rigid(&src, &dst, None).unwrap();
    assert_abs_diff_eq!(t.rotation_rad, FRAC_PI_2, epsilon = 1e-12);
    assert_abs_diff_eq!(t.translation_m[0], 1.0, epsilon = 1e-12);
    assert_abs_diff_eq!(t.translation_m[1], 2.0, epsilon = 1e-12);
}

#[test]
fn fit_rigid_weights_ignore_a_zero_weight_outlier() {
    let truth = Rigid2::new(0.3, [0.2, -0.1]);
    let mut src = vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.5, 0.5]];
    let mut dst: Vec<Point2> = src.iter().map(|&p| truth.apply(p)).collect();
    src.push([2.0, 2.0]);
    dst.push([-5.0, 7.0]);
    let t = fit_rigid(&src, &dst, Some(&[1.0, 2.0, 1.0, 3.0, 0.0])).unwrap();
    assert_abs_diff_eq!(t.rotation_rad, 0.3, epsilon = 1e-12);
    assert_abs_diff_eq!(t.translation_m[0], 0.2, epsilon = 1e-12);
    assert_abs_diff_eq!(t.translation_m[1], -0.1, epsilon = 1e-12);
}

#[test]
fn fit_rigid_refuses_bad_input() {
    let a = [[0.0, 0.0], [1.0, 0.0]];
    assert!(fit_rigid(&a[..1], &a[..1], None).is_none()); // one point
    assert!(fit_rigid(&a, &a[..1], None).is_none()); // lengths differ
    assert!(fit_rigid(&[[1.0, 1.0]; 3], &[[1.0, 1.0]; 3], None).is_none()); // coincident
    assert!(fit_rigid(&a, &[[0.0, f64::NAN], [1.0, 0.0]], None).is_none());
    assert!(fit_rigid(&a, &a, Some(&[1.0, -1.0])).is_none());
    assert!(fit_rigid(&a, &a, Some(&[1.0, 0.0])).is_none()); // one positive weight
}

#[test]
fn rigid_inverse_and_compose_round_trip() {
    let strat = (
        -4.0..4.0f64,
        -2.0..2.0f64,
        -2.0..2.0f64,
        -2.0..2.0f64,
        -2.0..2.0f64,
    );
    runner(256)
        .run(&strat, |(phi, tx, ty, px, py)| {
            let t = Rigid2::new(phi, [tx, ty]);
            let id = t.compose(&t.inverse());
            let q = id.apply([px, py]);
            prop_assert!((q[0] - px).abs() < 1e-12 && (q[1] - py).abs() < 1e-12);
            let tt = t.compose(&t).apply([px, py]);
            let twice = t.apply(t.apply([px, py]));
            prop_assert!((tt[0] - twice[0]).abs() < 1e-12 && (tt[1] - twice[1]).abs() < 1e-12);
            Ok(())
        })
        .unwrap();
}

#[test]
fn point_transform_matches_the_stated_model() {
    // p_t = R(−Δθ)(p_{t−1} − Δt) for Δt = (0.2, −0.1), Δθ = 0.4 at p = (1, 0.5).
    let m = motion(0.2, -0.1, 0.4);
    let q = m.point_transform().apply([1.0, 0.5]);
    let expect = rotate(-0.4, [0.8, 0.6]);
    assert_abs_diff_eq!(q[0], expect[0], epsilon = 1e-15);
    assert_abs_diff_eq!(q[1], expect[1], epsilon = 1e-15);
    let back = RobotMotion::from_point_transform(&m.point_transform());
    assert_abs_diff_eq!(back.dx_m, 0.2, epsilon = 1e-15);
    assert_abs_diff_eq!(back.dy_m, -0.1, epsilon = 1e-15);
    assert_abs_diff_eq!(back.dtheta_rad, 0.4, epsilon = 1e-15);
}

#[test]
fn forward_drive_moves_ceiling_points_backward() {
    // The robot drives 0.1 m forward: every ceiling point moves 0.1 m backward (−x).
    let src: Vec<Point2> = (0..12)
        .map(|i| [(i % 4) as f64 * 0.3 - 0.45, (i / 4) as f64 * 0.4 - 0.4])
        .collect();
    let dst: Vec<Point2> = src.iter().map(|p| [p[0] - 0.1, p[1]]).collect();
    let est = estimate_motion(&src, &dst, &RansacParams::default()).unwrap();
    assert_abs_diff_eq!(est.motion.dx_m, 0.1, epsilon = 1e-12);
    assert_abs_diff_eq!(est.motion.dy_m, 0.0, epsilon = 1e-12);
    assert_abs_diff_eq!(est.motion.dtheta_rad, 0.0, epsilon = 1e-12);
    assert_eq!(est.inliers.len(), 12);
    assert_eq!(est.sigma_m, 1e-3); // zero residuals: the floor
}

#[test]
fn left_turn_in_place_moves_points_clockwise() {
    // Turning 90° left, a point 1 m ahead ends up 1 m to the right: (1, 0) → (0, −1).
    let m = motion(0.0, 0.0, FRAC_PI_2);
    let q = m.point_transform().apply([1.0, 0.0]);
    assert_abs_diff_eq!(q[0], 0.0, epsilon = 1e-15);
    assert_abs_diff_eq!(q[1], -1.0, epsilon = 1e-15);
    let src = [
        [1.0, 0.0],
        [0.0, 1.0],
        [-1.0, 0.0],
        [0.0, -1.0],
        [0.5, 0.5],
        [-0.5, 0.3],
    ];
    let dst: Vec<Point2> = src.iter().map(|&p| m.point_transform().apply(p)).collect();
    let est = estimate_motion(&src, &dst, &params(6)).unwrap();
    assert_abs_diff_eq!(est.motion.dtheta_rad, FRAC_PI_2, epsilon = 1e-12);
    assert_abs_diff_eq!(est.motion.dx_m, 0.0, epsilon = 1e-12);
}

#[test]
fn known_motion_recovered_exactly_from_noise_free_points() {
    let truth = motion(0.25, -0.07, -0.35);
    let s = scene(11, &truth, 40, 0.0, 0.0);
    let est = estimate_motion(&s.src, &s.dst, &RansacParams::default()).unwrap();
    let e = est.motion.to_vector() - truth.to_vector();
    assert!(e.abs().max() < 1e-12, "{e}");
    assert_eq!(est.quality, MotionQuality::Good);
    assert!(est.rms_residual_m < 1e-12);
}

#[test]
fn three_points_use_the_exhaustive_pair_search() {
    let truth = motion(0.1, 0.05, 0.2);
    let src = [[0.0, 0.0], [0.6, 0.1], [0.2, 0.7]];
    let dst: Vec<Point2> = src
        .iter()
        .map(|&p| truth.point_transform().apply(p))
        .collect();
    let est = estimate_motion(&src, &dst, &params(3)).unwrap();
    assert!((est.motion.to_vector() - truth.to_vector()).abs().max() < 1e-12);
    assert_eq!(est.quality, MotionQuality::FewInliers);
}

#[test]
fn covariance_by_hand_on_a_symmetric_cross() {
    // Points (±1, 0), (0, ±1), identity motion: f_i = src_i, J_i = [−I | (f_y, −f_x)],
    // JᵀJ = [[4, 0, −Σf_y], [0, 4, Σf_x], [·, ·, Σ|f|²]] = 4 I. Zero residuals → σ = 1 mm (floor),
    // so Cov = (1e-3)² / 4 · I = 2.5e-7 I.
    let src = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]];
    let est = estimate_motion(&src, &src, &params(4)).unwrap();
    let expect = nalgebra::Matrix3::<f64>::identity() * 2.5e-7;
    assert!(
        (est.covariance - expect).abs().max() < 1e-20,
        "{}",
        est.covariance
    );
}

#[test]
fn covariance_grows_with_the_lever_arm() {
    // Points far from the robot (centroid at 3 m ahead): the heading uncertainty leaks into dy.
    let src: Vec<Point2> = (0..9)
        .map(|i| [3.0 + (i % 3) as f64 * 0.2, (i / 3) as f64 * 0.2 - 0.2])
        .collect();
    let est = estimate_motion(&src, &src, &RansacParams::default()).unwrap();
    let c = est.covariance;
    assert!(c[(1, 1)] > 10.0 * c[(0, 0)], "{c}");
    assert!(
        c[(1, 2)].abs() > 0.9 * (c[(1, 1)] * c[(2, 2)]).sqrt(),
        "{c}"
    );
}

#[test]
fn random_motion_noise_and_outliers_recovered() {
    let strat = (any::<u64>(), -0.3..0.3f64, -0.1..0.1f64, -0.5..0.5f64);
    runner(64)
        .run(&strat, |(seed, dx, dy, dth)| {
            let truth = motion(dx, dy, dth);
            let s = scene(seed, &truth, 60, 1e-3, 0.3);
            let p = RansacParams {
                seed,
                ..RansacParams::default()
            };
            let est = estimate_motion(&s.src, &s.dst, &p)
                .map_err(|e| TestCaseError::fail(e.to_string()))?;
            let e = est.motion.to_vector() - truth.to_vector();
            prop_assert!(e[0].abs() < 3e-3 && e[1].abs() < 3e-3, "{e}");
            prop_assert!(e[2].abs() < 3e-3, "{e}");
            prop_assert!(est.inliers.iter().all(|&i| !s.outlier[i]));
            prop_assert!(est.inliers.len() >= 40, "{} inliers", est.inliers.len());
            let nees = nees(&est, &truth);
            prop_assert!(nees < 25.0, "NEES {nees}");
            Ok(())
        })
        .unwrap();
}

fn nees(est: &MotionEstimate, truth: &RobotMotion) -> f64 {
    let e: Vector3<f64> = est.motion.to_vector() - truth.to_vector();
    (e.transpose() * est.covariance.try_inverse().unwrap() * e)[(0, 0)]
}

/// Wilson–Hilferty approximation of the χ²(k) quantile at standard-normal quantile `z`.
fn chi2_quantile(k: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

#[test]
fn covariance_is_consistent_over_many_trials() {
    // Σ NEES over N independent trials ~ χ²(3N); accept within the two-sided 99.9 % interval.
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let trials = 300;
    let mut total = 0.0;
    for k in 0..trials {
        let truth = motion(
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.5..0.5),
        );
        let s = scene(rng.random(), &truth, 60, 1e-3, 0.3);
        let p = RansacParams {
            seed: k,
            ..RansacParams::default()
        };
        total += nees(&estimate_motion(&s.src, &s.dst, &p).unwrap(), &truth);
    }
    let dof = 3.0 * trials as f64;
    let (lo, hi) = (chi2_quantile(dof, -3.29), chi2_quantile(dof, 3.29));
    assert!(
        lo < total && total < hi,
        "Σ NEES {total} outside [{lo}, {hi}]"
    );
}

#[test]
fn same_seed_same_result() {
    let truth = motion(0.1, 0.0, 0.1);
    let s = scene(5, &truth, 50, 1e-3, 0.4);
    let p = RansacParams::default();
    assert_eq!(
        estimate_motion(&s.src, &s.dst, &p),
        estimate_motion(&s.src, &s.dst, &p)
    );
}

#[test]
fn collinear_points_are_degenerate() {
    let src: Vec<Point2> = (0..10).map(|i| [i as f64 * 0.1, 0.5]).collect();
    let dst: Vec<Point2> = src.iter().map(|p| [p[0] - 0.05, p[1]]).collect();
    let err = estimate_motion(&src, &dst, &RansacParams::default()).unwrap_err();
    assert!(matches!(err, MotionError::DegenerateGeometry { spread_m, .. } if spread_m < 1e-9));
}

#[test]
fn coincident_points_are_degenerate() {
    let src = vec![[0.3, 0.3]; 8];
    let err = estimate_motion(&src, &src, &RansacParams::default()).unwrap_err();
    assert!(
        matches!(err, MotionError::DegenerateGeometry { .. }),
        "{err}"
    );
}

#[test]
fn inliers_on_a_line_among_scattered_outliers_are_degenerate() {
    // 10 inliers along a line, 4 scattered outliers: the point set is spread, the consensus is not.
    let mut src: Vec<Point2> = (0..10).map(|i| [i as f64 * 0.1, 0.2]).collect();
    let mut dst: Vec<Point2> = src.iter().map(|p| [p[0] - 0.05, p[1]]).collect();
    src.extend([[0.0, 1.0], [1.0, -1.0], [-1.0, 0.5], [0.5, -0.8]]);
    dst.extend([[0.7, -0.3], [-0.9, 0.2], [0.4, 0.9], [-0.3, -0.2]]);
    let err = estimate_motion(&src, &dst, &RansacParams::default()).unwrap_err();
    assert!(
        matches!(err, MotionError::DegenerateGeometry { .. }),
        "{err}"
    );
}

#[test]
fn input_errors_name_the_cause() {
    let p = RansacParams::default();
    let a = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
    assert_eq!(
        estimate_motion(&a, &a, &p),
        Err(MotionError::TooFewPoints { got: 3, need: 6 })
    );
    assert_eq!(
        estimate_motion(&a, &a[..2], &p),
        Err(MotionError::LengthMismatch { src: 3, dst: 2 })
    );
    let mut b = vec![
        [0.0, 0.0],
        [1.0, 0.0],
        [0.0, 1.0],
        [1.0, 1.0],
        [0.5, 0.2],
        [0.1, 0.9],
    ];
    b[4][1] = f64::INFINITY;
    assert_eq!(
        estimate_motion(&b, &b, &p),
        Err(MotionError::NonFinite { index: 4 })
    );
    let bad = RansacParams {
        inlier_threshold_m: 0.0,
        ..p
    };
    assert_eq!(
        estimate_motion(&a, &a, &bad),
        Err(MotionError::InvalidParam("inlier_threshold_m"))
    );
}

#[test]
fn random_matches_have_too_few_inliers() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut pt = || [rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5)];
    let src: Vec<Point2> = (0..40).map(|_| pt()).collect();
    let dst: Vec<Point2> = (0..40).map(|_| pt()).collect();
    let err = estimate_motion(&src, &dst, &RansacParams::default()).unwrap_err();
    assert!(
        matches!(err, MotionError::TooFewInliers { total: 40, need: 12, inliers } if inliers < 12),
        "{err}"
    );
}

#[test]
fn error_messages_name_the_numbers() {
    let cases = [
        (
            MotionError::TooFewPoints { got: 3, need: 6 },
            "too few point pairs: 3 given, 6 needed",
        ),
        (
            MotionError::LengthMismatch { src: 3, dst: 2 },
            "point lists differ in length: 3 vs 2",
        ),
        (
            MotionError::NonFinite { index: 4 },
            "point pair 4 is not finite",
        ),
        (
            MotionError::DegenerateGeometry {
                spread_m: 0.001,
                min_spread_m: 0.05,
            },
            "degenerate geometry: narrow-axis spread 0.001 m below 0.05 m",
        ),
        (
            MotionError::NoValidSample { tried: 200 },
            "no valid 2-point sample in 200 tries",
        ),
        (
            MotionError::TooFewInliers {
                inliers: 5,
                total: 40,
                need: 12,
            },
            "too few inliers: 5 of 40, 12 needed",
        ),
        (
            MotionError::EmptyRoi {
                roi: Roi::Front,
                points: 1,
                need: 3,
            },
            "Front ROI has 1 points, 3 needed",
        ),
        (
            MotionError::InvalidParam("inlier_threshold_m"),
            "parameter inlier_threshold_m is out of range",
        ),
    ];
    for (e, text) in cases {
        assert_eq!(e.to_string(), text);
        let _: &dyn std::error::Error = &e;
    }
}
