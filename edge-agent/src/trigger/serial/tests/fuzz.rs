use std::collections::VecDeque;
use std::io;
use std::pin::Pin;
use std::task::{Context, Poll};

use proptest::collection::vec;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

use super::config;
use crate::trigger::protocol::{self, Frame, MAX_ERROR_TEXT_LEN, Message};
use crate::trigger::serial::{MAX_ANSWERS, SerialTrigger};
use crate::trigger::{MAX_EXPOSURE_S, MIN_EXPOSURE_S, TriggerError, TriggerRequest};

const DEVICE: &str = "fuzz-port";

/// A port that replays scripted reads, then reports end of stream or stays silent; writes
/// are swallowed, or fail when `write_fails`.
struct ScriptedPort {
    reads: VecDeque<Vec<u8>>,
    eof: bool,
    write_fails: bool,
}

impl AsyncRead for ScriptedPort {
    fn poll_read(
        mut self: Pin<&mut Self>,
        _cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let Some(chunk) = self.reads.front_mut() else {
            // End of stream reads 0 bytes; a silent line never wakes (the timeout does).
            return if self.eof {
                Poll::Ready(Ok(()))
            } else {
                Poll::Pending
            };
        };
        let n = chunk.len().min(buf.remaining());
        buf.put_slice(&chunk[..n]);
        chunk.drain(..n);
        if chunk.is_empty() {
            self.reads.pop_front();
        }
        Poll::Ready(Ok(()))
    }
}

impl AsyncWrite for ScriptedPort {
    fn poll_write(
        self: Pin<&mut Self>,
        _cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        if self.write_fails {
            Poll::Ready(Err(io::Error::new(io::ErrorKind::BrokenPipe, "unplugged")))
        } else {
            Poll::Ready(Ok(buf.len()))
        }
    }
    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }
    fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }
}

/// One piece of what the controller sends.
#[derive(Debug, Clone)]
enum Piece {
    Garbage(Vec<u8>),
    Frame(Frame),
    /// `n` answers of exchange `seq` in a row (more than [`MAX_ANSWERS`] is a protocol
    /// violation).
    Answers {
        seq: u16,
        n: usize,
    },
}

fn seq() -> impl Strategy<Value = u16> {
    // The host numbers its exchanges 1, 2, …: mostly those, sometimes stale ones.
    prop_oneof![3 => 1u16..=2, 1 => any::<u16>()]
}

fn message() -> impl Strategy<Value = Message> {
    let text = "[a-z \\u{e9}]{0,20}".prop_map(|mut s: String| {
        while s.len() > MAX_ERROR_TEXT_LEN {
            s.pop();
        }
        s
    });
    prop_oneof![
        3 => (any::<u16>(), any::<u32>(), any::<u32>()).prop_map(|(landmark_code, a, b)| {
            Message::LandmarkAnswer {
                landmark_code,
                flash_start_us: a.min(b),
                flash_end_us: a.max(b),
            }
        }),
        3 => (any::<u64>(), any::<u64>(), any::<u8>()).prop_map(|(a, b, answer_count)| {
            Message::Shutter {
                request_time_us: a.min(b),
                shutter_time_us: a.max(b),
                answer_count,
            }
        }),
        1 => (any::<u16>(), text).prop_map(|(code, text)| Message::Error { code, text }),
        1 => (any::<u32>(), any::<u64>()).prop_map(|(nonce, controller_time_us)| {
            Message::Pong {
                nonce,
                controller_time_us,
            }
        }),
        1 => any::<u32>().prop_map(|nonce| Message::Ping { nonce }),
        1 => (any::<u16>(), any::<u32>()).prop_map(|(robot_code, exposure_us)| {
            Message::TriggerRequest {
                robot_code,
                exposure_us,
            }
        }),
    ]
}

fn piece() -> impl Strategy<Value = Piece> {
    prop_oneof![
        3 => vec(prop_oneof![3 => any::<u8>(), 1 => Just(0u8)], 1..120).prop_map(Piece::Garbage),
        6 => (seq(), message()).prop_map(|(seq, message)| Piece::Frame(Frame { seq, message })),
        1 => (seq(), 0usize..300).prop_map(|(seq, n)| Piece::Answers { seq, n }),
    ]
}

