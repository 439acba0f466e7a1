//! The planar-pose algebra of the robot-side pose: the Jacobians of the composition `a ⊕ b`, the
//! noise one odometry step added, and the covariance propagation through a composition.
//!
//! For `c = a ⊕ b` (`b` expressed in `a`'s frame, [`Pose2::compose`]):
//!
//! ```text
//! c_x = a_x + cos a_θ b_x − sin a_θ b_y
//! c_y = a_y + sin a_θ b_x + cos a_θ b_y
//! c_θ = a_θ + b_θ
//!
//! J_a = ∂c/∂a = | 1  0  −(c_y − a_y) |      J_b = ∂c/∂b = | cos a_θ  −sin a_θ  0 |
//!               | 0  1    c_x − a_x  |                    | sin a_θ   cos a_θ  0 |
//!               | 0  0    1          |                    | 0         0        1 |
//! ```
//!
//! so `Σ_c = J_a Σ_a J_aᵀ + J_b Σ_b J_bᵀ` when `a` and `b` are independent.

use asterism_model::{Pose2, wrap_angle};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// `J_a = ∂(a ⊕ b)/∂a`, evaluated at `a` and `b`.
pub fn jacobian_first(a: &Pose2, b: &Pose2) -> Matrix3<f64> {
    let (s, c) = a.theta.sin_cos();
    // c_x − a_x = cos a_θ b_x − sin a_θ b_y;  c_y − a_y = sin a_θ b_x + cos a_θ b_y
    let dx = c * b.x - s * b.y;
    let dy = s * b.x + c * b.y;
    #[rustfmt::skip]
    let j = Matrix3::new(
        1.0, 0.0, -dy,
        0.0, 1.0, dx,
        0.0, 0.0, 1.0,
    );
    j
}

/// `J_b = ∂(a ⊕ b)/∂b`: the rotation by `a_θ` (rad), heading passed through.
pub fn jacobian_second(a_theta: f64) -> Matrix3<f64> {
    let (s, c) = a_theta.sin_cos();
    #[rustfmt::skip]
    let j = Matrix3::new(
        c, -s, 0.0,
        s, c, 0.0,
        0.0, 0.0, 1.0,
    );
    j
}

/// `Σ_c` of `c = a ⊕ b` from `Σ_a` and `Σ_b` (independent): `J_a Σ_a J_aᵀ + J_b Σ_b J_bᵀ`.
pub fn compose_covariance(
    a: &Pose2,
    cov_a: &Matrix3<f64>,
    b: &Pose2,
    cov_b: &Matrix3<f64>,
) -> Matrix3<f64> {
    let ja = jacobian_first(a, b);
    let jb = jacobian_second(a.theta);
    symmetrize(&(ja * cov_a * ja.transpose() + jb * cov_b * jb.transpose()))
}

/// The noise one odometry step `p → c` added, in the robot's frame at `p` (the covariance of the
/// increment `δ = p⁻¹ ∘ c`, m², m·rad, rad²), from the odometry's cumulative covariances.
///
/// The odometry propagates `Σ_c = F Σ_p Fᵀ + R Q_δ Rᵀ` with `F = J_a(p, δ)` and `R = J_b(p_θ)`,
/// so `Q_δ = Rᵀ (Σ_c − F Σ_p Fᵀ) R`. Subtracting `F Σ_p Fᵀ` rather than `Σ_p` keeps out the growth
/// of the position variance that the *accumulated* heading variance causes, which is no noise of
/// this step. The result is symmetrized and its negative eigenvalues are clamped to zero (an
/// odometry whose covariance is reset or re-estimated can shrink).
pub fn increment_noise(
    p: &Pose2,
    cov_p: &Matrix3<f64>,
    c: &Pose2,
    cov_c: &Matrix3<f64>,
) -> Matrix3<f64> {
    let delta = c.relative_to(p);
    let f = jacobian_first(p, &delta);
    let r = jacobian_second(p.theta);
    // Q_odom = Σ_c − F Σ_p Fᵀ
    let q_odom = symmetrize(cov_c) - f * symmetrize(cov_p) * f.transpose();
    // Q_δ = Rᵀ Q_odom R
    clamp_negative(&(r.transpose() * q_odom * r))
}

/// `a − b` component by component, the heading difference wrapped to (−π, π] (map frame: m, m,
/// rad).
pub fn difference(a: &Pose2, b: &Pose2) -> Vector3<f64> {
    Vector3::new(a.x - b.x, a.y - b.y, wrap_angle(a.theta - b.theta))
}

/// `(M + Mᵀ) / 2`.
pub fn symmetrize(m: &Matrix3<f64>) -> Matrix3<f64> {
    0.5 * (m + m.transpose())
}

/// The symmetric matrix with its negative eigenvalues set to zero.
pub fn clamp_negative(m: &Matrix3<f64>) -> Matrix3<f64> {
    let m = symmetrize(m);
    let eigen = SymmetricEigen::new(m);
    if eigen.eigenvalues.iter().all(|v| *v >= 0.0) {
        return m;
    }
    let clamped = eigen.eigenvalues.map(|v| v.max(0.0));
    symmetrize(
        &(eigen.eigenvectors * Matrix3::from_diagonal(&clamped) * eigen.eigenvectors.transpose()),
    )
}

/// The squared Mahalanobis distance `eᵀ S⁻¹ e`, or `None` when `S` has no inverse (a zero or
/// non-finite covariance).
pub fn mahalanobis2(e: &Vector3<f64>, s: &Matrix3<f64>) -> Option<f64> {
    let s_inverse = s.try_inverse()?;
    let d2 = (e.transpose() * s_inverse * e)[(0, 0)];
    (d2.is_finite() && d2 >= 0.0).then_some(d2)
}
