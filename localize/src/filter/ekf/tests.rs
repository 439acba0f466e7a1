//! Hand-checked unit tests of the EKF equations.

use super::*;
use std::f64::consts::{FRAC_PI_6, PI};

fn no_min_noise() -> EkfParams {
    EkfParams {
        min_var_s_per_m: 0.0,
        min_var_lateral_per_m: 0.0,
        min_var_omega_per_rad: 0.0,
        min_var_omega_per_m: 0.0,
        ..EkfParams::default()
    }
}

fn diag3(a: f64, b: f64, c: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(a, b, c))
}

fn assert_mat_close(got: &Matrix3<f64>, want: &[[f64; 3]; 3], tol: f64) {
    for (i, row) in want.iter().enumerate() {
        for (j, w) in row.iter().enumerate() {
            assert!(
                (got[(i, j)] - w).abs() < tol,
                "P[{i}][{j}] = {} ≠ {w}\n{got}",
                got[(i, j)]
            );
        }
    }
}

fn input(s: f64, omega: f64, var_s: f64, var_omega: f64, var_lateral: f64) -> MotionInput {
    MotionInput {
        s,
        omega,
        lateral: 0.0,
        var_s,
        var_omega,
        var_lateral,
    }
}

#[test]
fn predict_exact_numbers() {
    let x0 = State::new(1.0, 2.0, FRAC_PI_6);
    let mut ekf = Ekf::new(x0, diag3(0.01, 0.02, 0.03), no_min_noise()).unwrap();
    ekf.predict(&input(0.5, FRAC_PI_6, 0.04, 0.01, 0.0009))
        .unwrap();
    // φ = π/6 + π/6 = π/3: cos φ = 1/2, sin φ = √3/2
    let x = ekf.state();
    assert!((x[0] - 1.25).abs() < 1e-15);
    assert!((x[1] - (2.0 + 0.25 * 3f64.sqrt())).abs() < 1e-15);
    assert!((x[2] - PI / 3.0).abs() < 1e-15);
    // A = [[1,0,−√3/4],[0,1,1/4],[0,0,1]], B = [[1/2, −√3/4],[√3/2, 1/4],[0,1]], n = (−√3/2, 1/2, 0)
    // P̄00 = 0.01 + 3/16·0.03 + 0.04/4 + 3/16·0.01 + 0.0009·3/4 = 0.028175
    // P̄01 = −√3/16·0.03 + 0.04·√3/4 − √3/16·0.01 − 0.0009·√3/4
    // P̄02 = −√3/4·(0.03 + 0.01), P̄11 = 0.02 + 0.03/16 + 0.04·3/4 + 0.01/16 + 0.0009/4
    // P̄12 = 0.03/4 + 0.01/4 = 0.01, P̄22 = 0.03 + 0.01
    let r3 = 3f64.sqrt();
    let p01 = r3 * (-0.03 / 16.0 + 0.01 - 0.01 / 16.0 - 0.0009 / 4.0);
    let p02 = -r3 / 4.0 * 0.04;
    let want = [
        [0.028175, p01, p02],
        [p01, 0.052725, 0.01],
        [p02, 0.01, 0.04],
    ];
    assert_mat_close(&ekf.covariance(), &want, 1e-15);
    assert!((p01 - 0.012600669625063584).abs() < 1e-15);
}

#[test]
fn a_sideways_input_moves_the_robot_to_its_left() {
    let mut ekf = Ekf::new(
        State::new(1.0, 2.0, 0.0),
        diag3(0.01, 0.02, 0.03),
        no_min_noise(),
    )
    .unwrap();
    let u = MotionInput {
        lateral: 0.5,
        ..input(0.0, 0.0, 0.04, 0.01, 0.0009)
    };
    ekf.predict(&u).unwrap();
    let x = ekf.state();
    assert!((x[0] - 1.0).abs() < 1e-15 && (x[1] - 2.5).abs() < 1e-15 && x[2] == 0.0);
    // A = [[1,0,−0.5],[0,1,0],[0,0,1]], B = [[1,−0.5],[0,0],[0,1]], n = (0, 1, 0):
    // P̄00 = 0.01 + 0.25·0.03 + 0.04 + 0.25·0.01, P̄02 = −0.5·0.03 − 0.5·0.01, P̄11 = 0.02 + 0.0009
    let want = [[0.06, 0.0, -0.02], [0.0, 0.0209, 0.0], [-0.02, 0.0, 0.04]];
    assert_mat_close(&ekf.covariance(), &want, 1e-15);
}

