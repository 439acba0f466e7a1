//! Scenario sections for the LEDs, their flash timing, and the camera with its mounting.

use super::{ScenarioError, finite, in_range, invalid, non_negative, positive};
use asterism_model::CameraMount;
use nalgebra::Vector3;
use serde::Deserialize;
use std::collections::BTreeMap;

/// `[leds]`: how an LED looks to the camera.
///
/// An LED is drawn as a Gaussian spot centred on the projection of its centre, with the second moment of
/// its diffuser disc (σ² = r²/4 per axis) plus the optics' blur, and the flux of that disc; so a lit LED's
/// intensity-weighted centroid is its projected centre.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Leds {
    /// Radiance of a lit LED's diffuser as DN per second of overlap between flash and exposure at gain 1.
    /// Default 30000: with the default camera a 2.8 m ceiling (1.9 m above the lens) peaks near 225 DN
    /// at a 5 ms exposure, bright but unsaturated, so sub-pixel centroids are not clipped.
    pub radiance_dn_per_s: f64,
    /// Diameter of the LED's diffuser disc (m). Default 0.02: a 5 mm LED behind a 20 mm diffuser dome.
    pub diameter_m: f64,
    /// Gaussian blur of the optics (px). Default 0.6: a good M12 lens at f/2.8 on 6 µm pixels.
    pub psf_sigma_px: f64,
    /// Sensor RGB response (0–1 each) per palette colour name. Default: red, green, blue, yellow, cyan,
    /// magenta, white, orange with typical Bayer-camera crosstalk.
    pub colours: BTreeMap<String, [f64; 3]>,
    /// Flash timing relative to the exposure; defaults in [`Flash`].
    pub flash: Flash,
}

impl Default for Leds {
    fn default() -> Self {
        let colours = [
            ("red", [1.0, 0.12, 0.06]),
            ("green", [0.1, 1.0, 0.25]),
            ("blue", [0.08, 0.3, 1.0]),
            ("yellow", [1.0, 0.85, 0.1]),
            ("cyan", [0.1, 0.9, 1.0]),
            ("magenta", [1.0, 0.15, 0.9]),
            ("white", [1.0, 1.0, 1.0]),
            ("orange", [1.0, 0.45, 0.05]),
        ]
        .into_iter()
        .map(|(n, c)| (n.to_string(), c))
        .collect();
        Self {
            radiance_dn_per_s: 30000.0,
            diameter_m: 0.02,
            psf_sigma_px: 0.6,
            colours,
            flash: Flash::default(),
        }
    }
}

impl Leds {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        non_negative("leds.radiance_dn_per_s", self.radiance_dn_per_s)?;
        positive("leds.diameter_m", self.diameter_m)?;
        in_range("leds.psf_sigma_px", self.psf_sigma_px, 0.3, 10.0)?;
        for (name, c) in &self.colours {
            for v in c {
                in_range(&format!("leds.colours.{name}"), *v, 0.0, 1.0)?;
            }
        }
        self.flash.validate()
    }
}

/// `[leds.flash]`: the IR handshake that makes landmarks flash while the camera exposes (§3.1 of the
/// landmark paper). When synchronised, each frame fires the robot's trigger into the simulated IR world
/// ([`crate::trigger::IrWorld`]): landmarks whose downward cone covers the robot queue it first-in
/// first-out (shared with every other robot in the same world), flash for `length_s`, and the shutter
/// opens `shutter_delay_s` after the first answer.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Flash {
    /// Whether the IR handshake synchronises flash and shutter. When false, every landmark flashes
    /// freely every `free_period_s` and an exposure catches only what overlaps. Default true.
    pub synchronized: bool,
    /// First answer → shutter opens (s). Default 0.0005: the landmark lights up half a millisecond
    /// before the shutter opens, time for the controller to see the answer and strobe the sensor.
    pub shutter_delay_s: f64,
    /// Flash length (s). Default 0.006: covers the default 5 ms exposure with margin for the jitter.
    pub length_s: f64,
    /// σ of the timing jitter of IR decode, answer and shutter (s), clamped at ±4σ. Default 0.0001:
    /// microcontroller interrupt latency.
    pub jitter_sigma_s: f64,
    /// Trigger emission → a landmark decodes it (s). Default 0.0001.
    pub ir_latency_s: f64,
    /// Half-angle of each landmark's downward IR cone (degrees). Default 60: a wide-angle IR LED
    /// and photodiode pair, reaching 3.5 m sideways from a robot 2 m below.
    pub ir_cone_half_angle_deg: f64,
    /// Slant range of the IR link (m). Default 6.0.
    pub ir_range_m: f64,
    /// Pause between two flash windows of one landmark (s), when it serves queued robots. Default
    /// 0.0005.
    pub turnaround_s: f64,
    /// How long the robot waits for a first answer before exposing unlit (s). Default 0.01.
    pub answer_timeout_s: f64,
    /// Most robots a landmark queues at once. Default 8.
    pub queue_capacity: usize,
    /// Probability that a landmark in range misses a trigger and stays dark. Default 0.
    pub miss_probability: f64,
    /// Period (s) of free-running flashes when not synchronised. Default 0.05.
    pub free_period_s: f64,
    /// Also expose a frame with the LEDs dark right after each lit one, and detect LEDs in the
    /// difference (lit − dark), which cancels ambient light. Needs `synchronized`. Default false.
    pub difference_image: bool,
}

