//! How well a robot is localized: a tracking status for people and the VDA 5050
//! `localizationScore` / `deviationRange` figures for fleet managers.

use super::Cov;

/// Whether a robot's pose can be trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TrackingStatus {
    /// The filter has no pose yet.
    Uninitialized,
    /// Landmark fixes are arriving and being accepted.
    Tracking,
    /// No recent accepted fix: the pose comes from odometry since the last one.
    DeadReckoning,
    /// The pose is too uncertain, or too old, to be used.
    Lost,
}

impl TrackingStatus {
    /// The status as a stable snake_case string for APIs and logs.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Uninitialized => "uninitialized",
            Self::Tracking => "tracking",
            Self::DeadReckoning => "dead_reckoning",
            Self::Lost => "lost",
        }
    }
}

/// Thresholds for [`StatusPolicy::classify`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusPolicy {
    /// A robot is tracking while its last accepted fix is at most this old, s. Default 2.0.
    pub tracking_max_fix_age_s: f64,
    /// A robot is lost once its last accepted fix is older than this, s. Default 120.0.
    pub lost_fix_age_s: f64,
    /// A robot is lost once its position standard deviation ([`position_std_m`]) exceeds this, m.
    /// Default 1.0.
    pub lost_position_std_m: f64,
}

impl Default for StatusPolicy {
    fn default() -> Self {
        Self {
            tracking_max_fix_age_s: 2.0,
            lost_fix_age_s: 120.0,
            lost_position_std_m: 1.0,
        }
    }
}

impl StatusPolicy {
    /// Classifies a robot's localization and says why.
    ///
    /// `initialized`: whether the filter has a pose; `last_fix_age_s`: seconds since the last
    /// *accepted* fix (`None`: none since initialization; a negative age from clock skew counts as 0,
    /// NaN as `None`); `cov`: the filter's covariance. The order of the checks is: uninitialized,
    /// covariance not finite, position too uncertain, fix too old, fix recent.
    pub fn classify(
        &self,
        initialized: bool,
        last_fix_age_s: Option<f64>,
        cov: &Cov,
    ) -> (TrackingStatus, &'static str) {
        if !initialized {
            return (TrackingStatus::Uninitialized, "no pose yet");
        }
        let std_m = position_std_m(cov);
        if !std_m.is_finite() {
            return (TrackingStatus::Lost, "covariance is not finite");
        }
        if std_m > self.lost_position_std_m {
            return (TrackingStatus::Lost, "position uncertainty above the limit");
        }
        match last_fix_age_s.filter(|a| !a.is_nan()).map(|a| a.max(0.0)) {
            None => (TrackingStatus::DeadReckoning, "no landmark fix yet"),
            Some(age) if age > self.lost_fix_age_s => {
                (TrackingStatus::Lost, "no landmark fix for too long")
            }
            Some(age) if age <= self.tracking_max_fix_age_s => {
                (TrackingStatus::Tracking, "recent landmark fix")
            }
            Some(_) => (TrackingStatus::DeadReckoning, "no recent landmark fix"),
        }
    }
}

/// Length scale of [`localization_score`], m.
pub(crate) const SCORE_LENGTH_SCALE_M: f64 = 0.05;

/// Position standard deviation, m: the square root of the largest eigenvalue of the xy block of `cov`
/// (the semi-major axis of the 1σ error ellipse). NaN when `cov` is not finite.
pub(crate) fn position_std_m(cov: &Cov) -> f64 {
    let (a, b, c) = (cov[(0, 0)], 0.5 * (cov[(0, 1)] + cov[(1, 0)]), cov[(1, 1)]);
    if !(a.is_finite() && b.is_finite() && c.is_finite()) {
        return f64::NAN;
    }
    // λ_max = (a + c)/2 + √(((a − c)/2)² + b²)
    let lambda_max = 0.5 * (a + c) + (0.5 * (a - c)).hypot(b);
    lambda_max.max(0.0).sqrt()
}

/// VDA 5050 `localizationScore` in [0, 1]: `exp(−σ / 0.05 m)` with σ = [`position_std_m`], so 1 for a
/// perfectly known position, 0.37 at σ = 5 cm, 0.14 at 10 cm, ~0 beyond 30 cm. 0 when `cov` is not
/// finite.
pub fn localization_score(cov: &Cov) -> f64 {
    let std_m = position_std_m(cov);
    if std_m.is_finite() {
        (-std_m / SCORE_LENGTH_SCALE_M).exp()
    } else {
        0.0
    }
}

