//! The framed serial protocol between the edge agent (host) and the trigger controller.
//!
//! Wire format (normative text in `docs/trigger-protocol.md`): every frame is
//! `0x00 · COBS(header · payload · crc) · 0x00`. The header is `version u8, type u8, seq u16,
//! payload_len u8`; all integers are little-endian; the CRC is CRC-16/CCITT-FALSE
//! (poly 0x1021, init 0xFFFF, no reflection, no final xor) over header and payload, sent
//! little-endian. Encoding and decoding are pure functions; [`FrameDecoder`] splits a byte stream
//! into frames and resynchronizes at the next delimiter after garbage.

use thiserror::Error;

use super::cobs::{self, CobsError};

/// Protocol version carried in every header; a frame with another version is rejected.
pub const PROTOCOL_VERSION: u8 = 1;
/// Frame delimiter on the wire (COBS output never contains it).
pub const DELIMITER: u8 = 0x00;
/// Header length in bytes: version, type, sequence number (2), payload length.
pub const HEADER_LEN: usize = 5;
/// CRC length in bytes.
pub const CRC_LEN: usize = 2;
/// Largest payload in bytes.
pub const MAX_PAYLOAD_LEN: usize = 64;
/// Largest unstuffed frame body (header + payload + CRC) in bytes.
pub const MAX_BODY_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN;
/// Largest COBS-encoded body in bytes (one code byte per started 254-byte block).
pub const MAX_ENCODED_LEN: usize = MAX_BODY_LEN + 1;
/// Largest error text in bytes of UTF-8 (the payload minus the 2-byte code).
pub const MAX_ERROR_TEXT_LEN: usize = MAX_PAYLOAD_LEN - 2;

const CRC: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// CRC-16/CCITT-FALSE (also catalogued as CRC-16/IBM-3740) of `bytes`; check value 0x29B1.
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC.checksum(bytes)
}

/// Message type codes (header byte 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MessageType {
    /// Host → controller: emit the IR trigger and expose the camera.
    TriggerRequest = 0x01,
    /// Controller → host: one landmark answered.
    LandmarkAnswer = 0x02,
    /// Controller → host: the shutter fired; ends the exchange.
    Shutter = 0x03,
    /// Controller → host: the request failed.
    Error = 0x04,
    /// Host → controller: liveness probe.
    Ping = 0x05,
    /// Controller → host: answer to a ping.
    Pong = 0x06,
}

impl MessageType {
    fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0x01 => Self::TriggerRequest,
            0x02 => Self::LandmarkAnswer,
            0x03 => Self::Shutter,
            0x04 => Self::Error,
            0x05 => Self::Ping,
            0x06 => Self::Pong,
            _ => return None,
        })
    }
}

/// Error codes a controller may send in [`Message::Error`]; other values are passed through.
pub mod error_code {
    /// The controller is still busy with an earlier exchange.
    pub const BUSY: u16 = 1;
    /// The request's fields were out of range (e.g. exposure too long).
    pub const BAD_REQUEST: u16 = 2;
    /// The IR emitter or receiver reported a fault.
    pub const IR_FAULT: u16 = 3;
    /// The camera trigger line reported a fault.
    pub const CAMERA_FAULT: u16 = 4;
    /// The controller did not understand the message type.
    pub const UNKNOWN_MESSAGE: u16 = 5;
    /// The controller does not speak this protocol version.
    pub const UNSUPPORTED_VERSION: u16 = 6;
}

/// One protocol message. Times are integer microseconds (µs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Message {
    /// Fire the IR trigger with `robot_code` and expose for `exposure_us` µs.
    TriggerRequest {
        /// The robot's IR trigger code.
        robot_code: u16,
        /// Exposure time in µs.
        exposure_us: u32,
    },
    /// A landmark answered; times are µs after the controller emitted the trigger.
    LandmarkAnswer {
        /// The landmark's IR code.
        landmark_code: u16,
        /// Start of the flash window, µs after the trigger.
        flash_start_us: u32,
        /// End of the flash window, µs after the trigger (≥ start).
        flash_end_us: u32,
    },
    /// The shutter fired. Both times are on the controller's free-running µs clock.
    Shutter {
        /// Controller clock when the IR trigger was emitted, µs.
        request_time_us: u64,
        /// Controller clock when the shutter opened, µs (≥ request time).
        shutter_time_us: u64,
        /// How many `LandmarkAnswer` frames the controller sent for this exchange.
        answer_count: u8,
    },
    /// The request failed with a code (see [`error_code`]) and a short UTF-8 text.
    Error {
        /// Error code.
        code: u16,
        /// Human-readable detail, at most [`MAX_ERROR_TEXT_LEN`] bytes.
        text: String,
    },
    /// Liveness probe carrying an opaque nonce.
    Ping {
        /// Echoed back in the pong.
        nonce: u32,
    },
    /// Answer to a ping.
    Pong {
        /// The ping's nonce.
        nonce: u32,
        /// Controller clock when the pong was sent, µs.
        controller_time_us: u64,
    },
}

