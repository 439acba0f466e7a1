//! Recovery from a kidnapped robot (picked up and moved, or an estimate gone badly wrong).
//!
//! The main filter gates fixes that disagree with its estimate, which protects it from a
//! misidentified landmark but also makes it ignore the truth after a kidnap. The [`Relocalizer`] keeps
//! a *shadow hypothesis* for that case:
//!
//! 1. The first fix the main filter gates seeds a shadow [`Ekf`] at that fix, with the fix's
//!    covariance. This fix counts as the first consistent one.
//! 2. Every odometry increment given to the main filter is also given to the shadow
//!    ([`Relocalizer::predict`]), so the shadow follows the robot from where the fixes say it is.
//! 3. Every further gated fix is offered to the shadow ([`Relocalizer::on_gated_fix`]). If the shadow's
//!    own gate accepts it, it is fused and the count of consistent fixes grows; if the shadow gates it
//!    too, the fixes disagree with each other and the shadow is re-seeded from this newest fix (count 1).
//! 4. When the count reaches [`RelocalizerParams::consistent_fixes`], `on_gated_fix` returns the
//!    shadow's (state, covariance) and clears itself; the caller resets the main filter to it.
//! 5. A fix the main filter accepts means the main estimate is fine: the caller calls
//!    [`Relocalizer::on_accepted_fix`], which drops the shadow. The shadow is also dropped when the
//!    robot travels more than [`RelocalizerParams::max_travel_between_fixes_m`] without a consistent
//!    fix, since its covariance would by then have grown wide enough to accept unrelated outliers.
//!
//! Fixes the main filter *rejects* (non-finite, singular) are not evidence either way and are not
//! given to the relocalizer.

use nalgebra::{Matrix3, Vector3};

use super::{Cov, Ekf, EkfParams, FilterError, MotionInput, State, UpdateOutcome};

/// Tuning of a [`Relocalizer`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelocalizerParams {
    /// Consecutive mutually consistent gated fixes (the seed included) needed before the shadow
    /// replaces the main estimate; at least 2. Default 3.
    pub consistent_fixes: usize,
    /// Distance the robot may travel between two consistent fixes before the shadow is dropped, m.
    /// Default 5.0.
    pub max_travel_between_fixes_m: f64,
}

impl Default for RelocalizerParams {
    fn default() -> Self {
        Self {
            consistent_fixes: 3,
            max_travel_between_fixes_m: 5.0,
        }
    }
}

impl RelocalizerParams {
    /// Checks the fields; the error names the first one out of range.
    pub fn validate(&self) -> Result<(), FilterError> {
        if self.consistent_fixes < 2 {
            return Err(FilterError::InvalidParam("consistent_fixes"));
        }
        let travel = self.max_travel_between_fixes_m;
        if !(travel.is_finite() && travel > 0.0) {
            return Err(FilterError::InvalidParam("max_travel_between_fixes_m"));
        }
        Ok(())
    }
}

/// The shadow hypothesis and its evidence.
#[derive(Debug, Clone, PartialEq)]
struct Shadow {
    ekf: Ekf,
    consistent: usize,
    travel_since_fix_m: f64,
}

/// Shadow-hypothesis relocalization for one robot; see the module documentation.
#[derive(Debug, Clone, PartialEq)]
pub struct Relocalizer {
    params: RelocalizerParams,
    ekf_params: EkfParams,
    shadow: Option<Shadow>,
}

impl Relocalizer {
    /// A relocalizer whose shadow filters run with `ekf_params` (use the main filter's).
    pub fn new(params: RelocalizerParams, ekf_params: EkfParams) -> Result<Self, FilterError> {
        params.validate()?;
        ekf_params.validate()?;
        Ok(Self {
            params,
            ekf_params,
            shadow: None,
        })
    }

    /// Predicts the shadow, if any, with the increment that was given to the main filter.
    pub fn predict(&mut self, u: &MotionInput) {
        let Some(shadow) = self.shadow.as_mut() else {
            return;
        };
        if shadow.ekf.predict(u).is_err() {
            // The main filter refuses the same input; nothing to follow.
            return;
        }
        shadow.travel_since_fix_m += u.s.hypot(u.lateral);
        if shadow.travel_since_fix_m > self.params.max_travel_between_fixes_m {
            self.shadow = None;
        }
    }

    /// The main filter accepted a fix: its estimate is consistent, so any shadow is dropped.
    pub fn on_accepted_fix(&mut self) {
        self.shadow = None;
    }

    /// The main filter gated the pose fix `z` (m, m, rad; map frame) with covariance `r`.
    /// Returns the shadow's (state, covariance) once enough consecutive gated fixes agree with it;
    /// the caller should then [`Ekf::reset`] the main filter to it.
    pub fn on_gated_fix(&mut self, z: &Vector3<f64>, r: &Matrix3<f64>) -> Option<(State, Cov)> {
        let Some(shadow) = self.shadow.as_mut() else {
            self.seed(z, r);
            return None;
        };
        match shadow.ekf.update_pose(z, r) {
            UpdateOutcome::Accepted { .. } => {
                shadow.consistent += 1;
                shadow.travel_since_fix_m = 0.0;
                if shadow.consistent >= self.params.consistent_fixes {
                    let found = (shadow.ekf.state(), shadow.ekf.covariance());
                    self.shadow = None;
                    return Some(found);
                }
                None
            }
            UpdateOutcome::Gated { .. } => {
                self.seed(z, r);
                None
            }
            UpdateOutcome::Rejected(_) => None,
        }
    }

