//! The fixes' common error as a considered state of the [`super::Ekf`] (Schmidt–Kalman).
//!
//! A fix's position error has a part that repeats from frame to frame: the camera's calibration
//! residual moves every fix of the same landmarks seen from about the same place by the same
//! amount, and so does the landmarks' survey error. Fused as if independent, a standing robot's
//! thousand fixes would make the filter a thousand times surer of a position they all share the
//! same error in. So the error is carried as a bias `b` (x, y in the map frame, m) that every fix
//! contains (`z = X + [b; 0] + w`), with covariance `B`, and the state's cross-covariance with it
//! `C = E[δX bᵀ]`. `b` itself is never estimated (it cannot be told from the pose by fixes alone):
//!
//! - innovation: `S = H P Hᵀ + H C Hbᵀ + Hb Cᵀ Hᵀ + Hb B Hbᵀ + R`;
//! - gain `K = (P Hᵀ + C Hbᵀ) S⁻¹`; `P ← P − K S Kᵀ`; `C ← C − K (H C + Hb B)`; `B` stays;
//! - prediction: `C ← A C φ`, with `φ = exp(−d / L − |ω| / Θ)` for a drive of `d` metres and a
//!   turn of `ω`: the robot moving on, the landmarks it sees sit elsewhere in the image and their
//!   error is another one (`L`, `Θ` in [`super::EkfParams`]).
//!
//! - gate: `d² = νᵀ S_g⁻¹ ν` with `S_g = H P Hᵀ + Hb B Hbᵀ + R`, without the correlation terms,
//!   which claim the next fix repeats the last ones' error: when the robot sees its landmarks
//!   anew it does not, and a gate that held it to the old error would refuse good fixes (and
//!   relocalize a robot nobody moved).
//!
//! `B` is each fix's own common covariance (set before the fix is fused): the frames of one stretch
//! share one error, of the size the newest frame says. With `C = 0` and `B = 0` every formula is
//! the plain EKF's.

use nalgebra::{Matrix2, Matrix3, Matrix3x2, SMatrix};

use super::{EkfParams, MotionInput};

/// The considered bias: its covariance and the state's cross-covariance with it.
///
/// The cross-covariance is kept normalized, with the bias in units of its own σ
/// (`C = Cε B^½`, `B^½` the symmetric square root): when the next fix says the shared error is
/// larger or smaller, the state's correlation with it is kept and `C` scales with it, so the joint
/// covariance of state and bias stays positive semi-definite however `B` changes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Bias {
    /// B, m² (map frame x, y).
    pub b: Matrix2<f64>,
    /// B^½, m.
    root: Matrix2<f64>,
    /// Its pseudo-inverse (directions without bias carry no correlation), 1/m.
    root_pinv: Matrix2<f64>,
    /// Cε = C B^-½ (m, rad).
    normalized: Matrix3x2<f64>,
    /// C = E[e bᵀ] with e = X − X̂ (m², rad·m).
    pub c: Matrix3x2<f64>,
}

impl Default for Bias {
    fn default() -> Self {
        Self {
            b: Matrix2::zeros(),
            root: Matrix2::zeros(),
            root_pinv: Matrix2::zeros(),
            normalized: Matrix3x2::zeros(),
            c: Matrix3x2::zeros(),
        }
    }
}

impl Bias {
    /// Whether no bias is carried (the plain EKF).
    pub fn is_zero(&self) -> bool {
        self.b == Matrix2::zeros() && self.c == Matrix3x2::zeros()
    }

    /// A new state not drawn from the fixes (a reset, an operator's pose): nothing shared with
    /// the bias.
    pub fn forget(&mut self) {
        self.normalized = Matrix3x2::zeros();
        self.c = Matrix3x2::zeros();
    }

    /// The bias's covariance from now on (symmetrized; negative directions dropped), the state's
    /// correlation with it kept.
    pub(crate) fn set_covariance(&mut self, b: &Matrix2<f64>) {
        if *b == Matrix2::zeros() {
            (self.b, self.root, self.root_pinv) = (*b, *b, *b);
            self.c = Matrix3x2::zeros();
            return;
        }
        let e = ((b + b.transpose()) * 0.5).symmetric_eigen();
        let v = e.eigenvectors;
        let var = e.eigenvalues.map(|x| x.max(0.0));
        self.b = v * Matrix2::from_diagonal(&var) * v.transpose();
        let sd = var.map(f64::sqrt);
        let largest = sd.amax();
        let inv = sd.map(|x| {
            if x > 1e-9 * largest && x > 0.0 {
                1.0 / x
            } else {
                0.0
            }
        });
        self.root = v * Matrix2::from_diagonal(&sd) * v.transpose();
        self.root_pinv = v * Matrix2::from_diagonal(&inv) * v.transpose();
        self.c = self.normalized * self.root;
    }

