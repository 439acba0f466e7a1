//! Reference implementation of the Kalman filter of Rusdinar & Kim, "Vision-Based Indoor
//! Localization Using Artificial Landmarks and Natural Features on the Ceiling with Optical Flow
//! and a Kalman Filter" (eqs. 11, 14–23), kept literal so the production EKF can be compared
//! against it (test code only: nothing in the product uses it).
//!
//! State `[x, y, θ]ᵀ` in the map frame (m, m, rad, θ wrapped to (−π, π]); input `u = (s, ω)`: the
//! translation step s (m, signed) along the *new* heading θ_{t−1} + ω and the heading change ω
//! (rad); the measurement is a full pose (H = I, eq. 23).
//!
//! Choice of linearisation point: eq. 17 writes A with `θ_t + ω_t`, eq. 18 writes B with
//! `θ_{t−1} + ω_t`. Differentiating eq. 11 gives `θ_{t−1} + ω_t` in both, which is what this module
//! uses (θ_t of eq. 17 is read as the prior heading).

use std::fmt;

use nalgebra::{Matrix2, Matrix3, Matrix3x2, Vector3};

use asterism_model::wrap_angle;

/// The paper's filter: mean and covariance of `[x, y, θ]` (m, m, rad; m², m·rad, rad²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperKf {
    /// State `[x, y, θ]ᵀ`: m, m, rad (θ wrapped to (−π, π]).
    pub x: Vector3<f64>,
    /// State covariance: m², m·rad, rad².
    pub p: Matrix3<f64>,
}

/// Why the filter refused an input; the state is untouched whenever one is returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaperKfError {
    /// The named input contains NaN or an infinity.
    NonFinite(&'static str),
    /// `H P̄ Hᵀ + E_z` is not invertible.
    SingularInnovation,
}

impl fmt::Display for PaperKfError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite(name) => write!(f, "{name} is not finite"),
            Self::SingularInnovation => write!(f, "innovation covariance is not invertible"),
        }
    }
}

impl std::error::Error for PaperKfError {}

impl PaperKf {
    /// A filter at state `x` (m, m, rad; θ is wrapped) with covariance `p` (m², m·rad, rad²).
    pub fn new(x: Vector3<f64>, p: Matrix3<f64>) -> Self {
        Self {
            x: Vector3::new(x[0], x[1], wrap_angle(x[2])),
            p,
        }
    }

    /// Prediction with the paper's state-space process noise: mean by eq. 11, covariance by
    /// eq. 19, `P̄ = A P Aᵀ + E_x`, with A from eq. 17 (see the module docs for its angle).
    /// `s_m`: step (m), `omega_rad`: heading change (rad), `ex`: process noise (m², m·rad, rad²).
    pub fn predict(
        &mut self,
        s_m: f64,
        omega_rad: f64,
        ex: &Matrix3<f64>,
    ) -> Result<(), PaperKfError> {
        check_finite(&[s_m, omega_rad], "input (s, ω)")?;
        check_finite(ex.as_slice(), "E_x")?;
        let a = jacobian_state(&self.x, s_m, omega_rad);
        self.x = motion_model(&self.x, s_m, omega_rad); // eq. 11 (= eq. 14 for the mean)
        self.p = a * self.p * a.transpose() + ex; // eq. 19
        Ok(())
    }

    /// Prediction in the standard EKF form: noise on the input `u = (s, ω)` with covariance
    /// `sigma_u` (m², m·rad, rad²), mapped through B of eq. 18: `P̄ = A P Aᵀ + B Σ_u Bᵀ`.
    pub fn predict_with_input_noise(
        &mut self,
        s_m: f64,
        omega_rad: f64,
        sigma_u: &Matrix2<f64>,
    ) -> Result<(), PaperKfError> {
        check_finite(&[s_m, omega_rad], "input (s, ω)")?;
        check_finite(sigma_u.as_slice(), "Σ_u")?;
        let a = jacobian_state(&self.x, s_m, omega_rad);
        let b = jacobian_input(&self.x, s_m, omega_rad);
        self.x = motion_model(&self.x, s_m, omega_rad); // eq. 11
        self.p = a * self.p * a.transpose() + b * sigma_u * b.transpose(); // eq. 19, E_x = B Σ_u Bᵀ
        Ok(())
    }

    /// Measurement update with a full-pose measurement `z = [x, y, θ]` (m, m, rad) and noise `ez`
    /// (m², m·rad, rad²), using the paper's covariance update `P = (I − K H) P̄` (eq. 22).
    /// Returns the innovation `z − H x̄` (heading wrapped to (−π, π]).
    pub fn update(
        &mut self,
        z: &Vector3<f64>,
        ez: &Matrix3<f64>,
    ) -> Result<Vector3<f64>, PaperKfError> {
        let (k, innovation) = self.gain_and_innovation(z, ez)?;
        let h = Matrix3::<f64>::identity(); // eq. 23
        self.x += k * innovation; // eq. 21
        self.x[2] = wrap_angle(self.x[2]);
        self.p = (Matrix3::identity() - k * h) * self.p; // eq. 22
        Ok(innovation)
    }

