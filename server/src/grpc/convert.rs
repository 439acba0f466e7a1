//! Validation of edge messages at the transport boundary, and conversion
//! between protobuf types and the server's own types. Every refusal names the
//! field that broke a rule.

use asterism_localize::filter::{OdomReading, TrackingStatus};
use asterism_model::CameraMount;
use asterism_proto::v1 as pb;
use nalgebra::{Matrix3, Vector3};

use crate::fleet::{LedInput, ObsError, ObservationInput, OdomSource, PoseSnapshot, Words};

/// Refusal of a stamp beyond `[limits] max_clock_skew_s` of the server clock.
pub const AHEAD_OF_SERVER: &str =
    "is ahead of the server clock by more than the allowed skew (limits.max_clock_skew_s)";
/// Refusal of a stamp beyond `[edge_link] max_ahead_s` of the edge clock estimated at the hello.
pub const AHEAD_OF_EDGE: &str = "is ahead of the edge's clock (estimated from the hello's sent_time) by more than edge_link.max_ahead_s";
/// Sequence numbers must stay below this (2^63), so a session can always go on.
pub const MAX_SEQ: u64 = 1 << 63;

/// Most a bearing's norm may differ from 1 before it is refused.
const BEARING_NORM_TOLERANCE: f64 = 1e-3;
/// Smallest accepted angular uncertainty, radians.
const MIN_SIGMA_RAD: f64 = 1e-6;
/// Largest accepted angular uncertainty, radians.
const MAX_SIGMA_RAD: f64 = 0.5;
/// Largest accepted |x|, |y| of cumulative odometry, metres.
const MAX_ODOM_M: f64 = 1.0e6;
/// Longest colour name, bytes.
const MAX_COLOUR_LEN: usize = 64;

fn invalid(field: impl Into<String>, message: impl Into<String>) -> ObsError {
    ObsError::invalid(field, message)
}

/// A field's path in an error, named only when there is an error: the checks run for every
/// field of every observation, and formatting paths such as `leds[3].bearing_x` up front costs
/// an allocation each.
trait FieldPath {
    fn path(self) -> String;
}

impl FieldPath for &str {
    fn path(self) -> String {
        self.to_owned()
    }
}

impl<F: FnOnce() -> String> FieldPath for F {
    fn path(self) -> String {
        self()
    }
}

fn finite(field: impl FieldPath, v: f64) -> Result<f64, ObsError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(invalid(field.path(), "must be a finite number"))
    }
}

/// Frame rate assumed for a hello that does not give one (Hz).
pub const DEFAULT_FRAME_RATE_HZ: f64 = 30.0;

/// What a hello declares about its bearings' errors, checked (each σ 0..=0.2 rad, the time
/// constant 0..=60 s; errors name `bearing_errors.<field>`), and the stream's frame rate (the
/// camera summary's, or [`DEFAULT_FRAME_RATE_HZ`] without one).
pub fn bearing_errors(
    hello: &pb::Hello,
) -> Result<(asterism_localize::filter::DeclaredErrors, f64), ObsError> {
    let e = hello.bearing_errors.unwrap_or_default();
    let within = |field: &'static str, v: f64, max: f64| {
        if v.is_finite() && (0.0..=max).contains(&v) {
            Ok(v)
        } else {
            Err(invalid(field, format!("must be a number in [0, {max}]")))
        }
    };
    let declared = asterism_localize::filter::DeclaredErrors {
        calibration_sigma_rad: within(
            "bearing_errors.calibration_sigma_rad",
            e.calibration_sigma_rad,
            0.2,
        )?,
        rocking_sigma_rad: within("bearing_errors.rocking_sigma_rad", e.rocking_sigma_rad, 0.2)?,
        rocking_time_constant_s: within(
            "bearing_errors.rocking_time_constant_s",
            e.rocking_time_constant_s,
            60.0,
        )?,
    };
    let rate = hello
        .camera
        .as_ref()
        .map(|c| c.frame_rate_hz)
        .filter(|r| r.is_finite() && *r > 0.0 && *r <= 1000.0)
        .unwrap_or(DEFAULT_FRAME_RATE_HZ);
    Ok((declared, rate))
}