    /// The bias's share of an innovation's covariance: `H C Hbᵀ + Hb Cᵀ Hᵀ + Hb B Hbᵀ`.
    pub(crate) fn innovation<const M: usize>(
        &self,
        h: &SMatrix<f64, M, 3>,
        hb: &SMatrix<f64, M, 2>,
    ) -> SMatrix<f64, M, M> {
        let hchb = h * self.c * hb.transpose();
        hchb + hchb.transpose() + hb * self.b * hb.transpose()
    }

    /// After a fused measurement with gain `k`: `C ← C − K (H C + Hb B)`.
    pub fn update<const M: usize>(
        &mut self,
        k: &SMatrix<f64, 3, M>,
        h: &SMatrix<f64, M, 3>,
        hb: &SMatrix<f64, M, 2>,
    ) {
        if self.is_zero() {
            return;
        }
        self.c -= k * (h * self.c + hb * self.b);
        self.normalize();
    }

    /// After a prediction with Jacobian `a` for the motion `u`: `C ← A C φ`.
    pub fn predict(&mut self, a: &Matrix3<f64>, u: &MotionInput, params: &EkfParams) {
        if self.c == Matrix3x2::zeros() {
            return;
        }
        let d = u.s.hypot(u.lateral).abs();
        let phi =
            (-d / params.bias_correlation_m - u.omega.abs() / params.bias_correlation_rad).exp();
        self.c = a * self.c * phi;
        self.normalize();
    }

    /// Cε = C B^-½.
    fn normalize(&mut self) {
        self.normalized = self.c * self.root_pinv;
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix2, Matrix3, Vector3};

    use crate::filter::{Ekf, EkfParams, MotionInput, UpdateOutcome};

    /// ρ² (independent) and β² (shared) of every fix, m² and rad².
    const RHO2: f64 = 0.01 * 0.01;
    const BETA2: f64 = 0.02 * 0.02;

    fn standing() -> Ekf {
        let p0 = Matrix3::from_diagonal(&Vector3::new(1e4, 1e4, 1.0));
        Ekf::new(Vector3::zeros(), p0, EkfParams::default()).unwrap()
    }

    fn fuse(ekf: &mut Ekf, z: Vector3<f64>, biased: bool) {
        let r = Matrix3::identity() * RHO2;
        let b = Matrix2::identity() * BETA2;
        let out = if biased {
            ekf.update_pose_biased(&z, &r, &b)
        } else {
            let mut full = r;
            let mut xy = full.fixed_view_mut::<2, 2>(0, 0);
            xy += b;
            ekf.update_pose(&z, &full)
        };
        assert!(matches!(out, UpdateOutcome::Accepted { .. }), "{out:?}");
    }

    fn drive(ekf: &mut Ekf, s: f64) {
        let u = MotionInput {
            s,
            omega: 0.0,
            lateral: 0.0,
            var_s: 1e-12,
            var_omega: 1e-12,
            var_lateral: 1e-12,
        };
        ekf.predict(&u).unwrap();
    }

    #[test]
    fn a_standing_robot_stays_as_unsure_as_the_error_its_fixes_share() {
        // From no knowledge, N fixes z = x + b + w of one place: the estimate is their mean, whose
        // error is b + mean(w), of variance β² + ρ²/N. Counted as independent, they would claim
        // (β² + ρ²)/N.
        let (mut biased, mut plain) = (standing(), standing());
        let n = 100;
        let mut sum = 0.0;
        for k in 0..n {
            let zx = 0.003 * ((k * 7 % 11) as f64 - 5.0);
            sum += zx;
            fuse(&mut biased, Vector3::new(zx, 0.0, 0.0), true);
            fuse(&mut plain, Vector3::new(zx, 0.0, 0.0), false);
        }
        let want = BETA2 + RHO2 / n as f64;
        let got = biased.covariance()[(0, 0)];
        assert!((got - want).abs() < 1e-3 * want, "{got} vs {want}");
        let claimed = plain.covariance()[(0, 0)];
        assert!((claimed - (BETA2 + RHO2) / n as f64).abs() < 1e-3 * claimed);
        // The estimate is the plain mean of the fixes all the same.
        assert!((biased.state().x - sum / n as f64).abs() < 1e-9);
        // Heading has no shared error: both average it down.
        assert!((biased.covariance()[(2, 2)] - RHO2 / n as f64).abs() < 1e-3 * RHO2 / n as f64);
    }

