//! A folder of PNG/JPEG frames played back as a camera. Frames are taken in
//! file-name order. Capture times come from `timestamps.txt` in the folder
//! when it exists (one UNIX-epoch time in seconds per line, in frame order),
//! otherwise from a start time and a frame rate.

use std::path::{Path, PathBuf};

use super::{CameraError, CapturedFrame, PixelFormat};

/// Frames played back from a folder.
#[derive(Debug)]
pub struct ImageSequence {
    files: Vec<PathBuf>,
    times_s: Option<Vec<f64>>,
    start_s: f64,
    rate_hz: f64,
    next: usize,
    size: Option<(u32, u32)>,
    format: PixelFormat,
}

fn unreadable(path: &Path, reason: impl ToString) -> CameraError {
    CameraError::Unreadable {
        path: path.to_owned(),
        reason: reason.to_string(),
    }
}

impl ImageSequence {
    /// Opens `dir`; frames without `timestamps.txt` are stamped
    /// `start_s + k / rate_hz`. `format` chooses RGB or gray frames.
    pub fn open(
        dir: &Path,
        format: PixelFormat,
        start_s: f64,
        rate_hz: f64,
    ) -> Result<Self, CameraError> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(unreadable(dir, "frame rate must be > 0 Hz"));
        }
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| unreadable(dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let ext = p
                    .extension()
                    .and_then(|e| e.to_str())
                    .map(str::to_ascii_lowercase);
                matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg"))
            })
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(unreadable(dir, "no PNG or JPEG frames"));
        }
        let stamps = dir.join("timestamps.txt");
        let times_s = if stamps.exists() {
            Some(read_times(&stamps, files.len())?)
        } else {
            None
        };
        Ok(Self {
            files,
            times_s,
            start_s,
            rate_hz,
            next: 0,
            size: None,
            format,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// Whether the folder holds no frames (never true for an opened sequence).
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }

    /// The first and last capture time of `timestamps.txt` (s), or `None` when the frames are
    /// stamped from the start time and rate instead.
    pub fn recorded_times(&self) -> Option<(f64, f64)> {
        let t = self.times_s.as_ref()?;
        Some((*t.first()?, *t.last()?))
    }

    /// The size of the first frame, pixels (read from its header, without decoding it).
    pub fn frame_size(&self) -> Result<(u32, u32), CameraError> {
        let first = &self.files[0];
        image::image_dimensions(first)
            .map_err(|e| unreadable(first, format!("cannot read the image: {e}")))
    }
}

/// Reads `n` increasing finite times, one per line.
fn read_times(path: &Path, n: usize) -> Result<Vec<f64>, CameraError> {
    let text = std::fs::read_to_string(path).map_err(|e| unreadable(path, e))?;
    let times: Vec<f64> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .enumerate()
        .map(|(i, l)| {
            l.parse::<f64>()
                .ok()
                .filter(|t| t.is_finite())
                .ok_or_else(|| {
                    unreadable(
                        path,
                        format!("line {}: `{l}` is not a time in seconds", i + 1),
                    )
                })
        })
        .collect::<Result<_, _>>()?;
    if times.len() != n {
        return Err(unreadable(
            path,
            format!("{} times for {n} frames", times.len()),
        ));
    }
    if times.windows(2).any(|w| w[1] <= w[0]) {
        return Err(unreadable(path, "times must increase"));
    }
    Ok(times)
}