impl Message {
    /// The type code of this message.
    pub fn message_type(&self) -> MessageType {
        match self {
            Self::TriggerRequest { .. } => MessageType::TriggerRequest,
            Self::LandmarkAnswer { .. } => MessageType::LandmarkAnswer,
            Self::Shutter { .. } => MessageType::Shutter,
            Self::Error { .. } => MessageType::Error,
            Self::Ping { .. } => MessageType::Ping,
            Self::Pong { .. } => MessageType::Pong,
        }
    }

    fn write_payload(&self, out: &mut Vec<u8>) {
        match self {
            Self::TriggerRequest {
                robot_code,
                exposure_us,
            } => {
                out.extend_from_slice(&robot_code.to_le_bytes());
                out.extend_from_slice(&exposure_us.to_le_bytes());
            }
            Self::LandmarkAnswer {
                landmark_code,
                flash_start_us,
                flash_end_us,
            } => {
                out.extend_from_slice(&landmark_code.to_le_bytes());
                out.extend_from_slice(&flash_start_us.to_le_bytes());
                out.extend_from_slice(&flash_end_us.to_le_bytes());
            }
            Self::Shutter {
                request_time_us,
                shutter_time_us,
                answer_count,
            } => {
                out.extend_from_slice(&request_time_us.to_le_bytes());
                out.extend_from_slice(&shutter_time_us.to_le_bytes());
                out.push(*answer_count);
            }
            Self::Error { code, text } => {
                out.extend_from_slice(&code.to_le_bytes());
                out.extend_from_slice(text.as_bytes());
            }
            Self::Ping { nonce } => out.extend_from_slice(&nonce.to_le_bytes()),
            Self::Pong {
                nonce,
                controller_time_us,
            } => {
                out.extend_from_slice(&nonce.to_le_bytes());
                out.extend_from_slice(&controller_time_us.to_le_bytes());
            }
        }
    }
}

/// A message with its sequence number. Replies carry the sequence number of their request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Sequence number chosen by the host for a request and echoed by the controller.
    pub seq: u16,
    /// The message.
    pub message: Message,
}

/// Why a frame could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EncodeError {
    /// The error text is longer than [`MAX_ERROR_TEXT_LEN`] bytes.
    #[error("error text is {len} bytes, the limit is {MAX_ERROR_TEXT_LEN}")]
    ErrorTextTooLong {
        /// Length of the text in bytes.
        len: usize,
    },
}

/// Why a received frame was rejected.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// The COBS layer was malformed.
    #[error("bad COBS stuffing: {0}")]
    Cobs(#[from] CobsError),
    /// More bytes arrived before a delimiter than any valid frame has.
    #[error("frame of at least {len} bytes exceeds the limit of {MAX_ENCODED_LEN}")]
    Oversize {
        /// Bytes seen before the frame was abandoned.
        len: usize,
    },
    /// The body is shorter than a header and a CRC.
    #[error("frame body of {len} bytes is shorter than header + CRC ({} bytes)", HEADER_LEN + CRC_LEN)]
    TooShort {
        /// Body length in bytes.
        len: usize,
    },
    /// The CRC did not match.
    #[error("CRC mismatch: frame says {received:#06x}, computed {computed:#06x}")]
    Crc {
        /// CRC carried in the frame.
        received: u16,
        /// CRC computed over header and payload.
        computed: u16,
    },
    /// The header's version is not [`PROTOCOL_VERSION`].
    #[error("unsupported protocol version {0}")]
    UnsupportedVersion(u8),
    /// The header's message type is unknown.
    #[error("unknown message type {0:#04x}")]
    UnknownType(u8),
    /// The header's payload length differs from the bytes present.
    #[error("header declares {declared} payload bytes but {actual} are present")]
    LengthMismatch {
        /// Payload length from the header.
        declared: usize,
        /// Payload bytes actually present.
        actual: usize,
    },
    /// The payload has the wrong size or inconsistent fields for its type.
    #[error("bad {message_type:?} payload: {reason}")]
    BadPayload {
        /// The message type whose payload was bad.
        message_type: MessageType,
        /// What was wrong.
        reason: &'static str,
    },
}

