//! Vision for the edge agent: LED landmark detection (the SCL paper's "cluster detection" and
//! "cluster filter", §3.2), camera calibration, undistortion and the mounting transform, ending in
//! unit bearings in the robot's base frame.
//!
//! Conventions used throughout this module:
//! - **Pixels**: origin at the *centre* of the top-left pixel, x to the right, y down (the same
//!   convention as OpenCV and ROS camera matrices, so no half-pixel shift is applied anywhere).
//! - **Camera frame**: x right, y down, z along the optical axis (OpenCV).
//! - **Base frame**: x forward, y left, z up (REP-103).
//! - A **bearing** is a unit vector in the base frame from the camera's optical centre toward an LED.
//!
//! Nothing here does I/O except [`calib::CameraModel::from_yaml_file`], which reads a calibration file.

pub mod calib;
mod calib_yaml;
pub mod corners;
pub mod distortion;
pub mod error;
pub mod flow;
mod flow_pyramid;
pub mod gray;
mod labeller;
pub mod leds;
pub mod motion;
pub mod palette;
mod palette_learn;
pub mod pipeline;
pub mod projection;
mod source;
pub mod vo;
pub mod words;

#[cfg(test)]
mod test_support;

pub use calib::{CalibError, CameraModel, Distortion};
pub use error::VisionError;
pub use leds::{Blob, Connectivity, DetectorParams, LedDetector};
pub use palette::{ColourClass, Palette, PaletteError};
pub use palette_learn::{LabelledFrame, LabelledLed, PaletteParams, learn_palette};
pub use pipeline::{LedBearing, Pipeline, PipelineParams};
pub use projection::Projection;

#[cfg(test)]
mod corners_tests;
#[cfg(test)]
mod flow_tests;
#[cfg(test)]
mod leds_tests;
#[cfg(test)]
mod motion_tests;
#[cfg(test)]
mod pipeline_tests;
#[cfg(test)]
mod real_data_tests;
#[cfg(test)]
mod vo_real_tests;
#[cfg(test)]
mod vo_tests;
#[cfg(test)]
mod words_tests;
