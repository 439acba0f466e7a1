//! The error sources of a landmark fix that its solver does not see. The solver propagates only the
//! detections' centroid noise; the errors that dominate on a real robot are common to every LED of a
//! frame and persist from frame to frame:
//!
//! - an angular error common to all bearings — residual mount tilt, the robot's rocking, a residual
//!   principal-point or focal-length error — moves the whole fix by about `d · δ` (d the height of
//!   the LEDs above the camera);
//! - the landmarks' survey error, per LED, averages over the fix's LEDs.
//!
//! The common error grows off the vertical. A bearing `u` meets the ceiling `d` above the camera
//! at `d s` with the slope `s = u_xy / u_z`; an angular error `ε` of the bearing moves that point by
//! `d ε (1 + |s|²)` along `s` (the elevation's change, `1 / cos² α`) and `d ε √(1 + |s|²)` across it
//! (the azimuth's, `1 / cos α`), so its covariance is `(d ε)² (1 + |s|²) (I + s sᵀ)` — the shape the
//! centroid noise of a ray has too ([`crate::locate::bearing::Ray`]). A landmark 60° off the axis of
//! a wide lens carries four times the shift of one overhead along `s`; a covariance that left this
//! out believed such fixes up to sixteen times too much ([`off_axis_shape`]).
//!
//! A single fix's covariance gets both ([`FixErrors::single`]). The filter fuses fix after fix, and
//! the common part does not average out over the frames that share it. By default the covariance
//! the EKF is given multiplies that part by the number of consecutive fixes it is shared by
//! ([`FixErrors::for_filter`]): after that many fixes the filter is exactly as sure of it as one
//! frame makes it, instead of that many times surer. With `[filter] fix_bias_considered` the
//! filter is given the two apart instead ([`FixErrors::split`]): the independent part as the fix's
//! covariance, the shared one as the covariance of a bias every fix of the stretch carries, which
//! the EKF considers (`Ekf::update_pose_biased`): a standing robot's thousandth fix leaves it as
//! unsure of its position as the shared error makes it, however many fixes came before.
//!
//! The magnitudes are server-wide (`[filter]`), and per robot and per map where they are known
//! better there: a robot declares its calibration residual and how it rocks in its hello
//! ([`DeclaredErrors`], [`FixErrors::for_robot`]), a map document its survey error
//! ([`FixErrors::with_survey`]). Rocking is a tilt of its own, added to the calibration error and
//! shared by the frames within its correlation time.

use nalgebra::{Matrix2, Matrix3, Rotation2, Vector3};

