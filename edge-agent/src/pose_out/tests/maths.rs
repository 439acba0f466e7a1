//! Hand-checked cases: a pose composed with odometry, the interpolation at the server's stamp,
//! the increment noise and the covariance growth.

use std::f64::consts::FRAC_PI_2;

use asterism_model::Pose2;
use nalgebra::Matrix3;

use super::{assert_matrix, assert_pose, odom, server, tracker};
use crate::pose_out::se2::{compose_covariance, increment_noise, jacobian_first};
use crate::pose_out::{Handover, PoseStatus, ServerStatus};

/// The odometry frame is turned: the robot stands at (1, 1) facing +y in `odom` while the server
/// puts it at (3, 1) facing +x in the map. `C = S ∘ O⁻¹`: `O⁻¹ = (−1, 1, −π/2)`, so
/// `C = (3 + 1·(−1) − 0·1, 1 + 0·(−1) + 1·1, −π/2) = (2, 2, −π/2)`. One metre forward in `odom`,
/// `O = (1, 2, π/2)`: `C ∘ O = (2 + 0·1 + 1·2, 2 − 1·1 + 0·2, 0) = (4, 1, 0)`, one metre
/// forward in the map.
#[test]
fn a_server_pose_composed_with_odometry() {
    let zero = Matrix3::zeros();
    let mut t = tracker();
    let first = t
        .on_odometry(odom(100.0, 1.0, 1.0, FRAC_PI_2, zero))
        .unwrap();
    assert_eq!(first.status, PoseStatus::Uninitialized);
    assert!(first.estimate.is_none());
    let s = server(
        7,
        100.0,
        Pose2::new(3.0, 1.0, 0.0),
        zero,
        ServerStatus::Tracking,
    );
    assert_eq!(t.on_server_pose(s), Handover::Initialized);
    let out = t
        .on_odometry(odom(100.25, 1.0, 2.0, FRAC_PI_2, zero))
        .unwrap();
    let e = out.estimate.expect("a pose");
    assert_pose(&e.pose, 4.0, 1.0, 0.0, 1e-12);
    assert_pose(&e.map_to_odom, 2.0, 2.0, -FRAC_PI_2, 1e-12);
    assert_pose(&out.odom, 1.0, 2.0, FRAC_PI_2, 0.0);
    assert_eq!(
        (out.status, e.server_seq, e.server_age_s),
        (PoseStatus::Tracking, 7, 0.25)
    );
    assert_eq!(e.last_fix_age_s, Some(0.25));
}

/// The server's stamp falls between two odometry samples: `O(10.5) = (0.5, 0, 0)`, so with
/// `S = (5, 5, π/2)`, `C = S ∘ (−0.5, 0, 0) = (5, 4.5, π/2)`, and at `O = (2, 0, 0)` the pose is
/// `(5, 6.5, π/2)`.
#[test]
fn the_odometry_is_interpolated_at_the_servers_stamp() {
    let zero = Matrix3::zeros();
    let mut t = tracker();
    t.on_odometry(odom(10.0, 0.0, 0.0, 0.0, zero)).unwrap();
    t.on_odometry(odom(11.0, 1.0, 0.0, 0.0, zero)).unwrap();
    let s = server(
        1,
        10.5,
        Pose2::new(5.0, 5.0, FRAC_PI_2),
        zero,
        ServerStatus::Tracking,
    );
    assert_eq!(t.on_server_pose(s), Handover::Initialized);
    let e = t
        .on_odometry(odom(12.0, 2.0, 0.0, 0.0, zero))
        .unwrap()
        .estimate
        .unwrap();
    assert_pose(&e.pose, 5.0, 6.5, FRAC_PI_2, 1e-12);
    assert_pose(&e.map_to_odom, 5.0, 4.5, FRAC_PI_2, 1e-12);
}

/// `Q_δ = Rᵀ (Σ_c − F Σ_p Fᵀ) R`. Facing +x with a heading variance of 0.01 rad², one metre
/// forward: `F = [[1, 0, 0], [0, 1, 1], [0, 0, 1]]` carries 0.01 into y (the accumulated heading
/// error), which is not this step's noise; what the odometry added on top is the increment's.
/// Facing +y, the noise along odom y is the noise along the robot's x.
#[test]
fn the_increment_noise_is_what_the_step_added() {
    let p = Pose2::new(0.0, 0.0, 0.0);
    let c = Pose2::new(1.0, 0.0, 0.0);
    let cov_p = Matrix3::from_diagonal(&[0.0, 0.0, 0.01].into());
    #[rustfmt::skip]
    let carried = Matrix3::new(
        0.0, 0.0, 0.0,
        0.0, 0.01, 0.01,
        0.0, 0.01, 0.01,
    );
    let added = Matrix3::from_diagonal(&[0.001, 0.002, 0.003].into());
    let q = increment_noise(&p, &cov_p, &c, &(carried + added));
    assert_matrix(&q, &added, 1e-15);
    // The plain difference would have counted the carried 0.01 m² as noise of the step.
    let facing_y = Pose2::new(0.0, 0.0, FRAC_PI_2);
    let ahead = Pose2::new(0.0, 1.0, FRAC_PI_2);
    let odom_frame = Matrix3::from_diagonal(&[0.005, 0.02, 0.0004].into());
    let q = increment_noise(&facing_y, &Matrix3::zeros(), &ahead, &odom_frame);
    assert_matrix(
        &q,
        &Matrix3::from_diagonal(&[0.02, 0.005, 0.0004].into()),
        1e-15,
    );
    // A covariance that shrank gives no negative noise.
    let q = increment_noise(&p, &Matrix3::identity(), &p, &Matrix3::zeros());
    assert_matrix(&q, &Matrix3::zeros(), 1e-15);
}

