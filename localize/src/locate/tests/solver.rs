use std::f64::consts::{FRAC_PI_2, FRAC_PI_6, PI};

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3, Vector4};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use rand::RngExt;

use super::sim;
use crate::locate::bearing::{BearingParams, intersect_horizontal};
use crate::locate::solver::{
    Correspondence, SolveError, SolverParams, rigid_fit, solve, two_led_fix, two_led_jacobian,
    two_led_pose,
};

fn corr(map: (f64, f64), base: (f64, f64)) -> Correspondence {
    let cov = Matrix2::identity() * 1e-4;
    Correspondence {
        map_xy: Vector2::new(map.0, map.1),
        base_xy: Vector2::new(base.0, base.1),
        cov,
    }
}

#[test]
fn paper_equations_right_angle_case() {
    // Map: L1 (2, 1), L2 (3, 1) → α = 0. Base: L1 (1, 0), L2 (1, 1) → β = atan2(1, 0) = π/2.
    // (1) Θ = 0 − π/2 = −π/2.  (2) X = 2 − 1·cos(−π/2) + 0·sin(−π/2) = 2.
    // (3) Y = 1 − 1·sin(−π/2) − 0·cos(−π/2) = 2.
    let p = two_led_fix(
        &corr((2.0, 1.0), (1.0, 0.0)),
        &corr((3.0, 1.0), (1.0, 1.0)),
        &SolverParams::default(),
    )
    .unwrap();
    sim::assert_pose(&p.pose, &Vector3::new(2.0, 2.0, -FRAC_PI_2), 1e-12, 1e-12);
    assert!(p.rms_residual_m < 1e-12);
    assert_eq!(p.leds, 2);
}

#[test]
fn paper_equations_thirty_degree_case() {
    // Robot at (4, 3), Θ = 30°. Base: L1 (0.6, −0.2), L2 (0.6, 0.3) → β = 90°, so α = 120°.
    // L1⁰ = (4, 3) + R(30°)(0.6, −0.2) = (4 + 0.519615 + 0.1, 3 + 0.3 − 0.173205) = (4.619615, 3.126795);
    // L2⁰ = L1⁰ + 0.5 (cos 120°, sin 120°) = (4.369615, 3.559808).
    // (2) X = 4.619615 − 0.6 cos 30° + (−0.2) sin 30° = 4.619615 − 0.519615 − 0.1 = 4.0
    // (3) Y = 3.126795 − 0.6 sin 30° − (−0.2) cos 30° = 3.126795 − 0.3 + 0.173205 = 3.0
    let pose = two_led_pose(
        &Vector2::new(4.619615, 3.126795),
        &Vector2::new(0.6, -0.2),
        &Vector2::new(4.369615, 3.559808),
        &Vector2::new(0.6, 0.3),
    );
    sim::assert_pose(&pose, &Vector3::new(4.0, 3.0, FRAC_PI_6), 2e-6, 2e-6);
}

#[test]
fn paper_equations_wrap_theta() {
    // α = 170°, β = −170° → α − β = 340°, wrapped to −20°. L1 at the origin in both frames → (0, 0).
    let d = |deg: f64| (deg.to_radians().cos(), deg.to_radians().sin());
    let p = two_led_fix(
        &corr((0.0, 0.0), (0.0, 0.0)),
        &corr(d(170.0), d(-170.0)),
        &SolverParams::default(),
    )
    .unwrap();
    sim::assert_pose(
        &p.pose,
        &Vector3::new(0.0, 0.0, (-20.0f64).to_radians()),
        1e-12,
        1e-12,
    );
    assert!(p.pose.z > -PI && p.pose.z <= PI);
}

#[test]
fn closed_form_anchors_on_l1_and_reports_l2_residual() {
    // As the right-angle case but L2 measured 0.1 m too far: same pose, L2 lands at (3.1, 1) → the
    // residuals are 0 and 0.1 m, rms = 0.1/√2.
    let p = two_led_fix(
        &corr((2.0, 1.0), (1.0, 0.0)),
        &corr((3.0, 1.0), (1.0, 1.1)),
        &SolverParams::default(),
    )
    .unwrap();
    sim::assert_pose(&p.pose, &Vector3::new(2.0, 2.0, -FRAC_PI_2), 1e-12, 1e-12);
    assert!((p.rms_residual_m - 0.1 / 2f64.sqrt()).abs() < 1e-12);
}

#[test]
fn closed_form_jacobian_matches_central_differences() {
    let (m1, m2) = (Vector2::new(1.0, 2.0), Vector2::new(1.4, 1.7));
    let q = Vector4::new(0.8, 0.3, 1.1, -0.1);
    let f = |q: Vector4<f64>| {
        two_led_pose(
            &m1,
            &Vector2::new(q[0], q[1]),
            &m2,
            &Vector2::new(q[2], q[3]),
        )
    };
    let theta = f(q).z;
    let j = two_led_jacobian(&Vector2::new(q[0], q[1]), &Vector2::new(q[2], q[3]), theta);
    for k in 0..4 {
        let mut e = Vector4::zeros();
        e[k] = 1e-6;
        let numeric = (f(q + e) - f(q - e)) / 2e-6;
        assert!(
            (j.column(k) - numeric).norm() < 1e-7,
            "column {k}: {} vs {numeric}",
            j.column(k)
        );
    }
}

