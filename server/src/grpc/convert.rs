//! Validation of edge messages at the transport boundary, and conversion
//! between protobuf types and the server's own types. Every refusal names the
//! field that broke a rule.

use asterism_proto::v1 as pb;
use nalgebra::{Matrix3, Vector3};

use crate::filter::{OdomReading, TrackingStatus};
use crate::fleet::{LedInput, ObsError, ObservationInput, OdomSource, PoseSnapshot, Words};
use asterism_model::CameraMount;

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

fn finite(field: &str, v: f64) -> Result<f64, ObsError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(invalid(field, "must be a finite number"))
    }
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
        return Err(invalid(
            "capture_time",
            "is ahead of the server clock by more than the allowed skew (limits.max_clock_skew_s)",
        ));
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
    let x = finite(&format!("{field}.x"), o.x)?;
    let y = finite(&format!("{field}.y"), o.y)?;
    let theta = finite(&format!("{field}.theta"), o.theta)?;
    if x.abs() > MAX_ODOM_M || y.abs() > MAX_ODOM_M || theta.abs() > 4.0 {
        return Err(invalid(field, "position within ±1e6 m and θ within ±4 rad"));
    }
    let cov = covariance(&format!("{field}.covariance"), &o.covariance)?;
    Ok(OdomReading { x, y, theta, cov })
}

/// A 9-value row-major covariance, checked by the filter's rules; errors name `field`.
fn covariance(field: &str, v: &[f64]) -> Result<Matrix3<f64>, ObsError> {
    crate::filter::check_covariance(v).map_err(|e| invalid(field, e.to_string()))
}