/// VDA 5050 `deviationRange`, m: twice [`position_std_m`] (the 2σ semi-major axis).
/// Infinity when `cov` is not finite, so callers should leave the optional field out then.
pub fn deviation_range_m(cov: &Cov) -> f64 {
    let std_m = position_std_m(cov);
    if std_m.is_finite() {
        2.0 * std_m
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn cov_xy(a: f64, b: f64, c: f64) -> Cov {
        Cov::new(a, b, 0.0, b, c, 0.0, 0.0, 0.0, 0.01)
    }

    #[test]
    fn strings_are_stable() {
        let all = [
            (TrackingStatus::Uninitialized, "uninitialized"),
            (TrackingStatus::Tracking, "tracking"),
            (TrackingStatus::DeadReckoning, "dead_reckoning"),
            (TrackingStatus::Lost, "lost"),
        ];
        for (status, s) in all {
            assert_eq!(status.as_str(), s);
        }
    }

    #[test]
    fn classify_cases() {
        let pol = StatusPolicy::default();
        let good = cov_xy(0.01, 0.0, 0.01);
        let use_ = |init, age, cov: &Cov| pol.classify(init, age, cov).0;
        assert_eq!(use_(false, Some(0.1), &good), TrackingStatus::Uninitialized);
        assert_eq!(use_(true, Some(0.5), &good), TrackingStatus::Tracking);
        assert_eq!(use_(true, Some(2.0), &good), TrackingStatus::Tracking);
        assert_eq!(use_(true, Some(-3.0), &good), TrackingStatus::Tracking);
        assert_eq!(use_(true, Some(2.5), &good), TrackingStatus::DeadReckoning);
        assert_eq!(use_(true, None, &good), TrackingStatus::DeadReckoning);
        assert_eq!(
            use_(true, Some(f64::NAN), &good),
            TrackingStatus::DeadReckoning
        );
        assert_eq!(
            use_(true, Some(120.0), &good),
            TrackingStatus::DeadReckoning
        );
        assert_eq!(use_(true, Some(120.5), &good), TrackingStatus::Lost);
        assert_eq!(use_(true, Some(f64::INFINITY), &good), TrackingStatus::Lost);
        // σ = √1.21 = 1.1 m > 1 m, even with a fresh fix
        assert_eq!(
            use_(true, Some(0.1), &cov_xy(1.21, 0.0, 0.1)),
            TrackingStatus::Lost
        );
        let mut nan = good;
        nan[(0, 1)] = f64::NAN;
        assert_eq!(use_(true, Some(0.1), &nan), TrackingStatus::Lost);
        assert_eq!(
            pol.classify(true, Some(0.1), &cov_xy(1.21, 0.0, 0.1)).1,
            "position uncertainty above the limit"
        );
    }

    #[test]
    fn position_std_uses_largest_eigenvalue() {
        // [[0.05, 0.03], [0.03, 0.05]] has eigenvalues 0.08 and 0.02
        let cov = cov_xy(0.05, 0.03, 0.05);
        assert!((position_std_m(&cov) - 0.08_f64.sqrt()).abs() < 1e-12);
        assert!((deviation_range_m(&cov) - 2.0 * 0.08_f64.sqrt()).abs() < 1e-12);
        let diag = Cov::from_diagonal(&Vector3::new(0.0004, 0.0001, 1.0));
        assert!((position_std_m(&diag) - 0.02).abs() < 1e-12);
    }

    #[test]
    fn score_decreases_with_uncertainty() {
        let zero = Cov::zeros();
        assert_eq!(localization_score(&zero), 1.0);
        // σ = 5 cm → e⁻¹
        let five_cm = cov_xy(0.0025, 0.0, 0.0);
        assert!((localization_score(&five_cm) - (-1.0_f64).exp()).abs() < 1e-12);
        let mut nan = zero;
        nan[(1, 1)] = f64::NAN;
        assert_eq!(localization_score(&nan), 0.0);
        assert_eq!(deviation_range_m(&nan), f64::INFINITY);
    }
}