impl super::Camera for ImageSequence {
    fn capture(&mut self) -> Result<Option<CapturedFrame>, CameraError> {
        let Some(path) = self.files.get(self.next).cloned() else {
            return Ok(None);
        };
        let k = self.next;
        self.next += 1;
        let img = image::open(&path)
            .map_err(|e| unreadable(&path, format!("cannot read the image: {e}")))?;
        let (width, height, data) = match self.format {
            PixelFormat::Rgb8 => {
                let i = img.to_rgb8();
                (i.width(), i.height(), i.into_raw())
            }
            PixelFormat::Gray8 => {
                let i = img.to_luma8();
                (i.width(), i.height(), i.into_raw())
            }
        };
        match self.size {
            Some(size) if size != (width, height) => {
                return Err(CameraError::Inconsistent {
                    path,
                    reason: format!(
                        "{width}×{height} px, the sequence is {}×{} px",
                        size.0, size.1
                    ),
                });
            }
            _ => self.size = Some((width, height)),
        }
        let capture_time_s = match &self.times_s {
            Some(t) => t[k],
            None => self.start_s + k as f64 / self.rate_hz,
        };
        Ok(Some(CapturedFrame {
            width,
            height,
            format: self.format,
            data,
            capture_time_s,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::super::Camera;
    use super::*;

    fn cycloid() -> PathBuf {
        PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../shared/data/cycloid-ceiling"
        ))
    }

    #[test]
    fn the_real_ceiling_frames_play_back_in_order() {
        let mut cam = ImageSequence::open(&cycloid(), PixelFormat::Gray8, 1000.0, 30.0).unwrap();
        assert_eq!(cam.len(), 100);
        assert_eq!(
            (cam.frame_size().unwrap(), cam.recorded_times()),
            ((640, 480), None)
        );
        let first = cam.capture().unwrap().unwrap();
        assert_eq!(
            (first.width, first.height, first.data.len()),
            (640, 480, 640 * 480)
        );
        assert_eq!(first.capture_time_s, 1000.0);
        let second = cam.capture().unwrap().unwrap();
        assert!((second.capture_time_s - (1000.0 + 1.0 / 30.0)).abs() < 1e-12);
        assert_ne!(first.data, second.data);
        let mut n = 2;
        while cam.capture().unwrap().is_some() {
            n += 1;
        }
        assert_eq!(n, 100);
    }

    #[test]
    fn timestamps_corrupt_frames_and_size_changes_are_reported_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let src = cycloid();
        std::fs::copy(src.join("frame000.png"), dir.path().join("a.png")).unwrap();
        let bytes = std::fs::read(src.join("frame001.png")).unwrap();
        std::fs::write(dir.path().join("b.png"), &bytes[..bytes.len() / 2]).unwrap();
        let small = image::GrayImage::new(8, 8);
        small.save(dir.path().join("c.png")).unwrap();
        std::fs::write(
            dir.path().join("timestamps.txt"),
            "# capture times\n10.0\n10.5\n11.0\n",
        )
        .unwrap();
        let mut cam = ImageSequence::open(dir.path(), PixelFormat::Rgb8, 0.0, 30.0).unwrap();
        assert_eq!(cam.recorded_times(), Some((10.0, 11.0)));
        let a = cam.capture().unwrap().unwrap();
        assert_eq!((a.capture_time_s, a.data.len()), (10.0, 640 * 480 * 3));
        let err = cam.capture().unwrap_err().to_string();
        assert!(
            err.contains("b.png") && err.contains("cannot read"),
            "{err}"
        );
        let err = cam.capture().unwrap_err().to_string();
        assert!(err.contains("c.png") && err.contains("8×8"), "{err}");
        assert!(cam.capture().unwrap().is_none());

        std::fs::write(dir.path().join("timestamps.txt"), "10.0\nsoon\n11.0\n").unwrap();
        let err = ImageSequence::open(dir.path(), PixelFormat::Rgb8, 0.0, 30.0)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("timestamps.txt") && err.contains("line 2"),
            "{err}"
        );
        std::fs::write(dir.path().join("timestamps.txt"), "10.0\n11.0\n").unwrap();
        assert!(
            ImageSequence::open(dir.path(), PixelFormat::Rgb8, 0.0, 30.0).is_err(),
            "two times for three frames"
        );
        let empty = tempfile::tempdir().unwrap();
        let err = ImageSequence::open(empty.path(), PixelFormat::Rgb8, 0.0, 30.0)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no PNG or JPEG"), "{err}");
    }
}