/// The top speed and turn rate a hello declares, checked (each 0..=100; 0 or absent keeps the
/// server's `[filter]` value; errors name `motion_limits.<field>`).
pub fn motion_limits(hello: &pb::Hello) -> Result<crate::fleet::MotionLimits, ObsError> {
    let m = hello.motion_limits.unwrap_or_default();
    let declared = |field: &'static str, v: f64| {
        if v.is_finite() && (0.0..=100.0).contains(&v) {
            Ok((v > 0.0).then_some(v))
        } else {
            Err(invalid(
                field,
                "must be a number in [0, 100] (0: the server's default)",
            ))
        }
    };
    Ok(crate::fleet::MotionLimits {
        max_speed_m_s: declared("motion_limits.max_speed_m_s", m.max_speed_m_s)?,
        max_turn_rate_rad_s: declared("motion_limits.max_turn_rate_rad_s", m.max_turn_rate_rad_s)?,
    })
}

/// Longest IR range a hello may declare, metres.
pub const MAX_IR_RANGE_M: f64 = 100.0;

/// The IR reach a hello declares, checked (range in [0, 100] m, half-angle in [0, π/2] rad; a
/// zero field or none leaves the reach unknown; errors name `ir_reach.<field>`).
pub fn ir_reach(hello: &pb::Hello) -> Result<Option<asterism_localize::locate::IrReach>, ObsError> {
    let Some(r) = hello.ir_reach else {
        return Ok(None);
    };
    let within = |field: &'static str, v: f64, hi: f64, rule: &'static str| {
        if v.is_finite() && (0.0..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(invalid(field, rule))
        }
    };
    let range_m = within(
        "ir_reach.range_m",
        r.range_m,
        MAX_IR_RANGE_M,
        "must be a number in [0, 100] m (0: unknown)",
    )?;
    let cone = within(
        "ir_reach.cone_half_angle_rad",
        r.cone_half_angle_rad,
        std::f64::consts::FRAC_PI_2,
        "must be a number in [0, π/2] rad (0: unknown)",
    )?;
    Ok(
        (range_m > 0.0 && cone > 0.0).then_some(asterism_localize::locate::IrReach {
            range_m,
            cone_half_angle_rad: cone,
        }),
    )
}

/// The camera mounting of a hello.
pub fn mount(hello: &pb::Hello) -> Result<CameraMount, ObsError> {
    let m = hello.mounting.unwrap_or_default();
    finite("mounting.camera_x", m.camera_x)?;
    finite("mounting.camera_y", m.camera_y)?;
    finite("mounting.camera_z", m.camera_z)?;
    finite("mounting.roll", m.roll)?;
    finite("mounting.pitch", m.pitch)?;
    let mount = asterism_proto::mount_from_message(&m);
    let offset = mount.offset_m;
    if offset.x.abs() > 5.0 || offset.y.abs() > 5.0 || !(0.0..=5.0).contains(&offset.z) {
        return Err(invalid(
            "mounting",
            "camera offset must be within 5 m of the base origin, at or above the floor",
        ));
    }
    Ok(mount)
}

/// Limits an observation is checked against.
#[derive(Debug, Clone, Copy)]
pub struct ObservationLimits {
    /// Most LED detections.
    pub max_leds: usize,
    /// Latest accepted capture time, UNIX-epoch ns (the server clock plus
    /// the allowed skew).
    pub latest_capture_ns: i64,
    /// Which limit `latest_capture_ns` is, for the refusal's message.
    pub ahead_rule: &'static str,
}