#[test]
fn predict_applies_minimum_process_noise() {
    let mut ekf = Ekf::new(
        State::zeros(),
        diag3(0.01, 0.01, 0.01),
        EkfParams::default(),
    )
    .unwrap();
    // odometry claims to be perfect
    ekf.predict(&input(2.0, 0.0, 0.0, 0.0, 0.0)).unwrap();
    // σ_s² = 1e-4·2, σ_ω² = 1e-3·0 + 1e-4·2, σ_lat² = 1e-4·2; A = [[1,0,0],[0,1,2],[0,0,1]]
    // B = [[1,0],[0,2],[0,1]], n = (0,1,0)
    let want = [
        [0.01 + 2e-4, 0.0, 0.0],
        [
            0.0,
            0.01 + 4.0 * 0.01 + 4.0 * 2e-4 + 2e-4,
            0.02 + 2.0 * 2e-4,
        ],
        [0.0, 0.02 + 2.0 * 2e-4, 0.01 + 2e-4],
    ];
    assert_mat_close(&ekf.covariance(), &want, 1e-15);
    assert_eq!(ekf.state(), State::new(2.0, 0.0, 0.0));
}

#[test]
fn update_pose_diagonal_sequence_matches_scalar_kalman() {
    // With P and R diagonal and H = I every axis is a scalar Kalman filter:
    // k = p/(p+r), x ← x + k (z − x), p ← (1−k)² p + k² r = p r/(p+r).
    let mut ekf = Ekf::new(
        State::new(0.0, 0.0, 0.0),
        diag3(1.0, 4.0, 0.25),
        EkfParams::default(),
    )
    .unwrap();
    let r = diag3(1.0, 1.0, 0.25);
    // first fix z = (1, 2, 0.5): d² = 1/2 + 4/5 + 0.25/0.5 = 1.8
    let out = ekf.update_pose(&Vector3::new(1.0, 2.0, 0.5), &r);
    assert!(
        matches!(out, UpdateOutcome::Accepted { mahalanobis2 } if (mahalanobis2 - 1.8).abs() < 1e-12)
    );
    // x = 1/2, y = 4/5·2 = 1.6, θ = 0.25; p = 1/2, 4/5, 1/8
    let x = ekf.state();
    assert!((x - Vector3::new(0.5, 1.6, 0.25)).norm() < 1e-15, "{x}");
    assert_mat_close(
        &ekf.covariance(),
        &[[0.5, 0.0, 0.0], [0.0, 0.8, 0.0], [0.0, 0.0, 0.125]],
        1e-15,
    );
    // second fix z = (0.8, 1.0, 0.1): ν = (0.3, −0.6, −0.15)
    // k = (1/3, 4/9, 1/3); x = 0.6, 1.6 − 4/15, 0.2; p = 1/3, 4/9, 1/12
    ekf.update_pose(&Vector3::new(0.8, 1.0, 0.1), &r);
    let x = ekf.state();
    assert!(
        (x - Vector3::new(0.6, 1.6 - 4.0 / 15.0, 0.2)).norm() < 1e-15,
        "{x}"
    );
    let want = [
        [1.0 / 3.0, 0.0, 0.0],
        [0.0, 4.0 / 9.0, 0.0],
        [0.0, 0.0, 1.0 / 12.0],
    ];
    assert_mat_close(&ekf.covariance(), &want, 1e-15);
}

type M3 = [[f64; 3]; 3];

