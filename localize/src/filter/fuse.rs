//! Two odometry sources measuring one increment: wheels predict, visual odometry measures.
//!
//! When a robot sends both wheel and visual odometry, each gives the same control input
//! u = (s, ω) of eq. 11 over the same interval, with its own noise. The increment does not depend on
//! the filter's state, so the two combine exactly as a Kalman update on u alone: the wheels' u is the
//! prior, the visual u the measurement, H = I:
//!
//! ```text
//! K = Σw (Σw + Σv)⁻¹,   u = uw + K (uv − uw),   Σ = (I − K) Σw
//! ```
//!
//! [`MotionInput`] keeps s, ω and the sideways displacement l uncorrelated, so this is three scalar
//! updates: `K_s = σ²_s,w / (σ²_s,w + σ²_s,v)` and so on. The gate below looks at s and ω only:
//! wheels measure almost no sideways motion and say so with a tiny variance, so l would gate out
//! every visual step of a robot that skids a little, which is what fusing it is for.
//!
//! The two disagree when one source is wrong (a wheel slipping on a wet floor; visual odometry under
//! a flickering lamp). The squared Mahalanobis distance of the difference,
//! `d² = Δs² / (σ²_s,w + σ²_s,v) + Δω² / (σ²_ω,w + σ²_ω,v)`, is χ² with two degrees of freedom when both
//! are right. Above the gate the filter cannot tell which one is wrong, so it keeps the wheels' u and
//! widens its variances by the squared differences, covering both hypotheses instead of believing
//! either with confidence.

use super::motion::MotionInput;

/// χ²(2) at 99.9 %: the default gate on the squared Mahalanobis distance of the two increments.
pub const DEFAULT_FUSION_GATE: f64 = 13.82;

/// What happened when two increments were combined.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FusionOutcome {
    /// Consistent: the result is the Kalman combination.
    Fused {
        /// Squared Mahalanobis distance between the two increments.
        mahalanobis2: f64,
    },
    /// Inconsistent: the prior is kept with its variances widened by the disagreement.
    Disagreed {
        /// Squared Mahalanobis distance between the two increments (above the gate).
        mahalanobis2: f64,
    },
}

/// One scalar Kalman update: the prior (value, variance) measured by (value, variance).
fn scalar_update(prior: f64, var_prior: f64, meas: f64, var_meas: f64) -> (f64, f64) {
    // K = P / (P + R)
    let k = var_prior / (var_prior + var_meas);
    // x = x̄ + K (z − x̄),  P = (1 − K) P̄
    (prior + k * (meas - prior), (1.0 - k) * var_prior)
}

impl MotionInput {
    /// Combines this increment (the prior, from the predicting source) with `measured`, an
    /// independent measurement of the same increment, gated at `gate` on the squared Mahalanobis
    /// distance (see the module documentation). Both inputs must be finite with positive variances,
    /// as [`MotionInput::from_odometry_with`] makes them.
    pub fn fuse(&self, measured: &MotionInput, gate: f64) -> (MotionInput, FusionOutcome) {
        let ds = measured.s - self.s;
        let dw = asterism_model::wrap_angle(measured.omega - self.omega);
        // d² = Δs² / (σ²_s,w + σ²_s,v) + Δω² / (σ²_ω,w + σ²_ω,v)
        let mahalanobis2 = ds * ds / (self.var_s + measured.var_s)
            + dw * dw / (self.var_omega + measured.var_omega);
        if mahalanobis2.is_nan() || mahalanobis2 > gate {
            let widened = MotionInput {
                var_s: self.var_s + ds * ds,
                var_omega: self.var_omega + dw * dw,
                ..*self
            };
            return (widened, FusionOutcome::Disagreed { mahalanobis2 });
        }
        let (s, var_s) = scalar_update(self.s, self.var_s, self.s + ds, measured.var_s);
        let (omega, var_omega) = scalar_update(
            self.omega,
            self.var_omega,
            self.omega + dw,
            measured.var_omega,
        );
        let (lateral, var_lateral) = scalar_update(
            self.lateral,
            self.var_lateral,
            measured.lateral,
            measured.var_lateral,
        );
        let fused = MotionInput {
            s,
            omega: asterism_model::wrap_angle(omega),
            lateral,
            var_s,
            var_omega,
            var_lateral,
        };
        (fused, FusionOutcome::Fused { mahalanobis2 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn equal_variances_average_by_hand() {
        let w = input(0.10, 0.02, 1e-4, 4e-4, 2e-4);
        let v = input(0.12, 0.00, 1e-4, 4e-4, 2e-4);
        let (u, outcome) = w.fuse(&v, DEFAULT_FUSION_GATE);
        // K = ½ everywhere: s = 0.11, ω = 0.01, every variance halves.
        assert!((u.s - 0.11).abs() < 1e-15, "{u:?}");
        assert!((u.omega - 0.01).abs() < 1e-15, "{u:?}");
        assert!((u.var_s - 5e-5).abs() < 1e-18);
        assert!((u.var_omega - 2e-4).abs() < 1e-18);
        assert!((u.var_lateral - 1e-4).abs() < 1e-18);
        // d² = 0.02² / 2e-4 + 0.02² / 8e-4 = 2 + 0.5
        let FusionOutcome::Fused { mahalanobis2 } = outcome else {
            panic!("{outcome:?}")
        };
        assert!((mahalanobis2 - 2.5).abs() < 1e-12);
    }

    #[test]
    fn the_confident_source_dominates() {
        // Wheels σ_s = 3 cm, vision σ_s = 1 cm: K = 9e-4 / 1e-3 = 0.9.
        let w = input(0.50, 0.0, 9e-4, 1e-4, 1e-4);
        let v = input(0.46, 0.0, 1e-4, 1e-4, 1e-4);
        let (u, _) = w.fuse(&v, DEFAULT_FUSION_GATE);
        assert!((u.s - 0.464).abs() < 1e-12, "{u:?}");
        assert!((u.var_s - 9e-5).abs() < 1e-15, "{u:?}");
    }

    #[test]
    fn headings_combine_across_pi() {
        let w = input(0.0, 3.1, 1e-2, 1e-2, 1e-4);
        let v = input(0.0, -3.1, 1e-2, 1e-2, 1e-4);
        let (u, _) = w.fuse(&v, DEFAULT_FUSION_GATE);
        // halfway between 3.1 and −3.1 the short way round is π
        assert!(
            (u.omega.abs() - std::f64::consts::PI).abs() < 1e-12,
            "{u:?}"
        );
    }

    #[test]
    fn disagreement_keeps_the_prior_and_widens_it() {
        let w = input(0.10, 0.0, 1e-6, 1e-6, 1e-6);
        let v = input(0.30, 0.1, 1e-6, 1e-6, 1e-6);
        let (u, outcome) = w.fuse(&v, DEFAULT_FUSION_GATE);
        assert!(matches!(outcome, FusionOutcome::Disagreed { .. }));
        assert_eq!((u.s, u.omega), (0.10, 0.0));
        // σ² grows by the squared differences: 0.2² and 0.1²
        assert!((u.var_s - (1e-6 + 0.04)).abs() < 1e-12);
        assert!((u.var_omega - (1e-6 + 0.01)).abs() < 1e-12);
    }
}