fn wire(pieces: &[Piece]) -> Vec<u8> {
    let mut out = Vec::new();
    for p in pieces {
        match p {
            Piece::Garbage(bytes) => out.extend(bytes),
            Piece::Frame(frame) => out.extend(protocol::encode_frame(frame).unwrap()),
            Piece::Answers { seq, n } => {
                for i in 0..*n {
                    let message = Message::LandmarkAnswer {
                        landmark_code: i as u16,
                        flash_start_us: 10,
                        flash_end_us: 20,
                    };
                    let frame = Frame { seq: *seq, message };
                    out.extend(protocol::encode_frame(&frame).unwrap());
                }
            }
        }
    }
    out
}

/// Every error of a started exchange names the device.
fn check_error(e: &TriggerError) -> Result<(), TestCaseError> {
    prop_assert!(
        matches!(
            e,
            TriggerError::Timeout { .. }
                | TriggerError::DeviceGone { .. }
                | TriggerError::BadFrame { .. }
                | TriggerError::Controller { .. }
        ),
        "{e:?}"
    );
    prop_assert!(e.to_string().contains(DEVICE), "{e}");
    Ok(())
}

#[test]
fn fuzz_controller_bytes_end_every_exchange_sanely() {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap();
    let input = (
        vec(piece(), 0..12),
        vec(1usize..300, 1..6),
        (any::<bool>(), prop::bool::weighted(0.05)),
        (any::<u16>(), MIN_EXPOSURE_S..=MAX_EXPOSURE_S, -1e9f64..1e9),
        vec(prop::option::of(any::<u32>()), 1..3),
    );
    let config_ = Config {
        cases: 2000,
        rng_algorithm: RngAlgorithm::ChaCha,
        failure_persistence: None,
        ..Config::default()
    };
    let mut runner = TestRunner::new_with_rng(
        config_,
        TestRng::from_seed(RngAlgorithm::ChaCha, &[0x5E; 32]),
    );
    runner
        .run(
            &input,
            |(pieces, sizes, (eof, write_fails), (robot_code, exposure_s, at), ops)| {
                let bytes = wire(&pieces);
                let mut reads = VecDeque::new();
                let mut rest = &bytes[..];
                for &size in sizes.iter().cycle() {
                    if rest.is_empty() {
                        break;
                    }
                    let (head, tail) = rest.split_at(size.min(rest.len()));
                    reads.push_back(head.to_vec());
                    rest = tail;
                }
                let port = ScriptedPort {
                    reads,
                    eof,
                    write_fails,
                };
                let mut trigger = SerialTrigger::new(DEVICE, port, config(50));
                let request = TriggerRequest {
                    robot_code,
                    exposure_s,
                    at,
                };
                rt.block_on(async {
                    let mut ok = 0;
                    for op in ops {
                        // `None` fires the trigger, `Some(nonce)` pings.
                        match op {
                            None => match trigger.fire_request(request).await {
                                Ok(outcome) => {
                                    ok += 1;
                                    prop_assert!(outcome.answers.len() <= MAX_ANSWERS);
                                    prop_assert_eq!(outcome.lit, !outcome.answers.is_empty());
                                    prop_assert!(outcome.shutter_time_s.is_finite());
                                    prop_assert!(outcome.shutter_time_s >= at);
                                    for a in &outcome.answers {
                                        prop_assert!(a.flash_start_s.is_finite());
                                        prop_assert!(a.flash_start_s <= a.flash_end_s);
                                    }
                                }
                                Err(e) => check_error(&e)?,
                            },
                            Some(nonce) => match trigger.ping(nonce).await {
                                Ok(_) => ok += 1,
                                Err(e) => check_error(&e)?,
                            },
                        }
                    }
                    prop_assert_eq!(trigger.stats().exchanges, ok);
                    Ok(())
                })
            },
        )
        .unwrap();
}
