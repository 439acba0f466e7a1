//! The per-robot extended Kalman filter over (x, y, θ) in the map frame.
//!
//! * Prediction: the motion model of eq. 11 with the control u = (s, ω) of a [`MotionInput`],
//!   A (eq. 17, evaluated at θ_{t−1}) and B (eq. 18); `P̄ = A P Aᵀ + B Σu Bᵀ + σ_lat² n nᵀ` (eq. 19
//!   with `E_x = B Σu Bᵀ + σ_lat² n nᵀ`).
//! * Pose fixes (from the pose solver, SCL eqs. 1–3): `h(X) = X`, `H = I` (eq. 23), eqs. 20–22 with the
//!   heading innovation wrapped and the covariance updated in Joseph form.
//! * Single-LED fixes: `h(X) = R(θ)ᵀ (L − p)`, the LED's horizontal position in the base frame.
//!
//! * The fixes' shared error (calibration residual, survey) is a considered bias (Schmidt–Kalman,
//!   [`bias`]): fix after fix of one place does not make the filter surer than that error allows.
//!
//! Every fix is gated on its squared Mahalanobis distance `d² = νᵀ S⁻¹ ν` against a chi-square
//! threshold, so a misidentified landmark cannot drag the estimate away. Inputs with NaN/∞ are refused
//! and leave the filter untouched; after every step P is symmetrized, its eigenvalues are kept
//! positive and its variances are floored and capped ([`EkfParams`]).

use nalgebra::{Matrix2, Matrix3, Matrix3x2, SMatrix, SVector, Vector2, Vector3};

use super::linalg::{
    all_finite, clamp_eigenvalues2, clamp_eigenvalues3, floor_and_cap_diagonal, symmetrize,
};
use super::{Cov, FilterError, MotionInput, State, StateIndex};
use asterism_model::wrap_angle;

mod bias;
mod params;
#[cfg(test)]
mod tests;

use bias::Bias;
pub use params::EkfParams;

/// What became of a fix given to [`Ekf::update_pose`] or [`Ekf::update_point`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateOutcome {
    /// The fix passed the gate and was fused; `mahalanobis2` is its d² = νᵀ S⁻¹ ν (dimensionless).
    Accepted {
        /// Squared Mahalanobis distance of the innovation.
        mahalanobis2: f64,
    },
    /// The fix failed the gate (d² above the threshold) and was not fused; the state is untouched.
    Gated {
        /// Squared Mahalanobis distance of the innovation.
        mahalanobis2: f64,
    },
    /// The fix could not be used (non-finite input, S not invertible); the state is untouched.
    Rejected(FilterError),
}

impl UpdateOutcome {
    /// True for [`UpdateOutcome::Accepted`].
    pub fn is_accepted(&self) -> bool {
        matches!(self, Self::Accepted { .. })
    }

    /// True for [`UpdateOutcome::Gated`].
    #[cfg(test)]
    pub(crate) fn is_gated(&self) -> bool {
        matches!(self, Self::Gated { .. })
    }
}

/// A measurement linearized at the current estimate: innovation ν, Jacobian H and covariance R.
#[derive(Debug, Clone, Copy)]
struct Linearized<const M: usize> {
    nu: SVector<f64, M>,
    h: SMatrix<f64, M, 3>,
    /// ∂h/∂b: how the fixes' common error (x, y in the map frame) enters the measurement.
    hb: SMatrix<f64, M, 2>,
    r: SMatrix<f64, M, M>,
}

/// The extended Kalman filter of one robot: state X = (x, y, θ) in the map frame and its covariance P.
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf {
    x: State,
    p: Cov,
    params: EkfParams,
    /// The fixes' common error, considered.
    bias: Bias,
}