#[test]
fn degenerate_inputs_are_errors() {
    let sp = SolverParams::default();
    let same_base = two_led_fix(
        &corr((0.0, 0.0), (1.0, 1.0)),
        &corr((0.3, 0.0), (1.0, 1.0)),
        &sp,
    );
    assert!(matches!(same_base, Err(SolveError::Degenerate { .. })));
    let same_map = two_led_fix(
        &corr((0.0, 0.0), (1.0, 1.0)),
        &corr((0.0, 0.0), (1.2, 1.0)),
        &sp,
    );
    assert!(matches!(same_map, Err(SolveError::Degenerate { .. })));
    let stack = [
        corr((0.0, 0.0), (1.0, 1.0)),
        corr((0.3, 0.0), (1.0, 1.0)),
        corr((0.1, 0.2), (1.0, 1.0)),
    ];
    assert!(matches!(
        rigid_fit(&stack, &sp),
        Err(SolveError::Degenerate { .. })
    ));
    assert_eq!(
        rigid_fit(&stack[..1], &sp),
        Err(SolveError::TooFewPoints { n: 1 })
    );
    let mut bad = [corr((0.0, 0.0), (1.0, 1.0)), corr((0.3, 0.0), (1.3, 1.0))];
    bad[1].cov = Matrix2::new(1e-4, 0.0, 0.0, -1e-4);
    assert_eq!(
        solve(&bad, &sp),
        Err(SolveError::BadCovariance { index: 1 })
    );
    bad[1].base_xy.x = f64::NAN;
    assert_eq!(solve(&bad, &sp), Err(SolveError::NonFinite { index: 1 }));
}

/// Exact bearings from a random pose to a random landmark of `n` LEDs on a random ceiling, intersected
/// at each LED's height, give correspondences that both solvers must invert exactly.
fn exact_correspondences(seed: u64, n: usize) -> (Vector3<f64>, Vec<Correspondence>) {
    let mut rng = sim::rng(seed);
    let pose = Vector3::new(
        rng.random_range(-50.0..50.0),
        rng.random_range(-50.0..50.0),
        rng.random_range(-PI..PI),
    );
    let mount = sim::mount(
        rng.random_range(-0.3..0.3),
        rng.random_range(-0.3..0.3),
        rng.random_range(0.1..1.0),
    );
    let ceiling = rng.random_range(2.0..6.0);
    let centre = pose.xy() + Vector2::new(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5));
    let params = BearingParams::default();
    let mut out = Vec::new();
    while out.len() < n {
        let z = ceiling + rng.random_range(-0.05..0.05);
        let m = Vector3::new(
            centre.x + rng.random_range(-0.4..0.4),
            centre.y + rng.random_range(-0.4..0.4),
            z,
        );
        if out
            .iter()
            .any(|c: &Correspondence| (c.map_xy - m.xy()).norm() < 0.05)
        {
            continue;
        }
        let u = sim::bearing_to(&pose, &mount, &m);
        let sigma = rng.random_range(0.0005..0.005);
        let p = intersect_horizontal(&u, sigma, &mount.offset_m, z, &params).unwrap();
        out.push(Correspondence {
            map_xy: m.xy(),
            base_xy: p.xy,
            cov: p.cov,
        });
    }
    (pose, out)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, rng_seed: RngSeed::Fixed(0x5c1_2024), ..ProptestConfig::default() })]

    #[test]
    fn closed_form_is_exact_on_noise_free_bearings(seed in any::<u64>()) {
        let (pose, c) = exact_correspondences(seed, 2);
        let fix = two_led_fix(&c[0], &c[1], &SolverParams::default()).unwrap();
        sim::assert_pose(&fix.pose, &pose, 1e-9, 1e-9);
        prop_assert!(fix.rms_residual_m < 1e-9);
    }

    #[test]
    fn least_squares_is_exact_on_noise_free_bearings(seed in any::<u64>(), n in 2usize..=8) {
        let (pose, c) = exact_correspondences(seed, n);
        let fix = rigid_fit(&c, &SolverParams::default()).unwrap();
        sim::assert_pose(&fix.pose, &pose, 1e-9, 1e-9);
        prop_assert!(fix.rms_residual_m < 1e-9);
        prop_assert_eq!(fix.leds, n);
        prop_assert!(fix.cov.cholesky().is_some());
    }
}

