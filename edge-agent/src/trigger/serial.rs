//! [`SerialTrigger`]: the trigger handshake through a trigger controller on a serial port.
//!
//! One exchange: the host sends a `TriggerRequest` frame with a fresh sequence number, then reads
//! until the `Shutter` frame of that sequence number arrives or the exchange timeout passes.
//! `LandmarkAnswer` frames of that sequence number are collected; frames of other sequence
//! numbers (late replies to an earlier exchange) are ignored and counted as stale; frames that
//! fail to decode (CRC, COBS, garbage) are ignored and counted as corrupted; an `Error` frame ends
//! the exchange with [`TriggerError::Controller`]. When the port reports end of stream or an I/O
//! error, it is dropped and the error names the device; the next fire reopens it through the
//! opener, if the trigger has one.
//!
//! Controller times are converted to the capture clock by anchoring the controller's
//! `request_time_us` at the request's `at`: the serial latency between the host stamping `at`
//! and the controller emitting the trigger is therefore not corrected here.

use std::io;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tracing::{debug, info, warn};

use super::protocol::{self, DecodeError, Frame, FrameDecoder, Message};
use super::{LandmarkAnswer, Trigger, TriggerError, TriggerOutcome, TriggerRequest};

/// A byte stream the trigger can talk over: a serial port, a pseudo-terminal, an in-memory pipe.
pub trait Port: AsyncRead + AsyncWrite + Send + Unpin {}

impl<T: AsyncRead + AsyncWrite + Send + Unpin> Port for T {}

/// A port of any type, for [`super::AnyTrigger`].
pub type BoxedPort = Box<dyn Port>;

/// Opens (or reopens) the port; called on the first fire and after the device was lost.
pub type Opener<P> = Box<dyn FnMut() -> io::Result<P> + Send>;

/// Most answers one exchange may carry (the `Shutter` frame counts them in a `u8`).
pub const MAX_ANSWERS: usize = 255;

/// Settings of a [`SerialTrigger`].
#[derive(Debug, Clone, PartialEq)]
pub struct SerialConfig {
    /// Longest wait from sending the request to receiving the `Shutter` frame.
    pub exchange_timeout: Duration,
}

impl Default for SerialConfig {
    fn default() -> Self {
        Self {
            exchange_timeout: Duration::from_millis(50),
        }
    }
}

/// Counters of a [`SerialTrigger`], for tests and health reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SerialStats {
    /// Exchanges completed with a `Shutter` (or `Pong`) frame.
    pub exchanges: u64,
    /// Frames that failed to decode (bad CRC, bad stuffing, garbage, oversize).
    pub corrupted: u64,
    /// Valid frames of another sequence number, ignored.
    pub stale: u64,
    /// Valid frames of this sequence number that did not fit the exchange, ignored.
    pub unexpected: u64,
    /// Answers the controller counted in `Shutter` but the host never received.
    pub missing_answers: u64,
    /// Times the port was opened through the opener.
    pub opens: u64,
}

/// A trigger controller on a serial port (or anything that carries bytes).
pub struct SerialTrigger<P> {
    device: String,
    port: Option<P>,
    opener: Option<Opener<P>>,
    decoder: FrameDecoder,
    next_seq: u16,
    config: SerialConfig,
    stats: SerialStats,
}

/// What ended an exchange successfully.
enum Reply {
    Shutter {
        answers: Vec<(u16, u32, u32)>,
        request_time_us: u64,
        shutter_time_us: u64,
    },
    Pong {
        controller_time_us: u64,
    },
}

/// The state of one exchange while frames arrive.
struct Pending {
    seq: u16,
    ping_nonce: Option<u32>,
    answers: Vec<(u16, u32, u32)>,
}

impl<P: Port> SerialTrigger<P> {
    /// A trigger over an already open `port`; `device` names it in errors and logs.
    pub fn new(device: impl Into<String>, port: P, config: SerialConfig) -> Self {
        let mut trigger = Self::unopened(device.into(), None, config);
        trigger.port = Some(port);
        trigger
    }

    /// A trigger that opens its port with `opener` on the first fire and again after a loss.
    pub fn with_opener(device: impl Into<String>, opener: Opener<P>, config: SerialConfig) -> Self {
        Self::unopened(device.into(), Some(opener), config)
    }

    fn unopened(device: String, opener: Option<Opener<P>>, config: SerialConfig) -> Self {
        let decoder = FrameDecoder::new();
        Self {
            device,
            port: None,
            opener,
            decoder,
            next_seq: 1,
            config,
            stats: SerialStats::default(),
        }
    }

