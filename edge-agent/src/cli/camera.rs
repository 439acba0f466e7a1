//! The camera a robot's `edge.toml` names: a folder of recorded frames, or a Video4Linux device
//! (with the `v4l` feature). Shared by `run` and `places record`.
//!
//! A recording streamed to a server needs UNIX-epoch capture times: the server refuses older
//! ones and keeps the robot's pose history by them. Frames without `timestamps.txt` are stamped
//! from the moment the run starts at `camera.rate_hz`; a `timestamps.txt` whose times cannot be
//! capture times (relative times from 0, a clock that was never set, times in the future) is
//! refused before anything is sent, with the reason.

use std::path::Path;

use crate::camera::{Camera, ImageSequence, PixelFormat};
use crate::config::EdgeConfig;

/// Earliest capture time a recording may give, UNIX-epoch s (2000-01-01T00:00:00Z): anything
/// earlier is a relative time or a clock that was never set.
pub const EARLIEST_CAPTURE_S: f64 = 946_684_800.0;

/// How far a recording's last time may be ahead of this host's clock, s (the server's default
/// `edge_link.max_ahead_s`).
pub const MAX_AHEAD_S: f64 = 5.0;

/// The configured camera (a recording or a V4L device).
pub fn camera(config: &EdgeConfig, format: PixelFormat) -> anyhow::Result<Box<dyn Camera + Send>> {
    let c = &config.camera;
    if c.source == "v4l" {
        return v4l_camera(config, format);
    }
    let dir = c.images.as_deref().unwrap_or(Path::new("."));
    Ok(Box::new(recording(dir, format, c.rate_hz, unix_now_s())?))
}

/// The host clock, UNIX-epoch seconds (the capture clock of live cameras and of recordings
/// without `timestamps.txt`).
pub fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or_default()
}

/// The recording in `dir` for streaming at `now_s` (UNIX-epoch s): its own `timestamps.txt` when
/// they are usable capture times, else stamped from `now_s` at `rate_hz`. Errors name the folder
/// and say what is wrong with its times.
pub fn recording(
    dir: &Path,
    format: PixelFormat,
    rate_hz: f64,
    now_s: f64,
) -> anyhow::Result<ImageSequence> {
    let frames = ImageSequence::open(dir, format, now_s, rate_hz)
        .map_err(|e| anyhow::anyhow!("camera.images: {e}"))?;
    let stamps = dir.join("timestamps.txt");
    match frames.recorded_times() {
        None => tracing::info!(
            folder = %dir.display(),
            frames = frames.len(),
            rate_hz,
            "recording without timestamps.txt: frames stamped from now at camera.rate_hz"
        ),
        Some((first, _)) if first < EARLIEST_CAPTURE_S => anyhow::bail!(
            "camera.images: {}: the first time is {first} s, not a UNIX-epoch capture time \
             (the server refuses times before 1970 and keeps the pose history by them): write \
             UNIX-epoch seconds, or remove timestamps.txt to stamp the frames from the start of \
             the run at camera.rate_hz",
            stamps.display()
        ),
        Some((_, last)) if last > now_s + MAX_AHEAD_S => anyhow::bail!(
            "camera.images: {}: the last time is {:.1} s ahead of this host's clock (the server \
             refuses capture times ahead of its own): fix the recording's clock, or remove \
             timestamps.txt to stamp the frames from the start of the run at camera.rate_hz",
            stamps.display(),
            last - now_s
        ),
        Some(_) => {}
    }
    Ok(frames)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder of two frames with `times` in its `timestamps.txt` (none when `None`).
    fn folder(times: Option<&str>) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        for name in ["a.png", "b.png"] {
            image::GrayImage::new(4, 4)
                .save(dir.path().join(name))
                .unwrap();
        }
        if let Some(t) = times {
            std::fs::write(dir.path().join("timestamps.txt"), t).unwrap();
        }
        dir
    }

    #[test]
    fn a_recording_without_times_is_stamped_from_now_at_its_rate() {
        let dir = folder(None);
        let now = 1.8e9;
        let mut frames = recording(dir.path(), PixelFormat::Gray8, 10.0, now).unwrap();
        let t: Vec<f64> = (0..2)
            .map(|_| frames.capture().unwrap().unwrap().capture_time_s)
            .collect();
        assert_eq!(t, [now, now + 0.1]);
    }

    #[test]
    fn unusable_times_are_refused_with_the_reason() {
        let now = 1.8e9;
        let relative = folder(Some("0.0\n0.033\n"));
        let e = recording(relative.path(), PixelFormat::Gray8, 30.0, now)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("timestamps.txt") && e.contains("not a UNIX-epoch") && e.contains("remove"),
            "{e}"
        );
        let future = folder(Some(&format!("{}\n{}\n", now + 59.0, now + 60.0)));
        let e = recording(future.path(), PixelFormat::Gray8, 30.0, now)
            .unwrap_err()
            .to_string();
        assert!(e.contains("60.0 s ahead"), "{e}");
        let good = folder(Some(&format!("{}\n{}\n", now - 60.0, now - 59.0)));
        let mut frames = recording(good.path(), PixelFormat::Gray8, 30.0, now).unwrap();
        assert_eq!(
            frames.capture().unwrap().unwrap().capture_time_s,
            now - 60.0
        );
    }
}