/// Encodes `frame` as its unstuffed body: header, payload, CRC.
pub fn encode_body(frame: &Frame) -> Result<Vec<u8>, EncodeError> {
    if let Message::Error { text, .. } = &frame.message
        && text.len() > MAX_ERROR_TEXT_LEN
    {
        return Err(EncodeError::ErrorTextTooLong { len: text.len() });
    }
    let mut body = Vec::with_capacity(MAX_BODY_LEN);
    body.extend_from_slice(&[PROTOCOL_VERSION, frame.message.message_type() as u8]);
    body.extend_from_slice(&frame.seq.to_le_bytes());
    body.push(0);
    frame.message.write_payload(&mut body);
    // Fits in a u8: every payload is at most MAX_PAYLOAD_LEN (64) bytes.
    body[4] = (body.len() - HEADER_LEN) as u8;
    let crc = crc16(&body);
    body.extend_from_slice(&crc.to_le_bytes());
    Ok(body)
}

/// Encodes `frame` for the wire: `0x00 · COBS(body) · 0x00`.
pub fn encode_frame(frame: &Frame) -> Result<Vec<u8>, EncodeError> {
    let body = encode_body(frame)?;
    let mut out = Vec::with_capacity(body.len() + 3);
    out.push(DELIMITER);
    cobs::encode(&body, &mut out);
    out.push(DELIMITER);
    Ok(out)
}

/// Decodes a COBS-encoded frame (the bytes between two delimiters, delimiters excluded).
pub fn decode_frame(encoded: &[u8]) -> Result<Frame, DecodeError> {
    if encoded.len() > MAX_ENCODED_LEN {
        return Err(DecodeError::Oversize { len: encoded.len() });
    }
    decode_body(&cobs::decode(encoded)?)
}

/// Decodes an unstuffed body: checks length, CRC, version, type and payload.
pub fn decode_body(body: &[u8]) -> Result<Frame, DecodeError> {
    if body.len() < HEADER_LEN + CRC_LEN {
        return Err(DecodeError::TooShort { len: body.len() });
    }
    if body.len() > MAX_BODY_LEN {
        return Err(DecodeError::Oversize { len: body.len() });
    }
    let (covered, crc_bytes) = body.split_at(body.len() - CRC_LEN);
    let received = u16::from_le_bytes([crc_bytes[0], crc_bytes[1]]);
    let computed = crc16(covered);
    if received != computed {
        return Err(DecodeError::Crc { received, computed });
    }
    let (header, payload) = covered.split_at(HEADER_LEN);
    if header[0] != PROTOCOL_VERSION {
        return Err(DecodeError::UnsupportedVersion(header[0]));
    }
    let message_type =
        MessageType::from_code(header[1]).ok_or(DecodeError::UnknownType(header[1]))?;
    let declared = usize::from(header[4]);
    if declared != payload.len() {
        return Err(DecodeError::LengthMismatch {
            declared,
            actual: payload.len(),
        });
    }
    let seq = u16::from_le_bytes([header[2], header[3]]);
    let message = decode_payload(message_type, payload)?;
    Ok(Frame { seq, message })
}

/// Payload length of each message type; `None` for the variable-length `Error` (≥ 2 bytes).
fn fixed_payload_len(message_type: MessageType) -> Option<usize> {
    match message_type {
        MessageType::TriggerRequest => Some(6),
        MessageType::LandmarkAnswer => Some(10),
        MessageType::Shutter => Some(17),
        MessageType::Error => None,
        MessageType::Ping => Some(4),
        MessageType::Pong => Some(12),
    }
}

/// Little-endian reads from a payload whose length was checked.
struct Le<'a>(&'a [u8]);

impl Le<'_> {
    fn u16(&self, i: usize) -> u16 {
        u16::from_le_bytes([self.0[i], self.0[i + 1]])
    }
    fn u32(&self, i: usize) -> u32 {
        u32::from_le_bytes([self.0[i], self.0[i + 1], self.0[i + 2], self.0[i + 3]])
    }
    fn u64(&self, i: usize) -> u64 {
        let mut bytes = [0u8; 8];
        bytes.copy_from_slice(&self.0[i..i + 8]);
        u64::from_le_bytes(bytes)
    }
}