impl Ekf {
    /// A filter at pose `x0` (m, m, rad; θ is wrapped) with covariance `p0` (conditioned like every P).
    ///
    /// Errors: [`FilterError::InvalidParam`] for bad `params`, [`FilterError::NonFinite`] for NaN/∞.
    pub fn new(x0: State, p0: Cov, params: EkfParams) -> Result<Self, FilterError> {
        params.validate()?;
        let mut ekf = Self {
            x: State::zeros(),
            p: Cov::identity(),
            params,
            bias: Bias::default(),
        };
        ekf.reset(x0, p0)?;
        Ok(ekf)
    }

    /// The current state estimate (x m, y m, θ rad).
    pub fn state(&self) -> State {
        self.x
    }

    /// The current covariance P (m², m·rad, rad²), symmetric positive definite.
    pub fn covariance(&self) -> Cov {
        self.p
    }

    /// The parameters this filter runs with.
    pub fn params(&self) -> &EkfParams {
        &self.params
    }

    /// Replaces the state and covariance (e.g. after a relocalization). θ is wrapped and P conditioned.
    /// A non-finite input is refused and leaves the filter untouched.
    pub fn reset(&mut self, x: State, p: Cov) -> Result<(), FilterError> {
        if !all_finite(&x) {
            return Err(FilterError::NonFinite("state"));
        }
        if !all_finite(&p) {
            return Err(FilterError::NonFinite("covariance"));
        }
        self.x = x;
        self.x[StateIndex::Theta.idx()] = wrap_angle(x[StateIndex::Theta.idx()]);
        self.p = self.condition(&p);
        self.bias.forget();
        Ok(())
    }

    /// Prediction with one odometry increment (eqs. 11, 14, 17–19).
    /// A non-finite input is refused and leaves the filter untouched.
    pub fn predict(&mut self, u: &MotionInput) -> Result<(), FilterError> {
        if !u.is_finite() {
            return Err(FilterError::NonFinite("motion input"));
        }
        let (s, l) = (u.s, u.lateral);
        // φ = θ_{t−1} + ω_t
        let phi = self.x[StateIndex::Theta.idx()] + u.omega;
        let (sin_phi, cos_phi) = phi.sin_cos();
        // the displacement s (cos φ, sin φ) + l (−sin φ, cos φ), and its derivative by φ
        let (dx, dy) = (s * cos_phi - l * sin_phi, s * sin_phi + l * cos_phi);
        // X̄_t = f(X_{t−1}, u_t)   (eq. 11, with the sideways displacement l)
        let x_pred = State::new(
            self.x[StateIndex::X.idx()] + dx,
            self.x[StateIndex::Y.idx()] + dy,
            wrap_angle(phi),
        );
        // A = ∂f/∂X_{t−1}   (eq. 17, with θ_{t−1})
        #[rustfmt::skip]
        let a = Cov::new(
            1.0, 0.0, -dy,
            0.0, 1.0, dx,
            0.0, 0.0, 1.0,
        );
        // B = ∂f/∂u_t   (eq. 18)
        #[rustfmt::skip]
        let b = Matrix3x2::new(
            cos_phi, -dy,
            sin_phi, dx,
            0.0, 1.0,
        );
        let (var_s, var_omega, var_lateral) = self.process_variances(u);
        // Σu = diag(σ_s², σ_ω²)
        let sigma_u = Matrix2::new(var_s, 0.0, 0.0, var_omega);
        // n = unit vector perpendicular to the direction of travel
        let n = Vector3::new(-sin_phi, cos_phi, 0.0);
        // P̄ = A P Aᵀ + B Σu Bᵀ + σ_lat² n nᵀ   (eq. 19)
        let p_pred = a * self.p * a.transpose()
            + b * sigma_u * b.transpose()
            + n * n.transpose() * var_lateral;
        if !all_finite(&x_pred) || !all_finite(&p_pred) {
            return Err(FilterError::NonFinite("predicted state"));
        }
        self.x = x_pred;
        self.p = self.condition(&p_pred);
        self.bias.predict(&a, u, &self.params);
        Ok(())
    }

