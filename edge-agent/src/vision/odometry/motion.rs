//! Robot motion between two frames from matched ceiling points (visual odometry on the ceiling
//! plane), plus the three-ROI optical-flow method of Rusdinar & Kim (eqs. 5–10, 12–13) kept for
//! comparison.
//!
//! Frames and units:
//! - Points are metric positions on the ceiling plane, in metres, in the robot's horizontal frame
//!   (x forward, y left), already undistorted and scaled by the ceiling height. `src[i]` is a point
//!   seen at frame t−1, `dst[i]` the same ceiling point seen at frame t.
//! - The robot's motion (Δt, Δθ) is expressed in the robot frame at t−1: the robot advances by Δt
//!   (m) and turns counter-clockwise by Δθ (rad). A point fixed in the world then appears at
//!   `p_t = R(−Δθ)(p_{t−1} − Δt)`.
//! - The point transform fitted to the data is `dst ≈ R(φ) src + t`; comparing with the line above,
//!   φ = −Δθ and t = −R(−Δθ) Δt, so the robot motion is the *inverse* of the point transform:
//!   `p_{t−1} = R(Δθ) p_t + Δt`, i.e. (Δt, Δθ) = `point_transform.inverse()`.
//!
//! The three-ROI functions work in pixels; see [`three_roi_motion`].

use nalgebra::{Matrix2, Matrix3, SymmetricEigen, Vector3};

use consensus::{fit_subset, ransac, select_inliers};

mod consensus;
mod error;
mod three_roi;

pub use error::MotionError;
pub use three_roi::{
    PaperStep, Roi, RoiFlow, ThreeRoiMotion, ThreeRoiParams, paper_step, three_roi_motion,
};

/// A planar point or vector `[x, y]` (metres for ceiling points, pixels in the three-ROI method).
pub type Point2 = [f64; 2];

/// A 2-D rigid transform `p ↦ R(rotation_rad) p + translation_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid2 {
    /// Counter-clockwise rotation angle, rad.
    pub rotation_rad: f64,
    /// Translation applied after the rotation, m.
    pub translation_m: Point2,
}

impl Rigid2 {
    /// The identity transform.
    pub const IDENTITY: Rigid2 = Rigid2 {
        rotation_rad: 0.0,
        translation_m: [0.0, 0.0],
    };

    /// Builds the transform `p ↦ R(rotation_rad) p + translation_m` (rad, m).
    pub const fn new(rotation_rad: f64, translation_m: Point2) -> Self {
        Self {
            rotation_rad,
            translation_m,
        }
    }

    /// Maps a point: `R p + t` (m).
    pub fn apply(&self, p: Point2) -> Point2 {
        let r = rotate(self.rotation_rad, p);
        [r[0] + self.translation_m[0], r[1] + self.translation_m[1]]
    }

    /// The inverse transform `q ↦ R(−φ)(q − t)`.
    pub fn inverse(&self) -> Self {
        let t = rotate(-self.rotation_rad, self.translation_m);
        Self::new(-self.rotation_rad, [-t[0], -t[1]])
    }

    /// `self ∘ other`: applies `other` first, then `self`. The angle is not wrapped.
    pub fn compose(&self, other: &Rigid2) -> Self {
        Self::new(
            self.rotation_rad + other.rotation_rad,
            self.apply(other.translation_m),
        )
    }
}

/// Rotates `p` counter-clockwise by `angle_rad`.
pub fn rotate(angle_rad: f64, p: Point2) -> Point2 {
    let (s, c) = angle_rad.sin_cos();
    [c * p[0] - s * p[1], s * p[0] + c * p[1]]
}

