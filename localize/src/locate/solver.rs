//! Robot pose from LEDs known in the map and measured in the base frame.
//!
//! The model for LED i: m_i = R(θ)·b_i + t, with m_i the LED's horizontal map position (exact, from the
//! map), b_i its measured horizontal base-frame position with covariance C_i, and (t, θ) = (x, y, θ) the
//! robot pose. Two solvers:
//!
//! * [`two_led_fix`]: the paper's closed form, eqs. 1–3 exactly as written (L1 anchors the position).
//!   Its covariance is J·diag(C₁, C₂)·Jᵀ with the analytic Jacobian of eqs. 1–3 with respect to the four
//!   measured coordinates (X₁¹, Y₁¹, X₂¹, Y₂¹) ([`two_led_jacobian`]).
//! * [`rigid_fit`]: weighted least squares for n ≥ 2 LEDs. A closed-form weighted Procrustes (rotation
//!   and translation, no scale, scalar weights 2/tr C_i) starts Gauss–Newton on the full 2×2 covariances:
//!   residual r_i = R b_i + t − m_i with weight W_i = (R C_i Rᵀ)⁻¹ and Jacobian J_i = [I₂ | R′ b_i].
//!   The covariance is (Σ J_iᵀ W_i J_i)⁻¹ at the solution.
//!
//! [`solve`] picks the closed form for exactly two LEDs and least squares for more, as DESIGN.md asks.

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Matrix3x4, Matrix4, Vector2, Vector3};
use thiserror::Error;

use asterism_model::wrap_angle;

/// One LED seen by the robot and identified in the map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Correspondence {
    /// The LED's horizontal position in the map frame, metres.
    pub map_xy: Vector2<f64>,
    /// The LED's measured horizontal position in the robot base frame, metres.
    pub base_xy: Vector2<f64>,
    /// Covariance of `base_xy`, m² (must be symmetric positive definite).
    pub cov: Matrix2<f64>,
}

/// A pose fix from one or more landmarks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// Robot pose (x m, y m, θ rad) in the map frame, θ wrapped to (−π, π].
    pub pose: Vector3<f64>,
    /// Covariance of `pose` (x, y, θ), SI units (m², m·rad, rad²).
    pub cov: Matrix3<f64>,
    /// Root mean square over the LEDs of |R b_i + t − m_i|, metres: how well the geometry fits.
    pub rms_residual_m: f64,
    /// Number of LEDs used.
    pub leds: usize,
}

/// Solver tuning.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverParams {
    /// Points closer together than this (metres) are coincident: the rotation is undefined. Default 1e-3.
    pub min_separation_m: f64,
    /// Gauss–Newton iteration limit after the Procrustes start. Default 10.
    pub max_iterations: usize,
    /// Gauss–Newton stops when the step's norm (m and rad mixed) falls below this. Default 1e-12.
    pub step_tolerance: f64,
}

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            min_separation_m: 1e-3,
            max_iterations: 10,
            step_tolerance: 1e-12,
        }
    }
}

/// Why no pose could be computed.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub(crate) enum SolveError {
    /// Fewer than two LEDs.
    #[error("need at least 2 LEDs, got {n}")]
    TooFewPoints {
        /// The number given.
        n: usize,
    },
    /// A position or covariance holds NaN or an infinity.
    #[error("correspondence {index} is not finite")]
    NonFinite {
        /// Index of the offending correspondence.
        index: usize,
    },
    /// A covariance is not symmetric positive definite.
    #[error("covariance of correspondence {index} is not positive definite")]
    BadCovariance {
        /// Index of the offending correspondence.
        index: usize,
    },
    /// The points (map or base) are coincident: no orientation can be derived.
    #[error("points are coincident (spread {spread_m} m)")]
    Degenerate {
        /// The spread that was found, metres.
        spread_m: f64,
    },
    /// The information matrix could not be inverted.
    #[error("information matrix is singular")]
    SingularInformation,
}

/// Fix from exactly two LEDs by the paper's closed form (eqs. 1–3) and its propagated covariance.
/// The rms residual comes from L2, which the closed form does not force onto its map position.
pub(crate) fn two_led_fix(
    l1: &Correspondence,
    l2: &Correspondence,
    params: &SolverParams,
) -> Result<Fix, SolveError> {
    let points = [*l1, *l2];
    validate(&points)?;
    let base_sep = (l2.base_xy - l1.base_xy).norm();
    let map_sep = (l2.map_xy - l1.map_xy).norm();
    if base_sep < params.min_separation_m || map_sep < params.min_separation_m {
        return Err(SolveError::Degenerate {
            spread_m: base_sep.min(map_sep),
        });
    }
    let pose = two_led_pose(&l1.map_xy, &l1.base_xy, &l2.map_xy, &l2.base_xy);
    let j = two_led_jacobian(&l1.base_xy, &l2.base_xy, pose.z);
    let mut sigma_q = Matrix4::zeros();
    sigma_q.fixed_view_mut::<2, 2>(0, 0).copy_from(&l1.cov);
    sigma_q.fixed_view_mut::<2, 2>(2, 2).copy_from(&l2.cov);
    let cov = symmetrize(&(j * sigma_q * j.transpose()));
    Ok(Fix {
        pose,
        cov,
        rms_residual_m: rms_residual(&pose, &points),
        leds: 2,
    })
}