    /// Fuses a full pose fix `z` (x m, y m, θ rad, map frame) with covariance `r` (m², m·rad, rad²):
    /// `H = I` (eq. 23), eqs. 20–22 in Joseph form, gated at [`EkfParams::gate_pose_chi2`].
    pub fn update_pose(&mut self, z: &Vector3<f64>, r: &Matrix3<f64>) -> UpdateOutcome {
        match self.pose_innovation(z, r) {
            Ok(lin) => self.fuse(&lin, self.params.gate_pose_chi2),
            Err(e) => UpdateOutcome::Rejected(e),
        }
    }

    /// Fuses a pose fix as [`Ekf::update_pose`] whose position also carries an error common to the
    /// fixes of the last metre or so (the camera's calibration residual, the LEDs' survey: the
    /// same while the robot sees the same landmarks from about the same place), of covariance
    /// `bias_cov` (m², map frame x, y); `r` is the rest, independent from fix to fix. The common
    /// error is a considered state (Schmidt–Kalman): it is not estimated, but its covariance and
    /// its cross-covariance with the state are carried, so fix after fix of a standing robot
    /// leaves the filter as unsure of its position as the common error makes it, not surer.
    pub fn update_pose_biased(
        &mut self,
        z: &Vector3<f64>,
        r: &Matrix3<f64>,
        bias_cov: &Matrix2<f64>,
    ) -> UpdateOutcome {
        if !all_finite(bias_cov) {
            return UpdateOutcome::Rejected(FilterError::NonFinite("fix bias covariance"));
        }
        self.bias.set_covariance(bias_cov);
        match self.pose_innovation(z, r) {
            Ok(mut lin) => {
                lin.hb = SMatrix::<f64, 3, 2>::identity();
                self.fuse(&lin, self.params.gate_pose_chi2)
            }
            Err(e) => UpdateOutcome::Rejected(e),
        }
    }

    /// The fixes from now on carry another shared error (the robot sees other landmarks than its
    /// last fixes did): the state's correlation with the old one no longer matters.
    pub fn new_bias(&mut self) {
        self.bias.forget();
    }

    /// Squared Mahalanobis distance `νᵀ S⁻¹ ν` of a pose fix against the current estimate, without
    /// fusing it. `f64::INFINITY` when the inputs are not finite or S is not invertible.
    #[cfg(test)]
    pub(crate) fn mahalanobis2_pose(&self, z: &Vector3<f64>, r: &Matrix3<f64>) -> f64 {
        self.pose_innovation(z, r)
            .ok()
            .and_then(|lin| self.mahalanobis2(&lin))
            .unwrap_or(f64::INFINITY)
    }

    /// Fuses one LED: `landmark_xy` is its position in the map frame (m), `measured_base_xy` the same
    /// LED's horizontal position in the robot base frame (m, from its bearing intersected with the
    /// ceiling), `r` the covariance of that measurement (m²). Measurement model
    /// `h(X) = R(θ)ᵀ (L − p)`; gated at [`EkfParams::gate_point_chi2`].
    pub fn update_point(
        &mut self,
        landmark_xy: &Vector2<f64>,
        measured_base_xy: &Vector2<f64>,
        r: &Matrix2<f64>,
    ) -> UpdateOutcome {
        match self.point_innovation(landmark_xy, measured_base_xy, r) {
            Ok(lin) => self.fuse(&lin, self.params.gate_point_chi2),
            Err(e) => UpdateOutcome::Rejected(e),
        }
    }

    /// (σ_s², σ_ω², σ_lat²) of an input, each raised to its per-metre / per-radian minimum.
    fn process_variances(&self, u: &MotionInput) -> (f64, f64, f64) {
        let p = &self.params;
        let (ds, dw) = (u.s.hypot(u.lateral), u.omega.abs());
        let var_s = u.var_s.max(p.min_var_s_per_m * ds);
        let var_omega = u
            .var_omega
            .max(p.min_var_omega_per_rad * dw + p.min_var_omega_per_m * ds);
        let var_lateral = u.var_lateral.max(p.min_var_lateral_per_m * ds);
        (var_s, var_omega, var_lateral)
    }

