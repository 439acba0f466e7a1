//! Tuning of the per-robot [`super::Ekf`], with validation that names the field.

use crate::filter::FilterError;

/// Tuning of an [`super::Ekf`]. The defaults suit a wheeled indoor robot with wheel odometry and
/// centimetre-level landmark fixes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfParams {
    /// Gate for pose fixes: largest accepted squared Mahalanobis distance (chi-square, 3 dof).
    /// Default 16.266 (p = 0.999).
    pub gate_pose_chi2: f64,
    /// Gate for single-LED fixes: largest accepted squared Mahalanobis distance (chi-square, 2 dof).
    /// Default 13.816 (p = 0.999).
    pub gate_point_chi2: f64,
    /// Minimum variance of s per metre travelled, m²/m: `σ_s² ≥ k |s|`. Default 1e-4
    /// (σ = 1 cm after 1 m). Odometry covariances are often optimistic.
    pub min_var_s_per_m: f64,
    /// Minimum sideways variance per metre travelled, m²/m. Default 1e-4.
    pub min_var_lateral_per_m: f64,
    /// Minimum variance of ω per radian turned, rad²/rad: `σ_ω² ≥ k_r |ω| + k_m |s|`.
    /// Default 1e-3 (σ ≈ 1.8° after one radian).
    pub min_var_omega_per_rad: f64,
    /// Minimum variance of ω per metre travelled, rad²/m (heading drift while driving straight).
    /// Default 1e-4 (σ ≈ 0.6° after 1 m).
    pub min_var_omega_per_m: f64,
    /// Floor of the x and y variances of P and of a fix's R, m². Default 1e-8 (σ = 0.1 mm).
    pub min_var_xy_m2: f64,
    /// Floor of the θ variance of P and of a fix's R, rad². Default 1e-8.
    pub min_var_theta_rad2: f64,
    /// Cap of the x and y variances of P, m². Default 1e4 (σ = 100 m).
    pub max_var_xy_m2: f64,
    /// Cap of the θ variance of P, rad². Default π² (a heading that is not known at all).
    pub max_var_theta_rad2: f64,
    /// Distance the robot drives before the fixes' common error is another, m: the considered
    /// bias decays by e⁻¹ over it ([`super::Ekf::update_pose_biased`]). Default 1.0.
    pub bias_correlation_m: f64,
    /// Turn after which the fixes' common error is another, rad. Default 0.5.
    pub bias_correlation_rad: f64,
}

impl Default for EkfParams {
    fn default() -> Self {
        Self {
            gate_pose_chi2: 16.266,
            gate_point_chi2: 13.816,
            min_var_s_per_m: 1e-4,
            min_var_lateral_per_m: 1e-4,
            min_var_omega_per_rad: 1e-3,
            min_var_omega_per_m: 1e-4,
            min_var_xy_m2: 1e-8,
            min_var_theta_rad2: 1e-8,
            max_var_xy_m2: 1e4,
            max_var_theta_rad2: std::f64::consts::PI * std::f64::consts::PI,
            bias_correlation_m: 1.0,
            bias_correlation_rad: 0.5,
        }
    }
}

impl EkfParams {
    /// Checks every field: gates > 0, minimum noises ≥ 0, floors > 0, caps ≥ floors, all finite.
    /// The error names the first field out of range.
    pub fn validate(&self) -> Result<(), FilterError> {
        let positive = [
            (self.gate_pose_chi2, "gate_pose_chi2"),
            (self.gate_point_chi2, "gate_point_chi2"),
            (self.min_var_xy_m2, "min_var_xy_m2"),
            (self.min_var_theta_rad2, "min_var_theta_rad2"),
            (self.bias_correlation_m, "bias_correlation_m"),
            (self.bias_correlation_rad, "bias_correlation_rad"),
        ];
        let non_negative = [
            (self.min_var_s_per_m, "min_var_s_per_m"),
            (self.min_var_lateral_per_m, "min_var_lateral_per_m"),
            (self.min_var_omega_per_rad, "min_var_omega_per_rad"),
            (self.min_var_omega_per_m, "min_var_omega_per_m"),
        ];
        let caps = [
            (self.max_var_xy_m2, self.min_var_xy_m2, "max_var_xy_m2"),
            (
                self.max_var_theta_rad2,
                self.min_var_theta_rad2,
                "max_var_theta_rad2",
            ),
        ];
        for (v, name) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(FilterError::InvalidParam(name));
            }
        }
        for (v, name) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(FilterError::InvalidParam(name));
            }
        }
        for (cap, floor, name) in caps {
            if !(cap.is_finite() && cap >= floor) {
                return Err(FilterError::InvalidParam(name));
            }
        }
        Ok(())
    }
}
