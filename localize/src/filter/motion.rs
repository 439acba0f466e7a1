//! Odometry readings and the control input u = (s, ω) of the motion model (eq. 11).
//!
//! # From two cumulative odometry poses to u and its noise
//!
//! Wheel (or visual) odometry reports a *cumulative* pose `o = (x, y, θ)` in its own odom frame with a
//! cumulative covariance `Σ`. The odom frame differs from the map frame by an unknown rigid motion, so
//! only the increment between two readings `o_p → o_c` is used, in quantities that do not depend on
//! that frame:
//!
//! * `ω = wrap(θ_c − θ_p)`, the heading change (rad);
//! * `d = (x_c − x_p, y_c − y_p)` and `s = d · t` (m), the component of `d` along the direction of
//!   travel of eq. 11, `t = (cos ψ, sin ψ)` with `ψ = θ_p + ω`: the least-squares `s` of the model
//!   (negative when driving backwards). Not `|d|`: a source that jitters from reading to reading
//!   (visual odometry does, by a few millimetres, its errors cancelling in the cumulative pose) would
//!   add the jitter's magnitude to every step — creeping forward while standing or turning in
//!   place — where the projection's error averages out;
//! * `l = d · n` (m), the sideways component, `n = (−sin ψ, cos ψ)`: so `d = s t + l n` exactly.
//!   A differential-drive robot's wheels give almost none (the chord of an arc), but a
//!   holonomic base, a skidding one, or visual odometry measuring a camera whose forward is not
//!   the robot's does move sideways, and the prediction must not drop that motion.
//!
//! The increment's noise `Q` is what the odometry added between the two readings. If the odometry
//! propagates its covariance with the same model, `Σ_c = F Σ_p Fᵀ + Q` with `F` the Jacobian of
//! eq. 17 evaluated in the odom frame (`ψ = θ_p + ω`):
//!
//! ```text
//! F = | 1  0  −s sin ψ − l cos ψ |        Q = Σ_c − F Σ_p Fᵀ
//!     | 0  1   s cos ψ − l sin ψ |
//!     | 0  0   1                 |
//! ```
//!
//! Subtracting `F Σ_p Fᵀ` rather than `Σ_p` matters: the plain difference `Σ_c − Σ_p` also contains the
//! growth of the position variance caused by the *accumulated* heading variance, which is not noise
//! of this step and would make the filter's covariance grow without bound. For a source that does not
//! propagate (a constant covariance, common in practice) and for a step without travel (`s = 0`) the
//! two are the same. `Q` is symmetrized and its negative eigenvalues are clamped to zero (a reset or
//! re-estimated odometry covariance can shrink).
//!
//! `Q` is then re-expressed in the direction of travel: with `t = (cos ψ, sin ψ)` and
//! `n = (−sin ψ, cos ψ)`, the model's noise for `Σu = diag(σ_s², σ_ω²)` plus a sideways variance
//! `σ_lat²` along `n` is, in the (t, n, θ) frame,
//!
//! ```text
//! | σ_s² + l² σ_ω²   −l s σ_ω²          −l σ_ω² |
//! | −l s σ_ω²        s² σ_ω² + σ_lat²    s σ_ω² |
//! | −l σ_ω²          s σ_ω²              σ_ω²   |
//! ```
//!
//! so matching the diagonal gives `σ_s² = max(tᵀ Q_xy t − l² σ_ω², 0)`, `σ_ω² = Q_θθ` and
//! `σ_lat² = max(nᵀ Q_xy n − s² σ_ω², 0)`. Correlations are dropped. Each variance is then raised to
//! its floor in [`MotionParams`] so that later algebra never meets an exact zero.

use nalgebra::{Matrix3, Vector2};

use super::FilterError;
use super::linalg::{all_finite, clamp_eigenvalues3, symmetrize};
use asterism_model::wrap_angle;

/// A cumulative odometry pose in the robot's odom frame with its cumulative covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomReading {
    /// Position along the odom frame's x axis, m.
    pub x: f64,
    /// Position along the odom frame's y axis, m.
    pub y: f64,
    /// Heading, counter-clockwise from the odom frame's x axis, rad (need not be wrapped).
    pub theta: f64,
    /// Covariance of (x, y, θ), m², m·rad, rad²; cumulative since the odometry started.
    pub cov: Matrix3<f64>,
}

