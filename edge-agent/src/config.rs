//! The edge agent's configuration file (`asterism-edge run --config edge.toml`).
//! Relative paths are relative to the file's folder.
//!
//! ```toml
//! [server]
//! url = "http://127.0.0.1:50051"   # the server's gRPC address
//! # urls = ["http://a:50051", "http://b:50051"]  # instead of url: 1–16 servers that share one
//! #                                # database, for failover (the link tries them in turn)
//! robot_id = "wheelchair-1"
//! token = "rt_…"                   # or ASTERISM_ROBOT_TOKEN
//! # url = "https://fleet.example:50051"  # TLS: then ca_file is required (for every https address)
//! # ca_file = "ca.crt"             # CA the server's certificate chains to (PEM)
//! # client_cert = "robot.crt"      # mutual TLS: this robot's certificate and key (PEM)
//! # client_key = "robot.key"
//! # server_name = "fleet.example"  # the name in the server's certificate, if not the URL's host
//! # keepalive_interval_s = 10.0    # HTTP/2 ping interval, s (0.1–600)
//! # keepalive_timeout_s = 20.0     # a ping unanswered this long ends the stream: next address
//!
//! [camera]
//! source = "images"                # "images" (a recording) or "v4l" (a live device)
//! images = "recording"             # images: a folder of PNG/JPEG frames (timestamps.txt optional)
//! rate_hz = 30.0                   # images: frame rate without timestamps.txt; v4l: frame rate
//! # device = "/dev/video0"         # v4l: the device (needs the `v4l` cargo feature)
//! # width = 640                    # v4l: frame size, pixels
//! # height = 480
//! # exposure_us = 5000             # v4l: manual exposure (µs); auto without it
//! format = "rgb"                   # "rgb" (colour LEDs) or "gray" (monochrome / IR)
//! calibration = "camera.yaml"      # ROS camera_calibration or OpenCV YAML
//!
//! # [trigger]                      # optional: the IR trigger controller (docs/trigger-protocol.md)
//! # device = "/dev/ttyACM0"
//! # baud = 115200
//! # robot_code = 7                 # this robot's IR code
//! # exposure_s = 0.005             # exposure the controller strobes
//! # timeout_ms = 50                # longest exchange
//! # ir_range_m = 6.0               # the IR link's slant range and the landmarks' cone, sent in
//! # ir_cone_half_angle_deg = 60.0  # the hello: a landmark out of reach is dark, not misread
//!
//! [mounting]                       # the camera's optical centre and tilt on the robot
//! offset_m = [0.1, 0.0, 0.9]       # base frame: x forward, y left, z up
//! roll_deg = 0.0
//! pitch_deg = 0.0
//! yaw_deg = 0.0
//! # calibration_sigma_deg = 0.1    # residual calibration error (server default without it)
//! # rocking_sigma_deg = 1.0        # how much the robot rocks on its floor, per axis
//! # rocking_time_constant_s = 0.5  # how long one rocking tilt lasts
//!
//! [detector]
//! palette = "palette.json"         # from `asterism-edge calibrate-colors`; omit for monochrome
//!
//! # [motion]                       # optional: this robot's own limits, sent in its hello; the
//! # max_speed_m_s = 1.5            # server refuses faster odometry as a jump (default: its
//! # max_turn_rate_rad_s = 3.0      # [filter] max_speed_m_s and max_turn_rate_rad_s)
//!
//! [odometry]
//! mode = "wheels"                  # "wheels", "visual" (ceiling optical flow, no encoders) or "both"
//! # wheels and both need exactly one of:
//! csv = "recording/odometry.csv"   # a recording: t_s,x,y,theta,var_x,var_y,var_theta per line
//! # udp = "127.0.0.1:7700"         # live: the robot's software sends the same lines as datagrams
//! # ros2 = "odom"                  # live: nav_msgs/Odometry on this ROS 2 topic (in the namespace
//! #                                # and domain of [pose_out.ros2], which it needs)
//!
//! # [visual_odometry]              # visual and both: settings (vision::odometry::VoParams, all optional)
//! # ceiling_height_m = 2.5         # above the camera, until landmarks give it
//! # max_tracks = 300
//!
//! # [pose_out]                     # the robot-side pose (docs/robot.md), all optional:
//! # udp = "127.0.0.1:9870"         # one JSON datagram per pose to this address
//! # link_timeout_s = 3.0           # no server pose this long: status link_lost
//! # (and tracking_age_s, blend_s, gate_chi2, history_s, map_frame, odom_frame, base_frame)
//!
//! # [pose_out.ros2]                # ROS 2: <ns>/asterism/pose, map → odom on <ns>/tf, /diagnostics,
//! # domain_id = 0                  # <ns>/initialpose in (docs/robot.md); default ROS_DOMAIN_ID
//! # namespace = "/wheelchair_1"    # default: the robot id made a ROS name
//! # rest_url = "http://127.0.0.1:8080"  # the server's REST API, for /initialpose
//! # api_key = "ak_…"               # admin key for it, or ASTERISM_API_KEY
//! # (and enabled, pose_topic, tf_topic, diagnostics_topic, initialpose_topic, transform_tolerance_s)
//!
//! # [imu]                          # optional: level the bearings by the robot's roll and pitch
//! # udp = "127.0.0.1:9871"         # lines t_s,roll_rad,pitch_rad (docs/robot.md), or
//! # ros2 = "imu"                   # the robot's sensor_msgs/Imu (with [pose_out.ros2])
//! # max_age_s = 0.05               # a reading holds this long after its time
//!
//! # [places]                       # optional: visual words for place recognition
//! # vocabulary = "rooms.json"      # from GET /v1/vocabularies/{id}
//! # every_frames = 10              # send the words of one frame in this many
//! ```

