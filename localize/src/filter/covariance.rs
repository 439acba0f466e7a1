//! Checks of a covariance that comes from outside (an edge's odometry, an operator's pose): the
//! one rule set both the edge link and the REST API apply.

use nalgebra::Matrix3;

/// Why a 3×3 covariance over (x, y, θ) was refused; the message is the rule, for people.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CovarianceError {
    /// Not nine values.
    #[error("must have 9 values (3×3 row-major), found {0}")]
    Length(usize),
    /// A NaN or an infinity.
    #[error("must hold finite numbers")]
    NonFinite,
    /// A negative variance on the diagonal.
    #[error("diagonal (variances) must be ≥ 0")]
    NegativeVariance,
    /// A variance larger than [`MAX_VARIANCE`]: no estimate at all, which the filter would have
    /// to replace by something of its own.
    #[error("variances must be ≤ 1e6 (σ of 1 km or 1000 rad); leave the estimate out instead")]
    TooLarge,
    /// Not symmetric within 1e-9 of its largest entry.
    #[error("must be symmetric")]
    Asymmetric,
    /// An eigenvalue below −1e-9 of its largest entry.
    #[error("must be positive semi-definite")]
    Indefinite,
}

/// Largest accepted variance (m² or rad²).
pub const MAX_VARIANCE: f64 = 1e6;

/// Parses a 9-value row-major covariance (m², m·rad, rad²) and checks it: finite, non-negative
/// variances, symmetric and positive semi-definite within 1e-9 relative to its largest entry.
pub fn check_covariance(values: &[f64]) -> Result<Matrix3<f64>, CovarianceError> {
    if values.len() != 9 {
        return Err(CovarianceError::Length(values.len()));
    }
    if values.iter().any(|c| !c.is_finite()) {
        return Err(CovarianceError::NonFinite);
    }
    let m = Matrix3::from_row_slice(values);
    if (0..3).any(|i| m[(i, i)] < 0.0) {
        return Err(CovarianceError::NegativeVariance);
    }
    if (0..3).any(|i| m[(i, i)] > MAX_VARIANCE) {
        return Err(CovarianceError::TooLarge);
    }
    let scale = m.abs().max().max(1e-12);
    if (m - m.transpose()).abs().max() > 1e-9 * scale {
        return Err(CovarianceError::Asymmetric);
    }
    if m.symmetric_eigenvalues().min() < -1e-9 * scale {
        return Err(CovarianceError::Indefinite);
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_rule_has_its_error() {
        let ok = [1.0, 0.1, 0.0, 0.1, 2.0, 0.0, 0.0, 0.0, 0.5];
        let m = check_covariance(&ok).unwrap();
        assert_eq!(m[(0, 1)], 0.1);
        assert_eq!(m[(2, 2)], 0.5);
        assert_eq!(check_covariance(&ok[..8]), Err(CovarianceError::Length(8)));
        let mut v = ok;
        v[4] = f64::NAN;
        assert_eq!(check_covariance(&v), Err(CovarianceError::NonFinite));
        let mut v = ok;
        v[8] = -0.1;
        assert_eq!(check_covariance(&v), Err(CovarianceError::NegativeVariance));
        let mut v = ok;
        v[1] = 0.2;
        assert_eq!(check_covariance(&v), Err(CovarianceError::Asymmetric));
        // Variances 1 and 1 with a correlation beyond ±1: eigenvalues 3 and −1.
        let v = [1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert_eq!(check_covariance(&v), Err(CovarianceError::Indefinite));
        assert_eq!(
            CovarianceError::Length(3).to_string(),
            "must have 9 values (3×3 row-major), found 3"
        );
    }

    #[test]
    fn a_variance_of_1e300_is_refused_not_replaced() {
        let mut v = [0.0; 9];
        v[0] = 1e300;
        v[4] = 1.0;
        v[8] = 1.0;
        assert_eq!(check_covariance(&v), Err(CovarianceError::TooLarge));
        v[0] = MAX_VARIANCE;
        assert!(check_covariance(&v).is_ok());
    }
}
