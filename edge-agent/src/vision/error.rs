//! Errors of the detection kernels and the pipeline.

use thiserror::Error;

/// What went wrong while setting up or running a vision kernel. Each variant names the offending
/// input or parameter.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum VisionError {
    /// A frame buffer does not have the length its image size needs.
    #[error("frame `{name}` has {got} bytes, expected {expected} ({width}x{height}x{channels})")]
    FrameSize {
        /// Which input buffer (`rgb`, `gray`, `lit`, `dark`).
        name: &'static str,
        /// Bytes expected.
        expected: usize,
        /// Bytes given.
        got: usize,
        /// Image width in pixels.
        width: u32,
        /// Image height in pixels.
        height: u32,
        /// Bytes per pixel.
        channels: u32,
    },
    /// A parameter is out of its allowed range.
    #[error("invalid parameter `{field}`: {reason}")]
    InvalidParam {
        /// Name of the parameter field.
        field: &'static str,
        /// The rule it broke.
        reason: String,
    },
    /// More blobs passed the size filter than `DetectorParams::max_blobs` allows (a noisy or badly
    /// exposed frame): raise the brightness floor or the minimum area.
    #[error("more than {limit} blobs passed the size filter (max_blobs)")]
    TooManyBlobs {
        /// The configured limit.
        limit: usize,
    },
    /// The corner detector refused its input.
    #[error("corners: {0}")]
    Corners(#[from] super::odometry::corners::CornerError),
    /// The optical-flow tracker refused its input.
    #[error("flow: {0}")]
    Flow(#[from] super::odometry::flow::FlowError),
}