    /// As [`Self::update`], but with the Joseph covariance update
    /// `P = (I − K H) P̄ (I − K H)ᵀ + K E_z Kᵀ`, algebraically equal to eq. 22 for the optimal gain
    /// and positive semi-definite under rounding; the result is symmetrised exactly.
    pub fn update_joseph(
        &mut self,
        z: &Vector3<f64>,
        ez: &Matrix3<f64>,
    ) -> Result<Vector3<f64>, PaperKfError> {
        let (k, innovation) = self.gain_and_innovation(z, ez)?;
        let h = Matrix3::<f64>::identity(); // eq. 23
        self.x += k * innovation; // eq. 21
        self.x[2] = wrap_angle(self.x[2]);
        let i_kh = Matrix3::identity() - k * h;
        let p = i_kh * self.p * i_kh.transpose() + k * ez * k.transpose(); // Joseph form of eq. 22
        self.p = (p + p.transpose()) * 0.5; // exact symmetry against rounding
        Ok(innovation)
    }

    /// Kalman gain (eq. 20) and wrapped innovation (the bracket of eq. 21).
    fn gain_and_innovation(
        &self,
        z: &Vector3<f64>,
        ez: &Matrix3<f64>,
    ) -> Result<(Matrix3<f64>, Vector3<f64>), PaperKfError> {
        check_finite(z.as_slice(), "z")?;
        check_finite(ez.as_slice(), "E_z")?;
        let h = Matrix3::<f64>::identity(); // eq. 23
        let s = h * self.p * h.transpose() + ez; // H P̄ Hᵀ + E_z
        let s_inv = s
            .try_inverse()
            .filter(|m| m.iter().all(|v| v.is_finite()))
            .ok_or(PaperKfError::SingularInnovation)?;
        let k = self.p * h.transpose() * s_inv; // eq. 20
        let mut innovation = z - h * self.x; // z_t − H X̄_t
        innovation[2] = wrap_angle(innovation[2]);
        Ok((k, innovation))
    }
}

/// Eq. 11: `x + s cos(θ+ω)`, `y + s sin(θ+ω)`, `θ + ω` (θ wrapped to (−π, π]).
pub fn motion_model(x: &Vector3<f64>, s_m: f64, omega_rad: f64) -> Vector3<f64> {
    let heading = x[2] + omega_rad; // θ_{t−1} + ω_t
    Vector3::new(
        x[0] + s_m * heading.cos(),
        x[1] + s_m * heading.sin(),
        wrap_angle(heading),
    )
}

/// A = ∂f/∂x_{t−1} of eq. 17, evaluated at θ_{t−1} + ω (see the module docs).
pub fn jacobian_state(x: &Vector3<f64>, s_m: f64, omega_rad: f64) -> Matrix3<f64> {
    let (sin, cos) = (x[2] + omega_rad).sin_cos();
    #[rustfmt::skip]
    let a = Matrix3::new(
        1.0, 0.0, -s_m * sin,
        0.0, 1.0, s_m * cos,
        0.0, 0.0, 1.0,
    );
    a
}

/// B = ∂f/∂u of eq. 18 for `u = (s, ω)`, evaluated at θ_{t−1} + ω.
pub fn jacobian_input(x: &Vector3<f64>, s_m: f64, omega_rad: f64) -> Matrix3x2<f64> {
    let (sin, cos) = (x[2] + omega_rad).sin_cos();
    #[rustfmt::skip]
    let b = Matrix3x2::new(
        cos, -s_m * sin,
        sin, s_m * cos,
        0.0, 1.0,
    );
    b
}

/// The input `(s, ω)` (m, rad) that best reproduces the move from pose `prev` to pose `cur`
/// (each `(x, y, θ)` in m, m, rad) under eq. 11.
///
/// `ω = wrap(θ_cur − θ_prev)`. Eq. 11 translates along the *new* heading θ_prev + ω, so only a
/// displacement `d` parallel to that heading is exactly representable; in general `s` is the
/// least-squares step `d · (cos θ_cur, sin θ_cur)`: `±|d|` for a displacement along the new heading
/// (negative when moving backwards), and the sideways part of `d` is dropped.
pub fn increment_from_poses(prev: (f64, f64, f64), cur: (f64, f64, f64)) -> (f64, f64) {
    let omega = wrap_angle(cur.2 - prev.2);
    let (sin, cos) = (prev.2 + omega).sin_cos();
    let s = (cur.0 - prev.0) * cos + (cur.1 - prev.1) * sin;
    (s, omega)
}

fn check_finite(values: &[f64], name: &'static str) -> Result<(), PaperKfError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(PaperKfError::NonFinite(name))
    }
}