/// The paper's eqs. 1–3 with no checks: map positions (X⁰, Y⁰) and base positions (X¹, Y¹) of L1 and
/// L2, metres, to the pose (x m, y m, θ rad).
pub(crate) fn two_led_pose(
    l1_map: &Vector2<f64>,
    l1_base: &Vector2<f64>,
    l2_map: &Vector2<f64>,
    l2_base: &Vector2<f64>,
) -> Vector3<f64> {
    let alpha = (l2_map.y - l1_map.y).atan2(l2_map.x - l1_map.x);
    let beta = (l2_base.y - l1_base.y).atan2(l2_base.x - l1_base.x);
    // (1) Θ_R = α − β
    let theta = wrap_angle(alpha - beta);
    let (s, c) = theta.sin_cos();
    // (2) X_R = X₁⁰ − X₁¹ cos Θ + Y₁¹ sin Θ
    let x = l1_map.x - l1_base.x * c + l1_base.y * s;
    // (3) Y_R = Y₁⁰ − X₁¹ sin Θ − Y₁¹ cos Θ
    let y = l1_map.y - l1_base.x * s - l1_base.y * c;
    Vector3::new(x, y, theta)
}

/// Analytic Jacobian of eqs. 1–3, ∂(X_R, Y_R, Θ_R)/∂(X₁¹, Y₁¹, X₂¹, Y₂¹), at orientation `theta` (rad).
pub(crate) fn two_led_jacobian(
    l1_base: &Vector2<f64>,
    l2_base: &Vector2<f64>,
    theta: f64,
) -> Matrix3x4<f64> {
    let d = l2_base - l1_base;
    let r2 = d.norm_squared();
    // ∂Θ/∂q = −∂β/∂q, β = atan2(dy, dx)
    let dtheta = [-d.y / r2, d.x / r2, d.y / r2, -d.x / r2];
    let (s, c) = theta.sin_cos();
    let (x1, y1) = (l1_base.x, l1_base.y);
    let dx_direct = [-c, s, 0.0, 0.0];
    let dy_direct = [-s, -c, 0.0, 0.0];
    let (kx, ky) = (x1 * s + y1 * c, -x1 * c + y1 * s);
    let mut j = Matrix3x4::zeros();
    for q in 0..4 {
        j[(0, q)] = dx_direct[q] + kx * dtheta[q];
        j[(1, q)] = dy_direct[q] + ky * dtheta[q];
        j[(2, q)] = dtheta[q];
    }
    j
}

/// Weighted least-squares rigid 2-D fit (no scale) over n ≥ 2 correspondences: weighted Procrustes,
/// refined by Gauss–Newton with the full covariances; covariance (Jᵀ W J)⁻¹.
pub(crate) fn rigid_fit(
    points: &[Correspondence],
    params: &SolverParams,
) -> Result<Fix, SolveError> {
    validate(points)?;
    let start = weighted_procrustes(points, params)?;
    let mut pose = start;
    for _ in 0..params.max_iterations {
        let (h, g) = normal_equations(points, &pose);
        // δ = −H⁻¹ g
        let step = -h
            .cholesky()
            .ok_or(SolveError::SingularInformation)?
            .solve(&g);
        if !step.iter().all(|v| v.is_finite()) {
            return Err(SolveError::SingularInformation);
        }
        pose += step;
        pose.z = wrap_angle(pose.z);
        if step.norm() < params.step_tolerance {
            break;
        }
    }
    let (h, _) = normal_equations(points, &pose);
    // Σ_pose = H⁻¹ = (Σ J_iᵀ W_i J_i)⁻¹
    let cov = h
        .cholesky()
        .ok_or(SolveError::SingularInformation)?
        .inverse();
    Ok(Fix {
        pose,
        cov: symmetrize(&cov),
        rms_residual_m: rms_residual(&pose, points),
        leds: points.len(),
    })
}