fn mul(a: &M3, b: &M3) -> M3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// 3×3 inverse by cofactors: A⁻¹ = adj(A) / det(A).
fn inv(a: &M3) -> M3 {
    let cof = |i: usize, j: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((j + 1) % 3, (j + 2) % 3);
        a[r0][c0] * a[r1][c1] - a[r0][c1] * a[r1][c0]
    };
    let det: f64 = (0..3).map(|j| a[0][j] * cof(0, j)).sum();
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = cof(j, i) / det;
        }
    }
    out
}

/// Reference update with H = I written with plain arrays: K = P (P + R)⁻¹, x += K ν, P = (I − K) P.
fn reference_update(x: &mut [f64; 3], p: &mut M3, z: [f64; 3], r: &M3) {
    let mut s = *p;
    for i in 0..3 {
        for j in 0..3 {
            s[i][j] += r[i][j];
        }
    }
    let k = mul(p, &inv(&s));
    let mut nu = [z[0] - x[0], z[1] - x[1], z[2] - x[2]];
    nu[2] = (nu[2] + PI).rem_euclid(2.0 * PI) - PI;
    for (i, xi) in x.iter_mut().enumerate() {
        *xi += (0..3).map(|j| k[i][j] * nu[j]).sum::<f64>();
    }
    let mut i_k = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            i_k[i][j] = f64::from(u8::from(i == j)) - k[i][j];
        }
    }
    *p = mul(&i_k, p);
}

#[test]
fn update_pose_sequence_matches_reference_computation() {
    let x0 = State::new(1.0, -1.0, 0.3);
    let p0 = Matrix3::new(0.2, 0.05, 0.01, 0.05, 0.3, -0.02, 0.01, -0.02, 0.1);
    let mut ekf = Ekf::new(x0, p0, no_min_noise()).unwrap();
    let mut x = [1.0, -1.0, 0.3];
    let mut p: M3 = [[0.2, 0.05, 0.01], [0.05, 0.3, -0.02], [0.01, -0.02, 0.1]];
    let r: M3 = [[0.04, 0.01, 0.0], [0.01, 0.05, 0.002], [0.0, 0.002, 0.01]];
    let rm = Matrix3::from_fn(|i, j| r[i][j]);
    let fixes = [
        [1.2, -0.8, 0.35],
        [1.1, -1.05, 0.2],
        [0.95, -0.9, 0.31],
        [1.05, -1.0, 0.27],
    ];
    for z in fixes {
        let out = ekf.update_pose(&Vector3::new(z[0], z[1], z[2]), &rm);
        assert!(out.is_accepted(), "{out:?}");
        reference_update(&mut x, &mut p, z, &r);
        assert!((ekf.state() - Vector3::new(x[0], x[1], x[2])).norm() < 1e-12);
        assert_mat_close(&ekf.covariance(), &p, 1e-12);
    }
}

#[test]
fn heading_innovation_wraps_across_pi() {
    let mut ekf = Ekf::new(
        State::new(0.0, 0.0, 3.1),
        diag3(0.1, 0.1, 0.01),
        EkfParams::default(),
    )
    .unwrap();
    // z θ = −3.0 is 2π − 6.1 ≈ 0.183 rad to the left of 3.1, not 6.1 rad to the right
    let out = ekf.update_pose(&Vector3::new(0.0, 0.0, -3.0), &diag3(0.1, 0.1, 0.01));
    let nu = 2.0 * PI - 6.1;
    let want_d2 = nu * nu / 0.02;
    assert!(
        matches!(out, UpdateOutcome::Accepted { mahalanobis2 } if (mahalanobis2 - want_d2).abs() < 1e-12)
    );
    // θ = 3.1 + ν/2 ≈ 3.19 > π, wrapped to 3.1 + ν/2 − 2π ≈ −3.09
    let want = 3.1 + nu / 2.0 - 2.0 * PI;
    assert!((ekf.state()[2] - want).abs() < 1e-12, "{}", ekf.state());
}