use std::path::{Path, PathBuf};

use asterism_model::{CameraMount, SettingError};
use nalgebra::Vector3;
use serde::Deserialize;

mod motion;
mod server;
mod trigger;
pub use motion::MotionConfig;
pub use server::{MAX_URLS, ServerConfig};
pub use trigger::TriggerConfig;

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
    /// The robot's own top speed and turn rate (the server's defaults without them).
    #[serde(default)]
    pub motion: MotionConfig,
    /// Visual odometry settings (used with `odometry.mode` = `visual` or `both`).
    #[serde(default)]
    pub visual_odometry: crate::vision::odometry::VoParams,
    /// The IR trigger controller; frames are not triggered without it.
    pub trigger: Option<TriggerConfig>,
    /// The robot-side pose: its sinks and its link-loss behaviour.
    #[serde(default)]
    pub pose_out: crate::pose_out::PoseOutConfig,
    /// Visual words for place recognition; none are sent without it.
    pub places: Option<PlacesConfig>,
    /// An IMU's roll and pitch to level the bearings by; none without it.
    pub imu: Option<ImuConfig>,
    /// Pace frames by their capture times (false: as fast as the server answers).
    #[serde(default = "yes")]
    pub realtime: bool,
}

fn yes() -> bool {
    true
}

/// `[camera]`: a recording or a live device.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// `images` or `v4l`.
    #[serde(default = "images")]
    pub source: String,
    /// Folder of frames (`images`).
    pub images: Option<PathBuf>,
    /// Video4Linux device (`v4l`).
    pub device: Option<PathBuf>,
    /// Frame width, pixels (`v4l`).
    #[serde(default = "vga_width")]
    pub width: u32,
    /// Frame height, pixels (`v4l`).
    #[serde(default = "vga_height")]
    pub height: u32,
    /// Manual exposure, µs (`v4l`); the driver's automatic exposure without it.
    pub exposure_us: Option<u32>,
    /// `rgb` or `gray`.
    #[serde(default = "rgb")]
    pub format: String,
    /// Frame rate, Hz: of a recording without `timestamps.txt`, or asked of a device.
    #[serde(default = "thirty")]
    pub rate_hz: f64,
    /// Calibration YAML.
    pub calibration: PathBuf,
}

fn images() -> String {
    "images".into()
}

fn vga_width() -> u32 {
    640
}

fn vga_height() -> u32 {
    480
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
    /// One-σ residual calibration error of the camera (principal point, focal length, mount
    /// tilt), degrees, 0..=11; sent in the hello, it replaces the server's default for this
    /// robot. Absent: the server's `[filter] fix_common_sigma_rad`.
    #[serde(default)]
    pub calibration_sigma_deg: Option<f64>,
    /// One-σ tilt of the camera from the robot rocking on its floor, per axis, degrees, 0..=11
    /// (a wheelchair seat or a rough floor: 0.5–2°). Absent: no rocking beyond the calibration σ.
    #[serde(default)]
    pub rocking_sigma_deg: Option<f64>,
    /// How long one rocking tilt lasts, seconds (0..=60, default 0.5).
    #[serde(default)]
    pub rocking_time_constant_s: Option<f64>,
}