impl OdomReading {
    /// True when the pose and its covariance contain no NaN or infinity.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite() && all_finite(&self.cov)
    }
}

/// Floors and limits used when turning two [`OdomReading`]s into a [`MotionInput`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionParams {
    /// Smallest variance of the travelled distance s, m². Default 1e-10 (σ = 10 µm).
    pub min_var_s_m2: f64,
    /// Smallest variance of the heading change ω, rad². Default 1e-10 (σ = 10 µrad).
    pub min_var_omega_rad2: f64,
    /// Smallest sideways variance, m². Default 1e-10 (σ = 10 µm).
    pub min_var_lateral_m2: f64,
    /// Largest distance between two consecutive readings, m; a larger step is refused as an odometry
    /// reset. Default 5.0.
    pub max_step_m: f64,
}

impl Default for MotionParams {
    fn default() -> Self {
        Self {
            min_var_s_m2: 1e-10,
            min_var_omega_rad2: 1e-10,
            min_var_lateral_m2: 1e-10,
            max_step_m: 5.0,
        }
    }
}

/// The control input u = (s, ω) of eq. 11 with its noise, and the sideways displacement l: the robot
/// first turns by ω, then travels s along its new heading and l to the left of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionInput {
    /// Signed travelled distance, m (negative when driving backwards).
    pub s: f64,
    /// Heading change, rad (wrapped to (−π, π]).
    pub omega: f64,
    /// Sideways displacement, m, to the left of the new heading (zero for a robot that cannot
    /// move sideways).
    pub lateral: f64,
    /// Variance of s, m².
    pub var_s: f64,
    /// Variance of ω, rad².
    pub var_omega: f64,
    /// Variance of the sideways displacement (perpendicular to the direction of travel), m².
    pub var_lateral: f64,
}

impl MotionInput {
    /// The increment between two cumulative odometry readings, with [`MotionParams::default`].
    /// See the module documentation for the derivation.
    #[cfg(test)]
    pub(crate) fn from_odometry(
        prev: &OdomReading,
        cur: &OdomReading,
    ) -> Result<Self, FilterError> {
        Self::from_odometry_with(prev, cur, &MotionParams::default())
    }

    /// The increment between two cumulative odometry readings (`prev` then `cur`, same odom frame).
    ///
    /// Errors: [`FilterError::NonFinite`] for a reading with NaN/∞, [`FilterError::StepTooLarge`]
    /// when the readings are more than `params.max_step_m` apart.
    pub fn from_odometry_with(
        prev: &OdomReading,
        cur: &OdomReading,
        params: &MotionParams,
    ) -> Result<Self, FilterError> {
        if !prev.is_finite() {
            return Err(FilterError::NonFinite("previous odometry reading"));
        }
        if !cur.is_finite() {
            return Err(FilterError::NonFinite("current odometry reading"));
        }
        // d = p_c − p_p (odom frame)
        let d = Vector2::new(cur.x - prev.x, cur.y - prev.y);
        let distance = d.norm();
        if distance > params.max_step_m {
            return Err(FilterError::StepTooLarge {
                distance_m: distance,
                limit_m: params.max_step_m,
            });
        }
        // ω = wrap(θ_c − θ_p)
        let omega = wrap_angle(cur.theta - prev.theta);
        // ψ = θ_p + ω, the direction of travel in the odom frame under eq. 11
        let psi = prev.theta + omega;
        let (sin_psi, cos_psi) = psi.sin_cos();
        let t = Vector2::new(cos_psi, sin_psi);
        let n = Vector2::new(-sin_psi, cos_psi);
        // s = d · t,  l = d · n
        let (s, lateral) = (d.dot(&t), d.dot(&n));
        let q = increment_noise(&prev.cov, &cur.cov, &d);
        let q_xy = q.fixed_view::<2, 2>(0, 0).into_owned();
        // σ_ω² = Q_θθ
        let var_omega = q[(2, 2)];
        // σ_s² = tᵀ Q_xy t − l² σ_ω²
        let var_s = t.dot(&(q_xy * t)) - lateral * lateral * var_omega;
        // σ_lat² = nᵀ Q_xy n − s² σ_ω²
        let var_lateral = n.dot(&(q_xy * n)) - s * s * var_omega;
        Ok(Self {
            s,
            omega,
            lateral,
            var_s: var_s.max(params.min_var_s_m2),
            var_omega: var_omega.max(params.min_var_omega_rad2),
            var_lateral: var_lateral.max(params.min_var_lateral_m2),
        })
    }

