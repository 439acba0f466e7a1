//! The OpenCV peer: `opencv_peer.py` (beside this file, opencv-python-headless) as one long-lived
//! child on the same PNG frames, pinned to the bench's core and single-threaded, timing on
//! request so that its repetitions alternate with Asterism's.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use asterism_edge::vision::Palette;
use serde::Deserialize;

/// The peer script, written next to the frames when the peer starts.
const SCRIPT: &str = include_str!("opencv_peer.py");

/// What the child says once its frames are loaded.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
pub struct Hello {
    /// `cv2.__version__`.
    pub opencv_version: String,
    /// `cv2.getNumThreads()` while timing.
    pub threads: i64,
    /// Frames loaded.
    pub frames: usize,
    /// LED blobs per frame.
    pub led_blobs_per_frame: Vec<usize>,
    /// Corners per frame.
    pub corners_per_frame: Vec<usize>,
}

#[derive(Deserialize)]
struct Samples {
    ns: Vec<i64>,
}

/// The running child.
pub struct Peer {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    /// Its greeting.
    pub hello: Hello,
}

impl Peer {
    /// Starts the peer on the frames in `dir` (`frame000.png`, …), pinned to `core` when given;
    /// `Err` says why it could not run (no python3, no cv2…).
    pub fn start(
        dir: &Path,
        palette: &Palette,
        points: usize,
        window: usize,
        levels: usize,
        core: Option<usize>,
    ) -> anyhow::Result<Self> {
        let palette_path = dir.join("palette.json");
        std::fs::write(&palette_path, serde_json::to_string(&hsv_palette(palette))?)?;
        let script = dir.join("opencv_peer.py");
        std::fs::write(&script, SCRIPT)?;
        let python = python();
        let mut cmd = Command::new(&python);
        cmd.arg(&script)
            .arg("--frames")
            .arg(dir)
            .arg("--palette")
            .arg(&palette_path)
            .args(["--points", &points.to_string()])
            .args(["--window", &window.to_string()])
            .args(["--levels", &levels.to_string()]);
        if let Some(c) = core {
            cmd.args(["--core", &c.to_string()]);
        }
        let err_path = dir.join("opencv_peer.err");
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&err_path)?)
            .spawn()
            .map_err(|e| anyhow::anyhow!("{}: {e}", python.display()))?;
        let stdin = child.stdin.take().expect("piped");
        let mut stdout = BufReader::new(child.stdout.take().expect("piped"));
        let hello = match read_line(&mut stdout) {
            Ok(line) => serde_json::from_str(&line)?,
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                let err = std::fs::read_to_string(&err_path).unwrap_or_default();
                anyhow::bail!("{e:#}: {}", err.trim());
            }
        };
        Ok(Self {
            child,
            stdin,
            stdout,
            hello,
        })
    }

    /// `warmup` untimed and `repeat` timed runs of `op` on frame `frame` in the child; the timed
    /// runs' times, ms.
    pub fn time(
        &mut self,
        op: &str,
        frame: usize,
        repeat: usize,
        warmup: usize,
    ) -> anyhow::Result<Vec<f64>> {
        let req =
            serde_json::json!({ "op": op, "frame": frame, "repeat": repeat, "warmup": warmup });
        writeln!(self.stdin, "{req}")?;
        self.stdin.flush()?;
        let s: Samples = serde_json::from_str(&read_line(&mut self.stdout)?)?;
        Ok(s.ns.iter().map(|&n| n as f64 / 1e6).collect())
    }
}

/// One line from the child; `Err` when it has exited.
fn read_line(r: &mut BufReader<ChildStdout>) -> anyhow::Result<String> {
    let mut line = String::new();
    anyhow::ensure!(r.read_line(&mut line)? > 0, "the OpenCV peer exited");
    Ok(line)
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin);
        let _ = self.stdin.flush();
        let _ = self.child.wait();
    }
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