    /// Drops the shadow (e.g. after the caller reset the main filter by other means).
    pub fn clear(&mut self) {
        self.shadow = None;
    }

    /// Number of consecutive consistent gated fixes behind the current shadow (0 without one).
    pub fn consistent_fixes(&self) -> usize {
        self.shadow.as_ref().map_or(0, |s| s.consistent)
    }

    /// The shadow filter, when a hypothesis is being tested.
    pub fn shadow(&self) -> Option<&Ekf> {
        self.shadow.as_ref().map(|s| &s.ekf)
    }

    /// Starts a new hypothesis at the fix; a fix that cannot seed a filter (non-finite) clears it.
    fn seed(&mut self, z: &Vector3<f64>, r: &Matrix3<f64>) {
        self.shadow = Ekf::new(*z, *r, self.ekf_params).ok().map(|ekf| Shadow {
            ekf,
            consistent: 1,
            travel_since_fix_m: 0.0,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fix_cov() -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(
            0.03_f64.powi(2),
            0.03_f64.powi(2),
            0.02_f64.powi(2),
        ))
    }

    fn still() -> MotionInput {
        MotionInput {
            s: 0.0,
            omega: 0.0,
            lateral: 0.0,
            var_s: 0.0,
            var_omega: 0.0,
            var_lateral: 0.0,
        }
    }

    fn relocalizer() -> Relocalizer {
        Relocalizer::new(RelocalizerParams::default(), EkfParams::default()).unwrap()
    }

    #[test]
    fn three_consistent_fixes_give_the_shadow_estimate() {
        let mut rl = relocalizer();
        let r = fix_cov();
        assert_eq!(rl.on_gated_fix(&Vector3::new(5.0, 5.0, 0.1), &r), None);
        assert_eq!(rl.consistent_fixes(), 1);
        rl.predict(&still());
        assert_eq!(rl.on_gated_fix(&Vector3::new(5.01, 4.99, 0.1), &r), None);
        assert_eq!(rl.consistent_fixes(), 2);
        let (x, p) = rl.on_gated_fix(&Vector3::new(4.99, 5.0, 0.11), &r).unwrap();
        assert!((x - Vector3::new(5.0, 5.0, 0.1033)).norm() < 0.01, "{x}");
        // three fixes fused: variances about a third of one fix's
        assert!(p[(0, 0)] < 0.5 * r[(0, 0)], "{p}");
        assert!(rl.shadow().is_none());
    }

    #[test]
    fn disagreeing_fix_reseeds_and_accepted_fix_clears() {
        let mut rl = relocalizer();
        let r = fix_cov();
        rl.on_gated_fix(&Vector3::new(5.0, 5.0, 0.1), &r);
        rl.on_gated_fix(&Vector3::new(5.0, 5.0, 0.1), &r);
        assert_eq!(rl.consistent_fixes(), 2);
        // 2 m away from the shadow: a new hypothesis starts there
        assert_eq!(rl.on_gated_fix(&Vector3::new(7.0, 5.0, 0.1), &r), None);
        assert_eq!(rl.consistent_fixes(), 1);
        assert!((rl.shadow().unwrap().state().x - 7.0).abs() < 1e-12);
        rl.on_accepted_fix();
        assert_eq!(rl.consistent_fixes(), 0);
        assert!(rl.shadow().is_none());
    }

    #[test]
    fn shadow_is_dropped_after_travelling_too_far_without_a_fix() {
        let mut rl = relocalizer();
        rl.on_gated_fix(&Vector3::new(0.0, 0.0, 0.0), &fix_cov());
        let step = MotionInput { s: 1.0, ..still() };
        for _ in 0..5 {
            rl.predict(&step);
        }
        assert!(rl.shadow().is_some(), "5 m is still within the limit");
        rl.predict(&step);
        assert!(rl.shadow().is_none());
    }

    #[test]
    fn non_finite_fix_neither_seeds_nor_counts() {
        let mut rl = relocalizer();
        let r = fix_cov();
        rl.on_gated_fix(&Vector3::new(f64::NAN, 0.0, 0.0), &r);
        assert!(rl.shadow().is_none());
        rl.on_gated_fix(&Vector3::new(1.0, 0.0, 0.0), &r);
        rl.on_gated_fix(&Vector3::new(1.0, f64::INFINITY, 0.0), &r);
        assert_eq!(rl.consistent_fixes(), 1);
    }

    #[test]
    fn params_are_validated() {
        let bad = RelocalizerParams {
            consistent_fixes: 1,
            ..Default::default()
        };
        assert_eq!(
            Relocalizer::new(bad, EkfParams::default()),
            Err(FilterError::InvalidParam("consistent_fixes"))
        );
    }
}
