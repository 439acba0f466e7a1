//! Tests of the transport-boundary checks and conversions.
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
    ahead_rule: AHEAD_OF_SERVER,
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
fn declared_bearing_errors_are_checked() {
    let mut hello = pb::Hello::default();
    let (d, rate) = bearing_errors(&hello).unwrap();
    assert_eq!(
        (d, rate),
        (
            crate::filter::DeclaredErrors::default(),
            DEFAULT_FRAME_RATE_HZ
        )
    );
    hello.camera = Some(pb::CameraSummary {
        frame_rate_hz: 15.0,
        ..Default::default()
    });
    hello.bearing_errors = Some(pb::BearingErrors {
        calibration_sigma_rad: 0.001,
        rocking_sigma_rad: 0.02,
        rocking_time_constant_s: 0.5,
    });
    let (d, rate) = bearing_errors(&hello).unwrap();
    assert_eq!(
        (d.rocking_sigma_rad, d.rocking_time_constant_s, rate),
        (0.02, 0.5, 15.0)
    );
    let field = |e: pb::BearingErrors| {
        let h = pb::Hello {
            bearing_errors: Some(e),
            ..Default::default()
        };
        bearing_errors(&h).unwrap_err().field
    };
    let e = pb::BearingErrors::default();
    let bad = [
        (
            pb::BearingErrors {
                calibration_sigma_rad: -0.1,
                ..e
            },
            "bearing_errors.calibration_sigma_rad",
        ),
        (
            pb::BearingErrors {
                rocking_sigma_rad: 0.3,
                ..e
            },
            "bearing_errors.rocking_sigma_rad",
        ),
        (
            pb::BearingErrors {
                rocking_sigma_rad: f64::NAN,
                ..e
            },
            "bearing_errors.rocking_sigma_rad",
        ),
        (
            pb::BearingErrors {
                rocking_time_constant_s: 61.0,
                ..e
            },
            "bearing_errors.rocking_time_constant_s",
        ),
    ];
    for (e, name) in bad {
        assert_eq!(field(e), name);
    }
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

/// Fuzz properties of the edge link's boundary: bytes off the wire decoded by the real tonic
/// server (prost underneath) as `EdgeMessage`s, and structured garbage observations and hellos
/// through the validation. Fixed-seed runners (ChaCha, constant seed, no failure files), 2000
/// cases each.
mod fuzz {
    use std::sync::{Arc, Mutex};

    use proptest::collection::vec;
    use proptest::prelude::*;
    use proptest::sample::select;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    use tonic::codegen::{Service, http};
    use tonic::{Request, Response, Status, Streaming};

    use super::super::{MAX_SEQ, MAX_WORDS, ObservationLimits, bearing_errors, mount, observation};
    use crate::fleet::{ObsCode, ObsError, OdomSource};
    use asterism_proto::v1 as pb;

    /// The filter's largest variance (`filter::covariance::MAX_VARIANCE`, private there).
    const MAX_VARIANCE: f64 = 1e6;
    /// The server's default `limits.max_grpc_message_bytes`.
    const MAX_MESSAGE_BYTES: usize = 64 * 1024;

    fn runner(seed: u8) -> TestRunner {
        let config = Config {
            cases: 2000,
            rng_algorithm: RngAlgorithm::ChaCha,
            failure_persistence: None,
            ..Config::default()
        };
        TestRunner::new_with_rng(
            config,
            TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]),
        )
    }

    // ---- A protobuf writer (the server has no direct prost dependency), so that structured
    // messages can be put on the wire and then mutated byte by byte.

    fn varint(out: &mut Vec<u8>, mut v: u64) {
        while v >= 0x80 {
            out.push((v as u8) | 0x80);
            v >>= 7;
        }
        out.push(v as u8);
    }

    fn key(out: &mut Vec<u8>, field: u32, wire_type: u8) {
        varint(out, (u64::from(field) << 3) | u64::from(wire_type));
    }

    fn uint(out: &mut Vec<u8>, field: u32, v: u64) {
        key(out, field, 0);
        varint(out, v);
    }

    fn double(out: &mut Vec<u8>, field: u32, v: f64) {
        key(out, field, 1);
        out.extend(v.to_le_bytes());
    }

    fn float(out: &mut Vec<u8>, field: u32, v: f32) {
        key(out, field, 5);
        out.extend(v.to_le_bytes());
    }

    fn bytes(out: &mut Vec<u8>, field: u32, b: &[u8]) {
        key(out, field, 2);
        varint(out, b.len() as u64);
        out.extend(b);
    }

    fn timestamp(t: &prost_types::Timestamp) -> Vec<u8> {
        let mut out = Vec::new();
        // int64 and int32 are sign-extended to 64 bits on the wire.
        uint(&mut out, 1, t.seconds as u64);
        uint(&mut out, 2, i64::from(t.nanos) as u64);
        out
    }

    fn odometry(o: &pb::Odometry) -> Vec<u8> {
        let mut out = Vec::new();
        double(&mut out, 1, o.x);
        double(&mut out, 2, o.y);
        double(&mut out, 3, o.theta);
        let packed: Vec<u8> = o.covariance.iter().flat_map(|c| c.to_le_bytes()).collect();
        bytes(&mut out, 4, &packed);
        out
    }

    fn led(d: &pb::LedDetection) -> Vec<u8> {
        let mut out = Vec::new();
        double(&mut out, 1, d.bearing_x);
        double(&mut out, 2, d.bearing_y);
        double(&mut out, 3, d.bearing_z);
        bytes(&mut out, 4, d.colour.as_bytes());
        float(&mut out, 5, d.area_px);
        double(&mut out, 6, d.sigma);
        out
    }

    fn packed_varints(vs: &[u32]) -> Vec<u8> {
        let mut out = Vec::new();
        for &v in vs {
            varint(&mut out, u64::from(v));
        }
        out
    }

    fn observation_bytes(o: &pb::Observation) -> Vec<u8> {
        let mut out = Vec::new();
        uint(&mut out, 1, o.seq);
        if let Some(t) = &o.capture_time {
            bytes(&mut out, 2, &timestamp(t));
        }
        if let Some(w) = &o.wheel_odometry {
            bytes(&mut out, 3, &odometry(w));
        }
        for d in &o.leds {
            bytes(&mut out, 4, &led(d));
        }
        if let Some(v) = &o.visual_odometry {
            bytes(&mut out, 10, &odometry(v));
        }
        if let Some(s) = &o.visual_odometry_stats {
            let mut m = Vec::new();
            uint(&mut m, 1, u64::from(s.tracked));
            uint(&mut m, 2, u64::from(s.inliers));
            double(&mut m, 3, s.rms_residual_m);
            double(&mut m, 4, s.ceiling_height_m);
            uint(&mut m, 5, u64::from(s.degraded));
            bytes(&mut out, 11, &m);
        }
        if let Some(w) = &o.words {
            let mut m = Vec::new();
            bytes(&mut m, 1, w.vocabulary_id.as_bytes());
            bytes(&mut m, 2, &packed_varints(&w.word));
            bytes(&mut m, 3, &packed_varints(&w.count));
            bytes(&mut out, 20, &m);
        }
        out
    }

    fn hello_bytes(h: &pb::Hello) -> Vec<u8> {
        let mut out = Vec::new();
        bytes(&mut out, 1, h.robot_id.as_bytes());
        bytes(&mut out, 2, h.software_version.as_bytes());
        if let Some(c) = &h.camera {
            let mut m = Vec::new();
            uint(&mut m, 1, u64::from(c.width_px));
            uint(&mut m, 2, u64::from(c.height_px));
            bytes(&mut m, 3, c.distortion_model.as_bytes());
            double(&mut m, 4, c.fx_px);
            double(&mut m, 5, c.fy_px);
            double(&mut m, 6, c.frame_rate_hz);
            bytes(&mut out, 3, &m);
        }
        if let Some(m) = &h.mounting {
            let mut b = Vec::new();
            for (i, v) in [m.camera_x, m.camera_y, m.camera_z, m.roll, m.pitch]
                .into_iter()
                .enumerate()
            {
                double(&mut b, i as u32 + 1, v);
            }
            bytes(&mut out, 4, &b);
        }
        uint(&mut out, 5, h.session);
        if let Some(e) = &h.bearing_errors {
            let mut b = Vec::new();
            double(&mut b, 1, e.calibration_sigma_rad);
            double(&mut b, 2, e.rocking_sigma_rad);
            double(&mut b, 3, e.rocking_time_constant_s);
            bytes(&mut out, 6, &b);
        }
        if let Some(t) = &h.sent_time {
            bytes(&mut out, 7, &timestamp(t));
        }
        out
    }

    fn edge_message_bytes(m: &pb::EdgeMessage) -> Vec<u8> {
        let mut out = Vec::new();
        match &m.body {
            Some(pb::edge_message::Body::Hello(h)) => bytes(&mut out, 1, &hello_bytes(h)),
            Some(pb::edge_message::Body::Observation(o)) => {
                bytes(&mut out, 2, &observation_bytes(o))
            }
            None => {}
        }
        out
    }

    /// One gRPC length-prefixed message (uncompressed).
    fn grpc_frame(payload: &[u8]) -> Vec<u8> {
        let mut out = vec![0];
        out.extend((payload.len() as u32).to_be_bytes());
        out.extend(payload);
        out
    }

    // ---- The real decoding path: the generated tonic server with the production size limit.

    type Decoded = Arc<Mutex<Vec<Result<pb::EdgeMessage, Status>>>>;

    /// An `EdgeLink` that only reads its inbound stream to the end.
    struct Probe(Decoded);

    #[tonic::async_trait]
    impl pb::edge_link_server::EdgeLink for Probe {
        type LinkStream = tokio_stream::wrappers::ReceiverStream<Result<pb::ServerMessage, Status>>;

        async fn link(
            &self,
            request: Request<Streaming<pb::EdgeMessage>>,
        ) -> Result<Response<Self::LinkStream>, Status> {
            let mut inbound = request.into_inner();
            loop {
                let next = inbound.message().await;
                let done = !matches!(next, Ok(Some(_)));
                if let Some(result) = next.transpose() {
                    self.0.lock().unwrap().push(result);
                }
                if done {
                    break;
                }
            }
            let (_, rx) = tokio::sync::mpsc::channel(1);
            Ok(Response::new(tokio_stream::wrappers::ReceiverStream::new(
                rx,
            )))
        }
    }

    /// Posts `body` as the request stream of `Link` and returns what the server decoded: the
    /// messages, then at most one error, which ends the stream.
    fn decode_stream(
        rt: &tokio::runtime::Runtime,
        body: Vec<u8>,
    ) -> Vec<Result<pb::EdgeMessage, Status>> {
        let decoded = Decoded::default();
        let mut server = pb::edge_link_server::EdgeLinkServer::new(Probe(decoded.clone()))
            .max_decoding_message_size(MAX_MESSAGE_BYTES);
        let request = http::Request::builder()
            .method("POST")
            .uri("/asterism.v1.EdgeLink/Link")
            .header("content-type", "application/grpc")
            .header("te", "trailers")
            .body(axum::body::Body::from(body))
            .unwrap();
        let response = rt.block_on(server.call(request)).expect("infallible");
        assert_eq!(response.status(), http::StatusCode::OK);
        std::mem::take(&mut *decoded.lock().unwrap())
    }

    // ---- The validation contracts.

    /// What a refusal must look like: a field of the message, a message for people.
    fn check_refusal(e: &ObsError, roots: &[&str]) -> Result<(), TestCaseError> {
        prop_assert_eq!(e.code, ObsCode::InvalidArgument);
        let root = e.field.split(['.', '[']).next().unwrap_or_default();
        prop_assert!(roots.contains(&root), "{:?}", e);
        prop_assert!(!e.message.is_empty(), "{:?}", e);
        Ok(())
    }

    /// A covariance the boundary let through: finite, symmetric, variances in range and
    /// positive semi-definite up to the check's tolerance (so every 2×2 principal minor of
    /// `M + tI` is ≥ 0).
    fn check_covariance(m: &nalgebra::Matrix3<f64>) -> Result<(), TestCaseError> {
        prop_assert!(m.iter().all(|v| v.is_finite()), "{}", m);
        let scale = m.abs().max().max(1e-12);
        let t = 1e-9 * scale;
        for i in 0..3 {
            prop_assert!((0.0..=MAX_VARIANCE).contains(&m[(i, i)]), "{}", m);
            for j in 0..3 {
                prop_assert!((m[(i, j)] - m[(j, i)]).abs() <= 1e-9 * scale, "{}", m);
                let bound = (m[(i, i)] + t) * (m[(j, j)] + t);
                prop_assert!(
                    m[(i, j)].powi(2) <= bound * (1.0 + 1e-6) + 1e-300,
                    "indefinite: {}",
                    m
                );
            }
        }
        Ok(())
    }

    fn check_odometry(r: &crate::filter::OdomReading) -> Result<(), TestCaseError> {
        prop_assert!(r.x.is_finite() && r.x.abs() <= 1e6);
        prop_assert!(r.y.is_finite() && r.y.abs() <= 1e6);
        prop_assert!(r.theta.is_finite() && r.theta.abs() <= 4.0);
        check_covariance(&r.cov)
    }

    const OBSERVATION_FIELDS: [&str; 6] = [
        "seq",
        "capture_time",
        "wheel_odometry",
        "visual_odometry",
        "leds",
        "words",
    ];

    /// `observation`'s contract: no panic; a refusal names a field of the observation; an
    /// accepted one keeps every rule the proto documents.
    fn check_observation(
        o: &pb::Observation,
        limits: &ObservationLimits,
    ) -> Result<(), TestCaseError> {
        let input = match observation(o, limits) {
            Err(e) => return check_refusal(&e, &OBSERVATION_FIELDS),
            Ok(input) => input,
        };
        prop_assert_eq!(input.seq, o.seq);
        prop_assert!(input.seq >= 1 && input.seq < MAX_SEQ);
        let t = o.capture_time.expect("accepted with a capture time");
        prop_assert!(t.seconds > 0 && (0..1_000_000_000).contains(&t.nanos));
        let ns = i128::from(t.seconds) * 1_000_000_000 + i128::from(t.nanos);
        prop_assert_eq!(i128::from(input.capture_ns), ns);
        prop_assert!(input.capture_ns <= limits.latest_capture_ns);
        check_odometry(&input.odometry)?;
        match (&o.wheel_odometry, &o.visual_odometry) {
            (Some(w), v) => {
                prop_assert_eq!(input.source, OdomSource::Wheels);
                prop_assert_eq!(input.odometry.x, w.x);
                prop_assert_eq!(input.visual.is_some(), v.is_some());
                if let Some(v) = &input.visual {
                    check_odometry(v)?;
                }
            }
            (None, Some(v)) => {
                prop_assert_eq!(input.source, OdomSource::Visual);
                prop_assert_eq!(input.odometry.x, v.x);
                prop_assert!(input.visual.is_none());
            }
            (None, None) => prop_assert!(false, "accepted without odometry"),
        }
        prop_assert_eq!(input.leds.len(), o.leds.len());
        prop_assert!(input.leds.len() <= limits.max_leds);
        for (l, d) in input.leds.iter().zip(&o.leds) {
            prop_assert!(l.bearing.iter().all(|c| c.is_finite()));
            prop_assert!((l.bearing.norm() - 1.0).abs() < 1e-12, "{}", l.bearing);
            prop_assert!(l.bearing.z > 0.0);
            prop_assert!((1e-6..=0.5).contains(&l.sigma_rad));
            prop_assert!(l.area_px.is_finite() && l.area_px >= 0.0);
            prop_assert!((1..=64).contains(&l.colour.len()));
            prop_assert_eq!(&l.colour, &d.colour);
        }
        match (&input.words, &o.words) {
            (None, None) => {}
            (Some((id, counts)), Some(w)) => {
                prop_assert_eq!(id, &w.vocabulary_id);
                prop_assert!((1..=64).contains(&id.len()));
                prop_assert_eq!(counts.len(), w.word.len());
                prop_assert!(counts.len() <= MAX_WORDS);
                prop_assert!(counts.values().all(|n| (1..=1_000_000).contains(n)));
            }
            (a, b) => prop_assert!(false, "words {:?} from {:?}", a, b),
        }
        Ok(())
    }

    /// The hello's checks: no panic; refusals name `mounting…` or `bearing_errors.…`;
    /// accepted values are in their documented ranges.
    fn check_hello(h: &pb::Hello) -> Result<(), TestCaseError> {
        match mount(h) {
            Ok(m) => {
                let o = m.offset_m;
                prop_assert!(o.iter().all(|c| c.is_finite()));
                prop_assert!(o.x.abs() <= 5.0 && o.y.abs() <= 5.0 && (0.0..=5.0).contains(&o.z));
                prop_assert!(m.roll_rad.is_finite() && m.pitch_rad.is_finite());
            }
            Err(e) => check_refusal(&e, &["mounting"])?,
        }
        match bearing_errors(h) {
            Ok((d, rate)) => {
                prop_assert!((0.0..=0.2).contains(&d.calibration_sigma_rad));
                prop_assert!((0.0..=0.2).contains(&d.rocking_sigma_rad));
                prop_assert!((0.0..=60.0).contains(&d.rocking_time_constant_s));
                prop_assert!(rate.is_finite() && rate > 0.0 && rate <= 1000.0);
            }
            Err(e) => {
                check_refusal(&e, &["bearing_errors"])?;
                prop_assert!(e.field.starts_with("bearing_errors."), "{:?}", e);
            }
        }
        let _ = super::super::super::edge_offset_ns(h, 1_800_000_000_000_000_000);
        Ok(())
    }

    /// Everything the server decoded goes through the checks it would meet on a stream; a
    /// decoding failure is a status that says so (and that the link reports as the edge's
    /// fault when it is a decode error).
    fn check_decoded(
        decoded: &[Result<pb::EdgeMessage, Status>],
        limits: &ObservationLimits,
    ) -> Result<(), TestCaseError> {
        for (i, result) in decoded.iter().enumerate() {
            match result {
                Ok(m) => match &m.body {
                    Some(pb::edge_message::Body::Hello(h)) => check_hello(h)?,
                    Some(pb::edge_message::Body::Observation(o)) => check_observation(o, limits)?,
                    None => {}
                },
                Err(status) => {
                    prop_assert_eq!(i, decoded.len() - 1, "an error ends the stream");
                    prop_assert!(!status.message().is_empty(), "{:?}", status);
                    let link = super::super::super::inbound_status(status.clone());
                    // Whatever the edge framed wrong is its fault, not the server's.
                    if status.code() == tonic::Code::Internal {
                        prop_assert_eq!(link.code(), tonic::Code::InvalidArgument, "{:?}", status);
                    }
                }
            }
        }
        Ok(())
    }

    // ---- Strategies.

    /// Doubles that break rules: NaN, infinities, signed zeros, subnormals, huge values.
    fn nasty_f64() -> impl Strategy<Value = f64> {
        select(vec![
            f64::NAN,
            -f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.0,
            -0.0,
            5e-324,
            f64::MIN_POSITIVE,
            f64::MAX,
            f64::MIN,
            1e300,
            -1e300,
            1e6,
            1.0e6 + 1e-9,
            4.0,
            -4.0000001,
            0.5,
            1e-6,
            0.2,
            60.0,
        ])
    }

    fn any_f64(typical: std::ops::Range<f64>) -> impl Strategy<Value = f64> {
        prop_oneof![20 => typical, 1 => nasty_f64(), 1 => any::<f64>()]
    }

    fn covariance() -> impl Strategy<Value = Vec<f64>> {
        prop_oneof![
            // Valid-looking: a diagonal with small symmetric terms.
            20 => (vec(0.0f64..1.0, 3), vec(-0.01f64..0.01, 3)).prop_map(|(d, o)| vec![
                d[0], o[0], o[1], o[0], d[1], o[2], o[1], o[2], d[2],
            ]),
            // Huge off-diagonal terms with small variances: indefinite.
            1 => (select(vec![1e300, f64::MAX, 1e155, 1e10]), 0.0f64..1.0).prop_map(|(c, d)| vec![
                d, c, 0.0, c, d, 0.0, 0.0, 0.0, d,
            ]),
            2 => vec(any_f64(-2.0..2.0), 9),
            1 => vec(any_f64(-2.0..2.0), 0..13),
        ]
    }

    fn odometry_strategy() -> impl Strategy<Value = pb::Odometry> {
        (
            any_f64(-100.0..100.0),
            any_f64(-100.0..100.0),
            any_f64(-4.0..4.0),
            covariance(),
        )
            .prop_map(|(x, y, theta, covariance)| pb::Odometry {
                x,
                y,
                theta,
                covariance,
            })
    }

    fn colour() -> impl Strategy<Value = String> {
        prop_oneof![
            40 => select(vec!["red", "green", "blue"]).prop_map(str::to_owned),
            1 => Just(String::new()),
            1 => any::<String>(),
            1 => select(vec![64usize, 65, 1000]).prop_map(|n| "c".repeat(n)),
        ]
    }

    fn led_strategy() -> impl Strategy<Value = pb::LedDetection> {
        // Mostly a unit vector above the horizon (the kind the edge sends), sometimes garbage.
        let bearing = prop_oneof![
            12 => (-1.0f64..1.0, -1.0f64..1.0, 0.05f64..1.0, 0.999f64..1.001).prop_map(
                |(x, y, z, scale)| {
                    let n = (x * x + y * y + z * z).sqrt();
                    (x / n * scale, y / n * scale, z / n * scale)
                }
            ),
            1 => (any_f64(-1.0..1.0), any_f64(-1.0..1.0), any_f64(-1.0..1.0)),
        ];
        let area = prop_oneof![
            12 => 0.0f32..500.0,
            1 => select(vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1.0, -0.0, f32::MAX]),
            1 => any::<f32>(),
        ];
        (bearing, colour(), area, any_f64(1e-6..0.5)).prop_map(
            |((bearing_x, bearing_y, bearing_z), colour, area_px, sigma)| pb::LedDetection {
                bearing_x,
                bearing_y,
                bearing_z,
                colour,
                area_px,
                sigma,
            },
        )
    }

    fn timestamp_strategy() -> impl Strategy<Value = prost_types::Timestamp> {
        let seconds = prop_oneof![
            20 => 1_700_000_000i64..1_900_000_000,
            1 => select(vec![
                -1i64, 0, 1, i64::MAX, i64::MIN, 9_223_372_036, 9_223_372_037,
            ]),
            1 => any::<i64>(),
        ];
        let nanos = prop_oneof![
            20 => 0i32..1_000_000_000,
            1 => select(vec![-1i32, 0, 999_999_999, 1_000_000_000, i32::MAX, i32::MIN]),
            1 => any::<i32>(),
        ];
        (seconds, nanos).prop_map(|(seconds, nanos)| prost_types::Timestamp { seconds, nanos })
    }

    fn words_strategy() -> impl Strategy<Value = pb::VisualWords> {
        let id = prop_oneof![
            12 => "[a-z0-9-]{1,16}",
            1 => Just(String::new()),
            1 => select(vec![64usize, 65]).prop_map(|n| "v".repeat(n)),
        ];
        let count =
            prop_oneof![20 => 1u32..1000, 1 => select(vec![0u32, 1_000_000, 1_000_001, u32::MAX])];
        let entries = prop_oneof![
            // Distinct words (sorted and deduplicated), or repeats.
            8 => vec((0u32..100_000, count.clone()), 0..40),
            1 => vec((0u32..5, count.clone()), 0..10),
            1 => vec((any::<u32>(), Just(1u32)), 4090..4100),
        ];
        (
            id,
            entries,
            prop::option::weighted(0.05, vec(any::<u32>(), 0..5)),
        )
            .prop_map(|(vocabulary_id, entries, extra_counts)| {
                let (word, mut count): (Vec<u32>, Vec<u32>) = entries.into_iter().unzip();
                if let Some(extra) = extra_counts {
                    count.extend(extra);
                }
                pb::VisualWords {
                    vocabulary_id,
                    word,
                    count,
                }
            })
    }

    fn observation_strategy() -> impl Strategy<Value = pb::Observation> {
        let seq = prop_oneof![
            20 => 1u64..1_000_000,
            1 => select(vec![0u64, 1, MAX_SEQ - 1, MAX_SEQ, MAX_SEQ + 1, u64::MAX]),
            1 => any::<u64>(),
        ];
        let stats = (
            any::<u32>(),
            any::<u32>(),
            any_f64(0.0..0.1),
            any_f64(0.0..5.0),
            any::<bool>(),
        )
            .prop_map(
                |(tracked, inliers, rms_residual_m, ceiling_height_m, degraded)| {
                    pb::VisualOdometryStats {
                        tracked,
                        inliers,
                        rms_residual_m,
                        ceiling_height_m,
                        degraded,
                    }
                },
            );
        let leds = prop_oneof![19 => vec(led_strategy(), 0..8), 1 => vec(led_strategy(), 60..70)];
        (
            seq,
            prop::option::weighted(0.95, timestamp_strategy()),
            prop::option::weighted(0.85, odometry_strategy()),
            prop::option::weighted(0.3, odometry_strategy()),
            leds,
            prop::option::weighted(0.2, stats),
            prop::option::weighted(0.25, words_strategy()),
        )
            .prop_map(
                |(
                    seq,
                    capture_time,
                    wheel_odometry,
                    visual_odometry,
                    leds,
                    visual_odometry_stats,
                    words,
                )| {
                    pb::Observation {
                        seq,
                        capture_time,
                        wheel_odometry,
                        leds,
                        visual_odometry,
                        visual_odometry_stats,
                        words,
                    }
                },
            )
    }

    fn hello_strategy() -> impl Strategy<Value = pb::Hello> {
        let camera = (
            any::<u32>(),
            any::<u32>(),
            colour(),
            any_f64(100.0..1000.0),
            any_f64(0.0..200.0),
        )
            .prop_map(
                |(width_px, height_px, distortion_model, fx_px, frame_rate_hz)| pb::CameraSummary {
                    width_px,
                    height_px,
                    distortion_model,
                    fx_px,
                    fy_px: fx_px,
                    frame_rate_hz,
                },
            );
        let mounting = vec(any_f64(-1.0..6.0), 5).prop_map(|v| pb::Mounting {
            camera_x: v[0],
            camera_y: v[1],
            camera_z: v[2],
            roll: v[3],
            pitch: v[4],
        });
        let errors = vec(any_f64(0.0..0.3), 3).prop_map(|v| pb::BearingErrors {
            calibration_sigma_rad: v[0],
            rocking_sigma_rad: v[1],
            rocking_time_constant_s: v[2] * 300.0,
        });
        (
            (colour(), colour()),
            prop::option::of(camera),
            prop::option::of(mounting),
            any::<u64>(),
            prop::option::of(errors),
            prop::option::of(timestamp_strategy()),
        )
            .prop_map(
                |(
                    (robot_id, software_version),
                    camera,
                    mounting,
                    session,
                    bearing_errors,
                    sent_time,
                )| {
                    pb::Hello {
                        robot_id,
                        software_version,
                        camera,
                        mounting,
                        session,
                        bearing_errors,
                        sent_time,
                    }
                },
            )
    }

    fn edge_message_strategy() -> impl Strategy<Value = pb::EdgeMessage> {
        prop_oneof![
            1 => hello_strategy().prop_map(|h| Some(pb::edge_message::Body::Hello(h))),
            4 => observation_strategy().prop_map(|o| Some(pb::edge_message::Body::Observation(o))),
            1 => Just(None),
        ]
        .prop_map(|body| pb::EdgeMessage { body })
    }

    fn limits_strategy() -> impl Strategy<Value = ObservationLimits> {
        let latest = prop_oneof![
            12 => Just(i64::MAX),
            2 => 1_700_000_000_000_000_000i64..1_900_000_000_000_000_000,
            1 => any::<i64>(),
        ];
        let max_leds = prop_oneof![4 => Just(64usize), 1 => 0usize..70];
        (max_leds, latest, any::<bool>()).prop_map(|(max_leds, latest_capture_ns, edge)| {
            ObservationLimits {
                max_leds,
                latest_capture_ns,
                ahead_rule: if edge {
                    super::super::AHEAD_OF_EDGE
                } else {
                    super::super::AHEAD_OF_SERVER
                },
            }
        })
    }

    fn runtime() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
    }

    // ---- The properties.

    /// Fuzz: structured garbage observations (NaN, infinities, huge and subnormal numbers,
    /// any sequence numbers and stamps, covariances of any length and shape, 0–70 LEDs, words
    /// with repeats and mismatched counts) against random limits. 2000 cases.
    #[test]
    fn fuzz_garbage_observations_are_accepted_sanely_or_refused_by_field() {
        runner(0x0B)
            .run(
                &(observation_strategy(), limits_strategy()),
                |(o, limits)| check_observation(&o, &limits),
            )
            .unwrap();
    }

    /// Fuzz: structured garbage hellos (mounting, declared errors, camera summary, sent time).
    /// 2000 cases.
    #[test]
    fn fuzz_garbage_hellos_are_accepted_sanely_or_refused_by_field() {
        runner(0x0C)
            .run(&hello_strategy(), |h| check_hello(&h))
            .unwrap();
    }

    /// Fuzz: arbitrary bytes as gRPC message payloads (and as a raw, unframed request body)
    /// into the generated server's prost decoder: no panic, and whatever decodes keeps the
    /// validation's contract. 2000 cases.
    #[test]
    fn fuzz_arbitrary_bytes_decode_as_edge_messages_or_fail_cleanly() {
        let rt = runtime();
        let payloads = vec(vec(any::<u8>(), 0..300), 0..4);
        let input = (payloads, any::<bool>(), limits_strategy());
        runner(0x0D)
            .run(&input, |(payloads, framed, limits)| {
                let body: Vec<u8> = if framed {
                    payloads.iter().flat_map(|p| grpc_frame(p)).collect()
                } else {
                    payloads.concat()
                };
                let decoded = decode_stream(&rt, body);
                check_decoded(&decoded, &limits)
            })
            .unwrap();
    }

    /// Fuzz, round trip: structured messages written by the writer above come out of the real
    /// decoder unchanged (so the mutations below start from exactly these messages), up to the
    /// first one over the size limit, which ends the stream with an error. 2000 cases.
    #[test]
    fn fuzz_structured_edge_messages_round_trip_through_the_decoder() {
        let rt = runtime();
        let input = (vec(edge_message_strategy(), 1..4), limits_strategy());
        runner(0x0F)
            .run(&input, |(messages, limits)| {
                let payloads: Vec<Vec<u8>> = messages.iter().map(edge_message_bytes).collect();
                let body = payloads.iter().flat_map(|p| grpc_frame(p)).collect();
                let decoded = decode_stream(&rt, body);
                let fit = payloads
                    .iter()
                    .position(|p| p.len() > MAX_MESSAGE_BYTES)
                    .unwrap_or(payloads.len());
                prop_assert_eq!(decoded.len(), fit + usize::from(fit < payloads.len()));
                for (d, m) in decoded.iter().zip(&messages[..fit]) {
                    let d = d
                        .as_ref()
                        .map_err(|s| TestCaseError::fail(format!("{s:?}")))?;
                    // Debug text, so that NaN compares equal to NaN.
                    prop_assert_eq!(format!("{d:?}"), format!("{m:?}"));
                }
                if fit < payloads.len() {
                    let status = decoded[fit].as_ref().expect_err("oversize");
                    prop_assert_eq!(status.code(), tonic::Code::OutOfRange, "{:?}", status);
                }
                check_decoded(&decoded, &limits)
            })
            .unwrap();
    }

    /// Fuzz: byte-level mutations of valid messages (bit flips, overwritten, inserted and
    /// dropped bytes, truncation, a wrong frame length, a compressed flag without an encoding)
    /// and soups of protobuf fields of any number and wire type (unknown fields, groups, nested
    /// groups, bad wire types) through the real decoder and the checks. 2000 cases.
    #[test]
    fn fuzz_mutated_edge_messages_decode_or_fail_cleanly() {
        #[derive(Debug, Clone)]
        enum Edit {
            Flip(usize, u8),
            Set(usize, u8),
            Insert(usize, u8),
            Drop(usize),
            Truncate(usize),
        }
        let edit = prop_oneof![
            (any::<usize>(), 0u8..8).prop_map(|(i, b)| Edit::Flip(i, b)),
            (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Set(i, b)),
            (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
            any::<usize>().prop_map(Edit::Drop),
            any::<usize>().prop_map(Edit::Truncate),
        ];
        // A field of any number and wire type, with a plausible or random payload.
        let field = (1u32..40, 0u8..8, vec(any::<u8>(), 0..12), 0usize..120).prop_map(
            |(number, wire_type, payload, depth)| {
                let mut out = Vec::new();
                match wire_type {
                    0 => uint(
                        &mut out,
                        number,
                        u64::from_le_bytes({
                            let mut b = [0u8; 8];
                            for (d, s) in b.iter_mut().zip(&payload) {
                                *d = *s;
                            }
                            b
                        }),
                    ),
                    2 => bytes(&mut out, number, &payload),
                    // Nested start groups, closed or not.
                    3 => {
                        for _ in 0..depth {
                            key(&mut out, number, 3);
                        }
                        if payload.first().is_some_and(|b| b % 2 == 0) {
                            for _ in 0..depth {
                                key(&mut out, number, 4);
                            }
                        }
                    }
                    _ => {
                        key(&mut out, number, wire_type);
                        out.extend(&payload);
                    }
                }
                out
            },
        );
        let message = prop_oneof![
            4 => (edge_message_strategy(), vec(edit, 0..4)).prop_map(|(m, edits)| (Some(m), edits, Vec::new())),
            1 => vec(field, 0..8).prop_map(|fields| (None, Vec::new(), fields.concat())),
        ];
        let frame_fault = prop_oneof![8 => Just(0u8), 1 => Just(1u8), 1 => Just(2u8)];
        let input = (vec((message, frame_fault), 1..4), limits_strategy());
        let rt = runtime();
        runner(0x0E)
            .run(&input, |(messages, limits)| {
                let mut body = Vec::new();
                for ((message, edits, soup), fault) in messages {
                    let mut payload = match &message {
                        Some(m) => edge_message_bytes(m),
                        None => soup,
                    };
                    for e in &edits {
                        let n = payload.len().max(1);
                        match *e {
                            Edit::Flip(i, b) if !payload.is_empty() => payload[i % n] ^= 1 << b,
                            Edit::Set(i, b) if !payload.is_empty() => payload[i % n] = b,
                            Edit::Insert(i, b) => payload.insert(i % (payload.len() + 1), b),
                            Edit::Drop(i) if !payload.is_empty() => {
                                payload.remove(i % n);
                            }
                            Edit::Truncate(i) => payload.truncate(i % n),
                            _ => {}
                        }
                    }
                    let mut frame = grpc_frame(&payload);
                    match fault {
                        // A compressed flag with no grpc-encoding header.
                        1 => frame[0] = 1,
                        // A length prefix longer than what follows.
                        2 => frame[1..5].copy_from_slice(&(payload.len() as u32 + 7).to_be_bytes()),
                        _ => {}
                    }
                    body.extend(frame);
                }
                let decoded = decode_stream(&rt, body);
                check_decoded(&decoded, &limits)?;
                Ok(())
            })
            .unwrap();
    }
}
