//! The synchronized IR trigger of the landmark paper's §3.1.
//!
//! The robot emits its frequency-coded IR trigger; every landmark in range queues the requesting
//! robots first-in first-out, flashes its LEDs for a short window and answers; the camera shutter
//! fires inside that window. [`Trigger`] is that handshake as one async call. Implementations:
//! [`IrWorldTrigger`] (one robot's trigger in a simulated IR world, [`ir_world`]: what the simulator
//! fires, one world shared by the robots of a simulated fleet) and [`SerialTrigger`] (a trigger
//! controller on a serial port, protocol in [`protocol`] and `docs/trigger-protocol.md`: what a
//! robot with a `[trigger]` in its `edge.toml` fires); [`AnyTrigger`] holds either. [`emulator`]
//! serves the protocol for tests and for the simulator.
//!
//! Times are `f64` seconds on the capture clock (the edge clock whose timestamps go into
//! observations); the caller stamps the request, so tests and the simulator drive time by hand.

pub mod cobs;
pub mod emulator;
pub mod ir_world;
pub mod protocol;
pub mod serial;

use std::future::Future;

use thiserror::Error;

pub use ir_world::{IrLandmark, IrWorld, IrWorldConfig, IrWorldTrigger};
pub use serial::{BoxedPort, SerialTrigger};

/// Longest exposure a trigger request may ask for, seconds.
pub const MAX_EXPOSURE_S: f64 = 0.1;
/// Shortest exposure a trigger request may ask for, seconds (one controller clock tick).
pub const MIN_EXPOSURE_S: f64 = 1e-6;

/// One trigger: fire the IR code and expose the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriggerRequest {
    /// The robot's IR trigger code (its modulation frequency index).
    pub robot_code: u16,
    /// Camera exposure, seconds, in [[`MIN_EXPOSURE_S`], [`MAX_EXPOSURE_S`]].
    pub exposure_s: f64,
    /// Capture-clock time at which the trigger is emitted, seconds.
    pub at: f64,
}

impl TriggerRequest {
    /// Checks that the fields are finite and in range; the error names the field.
    pub fn validate(&self) -> Result<(), TriggerError> {
        if !self.at.is_finite() {
            return Err(TriggerError::invalid(
                "at",
                format!("must be finite, got {}", self.at),
            ));
        }
        if !(MIN_EXPOSURE_S..=MAX_EXPOSURE_S).contains(&self.exposure_s) {
            let reason = format!(
                "must be in [{MIN_EXPOSURE_S}, {MAX_EXPOSURE_S}] s, got {}",
                self.exposure_s
            );
            return Err(TriggerError::invalid("exposure_s", reason));
        }
        Ok(())
    }
}

/// One landmark's answer: it flashed its LEDs over `[flash_start_s, flash_end_s]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkAnswer {
    /// The landmark's IR code.
    pub landmark_code: u16,
    /// Capture-clock time the flash started, seconds.
    pub flash_start_s: f64,
    /// Capture-clock time the flash ended, seconds (≥ start).
    pub flash_end_s: f64,
}

impl LandmarkAnswer {
    /// Seconds of the exposure `[shutter_s, shutter_s + exposure_s]` during which this landmark
    /// was lit (0 when they do not overlap).
    pub fn lit_overlap_s(&self, shutter_s: f64, exposure_s: f64) -> f64 {
        let start = self.flash_start_s.max(shutter_s);
        let end = self.flash_end_s.min(shutter_s + exposure_s);
        (end - start).max(0.0)
    }
}

/// What happened when the trigger fired.
#[derive(Debug, Clone, PartialEq)]
pub struct TriggerOutcome {
    /// Capture-clock time the shutter opened, seconds. The frame is exposed over
    /// `[shutter_time_s, shutter_time_s + exposure_s]`.
    pub shutter_time_s: f64,
    /// The landmarks that answered in time, earliest flash first.
    pub answers: Vec<LandmarkAnswer>,
    /// Whether any landmark answered in time (the frame shows lit LEDs). An unlit frame is still
    /// exposed, after the answer timeout: it is the "LEDs dark" half of a difference image.
    pub lit: bool,
}

/// Why a trigger failed. Every variant names what failed.
#[derive(Debug, Error)]
pub enum TriggerError {
    /// A request or configuration field was out of range.
    #[error("invalid trigger input: `{field}` {reason}")]
    InvalidRequest {
        /// The field's name.
        field: &'static str,
        /// The rule it broke.
        reason: String,
    },
    /// The controller did not finish the exchange in time.
    #[error("trigger controller on {device} did not finish the exchange within {waited_s} s")]
    Timeout {
        /// Device path or name.
        device: String,
        /// How long the host waited, seconds.
        waited_s: f64,
    },
    /// The device stopped working (closed, unplugged, I/O error); the next fire reopens it.
    #[error("trigger controller {device} is gone: {source}")]
    DeviceGone {
        /// Device path or name.
        device: String,
        /// The I/O error that showed it.
        #[source]
        source: std::io::Error,
    },
    /// The device could not be (re)opened.
    #[error("cannot open trigger controller {device}: {source}")]
    Open {
        /// Device path or name.
        device: String,
        /// The error from the opener.
        #[source]
        source: std::io::Error,
    },
    /// A frame with a valid checksum made no sense for the exchange.
    #[error("bad frame from trigger controller {device}: {detail}")]
    BadFrame {
        /// Device path or name.
        device: String,
        /// What was wrong.
        detail: String,
    },
    /// The controller reported an error for this request.
    #[error("trigger controller {device} reported error {code} ({}): {message}", protocol::error_code_name(*.code))]
    Controller {
        /// Device path or name.
        device: String,
        /// The controller's error code (see [`protocol::error_code`]).
        code: u16,
        /// The controller's text.
        message: String,
    },
}

impl TriggerError {
    fn invalid(field: &'static str, reason: String) -> Self {
        Self::InvalidRequest { field, reason }
    }
}

/// The IR trigger handshake of one robot.
pub trait Trigger {
    /// Emits the trigger at `request.at` and reports the landmarks that answered and when the
    /// shutter fired.
    fn fire(
        &mut self,
        request: TriggerRequest,
    ) -> impl Future<Output = Result<TriggerOutcome, TriggerError>> + Send;
}

/// Either trigger implementation, behind one type.
pub enum AnyTrigger {
    /// One robot's trigger in a simulated IR world.
    Simulated(IrWorldTrigger),
    /// A trigger controller on a serial port.
    Serial(SerialTrigger<BoxedPort>),
}

impl Trigger for AnyTrigger {
    async fn fire(&mut self, request: TriggerRequest) -> Result<TriggerOutcome, TriggerError> {
        match self {
            Self::Simulated(trigger) => trigger.fire(request).await,
            Self::Serial(trigger) => trigger.fire(request).await,
        }
    }
}
