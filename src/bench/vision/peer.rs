//! The OpenCV peer: `tools/opencv/bench_vision.py` (opencv-python-headless) run on the same PNG
//! frames, single-threaded, in the same run.

use std::path::{Path, PathBuf};
use std::process::Command;

use asterism_edge::vision::Palette;
use serde::Deserialize;

/// The committed peer script.
pub fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/opencv/bench_vision.py")
}

/// One operation's timing from the peer.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
pub struct PeerOp {
    /// Median over all samples, ms.
    pub median_ms: f64,
    /// Median of each frame, ms.
    pub per_frame_median_ms: Vec<f64>,
    /// True when the figure is derived rather than timed directly.
    #[serde(default)]
    pub estimated: bool,
}

/// What the peer reports (the fields the comparison uses).
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
pub struct PeerReport {
    /// `cv2.__version__`.
    pub opencv_version: String,
    /// `cv2.getNumThreads()` while timing.
    pub threads: i64,
    /// Per operation.
    pub ops: std::collections::BTreeMap<String, PeerOp>,
    /// LED blobs per frame.
    pub led_blobs_per_frame: Vec<usize>,
    /// Corners per frame.
    pub corners_per_frame: Vec<usize>,
}

/// The palette as hue ranges for the peer's HSV baseline: each class's mean chromaticity turned
/// into a hue, ±20°, saturation ≥ 0.3 and value ≥ the class's brightness floor.
pub fn hsv_palette(p: &Palette) -> serde_json::Value {
    let classes: Vec<serde_json::Value> = p
        .classes
        .iter()
        .map(|c| {
            let (r, g) = (f64::from(c.mean[0]), f64::from(c.mean[1]));
            let hue = hue_deg(r, g, (1.0 - r - g).max(0.0));
            serde_json::json!({
                "name": c.name,
                "hue_deg": [(hue - 20.0).rem_euclid(360.0), (hue + 20.0).rem_euclid(360.0)],
                "min_saturation": 0.3,
                "min_value": f64::from(c.min_brightness) / 255.0,
            })
        })
        .collect();
    serde_json::json!({ "classes": classes, "min_area_px": 3, "max_area_px": 5000 })
}

/// HSV hue (degrees) of an RGB triple.
fn hue_deg(r: f64, g: f64, b: f64) -> f64 {
    let max = r.max(g).max(b);
    let d = max - r.min(g).min(b);
    if d <= 0.0 {
        return 0.0;
    }
    let h = if max == r {
        ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        (b - r) / d + 2.0
    } else {
        (r - g) / d + 4.0
    };
    60.0 * h
}

/// The Python that runs the peer: `ASTERISM_PYTHON` when set, else the virtual environment that
/// `tools/python-env.sh` makes under `target/py`, else `python3` on the `PATH`.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("ASTERISM_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/py/bin/python3");
    if venv.exists() {
        venv
    } else {
        PathBuf::from("python3")
    }
}

/// Runs the peer on the frames in `dir`; `Err` says why it could not run (no python3, no cv2…).
pub fn run(
    dir: &Path,
    palette: &Palette,
    repeat: usize,
    points: usize,
    window: usize,
    levels: usize,
) -> anyhow::Result<PeerReport> {
    let palette_path = dir.join("palette.json");
    std::fs::write(&palette_path, serde_json::to_string(&hsv_palette(palette))?)?;
    let out_path = dir.join("opencv.json");
    let python = python();
    let out = Command::new(&python)
        .arg(script())
        .arg("--frames")
        .arg(dir)
        .arg("--palette")
        .arg(&palette_path)
        .args([
            "--repeat",
            &repeat.to_string(),
            "--points",
            &points.to_string(),
        ])
        .args([
            "--window",
            &window.to_string(),
            "--levels",
            &levels.to_string(),
        ])
        .arg("--json")
        .arg(&out_path)
        .output()
        .map_err(|e| anyhow::anyhow!("{}: {e}", python.display()))?;
    anyhow::ensure!(
        out.status.success(),
        "{} failed ({}): {}",
        script().display(),
        out.status,
        String::from_utf8_lossy(&out.stderr).trim()
    );
    let text = std::fs::read_to_string(&out_path)?;
    Ok(serde_json::from_str(&text)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hues_by_hand() {
        assert_eq!(hue_deg(1.0, 0.0, 0.0), 0.0);
        assert_eq!(hue_deg(0.0, 1.0, 0.0), 120.0);
        assert_eq!(hue_deg(0.0, 0.0, 1.0), 240.0);
        assert_eq!(hue_deg(0.5, 0.5, 0.0), 60.0);
        assert_eq!(hue_deg(0.5, 0.0, 0.5), 300.0);
    }
}