/// Sample covariance of poses from `solver` applied to `points` with base positions redrawn from their
/// covariances, and the solver's own covariance at the noise-free input.
fn monte_carlo(
    points: &[Correspondence],
    seed: u64,
    solver: impl Fn(&[Correspondence]) -> Vector3<f64>,
) -> Matrix3<f64> {
    let mut rng = sim::rng(seed);
    let n = 20_000;
    let truth = solver(points);
    let mut cov = Matrix3::zeros();
    for _ in 0..n {
        let noisy: Vec<_> = points
            .iter()
            .map(|p| Correspondence {
                base_xy: p.base_xy + sim::sample2(&mut rng, &p.cov),
                ..*p
            })
            .collect();
        let mut d = solver(&noisy) - truth;
        d.z = asterism_model::wrap_angle(d.z);
        cov += d * d.transpose();
    }
    cov / n as f64
}

/// Variances within 8 % and correlations within 0.05 (sampling error of a variance at N = 20 000 is
/// about 1 %; the rest allows for the linearisation at σ of 1–2 cm over 0.3–0.6 m baselines).
fn assert_cov_close(mc: &Matrix3<f64>, predicted: &Matrix3<f64>) {
    for k in 0..3 {
        let rel = mc[(k, k)] / predicted[(k, k)] - 1.0;
        assert!(
            rel.abs() < 0.08,
            "variance {k}: MC {mc} vs predicted {predicted}"
        );
    }
    for (a, b) in [(0, 1), (0, 2), (1, 2)] {
        let r = |m: &Matrix3<f64>| m[(a, b)] / (m[(a, a)] * m[(b, b)]).sqrt();
        assert!(
            (r(mc) - r(predicted)).abs() < 0.05,
            "correlation {a}{b}: MC {mc} vs predicted {predicted}"
        );
    }
}

fn rotated_points(
    map: &[(f64, f64)],
    pose: Vector3<f64>,
    covs: &[Matrix2<f64>],
) -> Vec<Correspondence> {
    let (s, c) = pose.z.sin_cos();
    map.iter()
        .zip(covs)
        .map(|(&(x, y), cov)| {
            let (dx, dy) = (x - pose.x, y - pose.y);
            let base = Vector2::new(c * dx + s * dy, -s * dx + c * dy);
            Correspondence {
                map_xy: Vector2::new(x, y),
                base_xy: base,
                cov: *cov,
            }
        })
        .collect()
}

#[test]
fn closed_form_covariance_matches_monte_carlo() {
    let pose = Vector3::new(1.0, -2.0, 0.7);
    let covs = [
        Matrix2::new(2e-4, 5e-5, 5e-5, 1e-4),
        Matrix2::new(1e-4, -3e-5, -3e-5, 3e-4),
    ];
    let points = rotated_points(&[(1.8, -1.0), (2.2, -0.6)], pose, &covs);
    let sp = SolverParams::default();
    let predicted = two_led_fix(&points[0], &points[1], &sp).unwrap().cov;
    let mc = monte_carlo(&points, 21, |p| {
        two_led_fix(&p[0], &p[1], &sp).unwrap().pose
    });
    assert_cov_close(&mc, &predicted);
}

#[test]
fn least_squares_covariance_matches_monte_carlo() {
    let pose = Vector3::new(-3.0, 4.0, -2.5);
    let covs = [
        Matrix2::new(3e-4, 1e-4, 1e-4, 1e-4),
        Matrix2::new(1e-4, 0.0, 0.0, 1e-4),
        Matrix2::new(1e-4, -5e-5, -5e-5, 4e-4),
        Matrix2::new(2e-4, 0.0, 0.0, 5e-5),
    ];
    let points = rotated_points(
        &[(-2.0, 4.5), (-1.7, 4.6), (-1.9, 4.9), (-2.2, 4.8)],
        pose,
        &covs,
    );
    let sp = SolverParams::default();
    let predicted = rigid_fit(&points, &sp).unwrap().cov;
    let mc = monte_carlo(&points, 22, |p| rigid_fit(p, &sp).unwrap().pose);
    assert_cov_close(&mc, &predicted);
}

#[test]
fn full_covariance_weighting_beats_ignoring_it() {
    // Two points with strongly anisotropic, differently oriented covariances: Gauss–Newton with the
    // full covariances must have a smaller MC error than the scalar-weight Procrustes start would.
    let pose = Vector3::new(0.5, 0.5, 0.3);
    let covs = [
        Matrix2::new(4e-4, 0.0, 0.0, 1e-6),
        Matrix2::new(1e-6, 0.0, 0.0, 4e-4),
        Matrix2::new(1e-4, 0.0, 0.0, 1e-4),
    ];
    let points = rotated_points(&[(1.0, 0.5), (1.0, 1.0), (0.7, 1.2)], pose, &covs);
    let sp = SolverParams::default();
    let no_refine = SolverParams {
        max_iterations: 0,
        ..sp
    };
    let refined = monte_carlo(&points, 23, |p| rigid_fit(p, &sp).unwrap().pose);
    let start = monte_carlo(&points, 23, |p| rigid_fit(p, &no_refine).unwrap().pose);
    assert!(
        refined.trace() < 0.8 * start.trace(),
        "refined {refined} start {start}"
    );
    assert_cov_close(&refined, &rigid_fit(&points, &sp).unwrap().cov);
}