    /// The device name used in errors.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// The counters so far.
    pub fn stats(&self) -> SerialStats {
        self.stats
    }

    /// Whether a port is currently open.
    pub fn is_open(&self) -> bool {
        self.port.is_some()
    }

    /// Liveness check: sends a `Ping` and returns the controller clock from the `Pong`, µs.
    pub async fn ping(&mut self, nonce: u32) -> Result<u64, TriggerError> {
        match self.exchange(Message::Ping { nonce }, Some(nonce)).await? {
            Reply::Pong { controller_time_us } => Ok(controller_time_us),
            Reply::Shutter { .. } => Err(self.bad_frame("a shutter ended a ping exchange")),
        }
    }

    /// Fires the trigger; see [`Trigger::fire`].
    pub async fn fire_request(
        &mut self,
        request: TriggerRequest,
    ) -> Result<TriggerOutcome, TriggerError> {
        request.validate()?;
        // Validated to [1 µs, 0.1 s], so the rounded value fits in a u32.
        let exposure_us = (request.exposure_s * 1e6).round() as u32;
        let message = Message::TriggerRequest {
            robot_code: request.robot_code,
            exposure_us,
        };
        let Reply::Shutter {
            answers,
            request_time_us,
            shutter_time_us,
        } = self.exchange(message, None).await?
        else {
            return Err(self.bad_frame("a pong ended a trigger exchange"));
        };
        let to_capture = |us: f64| request.at + us * 1e-6;
        let answers: Vec<LandmarkAnswer> = answers
            .into_iter()
            .map(|(landmark_code, start, end)| LandmarkAnswer {
                landmark_code,
                flash_start_s: to_capture(f64::from(start)),
                flash_end_s: to_capture(f64::from(end)),
            })
            .collect();
        let shutter_time_s = to_capture((shutter_time_us - request_time_us) as f64);
        Ok(TriggerOutcome {
            shutter_time_s,
            lit: !answers.is_empty(),
            answers,
        })
    }

    async fn exchange(
        &mut self,
        message: Message,
        ping_nonce: Option<u32>,
    ) -> Result<Reply, TriggerError> {
        self.ensure_open()?;
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        let wire = protocol::encode_frame(&Frame { seq, message })
            .expect("requests have no text to overflow");
        if let Err(error) = self.write(&wire).await {
            return Err(self.lost(error));
        }
        let deadline = tokio::time::Instant::now() + self.config.exchange_timeout;
        let mut pending = Pending {
            seq,
            ping_nonce,
            answers: Vec::new(),
        };
        let mut buf = [0u8; 256];
        let mut results = Vec::new();
        loop {
            let port = self.port.as_mut().expect("opened above");
            let n = match tokio::time::timeout_at(deadline, port.read(&mut buf)).await {
                Err(_elapsed) => {
                    let waited_s = self.config.exchange_timeout.as_secs_f64();
                    warn!(device = %self.device, seq, waited_s, "trigger controller timed out");
                    return Err(TriggerError::Timeout {
                        device: self.device.clone(),
                        waited_s,
                    });
                }
                Ok(Ok(0)) => {
                    return Err(self.lost(io::Error::new(
                        io::ErrorKind::UnexpectedEof,
                        "end of stream",
                    )));
                }
                Ok(Err(error)) => return Err(self.lost(error)),
                Ok(Ok(n)) => n,
            };
            self.decoder.extend(&buf[..n], &mut results);
            for result in results.drain(..) {
                if let Some(reply) = self.handle(result, &mut pending)? {
                    self.stats.exchanges += 1;
                    return Ok(reply);
                }
            }
        }
    }

    async fn write(&mut self, wire: &[u8]) -> io::Result<()> {
        let port = self.port.as_mut().expect("opened before writing");
        port.write_all(wire).await?;
        port.flush().await
    }

    /// Applies one decoded frame to the exchange; `Some` when the exchange is complete.
    fn handle(
        &mut self,
        result: Result<Frame, DecodeError>,
        pending: &mut Pending,
    ) -> Result<Option<Reply>, TriggerError> {
        let frame = match result {
            Ok(frame) => frame,
            Err(error) => {
                self.stats.corrupted += 1;
                warn!(device = %self.device, %error, "ignoring corrupted frame from trigger controller");
                return Ok(None);
            }
        };
        if frame.seq != pending.seq {
            self.stats.stale += 1;
            debug!(device = %self.device, seq = frame.seq, expected = pending.seq, "ignoring stale frame");
            return Ok(None);
        }
        self.apply(frame.message, pending)
    }

