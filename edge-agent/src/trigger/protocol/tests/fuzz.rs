use super::{body_with, decode_all};
use crate::trigger::protocol::*;
use proptest::collection::vec;
use proptest::prelude::*;

const CASES: u32 = 2000;

/// Text of at most `max` bytes of UTF-8, any characters.
fn text(max: usize) -> impl Strategy<Value = String> {
    vec(any::<char>(), 0..=max).prop_map(move |chars| {
        let mut s = String::new();
        for c in chars {
            if s.len() + c.len_utf8() > max {
                break;
            }
            s.push(c);
        }
        s
    })
}

/// Any message the protocol can carry (flash and shutter times in order, short texts).
fn message() -> impl Strategy<Value = Message> {
    prop_oneof![
        (any::<u16>(), any::<u32>()).prop_map(|(robot_code, exposure_us)| {
            Message::TriggerRequest {
                robot_code,
                exposure_us,
            }
        }),
        (any::<u16>(), any::<u32>(), any::<u32>()).prop_map(|(landmark_code, a, b)| {
            Message::LandmarkAnswer {
                landmark_code,
                flash_start_us: a.min(b),
                flash_end_us: a.max(b),
            }
        }),
        (any::<u64>(), any::<u64>(), any::<u8>()).prop_map(|(a, b, answer_count)| {
            Message::Shutter {
                request_time_us: a.min(b),
                shutter_time_us: a.max(b),
                answer_count,
            }
        }),
        (any::<u16>(), text(MAX_ERROR_TEXT_LEN))
            .prop_map(|(code, text)| Message::Error { code, text }),
        any::<u32>().prop_map(|nonce| Message::Ping { nonce }),
        (any::<u32>(), any::<u64>()).prop_map(|(nonce, controller_time_us)| Message::Pong {
            nonce,
            controller_time_us,
        }),
    ]
}

fn frame() -> impl Strategy<Value = Frame> {
    (any::<u16>(), message()).prop_map(|(seq, message)| Frame { seq, message })
}

/// Bytes with many delimiters and short COBS codes, so that runs end and blocks chain.
fn wire_byte() -> impl Strategy<Value = u8> {
    prop_oneof![
        4 => any::<u8>(),
        2 => Just(DELIMITER),
        2 => 1u8..12,
    ]
}

/// Feeds `bytes` to a fresh decoder in pieces of the given sizes (cycled; the rest at once).
fn decode_chunked(bytes: &[u8], sizes: &[usize]) -> Vec<Result<Frame, DecodeError>> {
    let mut decoder = FrameDecoder::new();
    let mut out = Vec::new();
    let mut rest = bytes;
    for &size in sizes.iter().cycle().take(bytes.len()) {
        if rest.is_empty() {
            break;
        }
        let (head, tail) = rest.split_at(size.min(rest.len()));
        decoder.extend(head, &mut out);
        rest = tail;
    }
    decoder.extend(rest, &mut out);
    out
}

/// A decoded frame is one the protocol could have sent: its body re-encodes and decodes to
/// the same frame (an `Error` text arrives lossily decoded, so it may re-encode longer).
fn check_decoded(frame: &Frame) -> Result<(), TestCaseError> {
    match &frame.message {
        Message::LandmarkAnswer {
            flash_start_us,
            flash_end_us,
            ..
        } => prop_assert!(flash_start_us <= flash_end_us),
        Message::Shutter {
            request_time_us,
            shutter_time_us,
            ..
        } => prop_assert!(request_time_us <= shutter_time_us),
        _ => {}
    }
    match encode_body(frame) {
        Ok(body) => {
            prop_assert!(body.len() <= MAX_BODY_LEN);
            prop_assert_eq!(decode_body(&body), Ok(frame.clone()));
        }
        Err(EncodeError::ErrorTextTooLong { len }) => {
            prop_assert!(
                matches!(frame.message, Message::Error { .. }),
                "{:?}",
                frame
            );
            prop_assert!(len > MAX_ERROR_TEXT_LEN);
        }
    }
    Ok(())
}