    /// ν = z − H X̄ with the angle wrapped, and R conditioned.
    fn pose_innovation(
        &self,
        z: &Vector3<f64>,
        r: &Matrix3<f64>,
    ) -> Result<Linearized<3>, FilterError> {
        if !all_finite(z) {
            return Err(FilterError::NonFinite("pose fix"));
        }
        if !all_finite(r) {
            return Err(FilterError::NonFinite("pose fix covariance"));
        }
        let th = StateIndex::Theta.idx();
        // ν = z − H X̄   (H = I, eq. 23)
        let mut nu = z - self.x;
        nu[th] = wrap_angle(z[th] - self.x[th]);
        let floor = self
            .params
            .min_var_xy_m2
            .min(self.params.min_var_theta_rad2);
        let r = clamp_eigenvalues3(r, floor);
        let (fxy, fth) = (self.params.min_var_xy_m2, self.params.min_var_theta_rad2);
        let r = floor_and_cap_diagonal(&r, &[fxy, fxy, fth], &[f64::INFINITY; 3]);
        Ok(Linearized {
            nu,
            h: Matrix3::identity(),
            hb: SMatrix::zeros(),
            r,
        })
    }

    /// ν = m − h(X̄), H = ∂h/∂X at X̄, and R conditioned, for one LED.
    fn point_innovation(
        &self,
        landmark_xy: &Vector2<f64>,
        measured_base_xy: &Vector2<f64>,
        r: &Matrix2<f64>,
    ) -> Result<Linearized<2>, FilterError> {
        if !all_finite(landmark_xy) {
            return Err(FilterError::NonFinite("landmark position"));
        }
        if !all_finite(measured_base_xy) {
            return Err(FilterError::NonFinite("measured landmark position"));
        }
        if !all_finite(r) {
            return Err(FilterError::NonFinite("landmark measurement covariance"));
        }
        let (sin_t, cos_t) = self.x[StateIndex::Theta.idx()].sin_cos();
        // L − p
        let dx = landmark_xy.x - self.x[StateIndex::X.idx()];
        let dy = landmark_xy.y - self.x[StateIndex::Y.idx()];
        // h(X̄) = R(θ)ᵀ (L − p)
        let h = Vector2::new(cos_t * dx + sin_t * dy, -sin_t * dx + cos_t * dy);
        // H = ∂h/∂X = [[−cos θ, −sin θ, h_y], [sin θ, −cos θ, −h_x]]
        #[rustfmt::skip]
        let jac = SMatrix::<f64, 2, 3>::new(
            -cos_t, -sin_t, h.y,
            sin_t, -cos_t, -h.x,
        );
        // ν = m − h(X̄)
        let nu = measured_base_xy - h;
        let floor = self.params.min_var_xy_m2;
        let r = clamp_eigenvalues2(r, floor);
        let r = floor_and_cap_diagonal(&r, &[floor; 2], &[f64::INFINITY; 2]);
        // The LED's apparent position moves with the fixes' common error as with the robot's.
        let hb = jac.fixed_view::<2, 2>(0, 0).into_owned();
        Ok(Linearized { nu, h: jac, hb, r })
    }

    /// d² = νᵀ S⁻¹ ν for the gate, with S = H P̄ Hᵀ + Hb B Hbᵀ + R: the bias's covariance but
    /// not the state's correlation with it, which would claim the next fix repeats the last
    /// ones' error; when the robot sees its landmarks anew that claim no longer holds, and a gate
    /// that trusted it would refuse good fixes. `None` when S is not invertible.
    fn mahalanobis2<const M: usize>(&self, lin: &Linearized<M>) -> Option<f64> {
        let (h, hb) = (&lin.h, &lin.hb);
        let s =
            symmetrize(&(h * self.p * h.transpose() + lin.r + hb * self.bias.b * hb.transpose()));
        let s_inv = symmetrize(&s.cholesky()?.inverse());
        let d2 = lin.nu.dot(&(s_inv * lin.nu));
        d2.is_finite().then_some(d2)
    }

