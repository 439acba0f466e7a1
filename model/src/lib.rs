//! The shared vocabulary of Asterism: the types and rules that the server, the edge and the
//! simulator all speak, in one place.
//!
//! - [`map`]: the landmark map document (what fleet managers import and export, what a scenario
//!   carries) and its one validator.
//! - [`vocab`]: the vocabulary tree of place recognition — training (k-means), validation and
//!   quantization of descriptors to visual words.
//! - [`Pose2`]: a planar pose (x, y, θ) with angle wrapping, [`wrap_angle`].
//! - [`time`]: UNIX-epoch nanoseconds, seconds and the (seconds, nanos) split of protobuf's
//!   `Timestamp`.
//! - [`CameraMount`]: where and how the upward camera sits on the robot.
//! - [`FieldError`]: a broken rule and the field path it names.
//! - [`SettingError`]: a configuration setting out of its rule, for every settings `validate()`.
//!
//! Pure data and maths: no runtime, no database, no web framework and no protobuf types, so both
//! sides of the edge link and every test can use it on its own.

#![warn(missing_docs)]

mod error;
pub mod map;
mod mount;
mod pose;
mod setting;
pub mod time;
pub mod vocab;

pub use error::FieldError;
pub use mount::CameraMount;
pub use pose::{Pose2, wrap_angle};
pub use setting::SettingError;