/// `S = (1, 2, π/2)`, `Σ_S = diag(0.01, 0.04, 0.0001)`; the odometry drives 1 m forward adding
/// `Q = diag(0.02, 0.005, 0.0004)`. `J_S = [[1, 0, −1], [0, 1, 0], [0, 0, 1]]` (the metre ahead
/// is +y in the map), so `J_S Σ_S J_Sᵀ = [[0.0101, 0, −0.0001], [0, 0.04, 0], [−0.0001, 0,
/// 0.0001]]`; `J_δ = rot(π/2)` swaps the increment's x and y: `diag(0.005, 0.02, 0.0004)`. The
/// sum is the published covariance at `(1, 3, π/2)`.
#[test]
fn the_covariance_grows_by_the_odometry_since_the_server_pose() {
    let q = Matrix3::from_diagonal(&[0.02, 0.005, 0.0004].into());
    let cov_s = Matrix3::from_diagonal(&[0.01, 0.04, 0.0001].into());
    let mut t = tracker();
    t.on_odometry(odom(0.5, 0.0, 0.0, 0.0, Matrix3::zeros()))
        .unwrap();
    let s = server(
        3,
        0.5,
        Pose2::new(1.0, 2.0, FRAC_PI_2),
        cov_s,
        ServerStatus::Tracking,
    );
    t.on_server_pose(s);
    let e = t
        .on_odometry(odom(1.0, 1.0, 0.0, 0.0, q))
        .unwrap()
        .estimate
        .unwrap();
    assert_pose(&e.pose, 1.0, 3.0, FRAC_PI_2, 1e-12);
    #[rustfmt::skip]
    let expected = Matrix3::new(
        0.0151, 0.0, -0.0001,
        0.0, 0.06, 0.0,
        -0.0001, 0.0, 0.0005,
    );
    assert_matrix(&e.covariance, &expected, 1e-15);
    // Standing still adds nothing more; the next metre adds the next increment's noise.
    let e = t
        .on_odometry(odom(1.5, 1.0, 0.0, 0.0, q))
        .unwrap()
        .estimate
        .unwrap();
    assert_matrix(&e.covariance, &expected, 1e-15);
    // The odometry's own propagation over its second metre: Σ₂ = F Σ₁ Fᵀ + Q with
    // F = [[1, 0, 0], [0, 1, 1], [0, 0, 1]] (facing +x in odom, one metre ahead).
    #[rustfmt::skip]
    let f = Matrix3::new(
        1.0, 0.0, 0.0,
        0.0, 1.0, 1.0,
        0.0, 0.0, 1.0,
    );
    let cov2 = f * q * f.transpose() + q;
    let e = t
        .on_odometry(odom(2.0, 2.0, 0.0, 0.0, cov2))
        .unwrap()
        .estimate
        .unwrap();
    let a = e.pose;
    assert_pose(&a, 1.0, 4.0, FRAC_PI_2, 1e-12);
    // J = [[1, 0, −1], [0, 1, 0], [0, 0, 1]] again on the previous Σ, then + rot(π/2) Q rot(π/2)ᵀ.
    let j = jacobian_first(&Pose2::new(1.0, 3.0, FRAC_PI_2), &Pose2::new(1.0, 0.0, 0.0));
    #[rustfmt::skip]
    let j_hand = Matrix3::new(
        1.0, 0.0, -1.0,
        0.0, 1.0, 0.0,
        0.0, 0.0, 1.0,
    );
    assert_matrix(&j, &j_hand, 1e-15);
    let twice = j_hand * expected * j_hand.transpose()
        + Matrix3::from_diagonal(&[0.005, 0.02, 0.0004].into());
    assert_matrix(&e.covariance, &twice, 1e-15);
    // The growth is a plain composition: the same as composing the two steps' covariances.
    let direct = compose_covariance(
        &Pose2::new(1.0, 3.0, FRAC_PI_2),
        &expected,
        &Pose2::new(1.0, 0.0, 0.0),
        &q,
    );
    assert_matrix(&e.covariance, &direct, 1e-15);
}
