//! The error sources of a landmark fix that its solver does not see. The solver propagates only the
//! detections' centroid noise; the errors that dominate on a real robot are common to every LED of a
//! frame and persist from frame to frame:
//!
//! - an angular error common to all bearings — residual mount tilt, the robot's rocking, a residual
//!   principal-point or focal-length error — moves the whole fix by about `d · δ` (d the height of
//!   the LEDs above the camera);
//! - the landmarks' survey error, per LED, averages over the fix's LEDs.
//!
//! A single fix's covariance gets both ([`FixErrors::single`]). The filter fuses fix after fix, and
//! the common part does not average out over the frames that share it, so the covariance the EKF
//! is given multiplies that part by the number of consecutive fixes it is shared by
//! ([`FixErrors::for_filter`]): after that many fixes the filter is exactly as sure of it as one
//! frame makes it, instead of that many times surer.

use nalgebra::Matrix3;

/// Magnitudes of the error sources (`[filter]` settings).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixErrors {
    /// One-σ angular error common to all bearings of a frame, rad.
    pub common_sigma_rad: f64,
    /// One-σ survey error of an LED's map position, per axis, m.
    pub survey_sigma_m: f64,
    /// Consecutive fixes a common error is shared by (≥ 1).
    pub correlated_fixes: f64,
}

impl FixErrors {
    /// The covariance of one fix: the solver's `cov` from `leds` LEDs `height_m` above the camera,
    /// with the common and survey errors added to its position block.
    pub fn single(&self, cov: &Matrix3<f64>, height_m: f64, leds: usize) -> Matrix3<f64> {
        self.with(cov, height_m, leds, 1.0)
    }

    /// The covariance to fuse the fix with: as [`FixErrors::single`] with the common part counted
    /// [`FixErrors::correlated_fixes`] times.
    pub fn for_filter(&self, cov: &Matrix3<f64>, height_m: f64, leds: usize) -> Matrix3<f64> {
        self.with(cov, height_m, leds, self.correlated_fixes.max(1.0))
    }

    fn with(
        &self,
        cov: &Matrix3<f64>,
        height_m: f64,
        leds: usize,
        common_factor: f64,
    ) -> Matrix3<f64> {
        let d = height_m.max(0.0);
        let common = (d * self.common_sigma_rad).powi(2) * common_factor;
        let survey = self.survey_sigma_m.powi(2) / leds.max(1) as f64;
        let mut out = *cov;
        out[(0, 0)] += common + survey;
        out[(1, 1)] += common + survey;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_checked_additions_to_the_position_block() {
        let e = FixErrors {
            common_sigma_rad: 0.002,
            survey_sigma_m: 0.004,
            correlated_fixes: 10.0,
        };
        let cov = Matrix3::from_diagonal(&nalgebra::Vector3::new(1e-6, 2e-6, 3e-6));
        // 2.5 m above the camera: (2.5 · 0.002)² = 2.5e-5; survey 0.004² / 4 LEDs = 4e-6.
        let one = e.single(&cov, 2.5, 4);
        assert!((one[(0, 0)] - (1e-6 + 2.5e-5 + 4e-6)).abs() < 1e-15);
        assert!((one[(1, 1)] - (2e-6 + 2.5e-5 + 4e-6)).abs() < 1e-15);
        assert_eq!(
            one[(2, 2)],
            3e-6,
            "the heading is left as the solver has it"
        );
        let fused = e.for_filter(&cov, 2.5, 4);
        assert!((fused[(0, 0)] - (1e-6 + 2.5e-4 + 4e-6)).abs() < 1e-15);
    }
}