/// Magnitudes of the error sources (`[filter]` settings, refined per robot and per map).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixErrors {
    /// One-σ angular error common to all bearings of a frame, rad.
    pub common_sigma_rad: f64,
    /// One-σ survey error of an LED's map position, per axis, m.
    pub survey_sigma_m: f64,
    /// Consecutive fixes a common error is shared by (≥ 1), when it is not considered.
    pub correlated_fixes: f64,
    /// Whether the filter considers the shared error as a bias ([`FixErrors::for_ekf`]).
    pub considered: bool,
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
    /// with the common and survey errors added to its position block; `off_axis` is the shape of
    /// the common error in the map frame ([`off_axis_shape`]; the identity straight overhead).
    pub fn single(
        &self,
        cov: &Matrix3<f64>,
        height_m: f64,
        leds: usize,
        off_axis: &Matrix2<f64>,
    ) -> Matrix3<f64> {
        self.with(cov, (height_m, leds, off_axis), (1.0, 1.0), 1.0)
    }

    /// The covariance to fuse the fix with: as [`FixErrors::single`] with the common part counted
    /// [`FixErrors::correlated_fixes`] times.
    pub(crate) fn for_filter(
        &self,
        cov: &Matrix3<f64>,
        height_m: f64,
        leds: usize,
        off_axis: &Matrix2<f64>,
    ) -> Matrix3<f64> {
        let factors = (self.correlated_fixes.max(1.0), self.rocking_fixes.max(1.0));
        self.with(cov, (height_m, leds, off_axis), factors, 1.0)
    }

    /// What the EKF is given for a fix: its independent covariance and the shared one it
    /// considers as a bias ([`FixErrors::split`]) when [`FixErrors::considered`], else
    /// [`FixErrors::for_filter`] and no shared part.
    pub fn for_ekf(
        &self,
        cov: &Matrix3<f64>,
        height_m: f64,
        leds: usize,
        off_axis: &Matrix2<f64>,
    ) -> (Matrix3<f64>, Matrix2<f64>) {
        if self.considered {
            self.split(cov, height_m, leds, off_axis)
        } else {
            let fused = self.for_filter(cov, height_m, leds, off_axis);
            (fused, Matrix2::zeros())
        }
    }

    /// The fix's covariance for the filter split in two: the part independent from fix to fix
    /// (the solver's, and the rocking counted [`FixErrors::rocking_fixes`] times: the filter
    /// would otherwise be that many times surer of the tilt the frames of one rocking share) and the position error it shares with the fixes around it (the
    /// calibration residual and the survey, m², map frame), which the filter considers as a bias
    /// ([`crate::filter::Ekf::update_pose_biased`]) instead of counting it again.
    pub fn split(
        &self,
        cov: &Matrix3<f64>,
        height_m: f64,
        leds: usize,
        off_axis: &Matrix2<f64>,
    ) -> (Matrix3<f64>, Matrix2<f64>) {
        let white = self.with(
            cov,
            (height_m, leds, off_axis),
            (0.0, self.rocking_fixes.max(1.0)),
            0.0,
        );
        let shared = self.with(
            &Matrix3::zeros(),
            (height_m, leds, off_axis),
            (1.0, 0.0),
            1.0,
        );
        (white, shared.fixed_view::<2, 2>(0, 0).into_owned())
    }

    /// `cov` with the common error counted `common_factor` times, the rocking `rocking_factor`
    /// times and the survey `survey_factor` times added to its position block.
    fn with(
        &self,
        cov: &Matrix3<f64>,
        (height_m, leds, off_axis): (f64, usize, &Matrix2<f64>),
        (common_factor, rocking_factor): (f64, f64),
        survey_factor: f64,
    ) -> Matrix3<f64> {
        let d = height_m.max(0.0);
        let common = (d * self.common_sigma_rad).powi(2) * common_factor
            + (d * self.rocking_sigma_rad).powi(2) * rocking_factor;
        let survey = self.survey_sigma_m.powi(2) / leds.max(1) as f64 * survey_factor;
        let mut out = *cov;
        let mut xy = out.fixed_view_mut::<2, 2>(0, 0);
        xy += off_axis * common + Matrix2::identity() * survey;
        out
    }
}