    /// True when every field is finite.
    pub fn is_finite(&self) -> bool {
        [
            self.s,
            self.omega,
            self.lateral,
            self.var_s,
            self.var_omega,
            self.var_lateral,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// `Q = Σ_c − F Σ_p Fᵀ` for the displacement `d` (odom frame, m), symmetrized, negative
/// eigenvalues clamped to zero.
fn increment_noise(
    cov_prev: &Matrix3<f64>,
    cov_cur: &Matrix3<f64>,
    d: &Vector2<f64>,
) -> Matrix3<f64> {
    // F = ∂f/∂X in the odom frame (eq. 17 with d = s t + l n: −s sin ψ − l cos ψ = −d_y, and
    // s cos ψ − l sin ψ = d_x)
    #[rustfmt::skip]
    let f = Matrix3::new(
        1.0, 0.0, -d.y,
        0.0, 1.0, d.x,
        0.0, 0.0, 1.0,
    );
    // Q = Σ_c − F Σ_p Fᵀ
    let q = symmetrize(cov_cur) - f * symmetrize(cov_prev) * f.transpose();
    clamp_eigenvalues3(&q, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn reading(x: f64, y: f64, theta: f64, cov: Matrix3<f64>) -> OdomReading {
        OdomReading { x, y, theta, cov }
    }

    fn diag(a: f64, b: f64, c: f64) -> Matrix3<f64> {
        Matrix3::from_diagonal(&nalgebra::Vector3::new(a, b, c))
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn forward_step_with_propagated_covariance() {
        let prev = reading(0.0, 0.0, 0.0, diag(0.01, 0.01, 0.001));
        let cur = reading(1.0, 0.0, 0.0, diag(0.02, 0.05, 0.003));
        let u = MotionInput::from_odometry(&prev, &cur).unwrap();
        assert_eq!((u.s, u.omega), (1.0, 0.0));
        // ψ = 0, F = [[1,0,0],[0,1,1],[0,0,1]]:
        // F Σp Fᵀ = [[0.01,0,0],[0,0.011,0.001],[0,0.001,0.001]]
        // Q = [[0.01,0,0],[0,0.039,−0.001],[0,−0.001,0.002]]
        assert!(close(u.var_s, 0.01), "{u:?}");
        assert!(close(u.var_omega, 0.002), "{u:?}");
        // σ_lat² = 0.039 − 1² · 0.002
        assert!(close(u.var_lateral, 0.037), "{u:?}");
    }

    #[test]
    fn backward_step_is_negative() {
        // facing +y, moving to −y
        let prev = reading(1.0, 1.0, FRAC_PI_2, diag(0.0, 0.0, 0.0));
        let cur = reading(1.0, 0.5, FRAC_PI_2, diag(0.004, 0.001, 0.0));
        let u = MotionInput::from_odometry(&prev, &cur).unwrap();
        assert!(close(u.s, -0.5), "{u:?}");
        assert_eq!(u.omega, 0.0);
        // ψ = π/2: t = (0, 1), n = (−1, 0); σ_s² = Q_yy, σ_lat² = Q_xx
        assert!(close(u.var_s, 0.001), "{u:?}");
        assert!(close(u.var_lateral, 0.004), "{u:?}");
        assert_eq!(u.var_omega, MotionParams::default().min_var_omega_rad2);
    }

    #[test]
    fn turning_step_and_wrap_across_pi() {
        let zero = Matrix3::zeros();
        let u = MotionInput::from_odometry(
            &reading(0.0, 0.0, 0.0, zero),
            &reading(0.5, 0.5, FRAC_PI_2, zero),
        )
        .unwrap();
        // eq. 11 travels along the new heading π/2: the least-squares s is d's y component, 0.5
        assert!(close(u.s, 0.5), "{u:?}");
        assert!(close(u.omega, FRAC_PI_2));
        // 3.0 → −3.0 is a left turn of 2π − 6
        let u = MotionInput::from_odometry(
            &reading(2.0, 2.0, 3.0, zero),
            &reading(2.0, 2.0, -3.0, zero),
        )
        .unwrap();
        assert_eq!(u.s, 0.0);
        assert!(close(u.omega, 2.0 * PI - 6.0), "{u:?}");
    }

    #[test]
    fn a_sideways_step_is_kept_as_lateral_motion() {
        // Facing +y, moving 0.3 m to −x (the robot's left) while turning 0.1 rad: d = s t + l n.
        let prev = reading(1.0, 1.0, FRAC_PI_2, diag(0.0, 0.0, 0.0));
        let cur = reading(0.7, 1.0, FRAC_PI_2 + 0.1, diag(0.002, 0.003, 0.001));
        let u = MotionInput::from_odometry(&prev, &cur).unwrap();
        let psi = FRAC_PI_2 + 0.1;
        let (t, n) = ((psi.cos(), psi.sin()), (-psi.sin(), psi.cos()));
        assert!(close(u.s * t.0 + u.lateral * n.0, -0.3), "{u:?}");
        assert!(close(u.s * t.1 + u.lateral * n.1, 0.0), "{u:?}");
        assert!(u.lateral > 0.29 && u.s.abs() < 0.04, "{u:?}");
        // σ_s² = tᵀ Q t − l² σ_ω² (Σ_p = 0, so Q = Σ_c)
        let q_tt = 0.002 * t.0 * t.0 + 0.003 * t.1 * t.1;
        assert!(
            close(u.var_s, (q_tt - u.lateral.powi(2) * 0.001).max(1e-10)),
            "{u:?}"
        );
    }

    #[test]
    fn jitter_does_not_creep_forward() {
        // Standing still, the readings jitter by ±2 mm around the same point: |d| would add 2 mm per
        // step; the projection on the heading adds +2 then −2.
        let zero = Matrix3::zeros();
        let a = reading(1.0, 1.0, 0.0, zero);
        let b = reading(1.002, 1.001, 0.0, zero);
        let there = MotionInput::from_odometry(&a, &b).unwrap().s;
        let back = MotionInput::from_odometry(&b, &a).unwrap().s;
        assert!(close(there, 0.002) && close(back, -0.002), "{there} {back}");
    }

    #[test]
    fn shrinking_covariance_is_clamped_to_floors() {
        let prev = reading(0.0, 0.0, 0.0, diag(0.5, 0.5, 0.5));
        let cur = reading(0.1, 0.0, 0.0, diag(0.1, 0.1, 0.1));
        let p = MotionParams::default();
        let u = MotionInput::from_odometry(&prev, &cur).unwrap();
        assert_eq!(u.var_s, p.min_var_s_m2);
        assert_eq!(u.var_omega, p.min_var_omega_rad2);
        assert_eq!(u.var_lateral, p.min_var_lateral_m2);
    }

    #[test]
    fn refuses_non_finite_and_reset_odometry() {
        let zero = Matrix3::zeros();
        let ok = reading(0.0, 0.0, 0.0, zero);
        let nan = reading(f64::NAN, 0.0, 0.0, zero);
        let mut bad_cov = zero;
        bad_cov[(1, 2)] = f64::INFINITY;
        assert!(matches!(
            MotionInput::from_odometry(&nan, &ok),
            Err(FilterError::NonFinite(_))
        ));
        assert!(matches!(
            MotionInput::from_odometry(&ok, &reading(0.0, 0.0, 0.0, bad_cov)),
            Err(FilterError::NonFinite(_))
        ));
        let jump = reading(6.0, 0.0, 0.0, zero);
        assert!(matches!(
            MotionInput::from_odometry(&ok, &jump),
            Err(FilterError::StepTooLarge { .. })
        ));
    }
}
