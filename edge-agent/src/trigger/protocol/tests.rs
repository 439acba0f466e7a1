//! Protocol vectors, written out byte by byte (computed by an independent reference of the
//! CRC and COBS), and the decoder's error and resynchronization paths.

use crate::trigger::protocol::*;

fn trigger_frame() -> Frame {
    Frame {
        seq: 0x0102,
        message: Message::TriggerRequest {
            robot_code: 0x1234,
            exposure_us: 1000,
        },
    }
}

fn answer_frame() -> Frame {
    let message = Message::LandmarkAnswer {
        landmark_code: 0xA5,
        flash_start_us: 120,
        flash_end_us: 2120,
    };
    Frame { seq: 7, message }
}

fn vectors() -> Vec<(Frame, Vec<u8>)> {
    vec![
        (
            trigger_frame(),
            vec![
                0x00, 0x0A, 0x01, 0x01, 0x02, 0x01, 0x06, 0x34, 0x12, 0xE8, 0x03, 0x01, 0x03, 0x1F,
                0x72, 0x00,
            ],
        ),
        (
            answer_frame(),
            vec![
                0x00, 0x04, 0x01, 0x02, 0x07, 0x03, 0x0A, 0xA5, 0x02, 0x78, 0x01, 0x01, 0x03, 0x48,
                0x08, 0x01, 0x03, 0xA9, 0x2D, 0x00,
            ],
        ),
        (
            Frame {
                seq: 7,
                message: Message::Shutter {
                    request_time_us: 1_000_000,
                    shutter_time_us: 1_000_370,
                    answer_count: 2,
                },
            },
            vec![
                0x00, 0x04, 0x01, 0x03, 0x07, 0x05, 0x11, 0x40, 0x42, 0x0F, 0x01, 0x01, 0x01, 0x01,
                0x04, 0xB2, 0x43, 0x0F, 0x01, 0x01, 0x01, 0x01, 0x04, 0x02, 0xCE, 0xE4, 0x00,
            ],
        ),
        (
            Frame {
                seq: 9,
                message: Message::Error {
                    code: 2,
                    text: "exposure".into(),
                },
            },
            vec![
                0x00, 0x04, 0x01, 0x04, 0x09, 0x03, 0x0A, 0x02, 0x0B, 0x65, 0x78, 0x70, 0x6F, 0x73,
                0x75, 0x72, 0x65, 0x0E, 0xDC, 0x00,
            ],
        ),
        (
            Frame {
                seq: 0,
                message: Message::Ping { nonce: 0xDEAD_BEEF },
            },
            vec![
                0x00, 0x03, 0x01, 0x05, 0x01, 0x08, 0x04, 0xEF, 0xBE, 0xAD, 0xDE, 0x82, 0xC6, 0x00,
            ],
        ),
        (
            Frame {
                seq: 0,
                message: Message::Pong {
                    nonce: 0xDEAD_BEEF,
                    controller_time_us: 5_000_000,
                },
            },
            vec![
                0x00, 0x03, 0x01, 0x06, 0x01, 0x09, 0x0C, 0xEF, 0xBE, 0xAD, 0xDE, 0x40, 0x4B, 0x4C,
                0x01, 0x01, 0x01, 0x01, 0x03, 0x77, 0xA2, 0x00,
            ],
        ),
    ]
}

fn decode_all(bytes: &[u8]) -> Vec<Result<Frame, DecodeError>> {
    let mut decoder = FrameDecoder::new();
    let mut out = Vec::new();
    decoder.extend(bytes, &mut out);
    out
}

#[test]
fn crc_matches_the_catalogue_check_value() {
    assert_eq!(crc16(b"123456789"), 0x29B1);
}

#[test]
fn every_message_encodes_to_its_written_out_vector() {
    for (frame, wire) in vectors() {
        assert_eq!(encode_frame(&frame).unwrap(), wire, "{frame:?}");
    }
}

#[test]
fn every_vector_decodes_to_its_message() {
    for (frame, wire) in vectors() {
        assert_eq!(decode_all(&wire), vec![Ok(frame)]);
    }
}

#[test]
fn round_trip_of_extreme_values() {
    let frames = [
        Frame {
            seq: u16::MAX,
            message: Message::TriggerRequest {
                robot_code: 0,
                exposure_us: u32::MAX,
            },
        },
        Frame {
            seq: 0,
            message: Message::Shutter {
                request_time_us: 0,
                shutter_time_us: u64::MAX,
                answer_count: 255,
            },
        },
        Frame {
            seq: 1,
            message: Message::Error {
                code: u16::MAX,
                text: "é".repeat(31),
            },
        },
        Frame {
            seq: 2,
            message: Message::Error {
                code: 0,
                text: String::new(),
            },
        },
    ];
    for frame in frames {
        let wire = encode_frame(&frame).unwrap();
        assert!(wire.len() <= MAX_ENCODED_LEN + 2);
        assert_eq!(decode_all(&wire), vec![Ok(frame)]);
    }
}

#[test]
fn error_text_longer_than_the_limit_is_refused() {
    let frame = Frame {
        seq: 1,
        message: Message::Error {
            code: 1,
            text: "x".repeat(MAX_ERROR_TEXT_LEN + 1),
        },
    };
    assert_eq!(
        encode_frame(&frame),
        Err(EncodeError::ErrorTextTooLong {
            len: MAX_ERROR_TEXT_LEN + 1
        })
    );
}