fn decode_payload(message_type: MessageType, payload: &[u8]) -> Result<Message, DecodeError> {
    let bad = |reason| DecodeError::BadPayload {
        message_type,
        reason,
    };
    let length_ok = match fixed_payload_len(message_type) {
        Some(len) => payload.len() == len,
        None => payload.len() >= 2,
    };
    if !length_ok {
        return Err(bad("wrong payload length"));
    }
    let p = Le(payload);
    Ok(match message_type {
        MessageType::TriggerRequest => Message::TriggerRequest {
            robot_code: p.u16(0),
            exposure_us: p.u32(2),
        },
        MessageType::LandmarkAnswer => {
            let (flash_start_us, flash_end_us) = (p.u32(2), p.u32(6));
            if flash_end_us < flash_start_us {
                return Err(bad("flash ends before it starts"));
            }
            Message::LandmarkAnswer {
                landmark_code: p.u16(0),
                flash_start_us,
                flash_end_us,
            }
        }
        MessageType::Shutter => {
            let (request_time_us, shutter_time_us) = (p.u64(0), p.u64(8));
            if shutter_time_us < request_time_us {
                return Err(bad("shutter fired before the request"));
            }
            Message::Shutter {
                request_time_us,
                shutter_time_us,
                answer_count: payload[16],
            }
        }
        // Lossy: a controller's garbled text should still reach the log with its code.
        MessageType::Error => Message::Error {
            code: p.u16(0),
            text: String::from_utf8_lossy(&payload[2..]).into_owned(),
        },
        MessageType::Ping => Message::Ping { nonce: p.u32(0) },
        MessageType::Pong => Message::Pong {
            nonce: p.u32(0),
            controller_time_us: p.u64(4),
        },
    })
}

/// Splits a byte stream into frames.
///
/// Bytes accumulate until a delimiter; an empty run (two delimiters in a row) is skipped; a run
/// longer than [`MAX_ENCODED_LEN`] is dropped and reported once as [`DecodeError::Oversize`] at
/// its delimiter. Garbage therefore costs at most the frame it touches: decoding resumes at the
/// next delimiter, and since every frame starts with one, a frame after garbage decodes intact.
#[derive(Debug, Default)]
pub struct FrameDecoder {
    buf: Vec<u8>,
    dropped: usize,
}

impl FrameDecoder {
    /// A decoder with an empty buffer.
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(MAX_ENCODED_LEN),
            dropped: 0,
        }
    }

    /// Feeds one byte; returns a result when the byte completes a frame.
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame, DecodeError>> {
        if byte != DELIMITER {
            if self.dropped > 0 || self.buf.len() == MAX_ENCODED_LEN {
                self.dropped += self.buf.len() + 1;
                self.buf.clear();
            } else {
                self.buf.push(byte);
            }
            return None;
        }
        if self.dropped > 0 {
            let len = std::mem::take(&mut self.dropped);
            return Some(Err(DecodeError::Oversize { len }));
        }
        if self.buf.is_empty() {
            return None;
        }
        let result = decode_frame(&self.buf);
        self.buf.clear();
        Some(result)
    }

    /// Feeds a chunk of bytes and appends every completed frame's result to `out`.
    pub fn extend(&mut self, bytes: &[u8], out: &mut Vec<Result<Frame, DecodeError>>) {
        out.extend(bytes.iter().filter_map(|&b| self.push(b)));
    }

    /// Bytes waiting for a delimiter.
    pub fn pending(&self) -> usize {
        self.buf.len() + self.dropped
    }

    /// Forgets any partial frame (e.g. after the port was reopened).
    pub fn reset(&mut self) {
        self.buf.clear();
        self.dropped = 0;
    }
}

/// A short name for a controller error code, for messages.
pub fn error_code_name(code: u16) -> &'static str {
    match code {
        error_code::BUSY => "busy",
        error_code::BAD_REQUEST => "bad request",
        error_code::IR_FAULT => "IR fault",
        error_code::CAMERA_FAULT => "camera fault",
        error_code::UNKNOWN_MESSAGE => "unknown message",
        error_code::UNSUPPORTED_VERSION => "unsupported version",
        _ => "unknown code",
    }
}

#[cfg(test)]
mod tests;