impl Default for Flash {
    fn default() -> Self {
        Self {
            synchronized: true,
            shutter_delay_s: 0.0005,
            length_s: 0.006,
            jitter_sigma_s: 0.0001,
            ir_latency_s: 0.0001,
            ir_cone_half_angle_deg: 60.0,
            ir_range_m: 6.0,
            turnaround_s: 0.0005,
            answer_timeout_s: 0.01,
            queue_capacity: 8,
            miss_probability: 0.0,
            free_period_s: 0.05,
            difference_image: false,
        }
    }
}

impl Flash {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        non_negative("leds.flash.shutter_delay_s", self.shutter_delay_s)?;
        positive("leds.flash.length_s", self.length_s)?;
        non_negative("leds.flash.jitter_sigma_s", self.jitter_sigma_s)?;
        non_negative("leds.flash.ir_latency_s", self.ir_latency_s)?;
        in_range(
            "leds.flash.ir_cone_half_angle_deg",
            self.ir_cone_half_angle_deg,
            1.0,
            90.0,
        )?;
        non_negative("leds.flash.ir_range_m", self.ir_range_m)?;
        non_negative("leds.flash.turnaround_s", self.turnaround_s)?;
        non_negative("leds.flash.answer_timeout_s", self.answer_timeout_s)?;
        if self.queue_capacity == 0 {
            return Err(invalid("leds.flash.queue_capacity", "must be ≥ 1"));
        }
        in_range(
            "leds.flash.miss_probability",
            self.miss_probability,
            0.0,
            1.0,
        )?;
        if self.difference_image && !self.synchronized {
            return Err(invalid(
                "leds.flash.difference_image",
                "needs synchronized = true (a free-running flash gives no dark frame)",
            ));
        }
        positive("leds.flash.free_period_s", self.free_period_s)
    }

    /// The simulated IR world's parameters for these settings.
    pub fn trigger_config(&self) -> crate::trigger::IrWorldConfig {
        crate::trigger::IrWorldConfig {
            cone_half_angle_rad: self.ir_cone_half_angle_deg.to_radians(),
            max_range_m: self.ir_range_m,
            ir_latency_s: self.ir_latency_s,
            flash_s: self.length_s,
            turnaround_s: self.turnaround_s,
            shutter_delay_s: self.shutter_delay_s,
            jitter_s: self.jitter_sigma_s,
            miss_probability: self.miss_probability,
            answer_timeout_s: self.answer_timeout_s,
            queue_capacity: self.queue_capacity,
        }
    }
}

/// Lens distortion model, as in ROS `camera_calibration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistortionModel {
    /// No distortion; `distortion` must be empty.
    Pinhole,
    /// Brown–Conrady `[k1, k2, p1, p2, k3]` (missing trailing coefficients are 0).
    PlumbBob,
    /// Kannala–Brandt fisheye `[k1, k2, k3, k4]`: r = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸).
    Equidistant,
}