/// Weighted least-squares rigid transform `dst ≈ R(φ) src + t` (closed form).
///
/// With centroids c_s, c_d and centred points a_i = src_i − c_s, b_i = dst_i − c_d:
/// φ = atan2(Σ w_i (a_i × b_i), Σ w_i (a_i · b_i)) and t = c_d − R(φ) c_s. Points in metres (or any
/// consistent unit), weights ≥ 0 (`None` = all 1).
///
/// Returns `None` when the slices differ in length, fewer than two points have positive weight,
/// a value is not finite, a weight is negative, or the weighted source points are coincident (RMS
/// spread below 1 pm), where the rotation is undefined.
pub fn fit_rigid(src: &[Point2], dst: &[Point2], weights: Option<&[f64]>) -> Option<Rigid2> {
    if src.len() != dst.len() || weights.is_some_and(|w| w.len() != src.len()) {
        return None;
    }
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let (mut sw, mut cs, mut cd, mut used) = (0.0, [0.0; 2], [0.0; 2], 0usize);
    for i in 0..src.len() {
        let wi = w(i);
        if !(wi >= 0.0 && wi.is_finite() && all_finite(&[src[i], dst[i]])) {
            return None;
        }
        used += usize::from(wi > 0.0);
        sw += wi;
        for k in 0..2 {
            cs[k] += wi * src[i][k];
            cd[k] += wi * dst[i][k];
        }
    }
    if used < 2 {
        return None;
    }
    cs = [cs[0] / sw, cs[1] / sw];
    cd = [cd[0] / sw, cd[1] / sw];
    let (mut sdot, mut scross, mut spread) = (0.0, 0.0, 0.0);
    for i in 0..src.len() {
        let a = sub(src[i], cs);
        let b = sub(dst[i], cd);
        sdot += w(i) * dot(a, b);
        scross += w(i) * cross(a, b);
        spread += w(i) * dot(a, a);
    }
    if spread / sw <= 1e-24 {
        return None;
    }
    let phi = scross.atan2(sdot);
    let rc = rotate(phi, cs);
    Some(Rigid2::new(phi, [cd[0] - rc[0], cd[1] - rc[1]]))
}

/// The robot's own motion between two frames, in the robot frame at t−1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotMotion {
    /// Forward displacement, m.
    pub dx_m: f64,
    /// Leftward displacement, m.
    pub dy_m: f64,
    /// Counter-clockwise heading change, rad (from a fit: −φ with φ ∈ (−π, π], so in [−π, π)).
    pub dtheta_rad: f64,
}

impl RobotMotion {
    /// The robot motion whose ceiling points move by `point_transform` (its inverse; see the module
    /// documentation).
    pub fn from_point_transform(point_transform: &Rigid2) -> Self {
        let inv = point_transform.inverse();
        Self {
            dx_m: inv.translation_m[0],
            dy_m: inv.translation_m[1],
            dtheta_rad: inv.rotation_rad,
        }
    }

    /// The transform that ceiling points undergo in the robot frame: `p_t = R(−Δθ)(p_{t−1} − Δt)`.
    pub fn point_transform(&self) -> Rigid2 {
        Rigid2::new(self.dtheta_rad, [self.dx_m, self.dy_m]).inverse()
    }

    /// `[dx, dy, dθ]` (m, m, rad), the order of [`MotionEstimate::covariance`].
    pub fn to_vector(&self) -> Vector3<f64> {
        Vector3::new(self.dx_m, self.dy_m, self.dtheta_rad)
    }
}

/// Settings of [`estimate_motion`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacParams {
    /// Number of 2-point hypotheses drawn (when the number of distinct pairs is not larger, every
    /// pair is tried once instead).
    pub iterations: usize,
    /// A pair is an inlier when `|dst − T(src)|` is below this, m.
    pub inlier_threshold_m: f64,
    /// Minimum number of inliers of an accepted estimate (at least 2 is enforced).
    pub min_inliers: usize,
    /// Minimum inlier fraction of an accepted estimate, in [0, 1].
    pub min_inlier_ratio: f64,
    /// Minimal samples whose two points are closer than this (in either frame) are skipped, m.
    pub min_sample_separation_m: f64,
    /// Minimum RMS spread of the inliers along their narrowest axis (square root of the smaller
    /// eigenvalue of their scatter matrix), m. Guards against coincident points and against points
    /// along a single edge, whose matches slide along it (aperture problem).
    pub min_spread_m: f64,
    /// Floor of the per-coordinate residual standard deviation used for the covariance, m.
    pub min_noise_m: f64,
    /// Seed of the ChaCha8 generator drawing the samples.
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self {
            iterations: 200,
            inlier_threshold_m: 0.01,
            min_inliers: 6,
            min_inlier_ratio: 0.3,
            min_sample_separation_m: 0.05,
            min_spread_m: 0.02,
            min_noise_m: 0.001,
            seed: 0,
        }
    }
}

/// How much an accepted [`MotionEstimate`] can be trusted. The first matching rule wins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MotionQuality {
    /// None of the weaknesses below.
    Good,
    /// Fewer than twice [`RansacParams::min_inliers`] inliers.
    FewInliers,
    /// Inlier ratio below halfway between [`RansacParams::min_inlier_ratio`] and 1.
    LowInlierRatio,
    /// RMS residual above half of [`RansacParams::inlier_threshold_m`].
    HighResidual,
    /// Narrow-axis spread below twice [`RansacParams::min_spread_m`].
    NarrowSpread,
}

