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

mod strategies;
mod wire;

use strategies::*;
use wire::*;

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

fn check_odometry(r: &asterism_localize::filter::OdomReading) -> Result<(), TestCaseError> {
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
fn check_observation(o: &pb::Observation, limits: &ObservationLimits) -> Result<(), TestCaseError> {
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