impl MountingConfig {
    /// What the hello declares about the bearings' errors (degrees turned to radians).
    pub fn bearing_errors(&self) -> asterism_proto::v1::BearingErrors {
        asterism_proto::v1::BearingErrors {
            calibration_sigma_rad: self.calibration_sigma_deg.unwrap_or(0.0).to_radians(),
            rocking_sigma_rad: self.rocking_sigma_deg.unwrap_or(0.0).to_radians(),
            rocking_time_constant_s: self.rocking_time_constant_s.unwrap_or(0.5),
        }
    }

    /// The camera mount this section describes (degrees turned to radians).
    pub fn camera_mount(&self) -> CameraMount {
        CameraMount {
            offset_m: Vector3::from(self.offset_m),
            roll_rad: self.roll_deg.to_radians(),
            pitch_rad: self.pitch_deg.to_radians(),
            yaw_rad: self.yaw_deg.to_radians(),
        }
    }
}

/// `[detector]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorConfig {
    /// Palette JSON; monochrome mode without it.
    pub palette: Option<PathBuf>,
}

/// `[imu]`: roll and pitch lines (`t_s,roll_rad,pitch_rad`, `crate::agent::imu`) that level each
/// frame's bearings before they are sent.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuConfig {
    /// The UDP address to receive the lines on (this or `ros2`).
    pub udp: Option<std::net::SocketAddr>,
    /// The robot's `sensor_msgs/Imu` topic, relative to its ROS 2 namespace (this or `udp`;
    /// needs `[pose_out.ros2]`).
    pub ros2: Option<String>,
    /// How long a reading holds after its time, s (0–1; the IMU's latency). Default 0.05.
    #[serde(default = "imu_max_age")]
    pub max_age_s: f64,
}

fn imu_max_age() -> f64 {
    0.05
}

/// `[places]`: visual words for the server's place recognition.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlacesConfig {
    /// The vocabulary file (as downloaded from the server).
    pub vocabulary: PathBuf,
    /// Send the words of one frame in this many (1–1000). Default 10.
    #[serde(default = "ten")]
    pub every_frames: u32,
}

fn ten() -> u32 {
    10
}