/// Validates an observation and converts it.
pub fn observation(
    o: &pb::Observation,
    limits: &ObservationLimits,
) -> Result<ObservationInput, ObsError> {
    let max_leds = limits.max_leds;
    if o.seq == 0 {
        return Err(invalid("seq", "must be ≥ 1"));
    }
    let t = o
        .capture_time
        .as_ref()
        .ok_or_else(|| invalid("capture_time", "is required"))?;
    if t.seconds <= 0 || !(0..1_000_000_000).contains(&t.nanos) {
        return Err(invalid(
            "capture_time",
            "must be a UNIX-epoch time after 1970 with nanos in [0, 1e9)",
        ));
    }
    let capture_ns = asterism_proto::ns_from_timestamp(t)
        .ok_or_else(|| invalid("capture_time", "is out of range"))?;
    if capture_ns > limits.latest_capture_ns {
        return Err(invalid("capture_time", limits.ahead_rule));
    }
    if o.seq >= MAX_SEQ {
        return Err(invalid("seq", "must be below 2^63"));
    }
    let wheels = o
        .wheel_odometry
        .as_ref()
        .map(|w| odometry("wheel_odometry", w))
        .transpose()?;
    let visual = o
        .visual_odometry
        .as_ref()
        .map(|v| odometry("visual_odometry", v))
        .transpose()?;
    let (odometry, source, visual) = match (wheels, visual) {
        (Some(w), v) => (w, OdomSource::Wheels, v),
        (None, Some(v)) => (v, OdomSource::Visual, None),
        (None, None) => {
            return Err(invalid(
                "wheel_odometry",
                "is required unless visual_odometry is given",
            ));
        }
    };
    if o.leds.len() > max_leds {
        return Err(invalid(
            "leds",
            format!("at most {max_leds} detections per observation"),
        ));
    }
    let leds = o
        .leds
        .iter()
        .enumerate()
        .map(|(i, d)| led(i, d))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(ObservationInput {
        seq: o.seq,
        capture_ns,
        odometry,
        source,
        visual,
        leds,
        words: words(o)?,
        place: None,
    })
}

/// Validates a cumulative odometry pose; `field` is `wheel_odometry` or `visual_odometry`.
fn odometry(field: &str, o: &pb::Odometry) -> Result<OdomReading, ObsError> {
    let x = finite(|| format!("{field}.x"), o.x)?;
    let y = finite(|| format!("{field}.y"), o.y)?;
    let theta = finite(|| format!("{field}.theta"), o.theta)?;
    if x.abs() > MAX_ODOM_M || y.abs() > MAX_ODOM_M || theta.abs() > 4.0 {
        return Err(invalid(field, "position within ±1e6 m and θ within ±4 rad"));
    }
    let cov = covariance(|| format!("{field}.covariance"), &o.covariance)?;
    Ok(OdomReading { x, y, theta, cov })
}

/// A 9-value row-major covariance, checked by the filter's rules; errors name `field`.
fn covariance(field: impl FieldPath, v: &[f64]) -> Result<Matrix3<f64>, ObsError> {
    asterism_localize::filter::check_covariance(v).map_err(|e| invalid(field.path(), e.to_string()))
}

fn led(i: usize, d: &pb::LedDetection) -> Result<LedInput, ObsError> {
    let path = |f: &str| format!("leds[{i}].{f}");
    let b = Vector3::new(
        finite(|| path("bearing_x"), d.bearing_x)?,
        finite(|| path("bearing_y"), d.bearing_y)?,
        finite(|| path("bearing_z"), d.bearing_z)?,
    );
    let norm = b.norm();
    if (norm - 1.0).abs() > BEARING_NORM_TOLERANCE {
        return Err(invalid(
            path("bearing"),
            format!("must be a unit vector (norm {norm:.6})"),
        ));
    }
    if b.z <= 0.0 {
        return Err(invalid(
            path("bearing_z"),
            "must be > 0: the bearing points at the floor, LEDs are on the ceiling",
        ));
    }
    if d.colour.is_empty() || d.colour.len() > MAX_COLOUR_LEN {
        return Err(invalid(
            path("colour"),
            format!("must be a palette colour name of 1–{MAX_COLOUR_LEN} bytes"),
        ));
    }
    let area = f64::from(d.area_px);
    if !area.is_finite() || area < 0.0 {
        return Err(invalid(path("area_px"), "must be a finite area ≥ 0"));
    }
    let sigma = finite(|| path("sigma"), d.sigma)?;
    if !(MIN_SIGMA_RAD..=MAX_SIGMA_RAD).contains(&sigma) {
        return Err(invalid(
            path("sigma"),
            format!("must be in [{MIN_SIGMA_RAD}, {MAX_SIGMA_RAD}] rad"),
        ));
    }
    Ok(LedInput {
        bearing: b / norm,
        colour: d.colour.clone(),
        area_px: d.area_px,
        sigma_rad: sigma,
    })
}