/// The solver DESIGN.md prescribes: eqs. 1–3 for exactly two LEDs, [`rigid_fit`] for more.
pub fn solve(points: &[Correspondence], params: &SolverParams) -> Result<Fix, SolveError> {
    match points {
        [l1, l2] => two_led_fix(l1, l2, params),
        _ => rigid_fit(points, params),
    }
}

/// Root mean square of |R(θ) b_i + t − m_i| over the correspondences, metres (0 for none).
pub fn rms_residual(pose: &Vector3<f64>, points: &[Correspondence]) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let rot = rotation(pose.z);
    let t = pose.xy();
    let sum: f64 = points
        .iter()
        .map(|p| (rot * p.base_xy + t - p.map_xy).norm_squared())
        .sum();
    (sum / points.len() as f64).sqrt()
}

fn validate(points: &[Correspondence]) -> Result<(), SolveError> {
    if points.len() < 2 {
        return Err(SolveError::TooFewPoints { n: points.len() });
    }
    for (index, p) in points.iter().enumerate() {
        let finite = p
            .map_xy
            .iter()
            .chain(p.base_xy.iter())
            .chain(p.cov.iter())
            .all(|v| v.is_finite());
        if !finite {
            return Err(SolveError::NonFinite { index });
        }
        if (p.cov[(0, 1)] - p.cov[(1, 0)]).abs() > 1e-9 * p.cov.norm() || p.cov.cholesky().is_none()
        {
            return Err(SolveError::BadCovariance { index });
        }
    }
    Ok(())
}

/// Closed-form weighted Procrustes (Kabsch in 2-D, no scale) with scalar weights w_i = 2 / tr C_i.
fn weighted_procrustes(
    points: &[Correspondence],
    params: &SolverParams,
) -> Result<Vector3<f64>, SolveError> {
    let weights = points.iter().map(|p| 2.0 / p.cov.trace());
    let total: f64 = weights.clone().sum();
    let (mut mean_b, mut mean_m) = (Vector2::zeros(), Vector2::zeros());
    for (p, w) in points.iter().zip(weights.clone()) {
        mean_b += p.base_xy * w;
        mean_m += p.map_xy * w;
    }
    mean_b /= total;
    mean_m /= total;
    let (mut dot, mut cross, mut spread_b, mut spread_m) = (0.0, 0.0, 0.0, 0.0);
    for (p, w) in points.iter().zip(weights) {
        let (b, m) = (p.base_xy - mean_b, p.map_xy - mean_m);
        dot += w * b.dot(&m);
        cross += w * (b.x * m.y - b.y * m.x);
        spread_b += w * b.norm_squared();
        spread_m += w * m.norm_squared();
    }
    // RMS distance from the weighted centroid; two points d apart give d/2.
    let spread = (spread_b / total).sqrt().min((spread_m / total).sqrt());
    if spread.is_nan() || spread < params.min_separation_m / 2.0 {
        return Err(SolveError::Degenerate { spread_m: spread });
    }
    let theta = cross.atan2(dot);
    let t = mean_m - rotation(theta) * mean_b;
    Ok(Vector3::new(t.x, t.y, theta))
}

/// H = Σ J_iᵀ W_i J_i and g = Σ J_iᵀ W_i r_i at `pose`.
fn normal_equations(
    points: &[Correspondence],
    pose: &Vector3<f64>,
) -> (Matrix3<f64>, Vector3<f64>) {
    let rot = rotation(pose.z);
    let (s, c) = pose.z.sin_cos();
    let d_rot = Matrix2::new(-s, -c, c, -s);
    let mut h = Matrix3::zeros();
    let mut g = Vector3::zeros();
    for p in points {
        let r = rot * p.base_xy + pose.xy() - p.map_xy;
        let rb = d_rot * p.base_xy;
        let j = Matrix2x3::new(1.0, 0.0, rb.x, 0.0, 1.0, rb.y);
        // W_i = (R C_i Rᵀ)⁻¹ = R C_i⁻¹ Rᵀ; C_i was checked positive definite.
        let cov_inverse = p.cov.try_inverse().unwrap_or_else(Matrix2::zeros);
        let w = rot * cov_inverse * rot.transpose();
        h += j.transpose() * w * j;
        g += j.transpose() * w * r;
    }
    (h, g)
}

/// Rotation matrix R(θ) taking base-frame vectors to the map frame.
pub(super) fn rotation(theta: f64) -> Matrix2<f64> {
    let (s, c) = theta.sin_cos();
    Matrix2::new(c, -s, s, c)
}

pub(super) fn symmetrize<const N: usize>(
    m: &nalgebra::SMatrix<f64, N, N>,
) -> nalgebra::SMatrix<f64, N, N> {
    (m + m.transpose()) * 0.5
}