/// `[odometry]`: which odometry the robot streams and, for wheels, exactly one source.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdometryConfig {
    /// Wheels, visual odometry or both. Default wheels.
    #[serde(default)]
    pub mode: crate::agent::OdometryMode,
    /// CSV of cumulative odometry: `t_s,x,y,theta,var_x,var_y,var_theta`.
    pub csv: Option<PathBuf>,
    /// Address to receive live odometry datagrams on (same lines as the CSV).
    pub udp: Option<std::net::SocketAddr>,
    /// ROS 2 topic of the robot's `nav_msgs/Odometry` (relative names in `[pose_out.ros2]`'s
    /// namespace), e.g. `odom`.
    pub ros2: Option<String>,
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
        if let Some(p) = &mut c.camera.images {
            rebase(p);
        }
        rebase(&mut c.camera.calibration);
        if let Some(p) = &mut c.odometry.csv {
            rebase(p);
        }
        if let Some(p) = &mut c.detector.palette {
            rebase(p);
        }
        if let Some(p) = &mut c.places {
            rebase(&mut p.vocabulary);
        }
        let s = &mut c.server;
        for p in [&mut s.ca_file, &mut s.client_cert, &mut s.client_key]
            .into_iter()
            .flatten()
        {
            rebase(p);
        }
        c.validate()
            .map_err(|e| anyhow::anyhow!("config {}: {e}", path.display()))?;
        Ok(c)
    }

    /// Checks the fields that serde cannot; the error names the field.
    fn validate(&self) -> Result<(), SettingError> {
        self.server.validate()?;
        self.validate_camera()?;
        self.motion.validate()?;
        self.validate_odometry()?;
        self.pose_out.validate()?;
        if let Some(p) = &self.places {
            SettingError::ensure(
                (1..=1000).contains(&p.every_frames),
                "places.every_frames",
                "must be in [1, 1000]",
            )?;
        }
        self.validate_imu()?;
        if let Some(t) = &self.trigger {
            t.validate()?;
        }
        Ok(())
    }

    /// `[camera]`: its source and what that source needs, the pixel format, the rate.
    fn validate_camera(&self) -> Result<(), SettingError> {
        let c = &self.camera;
        match c.source.as_str() {
            "images" => SettingError::ensure(
                c.images.is_some(),
                "camera.images",
                "is required with source = \"images\"",
            )?,
            "v4l" => SettingError::ensure(
                c.device.is_some(),
                "camera.device",
                "is required with source = \"v4l\"",
            )?,
            other => {
                return Err(SettingError::new(
                    "camera.source",
                    format!("must be `images` or `v4l`, got `{other}`"),
                ));
            }
        }
        SettingError::ensure(
            matches!(c.format.as_str(), "rgb" | "gray"),
            "camera.format",
            "must be `rgb` or `gray`",
        )?;
        SettingError::ensure(
            c.rate_hz.is_finite() && c.rate_hz > 0.0 && c.rate_hz <= 240.0,
            "camera.rate_hz",
            "must be in (0, 240]",
        )
    }

    /// `[odometry]` (one wheel source for the wheel modes, none for visual) and
    /// `[visual_odometry]`.
    fn validate_odometry(&self) -> Result<(), SettingError> {
        let o = &self.odometry;
        let sources = [o.csv.is_some(), o.udp.is_some(), o.ros2.is_some()];
        if o.mode.wheels() {
            SettingError::ensure(
                sources.iter().filter(|s| **s).count() == 1,
                "odometry",
                "needs exactly one of `csv` and `udp` (or `ros2`) (mode = wheels or both)",
            )?;
        } else {
            SettingError::ensure(
                !sources.contains(&true),
                "odometry.mode",
                "= \"visual\" uses none of odometry.csv, odometry.udp and odometry.ros2 (they \
                 are for wheel odometry)",
            )?;
        }
        if let Some(topic) = &o.ros2 {
            crate::pose_out::ros2::topic_name(topic)
                .map_err(|rule| SettingError::new("odometry.ros2", rule))?;
            SettingError::ensure(
                self.pose_out.ros2_enabled().is_some(),
                "odometry.ros2",
                "needs a [pose_out.ros2] section (enabled): its domain and namespace",
            )?;
        }
        if o.mode.visual() {
            self.visual_odometry
                .validate()
                .map_err(|e| SettingError::new("visual_odometry", format!("has {e}")))?;
        }
        Ok(())
    }

    /// `[imu]`: one source, ROS 2 only with a ROS 2 section, the age a reading holds.
    fn validate_imu(&self) -> Result<(), SettingError> {
        let Some(i) = &self.imu else { return Ok(()) };
        SettingError::ensure(
            i.udp.is_some() != i.ros2.is_some(),
            "imu",
            "needs exactly one of `udp` or `ros2`",
        )?;
        SettingError::ensure(
            i.ros2.is_none() || self.pose_out.ros2_enabled().is_some(),
            "imu.ros2",
            "needs a [pose_out.ros2] section (the ROS 2 domain and namespace)",
        )?;
        SettingError::ensure(
            (0.0..=1.0).contains(&i.max_age_s),
            "imu.max_age_s",
            format!("must be in [0, 1] s (got {})", i.max_age_s),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str) -> anyhow::Result<EdgeConfig> {
        let dir = tempfile::tempdir()?;
        let path = dir.path().join("edge.toml");
        std::fs::write(&path, text)?;
        EdgeConfig::load(&path)
    }

    #[test]
    fn the_example_robot_configuration_loads() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/edge.toml");
        let c = EdgeConfig::load(&path).unwrap();
        assert!(c.server.addresses()[0].starts_with("https://"));
        assert_eq!(c.camera.source, "v4l");
        let tls = crate::link::LinkTls::from_config(&c.server);
        // The example's certificate paths do not exist here: the error names the setting.
        assert!(tls.unwrap_err().to_string().contains("server.ca_file"));
    }

    const SERVER: &str = "[server]\nurl = \"http://127.0.0.1:1\"\nrobot_id = \"r\"\n";

    #[test]
    fn each_source_names_its_missing_or_bad_field() {
        let cases = [
            (
                "[camera]\ncalibration = \"c.yaml\"\n[odometry]\ncsv = \"o.csv\"\n",
                "camera.images",
            ),
            (
                "[camera]\nsource = \"v4l\"\ncalibration = \"c.yaml\"\n[odometry]\ncsv = \"o.csv\"\n",
                "camera.device",
            ),
            (
                "[camera]\nsource = \"usb\"\ncalibration = \"c.yaml\"\n[odometry]\ncsv = \"o.csv\"\n",
                "camera.source",
            ),
            (
                "[camera]\nimages = \"f\"\ncalibration = \"c.yaml\"\n[odometry]\n",
                "exactly one of `csv` and `udp`",
            ),
            (
                "[camera]\nimages = \"f\"\ncalibration = \"c.yaml\"\n[odometry]\nudp = \"127.0.0.1:7700\"\n\
                 [trigger]\ndevice = \"/dev/ttyACM0\"\nrobot_code = 7\nexposure_s = 0.5\n",
                "trigger.exposure_s",
            ),
        ];
        for (body, field) in cases {
            let err = format!("{:#}", load(&format!("{SERVER}{body}")).unwrap_err());
            assert!(err.contains(field), "{field}: {err}");
        }
    }

    #[test]
    fn odometry_modes_check_their_sources() {
        let cam = "[camera]\nimages = \"f\"\ncalibration = \"c.yaml\"\n";
        let c = load(&format!("{SERVER}{cam}[odometry]\nmode = \"visual\"\n")).unwrap();
        assert_eq!(c.odometry.mode, crate::agent::OdometryMode::Visual);
        assert_eq!(c.visual_odometry.max_tracks, 300);
        let cases = [
            (
                "[odometry]\nmode = \"visual\"\ncsv = \"o.csv\"\n",
                "odometry.csv",
            ),
            (
                "[odometry]\nmode = \"both\"\n",
                "exactly one of `csv` and `udp`",
            ),
            ("[odometry]\nmode = \"sonar\"\n", "mode"),
            (
                "[odometry]\nmode = \"visual\"\n[visual_odometry]\nceiling_height_m = -1.0\n",
                "ceiling_height_m",
            ),
        ];
        for (body, field) in cases {
            let err = format!("{:#}", load(&format!("{SERVER}{cam}{body}")).unwrap_err());
            assert!(err.contains(field), "{field}: {err}");
        }
    }

    #[test]
    fn an_imu_takes_exactly_one_source() {
        let base = format!(
            "{SERVER}[camera]\nimages = \"f\"\ncalibration = \"c.yaml\"\n[odometry]\nmode = \"visual\"\n"
        );
        let c = load(&format!("{base}[imu]\nudp = \"127.0.0.1:9871\"\n")).unwrap();
        let imu = c.imu.unwrap();
        assert_eq!((imu.udp.unwrap().port(), imu.max_age_s), (9871, 0.05));
        let cases = [
            ("[imu]\n", "exactly one of `udp` or `ros2`"),
            (
                "[imu]\nudp = \"127.0.0.1:9871\"\nros2 = \"imu\"\n",
                "exactly one of `udp` or `ros2`",
            ),
            ("[imu]\nros2 = \"imu\"\n", "[pose_out.ros2]"),
            (
                "[imu]\nudp = \"127.0.0.1:9871\"\nmax_age_s = 2.0\n",
                "imu.max_age_s",
            ),
        ];
        for (body, field) in cases {
            let err = format!("{:#}", load(&format!("{base}{body}")).unwrap_err());
            assert!(err.contains(field), "{field}: {err}");
        }
    }

    #[test]
    fn a_live_robot_config_loads_with_relative_paths_rebased() {
        let c = load(&format!(
            "{SERVER}[camera]\nsource = \"v4l\"\ndevice = \"/dev/video0\"\nexposure_us = 2000\n\
             calibration = \"c.yaml\"\n[odometry]\nudp = \"127.0.0.1:7700\"\n\
             [trigger]\ndevice = \"/dev/ttyACM0\"\nrobot_code = 7\n"
        ))
        .unwrap();
        assert!(c.camera.calibration.is_absolute());
        assert_eq!((c.camera.width, c.camera.height), (640, 480));
        let t = c.trigger.unwrap();
        assert_eq!((t.baud, t.exposure_s, t.timeout_ms), (115_200, 0.005, 50));
    }

    #[test]
    fn a_list_of_servers_loads_and_its_entries_are_checked_at_load() {
        let rest = "robot_id = \"r\"\n[camera]\nimages = \"f\"\ncalibration = \"c.yaml\"\n\
                    [odometry]\ncsv = \"o.csv\"\n";
        let c = load(&format!(
            "[server]\nurls = [\"http://a:1\", \"http://b:1\"]\n{rest}"
        ))
        .unwrap();
        assert_eq!(c.server.addresses(), ["http://a:1", "http://b:1"]);
        let err = format!(
            "{:#}",
            load(&format!(
                "[server]\nurls = [\"http://a:1\", \"b:1\"]\n{rest}"
            ))
            .unwrap_err()
        );
        assert!(err.contains("edge.toml: server.urls[1]"), "{err}");
        let err = format!("{:#}", load(&format!("[server]\n{rest}")).unwrap_err());
        assert!(err.contains("server.url"), "{err}");
    }
}