/// `[camera]`: the upward camera's sensor and optics. Pixels: origin at the top-left pixel's centre, x
/// right, y down.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Camera {
    /// Image width (px). Default 640.
    pub width: u32,
    /// Image height (px). Default 480.
    pub height: u32,
    /// Focal length along x (px). Default 400: a 77° × 62° field of view at 640×480, which sees a
    /// 3.0 m × 2.3 m patch of a 2.8 m ceiling from a 0.9 m mast.
    pub fx: f64,
    /// Focal length along y (px). Default 400.
    pub fy: f64,
    /// Principal point x (px). Default 319.5, the image centre.
    pub cx: f64,
    /// Principal point y (px). Default 239.5.
    pub cy: f64,
    /// Distortion model. Default `plumb_bob`.
    pub model: DistortionModel,
    /// Distortion coefficients for `model`. Default `[-0.05, 0.01, 0, 0, 0]`: mild barrel distortion.
    pub distortion: Vec<f64>,
    /// Exposure time (s). Default 0.005: short enough to darken the room (the paper's minimised aperture)
    /// and to keep motion blur under a pixel at walking speed.
    pub exposure_s: f64,
    /// Analogue gain (×). Default 1.
    pub gain: f64,
    /// Read noise σ (DN at the output). Default 2.0: a typical global-shutter CMOS at 8 bits.
    pub read_noise_dn: f64,
    /// Conversion factor (electrons per DN at gain 1); shot noise σ = √(signal/k) DN at gain 1.
    /// Default 40: ≈ 10 ke⁻ full well over 255 DN.
    pub electrons_per_dn: f64,
    /// Whether noise is added at all (false renders noiseless frames for ground-truth checks). Default true.
    pub noise: bool,
    /// Whether motion during the exposure blurs the image. Default true.
    pub motion_blur: bool,
    /// Most sub-poses per exposure for motion blur (1–16); fewer are used when the motion is below a pixel.
    /// Default 4.
    pub blur_samples: u32,
    /// The camera's mounting on the robot; defaults in [`Mount`].
    pub mount: Mount,
    /// How far the calibration the pipeline is given differs from this true camera; defaults in
    /// [`CalibrationError`].
    pub calibration_error: CalibrationError,
}

impl Default for Camera {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            fx: 400.0,
            fy: 400.0,
            cx: 319.5,
            cy: 239.5,
            model: DistortionModel::PlumbBob,
            distortion: vec![-0.05, 0.01, 0.0, 0.0, 0.0],
            exposure_s: 0.005,
            gain: 1.0,
            read_noise_dn: 2.0,
            electrons_per_dn: 40.0,
            noise: true,
            motion_blur: true,
            blur_samples: 4,
            mount: Mount::default(),
            calibration_error: CalibrationError::default(),
        }
    }
}

impl Camera {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        if !(16..=8192).contains(&self.width) || !(16..=8192).contains(&self.height) {
            return Err(invalid(
                "camera.width",
                "width and height must be within 16..=8192",
            ));
        }
        for (f, v) in [("camera.fx", self.fx), ("camera.fy", self.fy)] {
            in_range(f, v, 1.0, 100_000.0)?;
        }
        // The principal point lies within a frame's width (height) of the image.
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        in_range("camera.cx", self.cx, -w, 2.0 * w)?;
        in_range("camera.cy", self.cy, -h, 2.0 * h)?;
        finite("camera.distortion", &self.distortion)?;
        let max = match self.model {
            DistortionModel::Pinhole => 0,
            DistortionModel::PlumbBob => 5,
            DistortionModel::Equidistant => 4,
        };
        if self.distortion.len() > max {
            return Err(invalid(
                "camera.distortion",
                &format!("at most {max} coefficients for this model"),
            ));
        }
        in_range("camera.exposure_s", self.exposure_s, 1e-6, 1.0)?;
        in_range("camera.gain", self.gain, 0.1, 64.0)?;
        non_negative("camera.read_noise_dn", self.read_noise_dn)?;
        positive("camera.electrons_per_dn", self.electrons_per_dn)?;
        if !(1..=16).contains(&self.blur_samples) {
            return Err(invalid("camera.blur_samples", "must be within 1..=16"));
        }
        self.mount.validate()?;
        self.calibration_error.validate()
    }
}

/// `[camera.mount]`: where the camera sits on the robot, and how its body rocks. The nominal mount
/// is [`Mount::camera_mount`] (angle convention in `asterism_model::CameraMount`).
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Mount {
    /// Camera centre in the base frame (m; x forward, y left, z up). Default `[0.1, 0, 0.9]`: on a mast
    /// just ahead of the axle, at a wheelchair's armrest height.
    pub offset_m: [f64; 3],
    /// Nominal roll about base x (rad). Default 0.
    pub roll_rad: f64,
    /// Nominal pitch about base y (rad); positive tips the optical axis forward. Default 0.
    pub pitch_rad: f64,
    /// Nominal yaw about base z (rad). Default 0.
    pub yaw_rad: f64,
    /// σ of the robot body's roll and pitch from rocking (rad), each axis. Default 0.0035 (0.2°): a person
    /// shifting on a wheelchair seat, or an AGV on an uneven floor.
    pub tilt_sigma_rad: f64,
    /// Correlation time of the rocking (s), a first-order Gauss–Markov process. Default 0.5.
    pub tilt_time_constant_s: f64,
    /// The rocking σ (rad) the simulated robot declares in its hello, as its `edge.toml`
    /// `rocking_sigma_deg` would: what its operator knows about the floor, not the truth. Default
    /// 0: nothing declared, the server's defaults apply. The declared correlation time is
    /// `tilt_time_constant_s`.
    pub declared_rocking_sigma_rad: f64,
    /// The residual calibration σ (rad) the simulated robot declares in its hello, as its
    /// `edge.toml` `calibration_sigma_deg` would. Default 0: nothing declared, the server's
    /// `filter.fix_common_sigma_rad` applies.
    pub declared_calibration_sigma_rad: f64,
}

