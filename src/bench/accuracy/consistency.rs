//! Whether the server's covariances tell the truth: the normalized estimation error squared
//! (NEES, `eᵀ P⁻¹ e` over x, y, θ) of the landmark fixes and of the EKF pose against the
//! simulator's truth. For a consistent estimator the NEES is χ² with 3 degrees of freedom, so the
//! mean of N of them lies, 95 % of the time, within `[χ²₀.₀₂₅(3N), χ²₀.₉₇₅(3N)] / N` (for
//! independent samples; consecutive frames are correlated, so the band is a lower bound on the
//! spread a consistent filter shows).

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// Degrees of freedom of a pose error (x, y, θ).
const DOF: f64 = 3.0;
/// The standard normal's 97.5 % quantile.
const Z_975: f64 = 1.959_963_984_540_054;

/// The mean NEES of a run and its 95 % band.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Nees {
    /// Samples.
    pub n: usize,
    /// Mean NEES (3 for a consistent estimator).
    pub mean: f64,
    /// The 95 % band of the mean for `n` independent samples: [low, high].
    pub band: [f64; 2],
}

impl Nees {
    /// Whether the mean lies inside its band.
    pub fn consistent(&self) -> bool {
        self.mean >= self.band[0] && self.mean <= self.band[1]
    }

    /// The NEES of estimates against the truth; samples whose covariance is singular are left
    /// out. `None` without any sample.
    pub fn of(
        samples: impl IntoIterator<Item = (Vector3<f64>, Matrix3<f64>, Vector3<f64>)>,
    ) -> Option<Self> {
        let values: Vec<f64> = samples
            .into_iter()
            .filter_map(|(est, cov, truth)| nees(&est, &cov, &truth))
            .collect();
        if values.is_empty() {
            return None;
        }
        let n = values.len();
        let k = DOF * n as f64;
        Some(Self {
            n,
            mean: values.iter().sum::<f64>() / n as f64,
            band: [
                chi2_quantile(k, -Z_975) / n as f64,
                chi2_quantile(k, Z_975) / n as f64,
            ],
        })
    }
}

/// How large the position errors of a run are against what their covariances predict (the target's
/// "fix error within 1.3× of what its covariance predicts"): the RMS position error
/// `√(mean ‖e_xy‖²)` against `√(mean (P_xx + P_yy))`, the RMS error an estimator whose covariances
/// are honest shows. Their ratio is 1 for honest covariances, above 1 for overconfident ones.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorVsCovariance {
    /// Samples.
    pub n: usize,
    /// RMS position error against the truth, m.
    pub rms_m: f64,
    /// RMS position error the covariances predict, m.
    pub predicted_m: f64,
    /// `rms_m / predicted_m`.
    pub ratio: f64,
}

impl ErrorVsCovariance {
    /// The figures of estimates against the truth; samples with a non-finite or negative position
    /// variance are left out. `None` without any sample or with a zero predicted error.
    pub fn of(
        samples: impl IntoIterator<Item = (Vector3<f64>, Matrix3<f64>, Vector3<f64>)>,
    ) -> Option<Self> {
        let (mut n, mut e2, mut p2) = (0usize, 0.0, 0.0);
        for (est, cov, truth) in samples {
            let trace = cov[(0, 0)] + cov[(1, 1)];
            if !trace.is_finite() || trace < 0.0 {
                continue;
            }
            n += 1;
            e2 += (truth.x - est.x).powi(2) + (truth.y - est.y).powi(2);
            p2 += trace;
        }
        if n == 0 || p2 <= 0.0 {
            return None;
        }
        let (rms_m, predicted_m) = ((e2 / n as f64).sqrt(), (p2 / n as f64).sqrt());
        Some(Self {
            n,
            rms_m,
            predicted_m,
            ratio: rms_m / predicted_m,
        })
    }

    /// Whether the error is within `factor` of the prediction, either way
    /// (`1/factor ≤ ratio ≤ factor`): too pessimistic a covariance is as untrue as too confident a one.
    pub fn within(&self, factor: f64) -> bool {
        self.ratio <= factor && self.ratio >= 1.0 / factor
    }
}