/// The protobuf status of a tracking status.
pub fn status(s: TrackingStatus) -> pb::TrackingStatus {
    match s {
        TrackingStatus::Uninitialized => pb::TrackingStatus::Uninitialized,
        TrackingStatus::Tracking => pb::TrackingStatus::Tracking,
        TrackingStatus::DeadReckoning => pb::TrackingStatus::DeadReckoning,
        TrackingStatus::Lost => pb::TrackingStatus::Lost,
    }
}

/// The pose message for a snapshot.
pub fn pose(s: &PoseSnapshot) -> pb::PoseEstimate {
    pb::PoseEstimate {
        seq: s.seq,
        map_id: s.map_id.to_string(),
        x: s.pose.x,
        y: s.pose.y,
        theta: s.pose.theta,
        covariance: s.covariance_row_major().to_vec(),
        stamp: s.stamp_ns.map(asterism_proto::timestamp_from_ns),
        status: status(s.status).into(),
        last_fix_age_s: s
            .stamp_ns
            .and_then(|t| {
                s.last_fix_ns
                    .map(|f| asterism_model::time::ns_to_s((t - f).max(0)))
            })
            .unwrap_or(-1.0),
        landmarks_identified: s.landmarks_identified,
        landmark_ids: s.landmark_ids.clone(),
        fix: s.fix.map(|(z, r)| pb::LandmarkFix {
            x: z.x,
            y: z.y,
            theta: z.z,
            covariance: crate::fleet::row_major(&r).to_vec(),
        }),
        ceiling_height_m: s.ceiling_height_m.unwrap_or(0.0),
        place: s.place.as_ref().map(|p| pb::PlaceEstimate {
            id: p.id.clone().unwrap_or_default(),
            name: p.name.clone().unwrap_or_default(),
            score: p.best.as_ref().map_or(0.0, |b| b.1),
            best: p.best.as_ref().map(|b| b.0.clone()).unwrap_or_default(),
            runner_up: p
                .runner_up
                .as_ref()
                .map(|b| b.0.clone())
                .unwrap_or_default(),
            runner_up_score: p.runner_up.as_ref().map_or(0.0, |b| b.1),
            unknown: p.unknown,
            status: p.status.as_str().into(),
        }),
    }
}

/// The error message for a refused observation.
pub fn error(seq: u64, e: &ObsError) -> pb::ServerMessage {
    pb::ServerMessage {
        body: Some(pb::server_message::Body::Error(pb::Error {
            seq,
            field: e.field.clone(),
            message: e.message.clone(),
            code: e.code.as_str().to_owned(),
        })),
    }
}

/// Most distinct words in one observation's `words`.
pub const MAX_WORDS: usize = 4096;

/// The observation's visual words, checked.
pub fn words(o: &pb::Observation) -> Result<Option<Words>, ObsError> {
    let Some(w) = &o.words else { return Ok(None) };
    if w.vocabulary_id.is_empty() || w.vocabulary_id.len() > 64 {
        return Err(invalid("words.vocabulary_id", "must be 1 to 64 characters"));
    }
    if w.word.len() != w.count.len() {
        return Err(invalid("words.count", "must have one count per word"));
    }
    if w.word.len() > MAX_WORDS {
        return Err(invalid("words.word", format!("at most {MAX_WORDS} words")));
    }
    let mut counts = std::collections::BTreeMap::new();
    for (i, (word, n)) in w.word.iter().zip(&w.count).enumerate() {
        if !(1..=1_000_000).contains(n) {
            return Err(invalid(format!("words.count[{i}]"), "must be 1 to 1000000"));
        }
        if counts.insert(*word, *n).is_some() {
            return Err(invalid(format!("words.word[{i}]"), "each word once"));
        }
    }
    Ok(Some((w.vocabulary_id.clone(), counts)))
}

#[cfg(test)]
mod tests;
