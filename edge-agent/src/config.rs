//! The edge agent's configuration file (`asterism-edge run --config edge.toml`).
//! Relative paths are relative to the file's folder.
//!
//! ```toml
//! [server]
//! url = "http://127.0.0.1:50051"   # the server's gRPC address
//! robot_id = "wheelchair-1"
//! token = "rt_…"                   # or ASTERISM_ROBOT_TOKEN
//!
//! [camera]
//! images = "recording"             # a folder of PNG/JPEG frames (timestamps.txt optional)
//! format = "rgb"                   # "rgb" (colour LEDs) or "gray" (monochrome / IR)
//! rate_hz = 30.0                   # frame rate when there is no timestamps.txt
//! calibration = "camera.yaml"      # ROS camera_calibration or OpenCV YAML
//!
//! [mounting]                       # the camera's optical centre and tilt on the robot
//! offset_m = [0.1, 0.0, 0.9]       # base frame: x forward, y left, z up
//! roll_deg = 0.0
//! pitch_deg = 0.0
//! yaw_deg = 0.0
//!
//! [detector]
//! palette = "palette.json"         # from `asterism-edge calibrate-colors`; omit for monochrome
//!
//! [odometry]
//! csv = "recording/odometry.csv"   # t_s,x,y,theta,var_x,var_y,var_theta (cumulative, odometry frame)
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeConfig {
    /// Where to stream.
    pub server: ServerConfig,
    /// Where frames come from.
    pub camera: CameraConfig,
    /// The camera's pose on the robot.
    #[serde(default)]
    pub mounting: MountingConfig,
    /// Detector settings.
    #[serde(default)]
    pub detector: DetectorConfig,
    /// Where odometry comes from.
    pub odometry: OdometryConfig,
    /// Pace frames by their capture times (false: as fast as the server answers).
    #[serde(default = "yes")]
    pub realtime: bool,
}

fn yes() -> bool {
    true
}

/// `[server]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    /// gRPC address, e.g. `http://127.0.0.1:50051`.
    pub url: String,
    /// The robot's id as registered.
    pub robot_id: String,
    /// The robot's token; `ASTERISM_ROBOT_TOKEN` when absent.
    pub token: Option<String>,
}

/// `[camera]`: an image-sequence source.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Folder of frames.
    pub images: PathBuf,
    /// `rgb` or `gray`.
    #[serde(default = "rgb")]
    pub format: String,
    /// Frame rate without `timestamps.txt`, Hz.
    #[serde(default = "thirty")]
    pub rate_hz: f64,
    /// Calibration YAML.
    pub calibration: PathBuf,
}

fn rgb() -> String {
    "rgb".into()
}

fn thirty() -> f64 {
    30.0
}

/// `[mounting]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountingConfig {
    /// Optical centre in the base frame, metres.
    #[serde(default)]
    pub offset_m: [f64; 3],
    /// Roll about base x, degrees.
    #[serde(default)]
    pub roll_deg: f64,
    /// Pitch about base y, degrees.
    #[serde(default)]
    pub pitch_deg: f64,
    /// Yaw about base z, degrees.
    #[serde(default)]
    pub yaw_deg: f64,
}

/// `[detector]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorConfig {
    /// Palette JSON; monochrome mode without it.
    pub palette: Option<PathBuf>,
}

/// `[odometry]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdometryConfig {
    /// CSV of cumulative odometry: `t_s,x,y,theta,var_x,var_y,var_theta`.
    pub csv: PathBuf,
}

impl EdgeConfig {
    /// Reads and checks a configuration file; paths become relative to its folder.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("config {}: {e}", path.display()))?;
        let mut c: EdgeConfig =
            toml::from_str(&text).map_err(|e| anyhow::anyhow!("config {}: {e}", path.display()))?;
        let base = path.parent().unwrap_or(Path::new("."));
        let rebase = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        rebase(&mut c.camera.images);
        rebase(&mut c.camera.calibration);
        rebase(&mut c.odometry.csv);
        if let Some(p) = &mut c.detector.palette {
            rebase(p);
        }
        anyhow::ensure!(
            matches!(c.camera.format.as_str(), "rgb" | "gray"),
            "config {}: camera.format must be `rgb` or `gray`",
            path.display()
        );
        anyhow::ensure!(
            c.camera.rate_hz.is_finite() && c.camera.rate_hz > 0.0,
            "config {}: camera.rate_hz must be > 0",
            path.display()
        );
        Ok(c)
    }
}