    #[test]
    fn the_second_fix_of_one_place_halves_only_the_independent_part() {
        // Hand-worked: after the first fix P ≈ β² + ρ², C ≈ −β²; the second has S = 2ρ², K = ½,
        // P = β² + ρ²/2.
        let mut ekf = standing();
        fuse(&mut ekf, Vector3::zeros(), true);
        let p1 = ekf.covariance()[(0, 0)];
        assert!((p1 - (BETA2 + RHO2)).abs() < 1e-6 * p1);
        fuse(&mut ekf, Vector3::new(0.01, 0.0, 0.0), true);
        assert!((ekf.covariance()[(0, 0)] - (BETA2 + RHO2 / 2.0)).abs() < 1e-6 * BETA2);
        assert!((ekf.state().x - 0.005).abs() < 1e-6);
    }

    #[test]
    fn driving_on_makes_the_shared_error_another_one() {
        let mut ekf = standing();
        for _ in 0..50 {
            fuse(&mut ekf, Vector3::zeros(), true);
        }
        let stuck = ekf.covariance()[(0, 0)];
        // 20 correlation lengths later the fixes' error has nothing to do with the state's: the
        // next fix averages with the estimate as an independent one would.
        drive(&mut ekf, 20.0);
        let before = ekf.covariance()[(0, 0)];
        fuse(&mut ekf, Vector3::new(20.0, 0.0, 0.0), true);
        let after = ekf.covariance()[(0, 0)];
        let independent = before * (BETA2 + RHO2) / (before + BETA2 + RHO2);
        assert!(
            (after - independent).abs() < 1e-6 * independent,
            "{after} vs {independent}"
        );
        // Standing, the same fix would have left the filter where it was.
        assert!((stuck - (BETA2 + RHO2 / 50.0)).abs() < 1e-3 * stuck);
    }

    #[test]
    fn a_reset_forgets_what_the_state_shared_with_the_fixes() {
        let mut ekf = standing();
        fuse(&mut ekf, Vector3::zeros(), true);
        ekf.reset(Vector3::zeros(), Matrix3::identity() * 1e4)
            .unwrap();
        // As from scratch: the first fix gives β² + ρ² again.
        fuse(&mut ekf, Vector3::zeros(), true);
        let p = ekf.covariance()[(0, 0)];
        assert!((p - (BETA2 + RHO2)).abs() < 1e-6 * p);
    }

    #[test]
    fn a_smaller_shared_error_keeps_state_and_bias_jointly_possible() {
        // Twenty fixes with a 2 cm shared error, then one that says it is 2 mm: the state's
        // cross-covariance with the bias shrinks with it, so [[P, C], [Cᵀ, B]] stays positive
        // semi-definite (C kept at −β² against B = β²/100 would not be).
        let mut ekf = standing();
        for _ in 0..20 {
            fuse(&mut ekf, Vector3::zeros(), true);
        }
        let r = Matrix3::identity() * RHO2;
        let small = Matrix2::identity() * (BETA2 / 100.0);
        let out = ekf.update_pose_biased(&Vector3::zeros(), &r, &small);
        assert!(matches!(out, UpdateOutcome::Accepted { .. }));
        let mut joint = nalgebra::Matrix5::<f64>::zeros();
        joint
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&ekf.covariance());
        joint.fixed_view_mut::<3, 2>(0, 3).copy_from(&ekf.bias.c);
        joint
            .fixed_view_mut::<2, 3>(3, 0)
            .copy_from(&ekf.bias.c.transpose());
        joint.fixed_view_mut::<2, 2>(3, 3).copy_from(&ekf.bias.b);
        let lowest = joint.symmetric_eigenvalues().min();
        assert!(lowest > -1e-12, "joint covariance not PSD: {lowest}");
        // Still as unsure as the larger shared error made it: that error is in the estimate.
        assert!(ekf.covariance()[(0, 0)] > BETA2 / 100.0);
    }

    #[test]
    fn the_gate_does_not_hold_a_new_shared_error_against_the_old_one() {
        // Fifty fixes at 0, then one 5 cm off (2.5 σ of the shared error: the robot sees its
        // landmarks anew). Correlated with the old error the filter would expect it within
        // ≈ ρ = 1 cm (d² ≈ 24, beyond the 3-dof gate of 16.3); the gate counts the shared error's
        // covariance without that correlation: d² = 0.05² / (P + B + R) ≈ 2.8, taken.
        let mut ekf = standing();
        for _ in 0..50 {
            fuse(&mut ekf, Vector3::zeros(), true);
        }
        let r = Matrix3::identity() * RHO2;
        let b = Matrix2::identity() * BETA2;
        let z = Vector3::new(0.05, 0.0, 0.0);
        let want = 0.05f64.powi(2) / (ekf.covariance()[(0, 0)] + BETA2 + RHO2);
        match ekf.update_pose_biased(&z, &r, &b) {
            UpdateOutcome::Accepted { mahalanobis2 } => {
                assert!(
                    (mahalanobis2 - want).abs() < 1e-6,
                    "{mahalanobis2} vs {want}"
                )
            }
            other => panic!("{other:?}"),
        }
    }
}