#[test]
fn outlier_is_gated_and_state_untouched() {
    let p0 = diag3(0.01, 0.01, 0.01);
    let mut ekf = Ekf::new(State::new(2.0, 3.0, 0.0), p0, EkfParams::default()).unwrap();
    let r = diag3(0.01, 0.01, 0.01);
    let far = Vector3::new(3.0, 3.0, 0.0);
    // d² = 1² / 0.02 = 50 > 16.266
    assert!((ekf.mahalanobis2_pose(&far, &r) - 50.0).abs() < 1e-9);
    let before = ekf.clone();
    let out = ekf.update_pose(&far, &r);
    assert!(
        matches!(out, UpdateOutcome::Gated { mahalanobis2 } if (mahalanobis2 - 50.0).abs() < 1e-9)
    );
    assert_eq!(ekf, before);
    // just inside the gate: d² = 0.56² / 0.02 = 15.68
    assert!(
        ekf.update_pose(&Vector3::new(2.56, 3.0, 0.0), &r)
            .is_accepted()
    );
}

#[test]
fn non_finite_inputs_leave_the_filter_untouched() {
    let mut ekf = Ekf::new(
        State::new(1.0, 2.0, 0.5),
        diag3(0.1, 0.1, 0.1),
        EkfParams::default(),
    )
    .unwrap();
    let before = ekf.clone();
    let r3 = diag3(0.01, 0.01, 0.01);
    let nan = f64::NAN;
    assert!(ekf.predict(&input(nan, 0.0, 0.0, 0.0, 0.0)).is_err());
    assert!(
        ekf.predict(&input(0.1, 0.0, f64::INFINITY, 0.0, 0.0))
            .is_err()
    );
    let bad_z = ekf.update_pose(&Vector3::new(nan, 0.0, 0.0), &r3);
    assert!(matches!(
        bad_z,
        UpdateOutcome::Rejected(FilterError::NonFinite(_))
    ));
    let mut bad_r = r3;
    bad_r[(0, 1)] = f64::INFINITY;
    let bad_r_out = ekf.update_pose(&Vector3::new(1.0, 2.0, 0.5), &bad_r);
    assert!(matches!(
        bad_r_out,
        UpdateOutcome::Rejected(FilterError::NonFinite(_))
    ));
    let r2 = Matrix2::identity() * 0.01;
    let bad_l = ekf.update_point(&Vector2::new(nan, 0.0), &Vector2::new(1.0, 0.0), &r2);
    assert!(matches!(bad_l, UpdateOutcome::Rejected(_)));
    let bad_m = ekf.update_point(&Vector2::new(0.0, 0.0), &Vector2::new(1.0, nan), &r2);
    assert!(matches!(bad_m, UpdateOutcome::Rejected(_)));
    assert!(
        ekf.reset(State::new(0.0, nan, 0.0), diag3(1.0, 1.0, 1.0))
            .is_err()
    );
    assert!(ekf.reset(State::zeros(), diag3(1.0, nan, 1.0)).is_err());
    assert_eq!(ekf, before);
    assert_eq!(
        ekf.mahalanobis2_pose(&Vector3::new(nan, 0.0, 0.0), &r3),
        f64::INFINITY
    );
    assert!(Ekf::new(State::new(nan, 0.0, 0.0), r3, EkfParams::default()).is_err());
}

#[test]
fn covariance_guards_floor_cap_and_clamp() {
    // indefinite P0 with a negative variance and a huge one
    let p0 = Matrix3::new(-1.0, 0.0, 0.0, 0.0, 1e9, 0.0, 0.0, 0.0, 100.0);
    let prm = EkfParams::default();
    let ekf = Ekf::new(State::new(0.0, 0.0, 4.0), p0, prm).unwrap();
    let p = ekf.covariance();
    assert!((p[(0, 0)] / prm.min_var_xy_m2 - 1.0).abs() < 1e-9, "{p}");
    assert_eq!(p[(1, 1)], prm.max_var_xy_m2);
    assert_eq!(p[(2, 2)], prm.max_var_theta_rad2);
    assert!((ekf.state()[2] - (4.0 - 2.0 * PI)).abs() < 1e-15);
}

