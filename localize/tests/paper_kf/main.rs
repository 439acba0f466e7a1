//! The Kalman filter of Rusdinar & Kim, literal ([`kf`]), as the reference the EKF is compared
//! with. Its tests: hand-computed predict and update steps, heading wrap, covariance growth on a
//! straight run, a perfect measurement, the Joseph form and `increment_from_poses`; then the EKF
//! against it.

mod kf;

use kf::*;
use nalgebra::{Matrix2, Matrix3, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

fn assert_close(a: f64, b: f64, tol: f64) {
    assert!((a - b).abs() <= tol, "{a} vs {b} (tol {tol})");
}

fn assert_mat_close(a: &Matrix3<f64>, b: &Matrix3<f64>, tol: f64) {
    assert!((a - b).abs().max() <= tol, "{a} vs {b} (tol {tol})");
}

#[test]
fn predict_one_step_by_hand() {
    // x = (1, 2, 0), P = diag(0.01, 0.02, 0.03), s = 1, ω = π/2, E_x = 0.001 I.
    // Eq. 11: heading θ+ω = π/2 → x = (1 + cos π/2, 2 + sin π/2, π/2) = (1, 3, π/2).
    // Eq. 17: A = [[1, 0, −s sin(π/2)], [0, 1, s cos(π/2)], [0, 0, 1]] = [[1, 0, −1], [0, 1, 0], [0, 0, 1]].
    // A P Aᵀ = [[0.01 + 0.03, 0, −0.03], [0, 0.02, 0], [−0.03, 0, 0.03]]; + E_x (eq. 19):
    // P̄ = [[0.041, 0, −0.03], [0, 0.021, 0], [−0.03, 0, 0.031]].
    let mut kf = PaperKf::new(
        Vector3::new(1.0, 2.0, 0.0),
        Matrix3::from_diagonal(&Vector3::new(0.01, 0.02, 0.03)),
    );
    kf.predict(1.0, FRAC_PI_2, &(Matrix3::identity() * 0.001))
        .unwrap();
    assert_close(kf.x[0], 1.0, 1e-15);
    assert_close(kf.x[1], 3.0, 1e-15);
    assert_close(kf.x[2], FRAC_PI_2, 1e-15);
    #[rustfmt::skip]
    let expect = Matrix3::new(
        0.041, 0.0, -0.03,
        0.0, 0.021, 0.0,
        -0.03, 0.0, 0.031,
    );
    assert_mat_close(&kf.p, &expect, 1e-15);
}

#[test]
fn predict_uses_the_prior_heading_plus_omega() {
    // θ_{t−1} = π/2, ω = −π/2: the step goes along θ_{t−1} + ω = 0 (x), and A's column 3 is
    // (−s sin 0, s cos 0) = (0, s). (Reading eq. 17 literally with θ_t + ω = −π/2 would give (s, 0).)
    let mut kf = PaperKf::new(Vector3::new(0.0, 0.0, FRAC_PI_2), Matrix3::zeros());
    let a = jacobian_state(&kf.x, 2.0, -FRAC_PI_2);
    assert_close(a[(0, 2)], 0.0, 1e-15);
    assert_close(a[(1, 2)], 2.0, 1e-15);
    kf.predict(2.0, -FRAC_PI_2, &Matrix3::zeros()).unwrap();
    assert_close(kf.x[0], 2.0, 1e-15);
    assert_close(kf.x[1], 0.0, 1e-15);
    assert_close(kf.x[2], 0.0, 1e-15);
}

#[test]
fn input_noise_maps_through_b() {
    // θ = 0, ω = 0, s = 0.5: B = [[1, 0], [0, 0.5], [0, 1]] (eq. 18). With P = 0 and
    // Σ_u = diag(0.04, 0.01): B Σ_u Bᵀ = [[0.04, 0, 0], [0, 0.0025, 0.005], [0, 0.005, 0.01]].
    let mut kf = PaperKf::new(Vector3::zeros(), Matrix3::zeros());
    kf.predict_with_input_noise(0.5, 0.0, &Matrix2::new(0.04, 0.0, 0.0, 0.01))
        .unwrap();
    #[rustfmt::skip]
    let expect = Matrix3::new(
        0.04, 0.0, 0.0,
        0.0, 0.0025, 0.005,
        0.0, 0.005, 0.01,
    );
    assert_mat_close(&kf.p, &expect, 1e-15);
    assert_close(kf.x[0], 0.5, 1e-15);
}

#[test]
fn update_one_step_by_hand() {
    // P̄ = diag(0.04, 0.04, 0.01), E_z = diag(0.01, 0.04, 0.01), H = I:
    // K = P̄ (P̄ + E_z)⁻¹ = diag(0.04/0.05, 0.04/0.08, 0.01/0.02) = diag(0.8, 0.5, 0.5) (eq. 20).
    // x̄ = 0, z = (1, 2, 0.2): x = K z = (0.8, 1.0, 0.1) (eq. 21).
    // P = (I − K) P̄ = diag(0.2·0.04, 0.5·0.04, 0.5·0.01) = diag(0.008, 0.02, 0.005) (eq. 22).
    let mut kf = PaperKf::new(
        Vector3::zeros(),
        Matrix3::from_diagonal(&Vector3::new(0.04, 0.04, 0.01)),
    );
    let ez = Matrix3::from_diagonal(&Vector3::new(0.01, 0.04, 0.01));
    let innovation = kf.update(&Vector3::new(1.0, 2.0, 0.2), &ez).unwrap();
    assert_close(innovation[2], 0.2, 1e-15);
    assert_close(kf.x[0], 0.8, 1e-15);
    assert_close(kf.x[1], 1.0, 1e-15);
    assert_close(kf.x[2], 0.1, 1e-15);
    let expect = Matrix3::from_diagonal(&Vector3::new(0.008, 0.02, 0.005));
    assert_mat_close(&kf.p, &expect, 1e-15);
}

#[test]
fn heading_innovation_is_wrapped() {
    // x̄θ = 3.0, zθ = −3.1: raw difference −6.1, wrapped 2π − 6.1 = 0.18319. With K_θθ = 0.5 the
    // heading moves forward across π: 3.0 + 0.09159 = 3.09159 (no wrap needed yet).
    let mut kf = PaperKf::new(Vector3::new(0.0, 0.0, 3.0), Matrix3::identity() * 0.01);
    let innovation = kf
        .update(&Vector3::new(0.0, 0.0, -3.1), &(Matrix3::identity() * 0.01))
        .unwrap();
    assert_close(innovation[2], 2.0 * PI - 6.1, 1e-12);
    assert_close(kf.x[2], 3.0 + 0.5 * (2.0 * PI - 6.1), 1e-12);
    // A near-perfect measurement across π: 3.1 + (2π − 6.1) = 3.283 is wrapped to −3.0.
    let mut kf = PaperKf::new(Vector3::new(0.0, 0.0, 3.1), Matrix3::identity() * 0.01);
    kf.update(&Vector3::new(0.0, 0.0, -3.0), &(Matrix3::identity() * 1e-6))
        .unwrap();
    assert!(kf.x[2] < 0.0 && kf.x[2] > -PI, "θ = {}", kf.x[2]);
    assert_close(kf.x[2], -3.0, 1e-3);
}

#[test]
fn straight_run_covariance_grows_as_derived() {
    // θ = 0, ω = 0, s = 0.1, P₀ = 0, E_x = diag(qx, qy, qθ). A = [[1, 0, 0], [0, 1, s], [0, 0, 1]], so
    // after n steps: P_θθ = n qθ, P_yθ = s qθ n(n−1)/2, P_xx = n qx,
    // P_yy = n qy + s² qθ Σ_{k<n} k² = n qy + s² qθ (n−1) n (2n−1)/6 (cubic growth).
    let (s, qx, qy, qt) = (0.1, 1e-4, 2e-4, 1e-3);
    let ex = Matrix3::from_diagonal(&Vector3::new(qx, qy, qt));
    let mut kf = PaperKf::new(Vector3::zeros(), Matrix3::zeros());
    let mut prev_yy = 0.0;
    for n in 1..=50 {
        kf.predict(s, 0.0, &ex).unwrap();
        let nf = n as f64;
        assert_close(kf.p[(2, 2)], nf * qt, 1e-12);
        assert_close(kf.p[(0, 0)], nf * qx, 1e-12);
        assert_close(kf.p[(1, 2)], s * qt * nf * (nf - 1.0) / 2.0, 1e-12);
        let yy = nf * qy + s * s * qt * (nf - 1.0) * nf * (2.0 * nf - 1.0) / 6.0;
        assert_close(kf.p[(1, 1)], yy, 1e-12);
        assert!(kf.p[(1, 1)] > prev_yy);
        prev_yy = kf.p[(1, 1)];
    }
    assert_close(kf.x[0], 5.0, 1e-12);
    assert_close(kf.x[1], 0.0, 1e-15);
}

#[test]
fn perfect_measurement_snaps_to_it() {
    let mut kf = PaperKf::new(Vector3::new(1.0, -1.0, 0.5), Matrix3::identity() * 0.1);
    kf.predict(0.3, 0.1, &(Matrix3::identity() * 0.01)).unwrap();
    let z = Vector3::new(1.5, -0.7, 0.4);
    kf.update(&z, &(Matrix3::identity() * 1e-14)).unwrap();
    assert!((kf.x - z).abs().max() < 1e-9, "{}", kf.x);
    assert!(kf.p.abs().max() < 1e-12, "{}", kf.p);
}

#[test]
fn joseph_form_matches_eq_22_for_the_optimal_gain() {
    #[rustfmt::skip]
    let p = Matrix3::new(
        0.05, 0.01, -0.004,
        0.01, 0.03, 0.002,
        -0.004, 0.002, 0.02,
    );
    #[rustfmt::skip]
    let ez = Matrix3::new(
        0.02, 0.003, 0.0,
        0.003, 0.01, 0.0,
        0.0, 0.0, 0.005,
    );
    let z = Vector3::new(0.2, -0.1, 0.3);
    let mut a = PaperKf::new(Vector3::zeros(), p);
    let mut b = a;
    a.update(&z, &ez).unwrap();
    b.update_joseph(&z, &ez).unwrap();
    assert!((a.x - b.x).abs().max() < 1e-15);
    assert_mat_close(&a.p, &b.p, 1e-15);
    assert_mat_close(&b.p, &b.p.transpose(), 0.0);
}

#[test]
fn non_finite_and_singular_inputs_are_refused() {
    let mut kf = PaperKf::new(Vector3::zeros(), Matrix3::zeros());
    let before = kf;
    assert_eq!(
        kf.predict(f64::NAN, 0.0, &Matrix3::zeros()),
        Err(PaperKfError::NonFinite("input (s, ω)"))
    );
    assert_eq!(
        kf.update(&Vector3::zeros(), &Matrix3::zeros()),
        Err(PaperKfError::SingularInnovation)
    );
    assert_eq!(kf, before);
}

#[test]
fn increment_from_poses_round_trips_through_eq_11() {
    // Forward along the new heading: prev (1, 1, 0), cur (1 + 0.3 cos 0.4, 1 + 0.3 sin 0.4, 0.4).
    let cur = (1.0 + 0.3 * 0.4f64.cos(), 1.0 + 0.3 * 0.4f64.sin(), 0.4);
    let (s, w) = increment_from_poses((1.0, 1.0, 0.0), cur);
    assert_close(s, 0.3, 1e-15);
    assert_close(w, 0.4, 1e-15);
    let x = motion_model(&Vector3::new(1.0, 1.0, 0.0), s, w);
    assert!((x - Vector3::new(cur.0, cur.1, cur.2)).abs().max() < 1e-15);
}

#[test]
fn increment_from_poses_signs_and_wraps() {
    // Backwards 0.2 m at heading π/2: s = −0.2.
    let (s, w) = increment_from_poses((0.0, 0.0, FRAC_PI_2), (0.0, -0.2, FRAC_PI_2));
    assert_close(s, -0.2, 1e-15);
    assert_close(w, 0.0, 1e-15);
    // Heading 3.0 → −3.0 is a +0.283 rad turn (2π − 6), not −6 rad.
    let (_, w) = increment_from_poses((0.0, 0.0, 3.0), (0.0, 0.0, -3.0));
    assert_close(w, 2.0 * PI - 6.0, 1e-12);
    // Sideways 1 m at heading 0 is not representable: the least-squares step is 0.
    let (s, _) = increment_from_poses((0.0, 0.0, 0.0), (0.0, 1.0, 0.0));
    assert_close(s, 0.0, 1e-15);
    // Diagonal (1, 1) with heading 0: the projection on the heading, s = 1.
    let (s, _) = increment_from_poses((0.0, 0.0, 0.0), (1.0, 1.0, 0.0));
    assert_close(s, 1.0, 1e-15);
}

/// The server's EKF is the paper's KF (eqs. 11, 14–23) when its floors are off: the same control
/// inputs with the same input noise (B Σu Bᵀ) and the same full-pose fixes (H = I) give the same
/// state and covariance, step for step.
#[test]
fn the_servers_ekf_matches_the_papers_kf() {
    use asterism_localize::filter::{Ekf, EkfParams, MotionInput};
    let params = EkfParams {
        min_var_s_per_m: 0.0,
        min_var_lateral_per_m: 0.0,
        min_var_omega_per_rad: 0.0,
        min_var_omega_per_m: 0.0,
        gate_pose_chi2: 1e6,
        ..EkfParams::default()
    };
    let x0 = Vector3::new(0.5, 0.5, 0.0);
    let p0 = Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-4));
    let mut ekf = Ekf::new(x0, p0, params).unwrap();
    let mut kf = PaperKf::new(x0, p0);
    // The laboratory route of the optical-flow paper: 3.5 m, right turn, 2.2 m, left turn, 2 m.
    let mut route = vec![(0.05, 0.0); 70];
    route.extend(vec![(0.0, -FRAC_PI_2 / 10.0); 10]);
    route.extend(vec![(0.05, 0.0); 44]);
    route.extend(vec![(0.0, FRAC_PI_2 / 10.0); 10]);
    route.extend(vec![(0.05, 0.001); 40]);
    let (var_s, var_w) = (4e-6, 1e-6);
    for (k, (s, w)) in route.into_iter().enumerate() {
        let u = MotionInput {
            s,
            omega: w,
            lateral: 0.0,
            var_s,
            var_omega: var_w,
            var_lateral: 0.0,
        };
        ekf.predict(&u).unwrap();
        kf.predict_with_input_noise(s, w, &Matrix2::new(var_s, 0.0, 0.0, var_w))
            .unwrap();
        if k % 25 == 24 {
            // a landmark fix 2 cm and 0.01 rad off the estimate
            let z = kf.x + Vector3::new(0.02, -0.02, 0.01);
            let ez = Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-4));
            assert!(ekf.update_pose(&z, &ez).is_accepted());
            kf.update_joseph(&z, &ez).unwrap();
        }
        let dx = ekf.state() - kf.x;
        assert!(
            dx.xy().norm() < 1e-12 && asterism_model::wrap_angle(dx.z).abs() < 1e-12,
            "step {k}: {dx}"
        );
        assert_mat_close(&ekf.covariance(), &kf.p, 1e-12);
    }
}