fn led(i: usize, d: &pb::LedDetection) -> Result<LedInput, ObsError> {
    let path = |f: &str| format!("leds[{i}].{f}");
    let b = Vector3::new(
        finite(&path("bearing_x"), d.bearing_x)?,
        finite(&path("bearing_y"), d.bearing_y)?,
        finite(&path("bearing_z"), d.bearing_z)?,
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
    let sigma = finite(&path("sigma"), d.sigma)?;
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
mod tests {
    use super::*;

    fn obs() -> pb::Observation {
        pb::Observation {
            seq: 3,
            capture_time: Some(prost_types::Timestamp {
                seconds: 1_800_000_000,
                nanos: 5,
            }),
            wheel_odometry: Some(pb::Odometry {
                x: 1.0,
                y: 2.0,
                theta: 0.5,
                covariance: vec![1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-3],
            }),
            visual_odometry: None,
            visual_odometry_stats: None,
            words: None,
            leds: vec![pb::LedDetection {
                bearing_x: 0.0,
                bearing_y: 0.6,
                bearing_z: 0.8,
                colour: "red".into(),
                area_px: 30.0,
                sigma: 1e-3,
            }],
        }
    }

    const LIMITS: ObservationLimits = ObservationLimits {
        max_leds: 64,
        latest_capture_ns: i64::MAX,
    };

    fn field(o: &pb::Observation) -> String {
        observation(o, &LIMITS).expect_err("refused").field
    }

    #[test]
    fn a_valid_observation_converts_exactly() {
        let o = observation(&obs(), &LIMITS).unwrap();
        assert_eq!(o.seq, 3);
        assert_eq!(o.capture_ns, 1_800_000_000_000_000_005);
        assert_eq!(
            (o.odometry.x, o.odometry.y, o.odometry.theta),
            (1.0, 2.0, 0.5)
        );
        assert_eq!(o.odometry.cov[(2, 2)], 1e-3);
        assert_eq!(o.leds[0].bearing, Vector3::new(0.0, 0.6, 0.8));
        assert_eq!(o.leds[0].colour, "red");
    }

    #[test]
    fn odometry_sources_are_chosen_and_named() {
        let mut o = obs();
        let wheels = o.wheel_odometry.clone().unwrap();
        // Wheels alone
        let w = observation(&o, &LIMITS).unwrap();
        assert_eq!((w.source, w.visual.is_none()), (OdomSource::Wheels, true));
        // Both: the wheels predict, the visual reading rides beside them
        o.visual_odometry = Some(pb::Odometry {
            x: 7.0,
            ..wheels.clone()
        });
        let b = observation(&o, &LIMITS).unwrap();
        assert_eq!((b.source, b.odometry.x), (OdomSource::Wheels, 1.0));
        assert_eq!(b.visual.unwrap().x, 7.0);
        // Visual alone predicts
        o.wheel_odometry = None;
        let v = observation(&o, &LIMITS).unwrap();
        assert_eq!((v.source, v.odometry.x), (OdomSource::Visual, 7.0));
        assert!(v.visual.is_none());
        o.visual_odometry.as_mut().unwrap().y = f64::NAN;
        assert_eq!(field(&o), "visual_odometry.y");
        o.visual_odometry.as_mut().unwrap().y = 0.0;
        o.visual_odometry.as_mut().unwrap().covariance.pop();
        assert_eq!(field(&o), "visual_odometry.covariance");
        o.visual_odometry = None;
        assert_eq!(field(&o), "wheel_odometry");
    }

    #[test]
    fn nearly_unit_bearings_are_normalized() {
        let mut o = obs();
        o.leds[0].bearing_z = 0.8005;
        let b = observation(&o, &LIMITS).unwrap().leds[0].bearing;
        assert!((b.norm() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn each_rule_names_its_field() {
        let mut o = obs();
        o.seq = 0;
        assert_eq!(field(&o), "seq");
        let mut o = obs();
        o.capture_time.as_mut().unwrap().nanos = 1_000_000_000;
        assert_eq!(field(&o), "capture_time");
        let mut o = obs();
        o.wheel_odometry.as_mut().unwrap().theta = f64::NEG_INFINITY;
        assert_eq!(field(&o), "wheel_odometry.theta");
        let mut o = obs();
        o.wheel_odometry.as_mut().unwrap().covariance.pop();
        assert_eq!(field(&o), "wheel_odometry.covariance");
        let mut o = obs();
        o.wheel_odometry.as_mut().unwrap().covariance[0] = -1.0;
        assert_eq!(field(&o), "wheel_odometry.covariance");
        let mut o = obs();
        o.leds[0].bearing_z = -0.8;
        assert_eq!(field(&o), "leds[0].bearing_z");
        let mut o = obs();
        o.leds[0].bearing_y = 0.0;
        o.leds[0].bearing_z = 0.0;
        assert_eq!(field(&o), "leds[0].bearing");
        let mut o = obs();
        o.leds[0].area_px = f32::NAN;
        assert_eq!(field(&o), "leds[0].area_px");
        let mut o = obs();
        o.leds[0].sigma = 0.0;
        assert_eq!(field(&o), "leds[0].sigma");
        let mut o = obs();
        o.leds[0].colour.clear();
        assert_eq!(field(&o), "leds[0].colour");
        let o = obs();
        let few = ObservationLimits {
            max_leds: 0,
            ..LIMITS
        };
        assert_eq!(observation(&o, &few).unwrap_err().field, "leds");
        let early = ObservationLimits {
            latest_capture_ns: 1_700_000_000_000_000_000,
            ..LIMITS
        };
        assert_eq!(observation(&o, &early).unwrap_err().field, "capture_time");
        let mut o = obs();
        o.wheel_odometry.as_mut().unwrap().covariance =
            vec![1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert_eq!(field(&o), "wheel_odometry.covariance", "indefinite");
    }

    #[test]
    fn mounting_is_checked() {
        let mut hello = pb::Hello::default();
        assert_eq!(mount(&hello).unwrap().offset_m, Vector3::zeros());
        hello.mounting = Some(pb::Mounting {
            camera_z: f64::NAN,
            ..Default::default()
        });
        assert_eq!(mount(&hello).unwrap_err().field, "mounting.camera_z");
        hello.mounting = Some(pb::Mounting {
            camera_z: -1.0,
            ..Default::default()
        });
        assert_eq!(mount(&hello).unwrap_err().field, "mounting");
        hello.mounting = Some(pb::Mounting {
            pitch: f64::INFINITY,
            ..Default::default()
        });
        assert_eq!(mount(&hello).unwrap_err().field, "mounting.pitch");
        hello.mounting = Some(pb::Mounting {
            camera_z: 0.9,
            roll: 0.02,
            ..Default::default()
        });
        let m = mount(&hello).unwrap();
        assert_eq!((m.offset_m.z, m.roll_rad, m.yaw_rad), (0.9, 0.02, 0.0));
    }
}