impl Mount {
    /// What the robot's hello declares about its bearings: the declared calibration σ, the
    /// declared rocking and its correlation time (nothing when none is declared).
    pub fn declared_errors(&self) -> asterism_proto::v1::BearingErrors {
        let declared = self.declared_rocking_sigma_rad > 0.0;
        asterism_proto::v1::BearingErrors {
            calibration_sigma_rad: self.declared_calibration_sigma_rad,
            rocking_sigma_rad: self.declared_rocking_sigma_rad,
            rocking_time_constant_s: if declared {
                self.tilt_time_constant_s
            } else {
                0.0
            },
        }
    }

    /// The nominal camera mount (offset and tilt, without the rocking).
    pub fn camera_mount(&self) -> CameraMount {
        CameraMount {
            offset_m: Vector3::from(self.offset_m),
            roll_rad: self.roll_rad,
            pitch_rad: self.pitch_rad,
            yaw_rad: self.yaw_rad,
        }
    }
}

impl Default for Mount {
    fn default() -> Self {
        Self {
            offset_m: [0.1, 0.0, 0.9],
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: 0.0,
            tilt_sigma_rad: 0.0035,
            tilt_time_constant_s: 0.5,
            declared_rocking_sigma_rad: 0.0,
            declared_calibration_sigma_rad: 0.0,
        }
    }
}

impl Mount {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        finite("camera.mount.offset_m", &self.offset_m)?;
        for (f, v) in [
            ("camera.mount.roll_rad", self.roll_rad),
            ("camera.mount.pitch_rad", self.pitch_rad),
        ] {
            in_range(f, v, -0.5, 0.5)?;
        }
        finite("camera.mount.yaw_rad", &[self.yaw_rad])?;
        in_range("camera.mount.tilt_sigma_rad", self.tilt_sigma_rad, 0.0, 0.2)?;
        in_range(
            "camera.mount.declared_rocking_sigma_rad",
            self.declared_rocking_sigma_rad,
            0.0,
            0.2,
        )?;
        in_range(
            "camera.mount.declared_calibration_sigma_rad",
            self.declared_calibration_sigma_rad,
            0.0,
            0.1,
        )?;
        positive(
            "camera.mount.tilt_time_constant_s",
            self.tilt_time_constant_s,
        )
    }
}

/// `[camera.calibration_error]`: residual calibration error. The renderer uses the true camera above; a
/// consumer builds the pipeline's calibration with [`Camera::believed`], which applies these offsets.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationError {
    /// Relative focal-length error (fraction). Default 0.002: a checkerboard calibration's typical residual.
    pub focal_fraction: f64,
    /// Principal-point error (px, added to cx and cy). Default `[0.5, -0.4]`.
    pub principal_px: [f64; 2],
    /// Mount roll and pitch error (rad). Default `[0.001, -0.001]` (≈ 0.06°): a levelled mast.
    pub mount_tilt_rad: [f64; 2],
}

impl Default for CalibrationError {
    fn default() -> Self {
        Self {
            focal_fraction: 0.002,
            principal_px: [0.5, -0.4],
            mount_tilt_rad: [0.001, -0.001],
        }
    }
}

impl CalibrationError {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        in_range(
            "camera.calibration_error.focal_fraction",
            self.focal_fraction,
            -0.1,
            0.1,
        )?;
        // A residual, not a recalibration: a few pixels and a few degrees at most.
        for v in self.principal_px {
            in_range("camera.calibration_error.principal_px", v, -100.0, 100.0)?;
        }
        for v in self.mount_tilt_rad {
            in_range("camera.calibration_error.mount_tilt_rad", v, -0.2, 0.2)?;
        }
        Ok(())
    }
}

impl Camera {
    /// The camera as its (imperfect) calibration describes it: what the vision pipeline should be given.
    pub fn believed(&self) -> Camera {
        let e = &self.calibration_error;
        let mut c = self.clone();
        c.fx *= 1.0 + e.focal_fraction;
        c.fy *= 1.0 + e.focal_fraction;
        c.cx += e.principal_px[0];
        c.cy += e.principal_px[1];
        c.mount.roll_rad += e.mount_tilt_rad[0];
        c.mount.pitch_rad += e.mount_tilt_rad[1];
        c.calibration_error = CalibrationError {
            focal_fraction: 0.0,
            principal_px: [0.0, 0.0],
            mount_tilt_rad: [0.0, 0.0],
        };
        c
    }
}