/// Result of [`estimate_motion`].
#[derive(Debug, Clone, PartialEq)]
pub struct MotionEstimate {
    /// The robot's motion in the robot frame at t−1.
    pub motion: RobotMotion,
    /// The fitted point transform `dst ≈ R(φ) src + t` (the inverse of `motion`).
    pub point_transform: Rigid2,
    /// Covariance of `[dx, dy, dθ]`: m², m·rad, rad².
    pub covariance: Matrix3<f64>,
    /// Indices of the inlier pairs, ascending.
    pub inliers: Vec<usize>,
    /// Inliers over all pairs, in [0, 1].
    pub inlier_ratio: f64,
    /// RMS of the inlier residual vectors `|dst − T(src)|`, m.
    pub rms_residual_m: f64,
    /// Per-coordinate residual standard deviation used for the covariance (after the floor), m.
    pub sigma_m: f64,
    /// Narrow-axis RMS spread of the inlier source points, m.
    pub spread_m: f64,
    /// Trust grade.
    pub quality: MotionQuality,
}

/// Robot motion from matched ceiling points: RANSAC over 2-point samples, least squares on the best
/// consensus, one re-selection of inliers with the refined model and a final least-squares fit.
///
/// `src`, `dst`: the same ceiling points at t−1 and t, m, robot frame (see the module docs). The
/// covariance is `σ² (JᵀJ)⁻¹` (see [`motion_covariance`]). Deterministic for a given
/// [`RansacParams::seed`].
pub fn estimate_motion(
    src: &[Point2],
    dst: &[Point2],
    params: &RansacParams,
) -> Result<MotionEstimate, MotionError> {
    validate(src, dst, params)?;
    let spread_all = narrow_spread(src, &(0..src.len()).collect::<Vec<_>>());
    if spread_all < params.min_spread_m {
        return Err(degenerate(spread_all, params));
    }
    let hypothesis = ransac(src, dst, params)?;
    let first = select_inliers(src, dst, &hypothesis, params.inlier_threshold_m);
    let refined = fit_subset(src, dst, &first).unwrap_or(hypothesis);
    let inliers = select_inliers(src, dst, &refined, params.inlier_threshold_m);
    let need = required_inliers(src.len(), params);
    if inliers.len() < need {
        return Err(MotionError::TooFewInliers {
            inliers: inliers.len(),
            total: src.len(),
            need,
        });
    }
    let spread_m = narrow_spread(src, &inliers);
    if spread_m < params.min_spread_m {
        return Err(degenerate(spread_m, params));
    }
    let model = fit_subset(src, dst, &inliers).ok_or(degenerate(spread_m, params))?;
    Ok(finish(src, dst, model, inliers, spread_m, params))
}

/// Assembles the estimate (residual statistics, covariance, quality) for the final model.
fn finish(
    src: &[Point2],
    dst: &[Point2],
    model: Rigid2,
    inliers: Vec<usize>,
    spread_m: f64,
    params: &RansacParams,
) -> MotionEstimate {
    let n = inliers.len();
    let ssr: f64 = inliers
        .iter()
        .map(|&i| norm2(sub(dst[i], model.apply(src[i]))))
        .sum();
    let rms_residual_m = (ssr / n as f64).sqrt();
    // 2n scalar residuals, 3 parameters.
    let dof = (2 * n).saturating_sub(3).max(1) as f64;
    let sigma_m = (ssr / dof).sqrt().max(params.min_noise_m);
    let motion = RobotMotion::from_point_transform(&model);
    let covariance = motion_covariance(&motion, src, &inliers, sigma_m);
    let inlier_ratio = n as f64 / src.len() as f64;
    let quality = if n < 2 * params.min_inliers {
        MotionQuality::FewInliers
    } else if inlier_ratio < 0.5 * (1.0 + params.min_inlier_ratio) {
        MotionQuality::LowInlierRatio
    } else if rms_residual_m > 0.5 * params.inlier_threshold_m {
        MotionQuality::HighResidual
    } else if spread_m < 2.0 * params.min_spread_m {
        MotionQuality::NarrowSpread
    } else {
        MotionQuality::Good
    };
    MotionEstimate {
        motion,
        point_transform: model,
        covariance,
        inliers,
        inlier_ratio,
        rms_residual_m,
        sigma_m,
        spread_m,
        quality,
    }
}