/// Round trip: any sequence of valid frames, concatenated and read in arbitrary pieces,
/// decodes to exactly those frames; each fits the size limits.
#[test]
fn fuzz_valid_frames_round_trip_in_any_chunking() {
    let input = (vec(frame(), 1..6), vec(1usize..40, 1..8));
    crate::fuzzing::fuzz_runner(CASES, 0x71)
        .run(&input, |(frames, sizes)| {
            let mut wire = Vec::new();
            for f in &frames {
                let one = encode_frame(f).expect("texts are within the limit");
                prop_assert!(one.len() <= MAX_ENCODED_LEN + 2);
                prop_assert_eq!(one[0], DELIMITER);
                prop_assert_eq!(*one.last().unwrap(), DELIMITER);
                prop_assert!(!one[1..one.len() - 1].contains(&DELIMITER));
                prop_assert_eq!(decode_frame(&one[1..one.len() - 1]), Ok(f.clone()));
                wire.extend(one);
            }
            let expected: Vec<_> = frames.into_iter().map(Ok).collect();
            prop_assert_eq!(decode_chunked(&wire, &sizes), expected);
            Ok(())
        })
        .unwrap();
}

/// Arbitrary byte streams: no panic, one result per delimiter at most, the same results
/// however the stream is cut into reads, every frame that decodes is a valid one, every
/// error says what broke, and a valid frame after the garbage still decodes intact.
#[test]
fn fuzz_arbitrary_streams_never_panic_and_resync() {
    let stream = prop_oneof![vec(any::<u8>(), 0..800), vec(wire_byte(), 0..800)];
    let input = (stream, vec(1usize..300, 1..8), frame());
    crate::fuzzing::fuzz_runner(CASES, 0x72)
        .run(&input, |(stream, sizes, after)| {
            let whole = decode_all(&stream);
            let mut bytewise = Vec::new();
            let mut decoder = FrameDecoder::new();
            for &b in &stream {
                bytewise.extend(decoder.push(b));
            }
            prop_assert!(decoder.pending() <= stream.len());
            prop_assert_eq!(&whole, &bytewise);
            prop_assert_eq!(&whole, &decode_chunked(&stream, &sizes));
            let delimiters = stream.iter().filter(|&&b| b == DELIMITER).count();
            prop_assert!(whole.len() <= delimiters);
            for result in &whole {
                match result {
                    Ok(frame) => check_decoded(frame)?,
                    Err(error) => prop_assert!(!error.to_string().is_empty()),
                }
            }
            let mut resync = stream.clone();
            resync.extend(encode_frame(&after).expect("texts are within the limit"));
            let results = decode_all(&resync);
            let expected = Ok(after);
            prop_assert_eq!(results.last(), Some(&expected));
            Ok(())
        })
        .unwrap();
}

