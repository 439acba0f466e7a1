//! Frame to bearings: detect → undistort the centroid → mounting → unit bearings in the base frame.

use nalgebra::{Vector2, Vector3};

use super::detector::{Blob, DetectorParams, LedDetector};
use crate::vision::VisionError;
use crate::vision::camera::CameraModel;
use crate::vision::camera::projection::{Projection, ray_sigma_rad};
use asterism_model::CameraMount;

/// One LED seen from the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LedBearing {
    /// Unit vector in the base frame (x forward, y left, z up) from the camera's optical centre
    /// (`CameraMount::offset_m`) toward the LED.
    pub bearing: Vector3<f64>,
    /// Palette index of the LED's colour; `None` in monochrome mode.
    pub colour: Option<u16>,
    /// Blob size, pixels.
    pub area_px: u32,
    /// Blob centroid, pixels (origin at the top-left pixel's centre, x right,
    /// y down), for inspection.
    pub centroid_px: Vector2<f64>,
    /// Angular standard deviation of `bearing`, radians.
    pub sigma_rad: f64,
}

/// Settings of the pipeline beyond the detector's.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PipelineParams {
    /// Standard deviation of a blob centroid, pixels, turned into `sigma_rad` through the lens.
    /// The default 0.3 px is the bound the synthetic noisy-spot test holds the detector to.
    pub centroid_sigma_px: f64,
    /// Residual calibration error of a bearing, radians (principal point,
    /// focal length and mounting tilt after calibration), added in
    /// quadrature. Default 0.0015 (about 0.75 px at 500 px focal length
    /// plus 1 mrad of mount tilt).
    pub calibration_sigma_rad: f64,
}

impl Default for PipelineParams {
    fn default() -> Self {
        Self {
            centroid_sigma_px: 0.3,
            calibration_sigma_rad: 0.0015,
        }
    }
}

/// The edge's vision pipeline: a camera model, its mounting and a detector, with its own blob buffer.
pub struct Pipeline {
    /// Intrinsics and distortion.
    pub model: CameraModel,
    /// Camera-to-base transform.
    pub mounting: CameraMount,
    /// The LED detection kernel (same image size as `model`).
    pub detector: LedDetector,
    params: PipelineParams,
    blobs: Vec<Blob>,
}

impl Pipeline {
    /// Builds the pipeline; the detector gets the model's image size.
    pub fn new(
        model: CameraModel,
        mounting: CameraMount,
        detector_params: DetectorParams,
        params: PipelineParams,
    ) -> Result<Self, VisionError> {
        if !(params.centroid_sigma_px.is_finite() && params.centroid_sigma_px > 0.0) {
            return Err(VisionError::InvalidParam {
                field: "centroid_sigma_px",
                reason: "must be positive and finite".into(),
            });
        }
        let (w, h) = model.size();
        let detector = LedDetector::new(w, h, detector_params)?;
        let blobs = Vec::with_capacity(detector.params().max_blobs);
        Ok(Self {
            model,
            mounting,
            detector,
            params,
            blobs,
        })
    }

    /// Bearings of the LEDs in an RGB frame (see [`LedDetector::detect`]). Clears `out`.
    pub fn process(&mut self, rgb: &[u8], out: &mut Vec<LedBearing>) -> Result<(), VisionError> {
        let mut blobs = std::mem::take(&mut self.blobs);
        let r = self.detector.detect(rgb, &mut blobs);
        self.finish(r.is_ok(), &blobs, out);
        self.blobs = blobs;
        r
    }

    /// Bearings of the bright blobs in a gray frame (monochrome; see [`LedDetector::detect_gray`]).
    pub fn process_gray(
        &mut self,
        gray: &[u8],
        out: &mut Vec<LedBearing>,
    ) -> Result<(), VisionError> {
        let mut blobs = std::mem::take(&mut self.blobs);
        let r = self.detector.detect_gray(gray, &mut blobs);
        self.finish(r.is_ok(), &blobs, out);
        self.blobs = blobs;
        r
    }

    /// Bearings of the LEDs in `lit − dark` (see [`LedDetector::detect_difference`]).
    pub fn process_difference(
        &mut self,
        lit: &[u8],
        dark: &[u8],
        out: &mut Vec<LedBearing>,
    ) -> Result<(), VisionError> {
        let mut blobs = std::mem::take(&mut self.blobs);
        let r = self.detector.detect_difference(lit, dark, &mut blobs);
        self.finish(r.is_ok(), &blobs, out);
        self.blobs = blobs;
        r
    }

    /// The blobs behind the last `process*` call's bearings (including any whose pixel could not be
    /// unprojected, which yield no bearing).
    pub fn last_blobs(&self) -> &[Blob] {
        &self.blobs
    }

    fn finish(&self, ok: bool, blobs: &[Blob], out: &mut Vec<LedBearing>) {
        out.clear();
        if !ok {
            return;
        }
        let rot = self.mounting.camera_to_base();
        let sigma_px = self.params.centroid_sigma_px;
        for b in blobs {
            let Some(ray) = self.model.unproject(&b.centroid_px) else {
                continue;
            };
            // A rotation does not change angles: the ray's σ is the bearing's.
            let Some(sigma_rad) = ray_sigma_rad(&self.model, &b.centroid_px, sigma_px) else {
                continue;
            };
            out.push(LedBearing {
                bearing: (rot * ray).normalize(),
                colour: b.colour,
                centroid_px: b.centroid_px,
                area_px: b.area_px,
                sigma_rad: sigma_rad.hypot(self.params.calibration_sigma_rad),
            });
        }
    }
}

#[cfg(test)]
mod tests;