/// h(X) = R(θ)ᵀ (L − p) written out independently.
fn led_in_base(x: &State, l: &Vector2<f64>) -> Vector2<f64> {
    let (dx, dy) = (l.x - x[0], l.y - x[1]);
    Vector2::new(
        x[2].cos() * dx + x[2].sin() * dy,
        -x[2].sin() * dx + x[2].cos() * dy,
    )
}

#[test]
fn point_update_matches_finite_difference_linearization() {
    let x0 = State::new(1.0, 2.0, 0.7);
    let p0 = Matrix3::new(0.04, 0.01, 0.0, 0.01, 0.03, 0.005, 0.0, 0.005, 0.02);
    let mut ekf = Ekf::new(x0, p0, no_min_noise()).unwrap();
    let l = Vector2::new(2.5, 3.0);
    let m = Vector2::new(1.3, -0.2);
    let r = Matrix2::new(0.01, 0.0, 0.0, 0.02);
    // H by central differences of the independent h
    let eps = 1e-6;
    let mut h = SMatrix::<f64, 2, 3>::zeros();
    for j in 0..3 {
        let mut dx = State::zeros();
        dx[j] = eps;
        let col = (led_in_base(&(x0 + dx), &l) - led_in_base(&(x0 - dx), &l)) / (2.0 * eps);
        h.set_column(j, &col);
    }
    let nu = m - led_in_base(&x0, &l);
    let s = h * p0 * h.transpose() + r;
    let s_inv = s.try_inverse().unwrap();
    let k = p0 * h.transpose() * s_inv;
    let want_x = x0 + k * nu;
    let want_p = (Matrix3::identity() - k * h) * p0;
    let d2 = (nu.transpose() * s_inv * nu)[(0, 0)];
    match ekf.update_point(&l, &m, &r) {
        UpdateOutcome::Accepted { mahalanobis2 } => assert!((mahalanobis2 - d2).abs() < 1e-6),
        other => panic!("{other:?}"),
    }
    assert!(
        (ekf.state() - want_x).norm() < 1e-8,
        "{} vs {want_x}",
        ekf.state()
    );
    assert!((ekf.covariance() - want_p).norm() < 1e-8);
}

#[test]
fn point_outlier_is_gated() {
    let mut ekf = Ekf::new(
        State::new(0.0, 0.0, 0.0),
        diag3(0.01, 0.01, 0.001),
        EkfParams::default(),
    )
    .unwrap();
    let l = Vector2::new(1.0, 0.0);
    let r = Matrix2::identity() * 1e-4;
    let before = ekf.clone();
    // the LED appears 1 m off to the left of where it should be
    let out = ekf.update_point(&l, &Vector2::new(1.0, 1.0), &r);
    assert!(out.is_gated(), "{out:?}");
    assert_eq!(ekf, before);
    assert!(
        ekf.update_point(&l, &Vector2::new(1.02, 0.01), &r)
            .is_accepted()
    );
}

#[test]
fn params_are_validated() {
    let bad_gate = EkfParams {
        gate_pose_chi2: 0.0,
        ..EkfParams::default()
    };
    let bad_cap = EkfParams {
        max_var_xy_m2: f64::NAN,
        ..EkfParams::default()
    };
    let bad_noise = EkfParams {
        min_var_s_per_m: -1.0,
        ..EkfParams::default()
    };
    let x = State::zeros();
    let p = Cov::identity();
    assert_eq!(
        Ekf::new(x, p, bad_gate),
        Err(FilterError::InvalidParam("gate_pose_chi2"))
    );
    assert_eq!(
        Ekf::new(x, p, bad_cap),
        Err(FilterError::InvalidParam("max_var_xy_m2"))
    );
    assert_eq!(
        Ekf::new(x, p, bad_noise),
        Err(FilterError::InvalidParam("min_var_s_per_m"))
    );
    assert!(EkfParams::default().validate().is_ok());
}
