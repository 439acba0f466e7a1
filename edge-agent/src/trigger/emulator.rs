//! An emulated trigger controller: a task that serves the protocol on its end of a port.
//!
//! It answers every `TriggerRequest` with the configured `LandmarkAnswer` frames and a `Shutter`
//! frame (or an `Error` frame, or nothing), and every `Ping` with a `Pong`. Faults are
//! configurable: a delay before replying, raw garbage bytes before and between frames, frames
//! with a broken CRC, frames left out, a stale frame of the previous sequence number first.
//! Its controller clock is µs since the task started plus [`CONTROLLER_CLOCK_BASE_US`], on tokio's
//! clock (so paused-time tests control it). The tests use it; the simulator can drive it from a
//! [`super::ir_world::IrWorld`] through [`EmulatorConfig::from_outcome`].

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::{oneshot, watch};
use tokio::task::JoinHandle;
use tracing::debug;

use super::TriggerOutcome;
use super::protocol::{self, Frame, FrameDecoder, Message};
use super::serial::Port;

/// The emulated controller clock's value when its task starts, µs.
pub const CONTROLLER_CLOCK_BASE_US: u64 = 1_000_000;

/// One landmark answer the emulator sends; times in µs after the trigger.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmulatedAnswer {
    /// The landmark's IR code.
    pub landmark_code: u16,
    /// Flash start, µs after the trigger.
    pub flash_start_us: u32,
    /// Flash end, µs after the trigger.
    pub flash_end_us: u32,
}

/// How the emulated controller behaves; changeable while it runs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EmulatorConfig {
    /// Answers sent for every trigger request, in order.
    pub answers: Vec<EmulatedAnswer>,
    /// Shutter opening, µs after the trigger.
    pub shutter_offset_us: u32,
    /// Wait before the first reply frame.
    pub reply_delay: Duration,
    /// Receive requests but never reply (not even to pings).
    pub silent: bool,
    /// Reply to trigger requests with this `(code, text)` error instead of answers.
    pub error: Option<(u16, String)>,
    /// Raw bytes written before the reply frames.
    pub garbage_before: Vec<u8>,
    /// Raw bytes written between two reply frames.
    pub garbage_between: Vec<u8>,
    /// Indexes (0-based, in reply order: answers, then shutter) of frames sent with a bad CRC.
    pub corrupt_frames: Vec<usize>,
    /// Indexes (as for `corrupt_frames`) of frames not sent at all.
    pub drop_frames: Vec<usize>,
    /// Send a `Shutter` frame of the previous sequence number before the replies.
    pub stale_frame_first: bool,
}

impl EmulatorConfig {
    /// A well-behaved controller that reports `answers` and opens the shutter after
    /// `shutter_offset_us`.
    pub fn answering(answers: Vec<EmulatedAnswer>, shutter_offset_us: u32) -> Self {
        Self {
            answers,
            shutter_offset_us,
            ..Self::default()
        }
    }

    /// The answers and shutter of a simulated outcome for a request emitted at `at` (seconds on
    /// the same clock), so the simulator can put the serial path in the loop.
    pub fn from_outcome(outcome: &TriggerOutcome, at: f64) -> Self {
        let us = |t: f64| ((t - at) * 1e6).round().clamp(0.0, f64::from(u32::MAX)) as u32;
        let answers = outcome
            .answers
            .iter()
            .map(|a| EmulatedAnswer {
                landmark_code: a.landmark_code,
                flash_start_us: us(a.flash_start_s),
                flash_end_us: us(a.flash_end_s),
            })
            .collect();
        Self::answering(answers, us(outcome.shutter_time_s))
    }
}

/// Counters of the emulated controller.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Trigger requests received.
    pub requests: u64,
    /// Pings received.
    pub pings: u64,
    /// Received byte runs that did not decode.
    pub bad_frames: u64,
    /// The last request's robot code and exposure (µs), if any.
    pub last_request: Option<(u16, u32)>,
}

/// Handle to a running emulator task.
pub struct EmulatorHandle {
    config: watch::Sender<EmulatorConfig>,
    stats: watch::Receiver<EmulatorStats>,
    shutdown: Option<oneshot::Sender<()>>,
    task: JoinHandle<()>,
}

impl EmulatorHandle {
    /// Replaces the behaviour for the following requests.
    pub fn set_config(&self, config: EmulatorConfig) {
        self.config.send_replace(config);
    }

    /// The counters so far.
    pub fn stats(&self) -> EmulatorStats {
        *self.stats.borrow()
    }

    /// Stops the task and closes its end of the port, as if the device were unplugged.
    pub async fn close(mut self) {
        if let Some(shutdown) = self.shutdown.take() {
            // The task may have ended already (its port closed); nothing to stop then.
            let _ = shutdown.send(());
        }
        // A panic in the task would be a bug in the emulator; surface it in the test.
        if let Err(error) = (&mut self.task).await
            && error.is_panic()
        {
            std::panic::resume_unwind(error.into_panic());
        }
    }
}