/// Structured garbage past the CRC: bodies with a correct CRC but random version, type,
/// declared length and payload (random bytes rarely pass the CRC, so this is where the
/// payload decoding is reached). Each is refused for the first rule it breaks, in the
/// documented order, or decodes to a frame that re-encodes to the very same body; through
/// COBS and the stream decoder the result is the same.
#[test]
fn fuzz_bodies_with_a_valid_crc_decode_or_name_the_fault() {
    let version = prop_oneof![4 => Just(PROTOCOL_VERSION), 1 => any::<u8>()];
    let kind = prop_oneof![6 => 1u8..=6, 1 => any::<u8>()];
    let payload = prop_oneof![
        vec(any::<u8>(), 0..72),
        prop::sample::select(vec![0usize, 1, 2, 4, 6, 10, 12, 17, 64])
            .prop_flat_map(|n| vec(any::<u8>(), n)),
    ];
    let declared = prop_oneof![4 => Just(None), 1 => any::<u8>().prop_map(Some)];
    let input = (version, kind, any::<u16>(), payload, declared);
    crate::fuzzing::fuzz_runner(CASES, 0x73)
        .run(&input, |(version, kind, seq, payload, declared)| {
            let [s0, s1] = seq.to_le_bytes();
            let declared = declared.unwrap_or(payload.len() as u8);
            let body = body_with([version, kind, s0, s1, declared], &payload);
            let result = decode_body(&body);
            let fixed_len = match kind {
                1 => Some(6),
                2 => Some(10),
                3 => Some(17),
                5 => Some(4),
                6 => Some(12),
                _ => None,
            };
            if body.len() > MAX_BODY_LEN {
                prop_assert_eq!(&result, &Err(DecodeError::Oversize { len: body.len() }));
            } else if version != PROTOCOL_VERSION {
                prop_assert_eq!(&result, &Err(DecodeError::UnsupportedVersion(version)));
            } else if !(1..=6).contains(&kind) {
                prop_assert_eq!(&result, &Err(DecodeError::UnknownType(kind)));
            } else if usize::from(declared) != payload.len() {
                let mismatch = DecodeError::LengthMismatch {
                    declared: usize::from(declared),
                    actual: payload.len(),
                };
                prop_assert_eq!(&result, &Err(mismatch));
            } else if fixed_len.map_or(payload.len() < 2, |n| payload.len() != n) {
                prop_assert!(
                    matches!(&result, Err(DecodeError::BadPayload { reason, .. }) if reason.contains("length")),
                    "{:?}",
                    result
                );
            } else {
                match &result {
                    Ok(frame) => {
                        prop_assert_eq!(frame.seq, seq);
                        prop_assert_eq!(frame.message.message_type() as u8, kind);
                        check_decoded(frame)?;
                        if let Message::Error { code, text } = &frame.message {
                            prop_assert_eq!(code.to_le_bytes(), [payload[0], payload[1]]);
                            prop_assert_eq!(
                                text.as_str(),
                                String::from_utf8_lossy(&payload[2..])
                            );
                        } else {
                            let again = encode_body(frame);
                            prop_assert_eq!(again.as_ref(), Ok(&body));
                        }
                    }
                    // Only the two ordering rules remain.
                    Err(DecodeError::BadPayload { message_type, .. }) => prop_assert!(
                        matches!(
                            message_type,
                            MessageType::LandmarkAnswer | MessageType::Shutter
                        ),
                        "{:?}",
                        result
                    ),
                    Err(other) => prop_assert!(false, "unexpected {other:?}"),
                }
            }
            let mut wire = vec![DELIMITER];
            crate::trigger::cobs::encode(&body, &mut wire);
            wire.push(DELIMITER);
            let streamed = decode_all(&wire);
            prop_assert_eq!(streamed.len(), 1);
            match (&streamed[0], &result) {
                // The stream decoder measures the stuffed length first.
                (Err(DecodeError::Oversize { .. }), Err(DecodeError::Oversize { .. })) => {}
                (s, r) => prop_assert_eq!(s, r),
            }
            Ok(())
        })
        .unwrap();
}

/// Mutated valid frames (bit flips, dropped, inserted and overwritten bytes): no panic,
/// whatever still decodes is a valid frame, and the next intact frame decodes.
#[test]
fn fuzz_mutated_frames_never_panic_and_the_next_frame_decodes() {
    #[derive(Debug, Clone)]
    enum Edit {
        Flip(usize, u8),
        Drop(usize),
        Insert(usize, u8),
        Set(usize, u8),
    }
    let edit = prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(i, b)| Edit::Flip(i, b)),
        any::<usize>().prop_map(Edit::Drop),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Set(i, b)),
    ];
    let input = (vec(frame(), 1..4), vec(edit, 1..6), frame());
    crate::fuzzing::fuzz_runner(CASES, 0x74)
        .run(&input, |(frames, edits, after)| {
            let mut wire = Vec::new();
            for f in &frames {
                wire.extend(encode_frame(f).expect("texts are within the limit"));
            }
            for e in edits {
                let n = wire.len().max(1);
                match e {
                    Edit::Flip(i, bit) => wire[i % n] ^= 1 << bit,
                    Edit::Drop(i) => {
                        wire.remove(i % n);
                    }
                    Edit::Insert(i, b) => wire.insert(i % (n + 1), b),
                    Edit::Set(i, b) => wire[i % n] = b,
                }
                if wire.is_empty() {
                    wire.push(DELIMITER);
                }
            }
            wire.extend(encode_frame(&after).expect("texts are within the limit"));
            let results = decode_all(&wire);
            for frame in results.iter().flatten() {
                check_decoded(frame)?;
            }
            let expected = Ok(after);
            prop_assert_eq!(results.last(), Some(&expected));
            Ok(())
        })
        .unwrap();
}