/// Covariance of `[dx, dy, dθ]` (m², m·rad, rad²) of a least-squares fit: `σ² (JᵀJ)⁻¹`.
///
/// Model of inlier i: `f_i = R(−Δθ)(src_i − Δt)`, residual `r_i = dst_i − f_i` (2 scalars). With
/// `S = [[0, −1], [1, 0]]` (so `dR(α)/dα = S R(α)`), the 2×3 Jacobian of `f_i` is
/// `J_i = [ −R(−Δθ) | −S f_i ]`, i.e. `∂f_i/∂Δθ = (f_iy, −f_ix)`. Then
/// `JᵀJ = Σ J_iᵀ J_i = [[n I₂, R(Δθ) S Σf_i], [·, Σ|f_i|²]]`. `sigma_m` is the per-coordinate
/// residual standard deviation (m); a non-invertible `JᵀJ` (fewer than 2 distinct points) gives a
/// matrix of +∞.
pub fn motion_covariance(
    motion: &RobotMotion,
    src: &[Point2],
    inliers: &[usize],
    sigma_m: f64,
) -> Matrix3<f64> {
    let pt = motion.point_transform();
    let (s, c) = (-motion.dtheta_rad).sin_cos();
    let mut jtj = Matrix3::<f64>::zeros();
    for &i in inliers {
        let f = pt.apply(src[i]);
        // Rows of J_i: [∂f_x/∂dx, ∂f_x/∂dy, ∂f_x/∂dθ], [∂f_y/∂dx, ∂f_y/∂dy, ∂f_y/∂dθ].
        let jx = Vector3::new(-c, s, f[1]);
        let jy = Vector3::new(-s, -c, -f[0]);
        jtj += jx * jx.transpose() + jy * jy.transpose();
    }
    match jtj.try_inverse() {
        Some(inv) => {
            let cov = inv * (sigma_m * sigma_m);
            (cov + cov.transpose()) * 0.5
        }
        None => Matrix3::repeat(f64::INFINITY),
    }
}

/// Checks lengths, finiteness and parameter ranges.
fn validate(src: &[Point2], dst: &[Point2], params: &RansacParams) -> Result<(), MotionError> {
    if src.len() != dst.len() {
        return Err(MotionError::LengthMismatch {
            src: src.len(),
            dst: dst.len(),
        });
    }
    let checks = [
        (params.inlier_threshold_m > 0.0, "inlier_threshold_m"),
        (
            (0.0..=1.0).contains(&params.min_inlier_ratio),
            "min_inlier_ratio",
        ),
        (
            params.min_sample_separation_m >= 0.0,
            "min_sample_separation_m",
        ),
        (params.min_spread_m >= 0.0, "min_spread_m"),
        (params.min_noise_m > 0.0, "min_noise_m"),
        (params.iterations > 0, "iterations"),
    ];
    if let Some((_, name)) = checks.iter().find(|(ok, _)| !ok) {
        return Err(MotionError::InvalidParam(name));
    }
    let need = params.min_inliers.max(2);
    if src.len() < need {
        return Err(MotionError::TooFewPoints {
            got: src.len(),
            need,
        });
    }
    match (0..src.len()).find(|&i| !all_finite(&[src[i], dst[i]])) {
        Some(index) => Err(MotionError::NonFinite { index }),
        None => Ok(()),
    }
}

/// RMS spread (m) of `pts[idx]` along their narrowest axis: the square root of the smaller
/// eigenvalue of the scatter matrix `Σ (p − p̄)(p − p̄)ᵀ / n`. 0 for fewer than two points.
pub fn narrow_spread(pts: &[Point2], idx: &[usize]) -> f64 {
    if idx.len() < 2 {
        return 0.0;
    }
    let n = idx.len() as f64;
    let mean = idx.iter().fold([0.0; 2], |m, &i| {
        [m[0] + pts[i][0] / n, m[1] + pts[i][1] / n]
    });
    let mut scatter = Matrix2::<f64>::zeros();
    for &i in idx {
        let d = sub(pts[i], mean);
        scatter += Matrix2::new(d[0] * d[0], d[0] * d[1], d[1] * d[0], d[1] * d[1]) / n;
    }
    let eig = SymmetricEigen::new(scatter);
    eig.eigenvalues.min().max(0.0).sqrt()
}

/// Required inlier count: `max(min_inliers, ⌈min_inlier_ratio · total⌉, 2)`.
fn required_inliers(total: usize, params: &RansacParams) -> usize {
    let by_ratio = (params.min_inlier_ratio * total as f64).ceil() as usize;
    params.min_inliers.max(by_ratio).max(2)
}

fn degenerate(spread_m: f64, params: &RansacParams) -> MotionError {
    MotionError::DegenerateGeometry {
        spread_m,
        min_spread_m: params.min_spread_m,
    }
}

fn all_finite(ps: &[Point2]) -> bool {
    ps.iter().all(|p| p[0].is_finite() && p[1].is_finite())
}

fn sub(a: Point2, b: Point2) -> Point2 {
    [a[0] - b[0], a[1] - b[1]]
}

fn dot(a: Point2, b: Point2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// z component of `a × b`.
fn cross(a: Point2, b: Point2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn norm2(a: Point2) -> f64 {
    dot(a, a)
}

#[cfg(test)]
mod tests;