/// Starts an emulated controller serving `port`.
pub fn spawn_emulator<P: Port + 'static>(port: P, config: EmulatorConfig) -> EmulatorHandle {
    let (config_tx, config_rx) = watch::channel(config);
    let (stats_tx, stats_rx) = watch::channel(EmulatorStats::default());
    let (shutdown_tx, shutdown_rx) = oneshot::channel();
    let task = tokio::spawn(run(port, config_rx, stats_tx, shutdown_rx));
    EmulatorHandle {
        config: config_tx,
        stats: stats_rx,
        shutdown: Some(shutdown_tx),
        task,
    }
}

async fn run<P: Port>(
    mut port: P,
    config: watch::Receiver<EmulatorConfig>,
    stats: watch::Sender<EmulatorStats>,
    mut shutdown: oneshot::Receiver<()>,
) {
    let started = tokio::time::Instant::now();
    let mut decoder = FrameDecoder::new();
    let mut buf = [0u8; 256];
    let mut results = Vec::new();
    loop {
        let n = tokio::select! {
            _ = &mut shutdown => return,
            read = port.read(&mut buf) => match read {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            },
        };
        decoder.extend(&buf[..n], &mut results);
        for result in results.drain(..) {
            let Ok(frame) = result else {
                stats.send_modify(|s| s.bad_frames += 1);
                continue;
            };
            let now_us = CONTROLLER_CLOCK_BASE_US + started.elapsed().as_micros() as u64;
            let behaviour = config.borrow().clone();
            if let Err(error) = serve(&mut port, frame, &behaviour, now_us, &stats).await {
                debug!(%error, "emulated controller stops: port write failed");
                return;
            }
        }
    }
}

async fn serve<P: Port>(
    port: &mut P,
    frame: Frame,
    config: &EmulatorConfig,
    now_us: u64,
    stats: &watch::Sender<EmulatorStats>,
) -> std::io::Result<()> {
    let replies = match frame.message {
        Message::TriggerRequest {
            robot_code,
            exposure_us,
        } => {
            stats.send_modify(|s| {
                s.requests += 1;
                s.last_request = Some((robot_code, exposure_us));
            });
            trigger_replies(frame.seq, config, now_us)
        }
        Message::Ping { nonce } => {
            stats.send_modify(|s| s.pings += 1);
            vec![Message::Pong {
                nonce,
                controller_time_us: now_us,
            }]
        }
        _ => return Ok(()),
    };
    if config.silent {
        return Ok(());
    }
    if !config.reply_delay.is_zero() {
        tokio::time::sleep(config.reply_delay).await;
    }
    let mut out = config.garbage_before.clone();
    if config.stale_frame_first {
        let stale = Message::Shutter {
            request_time_us: 0,
            shutter_time_us: 1,
            answer_count: 0,
        };
        out.extend(encode(frame.seq.wrapping_sub(1), stale));
    }
    for (index, message) in replies.into_iter().enumerate() {
        if config.drop_frames.contains(&index) {
            continue;
        }
        let mut wire = encode(frame.seq, message);
        if config.corrupt_frames.contains(&index) {
            corrupt(&mut wire);
        }
        if index > 0 {
            out.extend_from_slice(&config.garbage_between);
        }
        out.extend(wire);
    }
    port.write_all(&out).await?;
    port.flush().await
}

fn trigger_replies(seq: u16, config: &EmulatorConfig, now_us: u64) -> Vec<Message> {
    if let Some((code, text)) = &config.error {
        debug!(seq, code, "emulated controller replies with an error");
        return vec![Message::Error {
            code: *code,
            text: text.clone(),
        }];
    }
    let mut replies: Vec<Message> = config
        .answers
        .iter()
        .map(|a| Message::LandmarkAnswer {
            landmark_code: a.landmark_code,
            flash_start_us: a.flash_start_us,
            flash_end_us: a.flash_end_us,
        })
        .collect();
    replies.push(Message::Shutter {
        request_time_us: now_us,
        shutter_time_us: now_us + u64::from(config.shutter_offset_us),
        answer_count: config.answers.len().min(255) as u8,
    });
    replies
}

fn encode(seq: u16, message: Message) -> Vec<u8> {
    // Error texts come from test configuration; an over-long one is cut to the protocol limit.
    let message = match message {
        Message::Error { code, mut text } => {
            while text.len() > protocol::MAX_ERROR_TEXT_LEN {
                text.pop();
            }
            Message::Error { code, text }
        }
        other => other,
    };
    protocol::encode_frame(&Frame { seq, message }).expect("error text was cut to the limit")
}

/// Flips bits of the last stuffed byte (a CRC byte) without creating a delimiter.
fn corrupt(wire: &mut [u8]) {
    let index = wire.len() - 2;
    let flipped = wire[index] ^ 0x80;
    wire[index] = if flipped == 0 {
        wire[index] ^ 0x01
    } else {
        flipped
    };
}
