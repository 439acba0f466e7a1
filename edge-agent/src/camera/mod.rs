//! Cameras: where frames come from. A camera hands out frames with their
//! capture times; the agent does not care whether they come from a sensor, a
//! recording or the simulator.
//!
//! Implementations: [`ImageSequence`] (a folder of PNG/JPEG frames with
//! optional timestamps, for replaying recordings and the real images in
//! `shared/data`); `v4l::V4lCamera` (a Video4Linux device, behind the
//! `v4l` cargo feature). The simulator renders its own frames (`crate::sim`).
//! Pixels: origin at the top-left pixel's centre, x right, y down.

mod sequence;
#[cfg(all(feature = "v4l", target_os = "linux"))]
pub mod v4l;

pub use sequence::ImageSequence;

use std::path::PathBuf;

/// Pixel layout of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// Interleaved 8-bit RGB, `width × height × 3` bytes.
    Rgb8,
    /// 8-bit gray (monochrome or IR cameras), `width × height` bytes.
    Gray8,
}

/// One captured frame.
#[derive(Debug, Clone, PartialEq)]
pub struct CapturedFrame {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Layout of `data`.
    pub format: PixelFormat,
    /// Row-major pixels.
    pub data: Vec<u8>,
    /// Middle of the exposure, UNIX-epoch seconds (edge clock).
    pub capture_time_s: f64,
}

/// Why a camera could not deliver.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The source folder or a frame file could not be read.
    #[error("{path}: {reason}")]
    Unreadable {
        /// The file or folder.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The frames do not fit together.
    #[error("{path}: {reason}")]
    Inconsistent {
        /// The offending file.
        path: PathBuf,
        /// What does not fit.
        reason: String,
    },
}

/// A source of frames.
pub trait Camera {
    /// The next frame; `Ok(None)` when the source has ended. A frame that
    /// cannot be read is an error naming it; the next call goes on with the
    /// frame after it.
    fn capture(&mut self) -> Result<Option<CapturedFrame>, CameraError>;
}
