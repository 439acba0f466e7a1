//! The camera a robot's `edge.toml` names: a folder of recorded frames, or a Video4Linux device
//! (with the `v4l` feature). Shared by `run` and `places record`.

use std::path::Path;

use crate::camera::{Camera, ImageSequence, PixelFormat};
use crate::config::EdgeConfig;

/// The configured camera (a recording or a V4L device).
pub fn camera(config: &EdgeConfig, format: PixelFormat) -> anyhow::Result<Box<dyn Camera + Send>> {
    let c = &config.camera;
    if c.source == "v4l" {
        return v4l_camera(config, format);
    }
    let dir = c.images.as_deref().unwrap_or(Path::new("."));
    Ok(Box::new(ImageSequence::open(dir, format, 0.0, c.rate_hz)?))
}

#[cfg(all(feature = "v4l", target_os = "linux"))]
fn v4l_camera(config: &EdgeConfig, format: PixelFormat) -> anyhow::Result<Box<dyn Camera + Send>> {
    use crate::camera::v4l::{V4lCamera, V4lConfig};
    let c = &config.camera;
    let v4l = V4lConfig {
        device: c.device.clone().unwrap_or_default(),
        width: c.width,
        height: c.height,
        format,
        fps: Some(c.rate_hz.round() as u32),
        exposure_us: c.exposure_us,
    };
    Ok(Box::new(V4lCamera::open(v4l)?))
}

#[cfg(not(all(feature = "v4l", target_os = "linux")))]
fn v4l_camera(_: &EdgeConfig, _: PixelFormat) -> anyhow::Result<Box<dyn Camera + Send>> {
    anyhow::bail!(
        "camera.source = \"v4l\" needs asterism-edge built with the `v4l` feature (cargo build --features v4l)"
    )
}
