//! Tuning of identification, with validation that names the offending field.

use thiserror::Error;

use super::bearing::BearingParams;
use super::reach::IrReach;
use super::solver::SolverParams;

/// Most detections one observation may carry (one bit each in the per-observation masks).
pub(crate) const MAX_DETECTIONS: usize = 64;

/// Tuning of identification. Defaults suit LEDs tens of centimetres apart within a landmark, landmarks
/// metres apart, ceilings 2–6 m high and bearing σ of about a milliradian.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdentifyParams {
    /// Bearing validation and σ floor.
    pub bearing: BearingParams,
    /// Pose solver tuning.
    pub solver: SolverParams,
    /// Smallest accepted blob area, pixels (the paper's cluster filter). Default 1.
    pub min_area_px: f32,
    /// Largest accepted blob area, pixels. Default 100 000.
    pub max_area_px: f32,
    /// Largest ratio of blob areas that can all be LEDs: within one landmark's detections (its LEDs
    /// are at about the same distance and of one make), and of a lone LED to the largest LED blob of
    /// the frame's identified landmarks. A lamp's blob is many times an LED's. Default 4.
    pub max_area_ratio: f32,
    /// Detections considered per observation (≤ [`MAX_DETECTIONS`]); the rest count as `over_limit`.
    /// Default 64.
    pub max_detections: usize,
    /// Added to the largest landmark spread to link points into one cluster, metres. Default 0.15.
    pub link_margin_m: f64,
    /// Absolute tolerance on an inter-LED distance (map survey and centroid errors), metres. Default 0.02.
    pub dist_tol_m: f64,
    /// Multiple of the measured distance's σ added to `dist_tol_m`. Default 3.
    pub dist_sigma_factor: f64,
    /// Absolute part of the largest accepted rms residual of a landmark fit, metres. Default 0.02.
    pub max_rms_residual_m: f64,
    /// Multiple of the points' rms σ added to `max_rms_residual_m`. Default 3.
    pub rms_sigma_factor: f64,
    /// A cluster that fits this many landmark/assignment hypotheses or more is refused as ambiguous
    /// (the list would be incomplete). Default 64.
    pub max_hypotheses: usize,
    /// χ² gate (3 dof) of a fix against the prediction when landmarks compete. Default 11.34 (99 %).
    pub gate_chi2: f64,
    /// With a prediction, a lone hypothesis with fewer LEDs than this must pass `gate_chi2`. Default 3
    /// (two-LED matches are gated; set 2 to trust them always).
    pub min_leds_ungated: usize,
    /// The runner-up's d² must exceed the best's by at least this. Default 9.
    pub ambiguity_gap: f64,
    /// The runner-up's d² must be at least this multiple of the best's. Default 2.
    pub ambiguity_ratio: f64,
    /// χ² gate (2 dof) of a lone LED against its predicted position. Default 9.21 (99 %).
    pub point_gate_chi2: f64,
    /// Largest rms residual of the combined fit over all landmarks, metres; above it the sightings
    /// disagree and no combined fix is given. Default 0.10.
    pub max_combined_rms_m: f64,
    /// How far the robot's IR trigger reaches (from its hello): with a prediction, lone LEDs and
    /// weak or competing matches are taken only for landmarks it can light. `None` (the default):
    /// every landmark in view may be lit.
    pub ir_reach: Option<IrReach>,
}

impl Default for IdentifyParams {
    fn default() -> Self {
        Self {
            bearing: BearingParams::default(),
            solver: SolverParams::default(),
            min_area_px: 1.0,
            max_area_px: 100_000.0,
            max_area_ratio: 4.0,
            max_detections: MAX_DETECTIONS,
            link_margin_m: 0.15,
            dist_tol_m: 0.02,
            dist_sigma_factor: 3.0,
            max_rms_residual_m: 0.02,
            rms_sigma_factor: 3.0,
            max_hypotheses: 64,
            gate_chi2: 11.34,
            min_leds_ungated: 3,
            ambiguity_gap: 9.0,
            ambiguity_ratio: 2.0,
            point_gate_chi2: 9.21,
            max_combined_rms_m: 0.10,
            ir_reach: None,
        }
    }
}

/// A parameter that breaks its rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("identify params: {field} {rule}")]
pub struct ParamError {
    /// The field's name.
    pub field: &'static str,
    /// The rule it broke.
    pub rule: &'static str,
}

impl IdentifyParams {
    /// Checks every field; call once when configuration is loaded.
    pub fn validate(&self) -> Result<(), ParamError> {
        let err = |field, rule| Err(ParamError { field, rule });
        let b = &self.bearing;
        if !(b.min_up_z > 0.0 && b.min_up_z <= 1.0) {
            return err("bearing.min_up_z", "must be in (0, 1]");
        }
        let positive = [
            (
                "bearing.min_plane_above_camera_m",
                b.min_plane_above_camera_m,
            ),
            ("bearing.min_sigma_rad", b.min_sigma_rad),
            ("bearing.unit_tolerance", b.unit_tolerance),
            ("solver.min_separation_m", self.solver.min_separation_m),
            ("gate_chi2", self.gate_chi2),
            ("point_gate_chi2", self.point_gate_chi2),
            ("max_combined_rms_m", self.max_combined_rms_m),
        ];
        let non_negative = [
            ("link_margin_m", self.link_margin_m),
            ("dist_tol_m", self.dist_tol_m),
            ("dist_sigma_factor", self.dist_sigma_factor),
            ("max_rms_residual_m", self.max_rms_residual_m),
            ("rms_sigma_factor", self.rms_sigma_factor),
            ("ambiguity_gap", self.ambiguity_gap),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return err(field, "must be finite and > 0");
            }
        }
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return err(field, "must be finite and >= 0");
            }
        }
        if !(b.max_sigma_rad.is_finite() && b.max_sigma_rad >= b.min_sigma_rad) {
            return err(
                "bearing.max_sigma_rad",
                "must be finite and >= bearing.min_sigma_rad",
            );
        }
        if !(self.ambiguity_ratio.is_finite() && self.ambiguity_ratio >= 1.0) {
            return err("ambiguity_ratio", "must be finite and >= 1");
        }
        if !(self.min_area_px >= 0.0 && self.max_area_px >= self.min_area_px) {
            return err("max_area_px", "must be >= min_area_px >= 0");
        }
        if !(self.max_area_ratio.is_finite() && self.max_area_ratio >= 1.0) {
            return err("max_area_ratio", "must be finite and >= 1");
        }
        if !(1..=MAX_DETECTIONS).contains(&self.max_detections) {
            return err("max_detections", "must be in 1..=64");
        }
        if self.max_hypotheses == 0 {
            return err("max_hypotheses", "must be >= 1");
        }
        Ok(())
    }
}
