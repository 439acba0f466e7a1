//! Vision for the edge agent: pure code from pixels to what the robot streams. Laid out by concern:
//!
//! - [`camera`]: camera geometry — the calibration ([`CameraModel`], read from ROS
//!   `camera_calibration` or OpenCV YAML), lens distortion and the [`Projection`] trait. (The
//!   camera's mounting on the robot is `asterism_model::CameraMount`.)
//! - [`leds`]: LED landmark detection (the SCL paper's "cluster detection" and "cluster filter",
//!   §3.2): the [`LedDetector`], the colour [`Palette`] and its learning from labelled frames, and
//!   the [`Pipeline`] from a frame to unit bearings in the robot's base frame.
//! - [`odometry`]: ceiling visual odometry (the optical-flow paper): Harris corners, pyramidal
//!   Lucas–Kanade flow, the motion from the tracks, and the cumulative
//!   [`VisualOdometry`](odometry::VisualOdometry).
//! - [`words`]: visual words for place recognition (the TF-IDF paper's precategorizer).
//! - [`gray`]: 8-bit grey frames ([`GrayView`](gray::GrayView)) and the RGB → grey conversion of
//!   the odometry kernels; [`error`]: the [`VisionError`] of the kernels and the pipeline.
//!
//! Conventions used throughout this module:
//! - **Pixels**: origin at the *centre* of the top-left pixel, x to the right, y down (the same
//!   convention as OpenCV and ROS camera matrices, so no half-pixel shift is applied anywhere).
//! - **Camera frame**: x right, y down, z along the optical axis (OpenCV).
//! - **Base frame**: x forward, y left, z up (REP-103).
//! - A **bearing** is a unit vector in the base frame from the camera's optical centre toward an LED.
//!
//! Nothing here does I/O except [`CameraModel::from_yaml_file`], which reads a calibration file.

pub mod camera;
pub mod error;
pub mod gray;
pub mod leds;
pub mod odometry;
pub mod words;

#[cfg(test)]
pub(crate) mod test_support;

pub use camera::{CalibError, CameraModel, Distortion, Projection};
pub use error::VisionError;
pub use leds::{
    Blob, ColourClass, Connectivity, DetectorParams, LabelledFrame, LabelledLed, LedBearing,
    LedDetector, Palette, PaletteError, PaletteParams, Pipeline, PipelineParams, learn_palette,
};