    /// Applies a valid frame of this exchange's sequence number.
    fn apply(
        &mut self,
        message: Message,
        pending: &mut Pending,
    ) -> Result<Option<Reply>, TriggerError> {
        match (message, pending.ping_nonce) {
            (Message::Error { code, text }, _) => {
                warn!(device = %self.device, code, %text, "trigger controller reported an error");
                Err(TriggerError::Controller {
                    device: self.device.clone(),
                    code,
                    message: text,
                })
            }
            (
                Message::Pong {
                    nonce,
                    controller_time_us,
                },
                Some(expected),
            ) if nonce == expected => Ok(Some(Reply::Pong { controller_time_us })),
            (
                Message::LandmarkAnswer {
                    landmark_code,
                    flash_start_us,
                    flash_end_us,
                },
                None,
            ) => {
                if pending.answers.len() == MAX_ANSWERS {
                    let detail = format!(
                        "more than {MAX_ANSWERS} landmark answers in exchange {}",
                        pending.seq
                    );
                    return Err(TriggerError::BadFrame {
                        device: self.device.clone(),
                        detail,
                    });
                }
                pending
                    .answers
                    .push((landmark_code, flash_start_us, flash_end_us));
                Ok(None)
            }
            (
                Message::Shutter {
                    request_time_us,
                    shutter_time_us,
                    answer_count,
                },
                None,
            ) => {
                let received = pending.answers.len();
                if usize::from(answer_count) > received {
                    let missing = usize::from(answer_count) - received;
                    self.stats.missing_answers += missing as u64;
                    warn!(device = %self.device, missing, "landmark answers lost on the serial line");
                }
                let answers = std::mem::take(&mut pending.answers);
                Ok(Some(Reply::Shutter {
                    answers,
                    request_time_us,
                    shutter_time_us,
                }))
            }
            (other, _) => {
                self.stats.unexpected += 1;
                debug!(device = %self.device, message = ?other.message_type(), "ignoring unexpected frame");
                Ok(None)
            }
        }
    }

    fn ensure_open(&mut self) -> Result<(), TriggerError> {
        if self.port.is_some() {
            return Ok(());
        }
        let Some(opener) = self.opener.as_mut() else {
            let source = io::Error::new(
                io::ErrorKind::NotConnected,
                "closed earlier and no way to reopen it",
            );
            return Err(TriggerError::DeviceGone {
                device: self.device.clone(),
                source,
            });
        };
        match opener() {
            Ok(port) => {
                self.port = Some(port);
                self.decoder.reset();
                self.stats.opens += 1;
                info!(device = %self.device, "opened trigger controller");
                Ok(())
            }
            Err(source) => Err(TriggerError::Open {
                device: self.device.clone(),
                source,
            }),
        }
    }

    /// A protocol violation by a frame whose checksum was valid.
    fn bad_frame(&self, detail: &str) -> TriggerError {
        TriggerError::BadFrame {
            device: self.device.clone(),
            detail: detail.to_owned(),
        }
    }

    /// Drops the port after an I/O failure and builds the error that names the device.
    fn lost(&mut self, source: io::Error) -> TriggerError {
        warn!(device = %self.device, error = %source, "trigger controller lost; will reopen on the next fire");
        self.port = None;
        self.decoder.reset();
        TriggerError::DeviceGone {
            device: self.device.clone(),
            source,
        }
    }
}

impl SerialTrigger<BoxedPort> {
    /// A trigger on the serial device at `path` (e.g. `/dev/ttyACM0`) at `baud_rate` bit/s,
    /// opened on the first fire and reopened after the device disappears.
    pub fn open(path: &str, baud_rate: u32, config: SerialConfig) -> Self {
        let owned = path.to_owned();
        let opener: Opener<BoxedPort> = Box::new(move || {
            let stream =
                tokio_serial::SerialStream::open(&tokio_serial::new(owned.as_str(), baud_rate))
                    .map_err(io::Error::from)?;
            Ok(Box::new(stream) as BoxedPort)
        });
        Self::with_opener(path, opener, config)
    }
}

impl<P: Port> Trigger for SerialTrigger<P> {
    async fn fire(&mut self, request: TriggerRequest) -> Result<TriggerOutcome, TriggerError> {
        self.fire_request(request).await
    }
}

#[cfg(test)]
mod tests;