/// The shape of a common angular error's shift on the ceiling for a fix from `bearings` (unit,
/// base frame, pointing up) of a robot heading `theta_rad`, in the map frame: the mean over the
/// bearings of `(1 + |s|²) (I + s sᵀ)` with `s = u_xy / u_z`, turned by the heading (module docs).
/// The identity without bearings (or for bearings straight up); bearings not pointing up are left
/// out.
pub fn off_axis_shape(
    bearings: impl IntoIterator<Item = Vector3<f64>>,
    theta_rad: f64,
) -> Matrix2<f64> {
    let mut sum = Matrix2::zeros();
    let mut n = 0usize;
    for u in bearings
        .into_iter()
        .filter(|u| u.z > 0.0 && u.iter().all(|v| v.is_finite()))
    {
        let s = u.xy() / u.z;
        sum += (Matrix2::identity() + s * s.transpose()) * (1.0 + s.norm_squared());
        n += 1;
    }
    if n == 0 {
        return Matrix2::identity();
    }
    let r = Rotation2::new(theta_rad);
    let base = sum / n as f64;
    r.matrix() * base * r.matrix().transpose()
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
            considered: false,
            rocking_sigma_rad: 0.0,
            rocking_fixes: 1.0,
        };
        let cov = Matrix3::from_diagonal(&nalgebra::Vector3::new(1e-6, 2e-6, 3e-6));
        // 2.5 m above the camera: (2.5 · 0.002)² = 2.5e-5; survey 0.004² / 4 LEDs = 4e-6.
        let one = e.single(&cov, 2.5, 4, &Matrix2::identity());
        assert!((one[(0, 0)] - (1e-6 + 2.5e-5 + 4e-6)).abs() < 1e-15);
        assert!((one[(1, 1)] - (2e-6 + 2.5e-5 + 4e-6)).abs() < 1e-15);
        assert_eq!(
            one[(2, 2)],
            3e-6,
            "the heading is left as the solver has it"
        );
        // By default the common part counted 10 times, nothing considered.
        let (fused, none) = e.for_ekf(&cov, 2.5, 4, &Matrix2::identity());
        assert!((fused[(0, 0)] - (1e-6 + 2.5e-4 + 4e-6)).abs() < 1e-15);
        assert_eq!(none, Matrix2::zeros());
        // Considered: the solver's alone, and the rest shared.
        let (white, shared) = e.split(&cov, 2.5, 4, &Matrix2::identity());
        assert_eq!(white, cov);
        assert!((shared[(0, 0)] - (2.5e-5 + 4e-6)).abs() < 1e-15 && shared[(0, 1)] == 0.0);
    }

    #[test]
    fn a_robot_declares_its_calibration_and_rocking_and_a_map_its_survey() {
        let site = FixErrors {
            common_sigma_rad: 0.003,
            survey_sigma_m: 0.003,
            correlated_fixes: 10.0,
            considered: true,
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
        let one = robot.single(&zero, 2.0, 3, &Matrix2::identity());
        let expected = 4e-6 + 1.6e-3 + 3e-6;
        assert!((one[(0, 0)] - expected).abs() < 1e-15, "{}", one[(0, 0)]);
        // For the filter (considered): the rocking ×15 independent, the calibration and survey
        // shared.
        let (white, shared) = robot.for_ekf(&zero, 2.0, 3, &Matrix2::identity());
        assert!((white[(1, 1)] - 2.4e-2).abs() < 1e-12, "{}", white[(1, 1)]);
        assert!(
            (shared[(1, 1)] - (4e-6 + 3e-6)).abs() < 1e-15,
            "{}",
            shared[(1, 1)]
        );
        // A map's own survey σ replaces the site's; none keeps it.
        let mapped = robot
            .with_survey(Some(0.03))
            .single(&zero, 0.0, 1, &Matrix2::identity());
        assert!((mapped[(0, 0)] - 9e-4).abs() < 1e-15);
        assert_eq!(robot.with_survey(None), robot);
    }

    #[test]
    fn the_common_error_grows_off_the_vertical() {
        // 45° off the vertical along base x: s = (1, 0), (1 + 1) (I + diag(1, 0)) = diag(4, 2).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let shape = off_axis_shape([Vector3::new(h, 0.0, h)], 0.0);
        let close = |m: &Matrix2<f64>, want: [f64; 4]| {
            m.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12)
        };
        assert!(close(&shape, [4.0, 0.0, 0.0, 2.0]), "{shape}");
        // Heading +y: the long axis is the map's y.
        let turned = off_axis_shape([Vector3::new(h, 0.0, h)], std::f64::consts::FRAC_PI_2);
        assert!(close(&turned, [2.0, 0.0, 0.0, 4.0]), "{turned}");
        // Straight up, none at all, or only downward bearings: the identity.
        for b in [vec![Vector3::z()], vec![], vec![-Vector3::z()]] {
            assert!(close(&off_axis_shape(b, 0.3), [1.0, 0.0, 0.0, 1.0]));
        }
        // The mean of two: overhead and 45° along y: (I + diag(2, 4)) / 2 = diag(1.5, 2.5).
        let two = off_axis_shape([Vector3::z(), Vector3::new(0.0, h, h)], 0.0);
        assert!(close(&two, [1.5, 0.0, 0.0, 2.5]), "{two}");
        // In a fix 2 m below the LEDs with a 1 mrad common error: (2 · 0.001)² · diag(4, 2).
        let e = FixErrors {
            common_sigma_rad: 0.001,
            survey_sigma_m: 0.0,
            correlated_fixes: 1.0,
            considered: false,
            rocking_sigma_rad: 0.0,
            rocking_fixes: 1.0,
        };
        let one = e.single(&Matrix3::zeros(), 2.0, 3, &shape);
        assert!((one[(0, 0)] - 1.6e-5).abs() < 1e-18 && (one[(1, 1)] - 8e-6).abs() < 1e-18);
    }
}
