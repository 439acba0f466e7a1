//! Camera geometry: the intrinsic calibration ([`CameraModel`]: pinhole, plumb_bob or equidistant
//! distortion, read from ROS `camera_calibration` or OpenCV YAML), the distortion models, and the
//! [`Projection`] between camera-frame rays and pixels. The camera's mounting on the robot is
//! `asterism_model::CameraMount`.

pub mod calib;
mod calib_yaml;
pub mod distortion;
pub mod projection;

pub use calib::{CalibError, CameraModel};
pub use distortion::Distortion;
pub use projection::Projection;