/// `eᵀ P⁻¹ e` with `e = truth − est` (θ wrapped); `None` when `P` is not positive definite.
pub fn nees(est: &Vector3<f64>, cov: &Matrix3<f64>, truth: &Vector3<f64>) -> Option<f64> {
    let mut e = truth - est;
    e.z = asterism_model::wrap_angle(e.z);
    let chol = cov.cholesky()?;
    let v = (e.transpose() * chol.solve(&e))[(0, 0)];
    v.is_finite().then_some(v)
}

/// The quantile of χ²(k) at the standard-normal quantile `z`, by Wilson and Hilferty's cube-root
/// approximation (relative error below 1e-3 from k = 10 on).
pub fn chi2_quantile(k: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nees_of_a_hand_checked_error() {
        // e = (0.02, −0.01, 0.03) against P = diag(1e-4, 1e-4, 9e-4): 4 + 1 + 1 = 6.
        let p = Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 9e-4));
        let v = nees(
            &Vector3::new(1.0, 2.0, 3.1),
            &p,
            &Vector3::new(1.02, 1.99, 3.13),
        )
        .unwrap();
        assert!((v - 6.0).abs() < 1e-9, "{v}");
        // θ wraps: 3.13 against −3.13 is 0.0232 rad apart, not 6.26.
        let v = nees(
            &Vector3::new(0.0, 0.0, 3.13),
            &p,
            &Vector3::new(0.0, 0.0, -3.13),
        )
        .unwrap();
        let d = 2.0 * std::f64::consts::PI - 6.26;
        assert!((v - d * d / 9e-4).abs() < 1e-6, "{v}");
        assert!(nees(&Vector3::zeros(), &Matrix3::zeros(), &Vector3::zeros()).is_none());
    }

    #[test]
    fn error_against_covariance_by_hand() {
        // Errors (3, 4) cm and (0, 0): RMS 5/√2 cm; P = diag(1, 1.5) cm² twice: predicted √2.5 cm.
        let p = Matrix3::from_diagonal(&Vector3::new(1e-4, 1.5e-4, 1e-4));
        let at = |x: f64, y: f64| (Vector3::zeros(), p, Vector3::new(x, y, 0.3));
        let r = ErrorVsCovariance::of([at(0.03, 0.04), at(0.0, 0.0)]).unwrap();
        assert_eq!(r.n, 2);
        assert!((r.rms_m - 0.05 / 2f64.sqrt()).abs() < 1e-12, "{r:?}");
        assert!((r.predicted_m - 2.5e-4f64.sqrt()).abs() < 1e-12, "{r:?}");
        assert!((r.ratio - 2.236).abs() < 1e-3 && !r.within(1.3));
        let honest = ErrorVsCovariance { ratio: 1.2, ..r };
        let pessimistic = ErrorVsCovariance { ratio: 0.7, ..r };
        assert!(honest.within(1.3) && !pessimistic.within(1.3));
        assert!(
            ErrorVsCovariance::of([(Vector3::zeros(), Matrix3::zeros(), Vector3::zeros())])
                .is_none()
        );
    }

    #[test]
    fn chi2_quantiles_match_the_tables() {
        // χ²₀.₉₇₅(30) = 46.979, χ²₀.₀₂₅(30) = 16.791; χ²₀.₉₇₅(300) = 349.874.
        assert!((chi2_quantile(30.0, Z_975) - 46.979).abs() < 0.05);
        assert!((chi2_quantile(30.0, -Z_975) - 16.791).abs() < 0.05);
        assert!((chi2_quantile(300.0, Z_975) - 349.874).abs() < 0.1);
    }

    #[test]
    fn a_mean_of_three_is_consistent_and_the_band_narrows_with_samples() {
        let p = Matrix3::identity();
        let unit = |x: f64| (Vector3::zeros(), p, Vector3::new(x, 0.0, 0.0));
        // Errors of √3 give NEES 3 each.
        let n = Nees::of((0..100).map(|_| unit(3f64.sqrt()))).unwrap();
        assert!((n.mean - 3.0).abs() < 1e-12 && n.consistent(), "{n:?}");
        let few = Nees::of((0..10).map(|_| unit(3f64.sqrt()))).unwrap();
        assert!(few.band[1] - few.band[0] > n.band[1] - n.band[0]);
        // Errors ten times the claimed σ are inconsistent.
        assert!(!Nees::of((0..100).map(|_| unit(10.0))).unwrap().consistent());
    }
}