#[test]
fn corrupted_crc_is_rejected() {
    let mut body = encode_body(&trigger_frame()).unwrap();
    let last = body.len() - 1;
    body[last] ^= 0x01;
    assert_eq!(
        decode_body(&body),
        Err(DecodeError::Crc {
            received: 0x731F,
            computed: 0x721F
        })
    );
    let mut body = encode_body(&trigger_frame()).unwrap();
    body[6] ^= 0x40; // a payload bit
    assert!(matches!(decode_body(&body), Err(DecodeError::Crc { .. })));
}

#[test]
fn truncated_frames_are_rejected() {
    let body = encode_body(&answer_frame()).unwrap();
    assert_eq!(
        decode_body(&body[..6]),
        Err(DecodeError::TooShort { len: 6 })
    );
    // Long enough for a header and a CRC, so the CRC is what fails.
    assert!(matches!(
        decode_body(&body[..body.len() - 3]),
        Err(DecodeError::Crc { .. })
    ));
    assert_eq!(
        decode_body(&body[..4]),
        Err(DecodeError::TooShort { len: 4 })
    );
    // A wire frame cut short inside a COBS block.
    let wire = encode_frame(&answer_frame()).unwrap();
    let cut = &wire[1..7];
    assert!(matches!(decode_frame(cut), Err(DecodeError::Cobs(_))));
}

fn body_with(header: [u8; 5], payload: &[u8]) -> Vec<u8> {
    let mut body = header.to_vec();
    body.extend_from_slice(payload);
    let crc = crc16(&body);
    body.extend_from_slice(&crc.to_le_bytes());
    body
}

#[test]
fn header_and_payload_checks_name_the_fault() {
    assert_eq!(
        decode_body(&body_with([2, 1, 0, 0, 0], &[])),
        Err(DecodeError::UnsupportedVersion(2))
    );
    assert_eq!(
        decode_body(&body_with([1, 0x7F, 0, 0, 0], &[])),
        Err(DecodeError::UnknownType(0x7F))
    );
    assert_eq!(
        decode_body(&body_with([1, 5, 0, 0, 3], &[1, 2, 3, 4])),
        Err(DecodeError::LengthMismatch {
            declared: 3,
            actual: 4
        })
    );
    let short_ping = decode_body(&body_with([1, 5, 0, 0, 3], &[1, 2, 3]));
    assert_eq!(
        short_ping,
        Err(DecodeError::BadPayload {
            message_type: MessageType::Ping,
            reason: "wrong payload length"
        })
    );
    let mut backwards = vec![0xA5, 0];
    backwards.extend_from_slice(&200u32.to_le_bytes());
    backwards.extend_from_slice(&100u32.to_le_bytes());
    assert!(matches!(
        decode_body(&body_with([1, 2, 0, 0, 10], &backwards)),
        Err(DecodeError::BadPayload {
            message_type: MessageType::LandmarkAnswer,
            ..
        })
    ));
}

#[test]
fn oversize_run_is_dropped_and_the_next_frame_decodes() {
    let mut stream = vec![0x00];
    stream.extend(std::iter::repeat_n(0x55, MAX_ENCODED_LEN + 40));
    stream.extend(encode_frame(&trigger_frame()).unwrap());
    let results = decode_all(&stream);
    assert_eq!(
        results,
        vec![
            Err(DecodeError::Oversize {
                len: MAX_ENCODED_LEN + 40
            }),
            Ok(trigger_frame())
        ]
    );
    assert!(matches!(
        decode_frame(&[0x55; MAX_ENCODED_LEN + 1]),
        Err(DecodeError::Oversize { .. })
    ));
}

#[test]
fn garbage_before_a_frame_resyncs_at_the_delimiter() {
    let mut stream = vec![0x13, 0x37, 0xFF, 0x42, 0x99];
    stream.extend(encode_frame(&trigger_frame()).unwrap());
    stream.extend([0xAB, 0xCD]); // garbage after, left pending
    stream.extend(encode_frame(&answer_frame()).unwrap());
    let results = decode_all(&stream);
    assert_eq!(results.len(), 4, "{results:?}");
    assert!(results[0].is_err(), "the garbage itself is reported");
    assert_eq!(results[1], Ok(trigger_frame()));
    assert!(results[2].is_err());
    assert_eq!(results[3], Ok(answer_frame()));
}

#[test]
fn frames_split_across_reads_and_empty_runs() {
    let wire = encode_frame(&answer_frame()).unwrap();
    let mut decoder = FrameDecoder::new();
    let mut out = Vec::new();
    decoder.extend(&[0, 0, 0], &mut out);
    assert!(out.is_empty(), "empty runs are not frames");
    for byte in &wire[..wire.len() - 1] {
        decoder.extend(std::slice::from_ref(byte), &mut out);
    }
    assert!(out.is_empty());
    assert_eq!(decoder.pending(), wire.len() - 2);
    decoder.extend(&wire[wire.len() - 1..], &mut out);
    assert_eq!(out, vec![Ok(answer_frame())]);
    decoder.extend(&[0x01, 0x02], &mut out);
    decoder.reset();
    assert_eq!(decoder.pending(), 0);
}

// Fuzz properties: fixed-seed runners (ChaCha, constant seed, no failure files), 2000 cases each.

mod fuzz;
