//! The settings of the visual odometry (`[visual_odometry]` in `edge.toml`) and their checks.

use crate::vision::VisionError;

/// Settings of the visual odometry.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VoParams {
    /// Ceiling height above the camera's optical centre when no landmark gives one, m. Default 2.5.
    pub ceiling_height_m: f64,
    /// A landmark-derived height older than this falls back to `ceiling_height_m`, s. Default 10.
    pub ceiling_height_max_age_s: f64,
    /// Corners kept in track, at most. Default 300.
    pub max_tracks: usize,
    /// Corners are detected again when fewer than this many tracks survive. Default 150.
    pub redetect_below: usize,
    /// Fewest RANSAC inliers for a measured step. Default 12.
    pub min_inliers: usize,
    /// Pixels at or above this value are not ceiling texture (LEDs, lamps), DN; 0 masks nothing
    /// (a ceiling whose only texture is its lights). Default 250.
    pub saturation_dn: u8,
    /// Margin masked around saturated pixels, px. Default 6.
    pub mask_margin_px: usize,
    /// Inlier threshold of the rigid fit, in image pixels: on the ceiling plane it becomes
    /// `px · h / f` (h the ceiling height, f the focal length in pixels), so what is accepted does
    /// not depend on the height or the lens. Default 2.
    pub inlier_threshold_px: f64,
    /// Floor of the per-point measurement noise, in image pixels (`px · h / f` on the ceiling).
    /// Default 0.3.
    pub min_point_sigma_px: f64,
    /// The robot's top speed, m/s: bounds a degraded step's uncertainty. Default 1.5.
    pub max_speed_m_s: f64,
    /// The robot's top turn rate, rad/s: bounds a degraded step's uncertainty. Default 2.0.
    pub max_turn_rate_rad_s: f64,
    /// Minimum distance between corners, px. Default 10.
    pub min_corner_distance_px: f32,
    /// Harris k (see [`HarrisParams::k`](super::super::corners::HarrisParams::k)). Default 0.04.
    pub harris_k: f32,
    /// Variance added to x and to y per metre travelled, m²/m: an allowance for errors that do not
    /// average out over the points (ceiling height, focal length, a slightly tilted camera), as the
    /// server floors wheel odometry. Default 1e-4 (1 cm after 1 m).
    pub var_xy_per_m: f64,
    /// Heading variance added per metre travelled, rad²/m. Default 1e-5.
    pub var_theta_per_m: f64,
    /// Heading variance added per radian turned, rad²/rad. Default 1e-4.
    pub var_theta_per_rad: f64,
    /// Tracks whose ray is further than this from the vertical are not used, degrees: near the
    /// horizon a fraction of a pixel is a large distance on the ceiling (a fisheye's rim).
    /// Default 60.
    pub max_zenith_deg: f64,
}

impl Default for VoParams {
    fn default() -> Self {
        Self {
            ceiling_height_m: 2.5,
            ceiling_height_max_age_s: 10.0,
            max_tracks: 300,
            redetect_below: 150,
            min_inliers: 12,
            saturation_dn: 250,
            mask_margin_px: 6,
            inlier_threshold_px: 2.0,
            min_point_sigma_px: 0.3,
            max_speed_m_s: 1.5,
            max_turn_rate_rad_s: 2.0,
            min_corner_distance_px: 10.0,
            harris_k: 0.04,
            var_xy_per_m: 1e-4,
            var_theta_per_m: 1e-5,
            var_theta_per_rad: 1e-4,
            max_zenith_deg: 60.0,
        }
    }
}

impl VoParams {
    /// Checks every field; the error names the field and its rule.
    pub fn validate(&self) -> Result<(), VisionError> {
        let bad = |field: &'static str, reason: &str| {
            Err(VisionError::InvalidParam {
                field,
                reason: reason.to_string(),
            })
        };
        let positive = [
            ("ceiling_height_m", self.ceiling_height_m),
            ("ceiling_height_max_age_s", self.ceiling_height_max_age_s),
            ("inlier_threshold_px", self.inlier_threshold_px),
            ("min_point_sigma_px", self.min_point_sigma_px),
            ("max_speed_m_s", self.max_speed_m_s),
            ("max_turn_rate_rad_s", self.max_turn_rate_rad_s),
            (
                "min_corner_distance_px",
                f64::from(self.min_corner_distance_px),
            ),
            ("harris_k", f64::from(self.harris_k)),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, "must be a positive number");
            }
        }
        for (field, v) in [
            ("var_xy_per_m", self.var_xy_per_m),
            ("var_theta_per_m", self.var_theta_per_m),
            ("var_theta_per_rad", self.var_theta_per_rad),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return bad(field, "must be in [0, 1]");
            }
        }
        if !(self.max_zenith_deg > 0.0 && self.max_zenith_deg < 89.0) {
            return bad("max_zenith_deg", "must be in (0, 89) degrees");
        }
        if self.ceiling_height_m > 50.0 {
            return bad("ceiling_height_m", "must be at most 50 m");
        }
        if !(8..=2000).contains(&self.max_tracks) {
            return bad("max_tracks", "must be in [8, 2000]");
        }
        if self.redetect_below > self.max_tracks {
            return bad("redetect_below", "must not exceed max_tracks");
        }
        if !(3..=self.max_tracks).contains(&self.min_inliers) {
            return bad("min_inliers", "must be in [3, max_tracks]");
        }
        if self.mask_margin_px > 64 {
            return bad("mask_margin_px", "must be at most 64 px");
        }
        if self.harris_k >= 0.25 {
            return bad("harris_k", "must be below 0.25");
        }
        Ok(())
    }
}
