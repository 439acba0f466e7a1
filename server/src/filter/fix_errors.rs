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
//!
//! The magnitudes are server-wide (`[filter]`), and per robot and per map where they are known
//! better there: a robot declares its calibration residual and how it rocks in its hello
//! ([`DeclaredErrors`], [`FixErrors::for_robot`]), a map document its survey error
//! ([`FixErrors::with_survey`]). Rocking is a tilt of its own, added to the calibration error and
//! shared by the frames within its correlation time.

use nalgebra::Matrix3;

/// Magnitudes of the error sources (`[filter]` settings, refined per robot and per map).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixErrors {
    /// One-σ angular error common to all bearings of a frame, rad.
    pub common_sigma_rad: f64,
    /// One-σ survey error of an LED's map position, per axis, m.
    pub survey_sigma_m: f64,
    /// Consecutive fixes a common error is shared by (≥ 1).
    pub correlated_fixes: f64,
    /// One-σ tilt from the robot rocking, rad (0 when none is declared).
    pub rocking_sigma_rad: f64,
    /// Consecutive fixes one rocking tilt is shared by (≥ 1).
    pub rocking_fixes: f64,
}

/// What a robot declares about its bearings (the hello's `BearingErrors`, checked): each field 0
/// when not declared.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DeclaredErrors {
    /// One-σ residual calibration error, rad; replaces the server's common σ when > 0.
    pub calibration_sigma_rad: f64,
    /// One-σ tilt from rocking, rad, per axis.
    pub rocking_sigma_rad: f64,
    /// Correlation time of the rocking, s.
    pub rocking_time_constant_s: f64,
}

impl FixErrors {
    /// The magnitudes for a robot that declared `d` and streams at `frame_rate_hz` (frames within
    /// the rocking's correlation time share its tilt: `max(1, τ · rate)` fixes).
    pub fn for_robot(&self, d: &DeclaredErrors, frame_rate_hz: f64) -> Self {
        let mut out = *self;
        if d.calibration_sigma_rad > 0.0 {
            out.common_sigma_rad = d.calibration_sigma_rad;
        }
        out.rocking_sigma_rad = d.rocking_sigma_rad.max(0.0);
        out.rocking_fixes = (d.rocking_time_constant_s * frame_rate_hz).max(1.0);
        out
    }

    /// The magnitudes with a map's own survey σ (m) when it declares one.
    pub fn with_survey(&self, survey_sigma_m: Option<f64>) -> Self {
        Self {
            survey_sigma_m: survey_sigma_m.unwrap_or(self.survey_sigma_m),
            ..*self
        }
    }

    /// The covariance of one fix: the solver's `cov` from `leds` LEDs `height_m` above the camera,
    /// with the common and survey errors added to its position block.
    pub fn single(&self, cov: &Matrix3<f64>, height_m: f64, leds: usize) -> Matrix3<f64> {
        self.with(cov, height_m, leds, (1.0, 1.0))
    }

    /// The covariance to fuse the fix with: as [`FixErrors::single`] with the common part counted
    /// [`FixErrors::correlated_fixes`] times.
    pub fn for_filter(&self, cov: &Matrix3<f64>, height_m: f64, leds: usize) -> Matrix3<f64> {
        let factors = (self.correlated_fixes.max(1.0), self.rocking_fixes.max(1.0));
        self.with(cov, height_m, leds, factors)
    }

    fn with(
        &self,
        cov: &Matrix3<f64>,
        height_m: f64,
        leds: usize,
        (common_factor, rocking_factor): (f64, f64),
    ) -> Matrix3<f64> {
        let d = height_m.max(0.0);
        let common = (d * self.common_sigma_rad).powi(2) * common_factor
            + (d * self.rocking_sigma_rad).powi(2) * rocking_factor;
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
            rocking_sigma_rad: 0.0,
            rocking_fixes: 1.0,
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

    #[test]
    fn a_robot_declares_its_calibration_and_rocking_and_a_map_its_survey() {
        let site = FixErrors {
            common_sigma_rad: 0.003,
            survey_sigma_m: 0.003,
            correlated_fixes: 10.0,
            rocking_sigma_rad: 0.0,
            rocking_fixes: 1.0,
        };
        let declared = DeclaredErrors {
            calibration_sigma_rad: 0.001,
            rocking_sigma_rad: 0.02,
            rocking_time_constant_s: 0.5,
        };
        let robot = site.for_robot(&declared, 30.0);
        assert_eq!(robot.common_sigma_rad, 0.001);
        assert_eq!((robot.rocking_sigma_rad, robot.rocking_fixes), (0.02, 15.0));
        // Nothing declared keeps the site's magnitudes.
        assert_eq!(site.for_robot(&DeclaredErrors::default(), 30.0), site);
        let zero = Matrix3::zeros();
        // 2 m above the camera, 3 LEDs: (2·0.001)² + (2·0.02)² + 0.003² / 3 on each axis.
        let one = robot.single(&zero, 2.0, 3);
        let expected = 4e-6 + 1.6e-3 + 3e-6;
        assert!((one[(0, 0)] - expected).abs() < 1e-15, "{}", one[(0, 0)]);
        // Fused: the calibration part ×10, the rocking part ×15.
        let fused = robot.for_filter(&zero, 2.0, 3);
        let expected = 4e-5 + 2.4e-2 + 3e-6;
        assert!(
            (fused[(1, 1)] - expected).abs() < 1e-12,
            "{}",
            fused[(1, 1)]
        );
        // A map's own survey σ replaces the site's; none keeps it.
        let mapped = robot.with_survey(Some(0.03)).single(&zero, 0.0, 1);
        assert!((mapped[(0, 0)] - 9e-4).abs() < 1e-15);
        assert_eq!(robot.with_survey(None), robot);
    }
}