    /// S⁻¹ = (H P̄ Hᵀ + R + the considered bias's terms, [`Bias::innovation`])⁻¹ through a
    /// Cholesky factorization; `None` when S is not positive definite.
    fn innovation_cov_inverse<const M: usize>(
        &self,
        lin: &Linearized<M>,
    ) -> Option<SMatrix<f64, M, M>> {
        let s = self.innovation_cov(lin);
        // S⁻¹
        let s_inv = symmetrize(&s.cholesky()?.inverse());
        all_finite(&s_inv).then_some(s_inv)
    }

    /// S = H P̄ Hᵀ + R + H C Hbᵀ + Hb Cᵀ Hᵀ + Hb B Hbᵀ, symmetrized.
    fn innovation_cov<const M: usize>(&self, lin: &Linearized<M>) -> SMatrix<f64, M, M> {
        let (h, r) = (&lin.h, &lin.r);
        symmetrize(&(h * self.p * h.transpose() + r + self.bias.innovation(h, &lin.hb)))
    }

    /// Gated EKF update (eqs. 20–22) with innovation ν, Jacobian H and measurement covariance R.
    fn fuse<const M: usize>(&mut self, lin: &Linearized<M>, gate_chi2: f64) -> UpdateOutcome {
        let Linearized { nu, h, hb, r } = *lin;
        let Some(s_inv) = self.innovation_cov_inverse(lin) else {
            return UpdateOutcome::Rejected(FilterError::SingularInnovation);
        };
        let Some(d2) = self.mahalanobis2(lin) else {
            return UpdateOutcome::Rejected(FilterError::SingularInnovation);
        };
        if d2 > gate_chi2 {
            return UpdateOutcome::Gated { mahalanobis2: d2 };
        }
        // K = (P̄ Hᵀ + C Hbᵀ) S⁻¹   (eq. 20, with the considered bias)
        let k = (self.p * h.transpose() + self.bias.c * hb.transpose()) * s_inv;
        // X = X̄ + K ν   (eq. 21)
        let mut x = self.x + k * nu;
        x[StateIndex::Theta.idx()] = wrap_angle(x[StateIndex::Theta.idx()]);
        let p = if self.bias.is_zero() {
            // I − K H
            let i_kh = Cov::identity() - k * h;
            // P = (I − K H) P̄ (I − K H)ᵀ + K R Kᵀ   (eq. 22, Joseph form)
            i_kh * self.p * i_kh.transpose() + k * r * k.transpose()
        } else {
            // P = P̄ − K S Kᵀ (the Schmidt update; the Joseph form has no room for the bias)
            let s = self.innovation_cov(lin);
            symmetrize(&(self.p - k * s * k.transpose()))
        };
        if !all_finite(&x) || !all_finite(&p) {
            return UpdateOutcome::Rejected(FilterError::NonFinite("updated state"));
        }
        self.bias.update(&k, &h, &hb);
        self.x = x;
        self.p = self.condition(&p);
        UpdateOutcome::Accepted { mahalanobis2: d2 }
    }

    /// Keeps P symmetric positive definite with its variances within the configured floors and caps.
    fn condition(&self, p: &Cov) -> Cov {
        let prm = &self.params;
        let (fxy, fth) = (prm.min_var_xy_m2, prm.min_var_theta_rad2);
        let (cxy, cth) = (prm.max_var_xy_m2, prm.max_var_theta_rad2);
        let p = clamp_eigenvalues3(p, fxy.min(fth));
        floor_and_cap_diagonal(&p, &[fxy, fxy, fth], &[cxy, cxy, cth])
    }
}
