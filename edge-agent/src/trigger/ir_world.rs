//! A simulated IR world shared by several robots.
//!
//! # Model
//! - Each landmark sits at `position_m` (map frame, z up) and has an IR code. Its IR link covers a
//!   cone pointing straight down: a robot's receiver at `p` is in range when it is below the
//!   landmark, `|p − l| ≤ max_range_m`, and the angle between `p − l` and −z is at most
//!   `cone_half_angle_rad`.
//! - A trigger emitted at `at` reaches each landmark in range after `ir_latency_s` plus jitter;
//!   with probability `miss_probability` the landmark misses it (no answer, no flash).
//! - Each landmark keeps a FIFO of requesting robots, at most `queue_capacity` long: it serves one
//!   flash window of `flash_s` at a time, then waits `turnaround_s` before the next. A request is
//!   served at `max(arrival, previous window end + turnaround)`. The FIFO order is the order in
//!   which `fire` is called, so callers fire in capture-clock order.
//! - The answer travels at light speed: the robot learns of a flash when it starts. The shutter
//!   opens `shutter_delay_s` plus jitter after the earliest answer; answers whose flash starts
//!   more than `answer_timeout_s` after `at` are too late and not reported (the landmark still
//!   flashes). With no answer in time the shutter opens at `at + answer_timeout_s`, unlit.
//! - Jitter is Gaussian with standard deviation `jitter_s`, clamped at ±4σ so that timing stays
//!   physical. Everything is drawn from one ChaCha8 stream seeded at construction, so a run is
//!   reproducible given the seed and the order of calls.
//!
//! Defaults: flash 2 ms, turnaround 0.5 ms, IR latency 100 µs, shutter delay 250 µs, jitter
//! 50 µs, miss 1 %, cone half-angle 40°, range 8 m, answer timeout 10 ms, queue 8. With the
//! default 1 ms exposure the exposure lies inside the flash window even at the jitter bounds.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tracing::debug;

use super::{LandmarkAnswer, Trigger, TriggerError, TriggerOutcome, TriggerRequest};

/// Jitter is clamped at this many standard deviations.
pub const JITTER_CLAMP_SIGMAS: f64 = 4.0;

/// A landmark of the simulated world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IrLandmark {
    /// The landmark's IR code.
    pub code: u16,
    /// Position of its IR transceiver in the map frame, metres (z up, on the ceiling).
    pub position_m: [f64; 3],
}

/// Parameters of the simulated IR world; see the module documentation for the model.
#[derive(Debug, Clone, PartialEq)]
pub struct IrWorldConfig {
    /// Half-angle of each landmark's downward IR cone, radians.
    pub cone_half_angle_rad: f64,
    /// Maximum IR range, metres.
    pub max_range_m: f64,
    /// Trigger emission → landmark decodes the code, seconds.
    pub ir_latency_s: f64,
    /// Length of one flash window, seconds.
    pub flash_s: f64,
    /// Pause between two flash windows of one landmark, seconds.
    pub turnaround_s: f64,
    /// First answer → shutter opens, seconds.
    pub shutter_delay_s: f64,
    /// Standard deviation of the Gaussian timing jitter, seconds.
    pub jitter_s: f64,
    /// Probability that a landmark in range misses a trigger, in [0, 1].
    pub miss_probability: f64,
    /// How long the robot waits for a first answer, seconds.
    pub answer_timeout_s: f64,
    /// Most robots a landmark queues at once; further requests are not answered.
    pub queue_capacity: usize,
}

impl Default for IrWorldConfig {
    fn default() -> Self {
        Self {
            cone_half_angle_rad: 40f64.to_radians(),
            max_range_m: 8.0,
            ir_latency_s: 100e-6,
            flash_s: 2e-3,
            turnaround_s: 0.5e-3,
            shutter_delay_s: 250e-6,
            jitter_s: 50e-6,
            miss_probability: 0.01,
            answer_timeout_s: 10e-3,
            queue_capacity: 8,
        }
    }
}

impl IrWorldConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), TriggerError> {
        let non_negative = [
            ("max_range_m", self.max_range_m),
            ("ir_latency_s", self.ir_latency_s),
            ("flash_s", self.flash_s),
            ("turnaround_s", self.turnaround_s),
            ("shutter_delay_s", self.shutter_delay_s),
            ("jitter_s", self.jitter_s),
            ("answer_timeout_s", self.answer_timeout_s),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(TriggerError::invalid(
                    field,
                    format!("must be finite and ≥ 0, got {value}"),
                ));
            }
        }
        let angle = self.cone_half_angle_rad;
        if !(angle > 0.0 && angle <= std::f64::consts::FRAC_PI_2) {
            return Err(TriggerError::invalid(
                "cone_half_angle_rad",
                format!("must be in (0, π/2], got {angle}"),
            ));
        }
        if !(0.0..=1.0).contains(&self.miss_probability) {
            let reason = format!("must be in [0, 1], got {}", self.miss_probability);
            return Err(TriggerError::invalid("miss_probability", reason));
        }
        if self.queue_capacity == 0 {
            return Err(TriggerError::invalid(
                "queue_capacity",
                "must be at least 1".into(),
            ));
        }
        Ok(())
    }
}

/// Counters of the simulated world, for tests and logs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IrWorldStats {
    /// Triggers fired.
    pub requests: u64,
    /// Landmark-in-range events (one per landmark per trigger).
    pub in_range: u64,
    /// Triggers a landmark in range missed.
    pub missed: u64,
    /// Triggers a landmark dropped because its queue was full.
    pub queue_full: u64,
    /// Answers reported in time.
    pub answered: u64,
    /// Flash windows that started after the robot's answer timeout.
    pub late: u64,
}

/// One scheduled flash window of a landmark.
#[derive(Debug, Clone, Copy)]
struct Window {
    end_s: f64,
}

#[derive(Debug)]
struct WorldState {
    landmarks: Vec<IrLandmark>,
    queues: Vec<VecDeque<Window>>,
    config: IrWorldConfig,
    rng: ChaCha8Rng,
    stats: IrWorldStats,
}

/// The shared simulated IR world: a cheap handle; clones see the same landmarks and queues.
#[derive(Debug, Clone)]
pub struct IrWorld {
    state: Arc<Mutex<WorldState>>,
}

impl IrWorld {
    /// A world with `landmarks`, `config` and a random `seed`. Landmark codes must be distinct
    /// and positions finite.
    pub fn new(
        landmarks: Vec<IrLandmark>,
        config: IrWorldConfig,
        seed: u64,
    ) -> Result<Self, TriggerError> {
        config.validate()?;
        for (i, landmark) in landmarks.iter().enumerate() {
            if landmark.position_m.iter().any(|v| !v.is_finite()) {
                return Err(TriggerError::invalid(
                    "position_m",
                    format!("landmark {} is not finite", landmark.code),
                ));
            }
            if landmarks[..i]
                .iter()
                .any(|other| other.code == landmark.code)
            {
                return Err(TriggerError::invalid(
                    "code",
                    format!("landmark code {} appears twice", landmark.code),
                ));
            }
        }
        let state = WorldState {
            queues: vec![VecDeque::new(); landmarks.len()],
            landmarks,
            config,
            rng: ChaCha8Rng::seed_from_u64(seed),
            stats: IrWorldStats::default(),
        };
        Ok(Self {
            state: Arc::new(Mutex::new(state)),
        })
    }

    /// A trigger for one robot, its receiver initially at the map origin.
    pub fn trigger(&self) -> IrWorldTrigger {
        IrWorldTrigger {
            world: self.clone(),
            position_m: [0.0; 3],
        }
    }

    /// The codes of the landmarks whose IR cone covers `position_m` (map frame, metres).
    pub fn landmarks_in_range(&self, position_m: [f64; 3]) -> Vec<u16> {
        let state = self.lock();
        let config = &state.config;
        state
            .landmarks
            .iter()
            .filter(|l| in_cone(l, position_m, config))
            .map(|l| l.code)
            .collect()
    }

    /// The counters so far.
    pub fn stats(&self) -> IrWorldStats {
        self.lock().stats
    }

    fn lock(&self) -> MutexGuard<'_, WorldState> {
        // A panic elsewhere cannot leave the state inconsistent: every update is a plain push.
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn fire(&self, request: &TriggerRequest, position_m: [f64; 3]) -> TriggerOutcome {
        let mut guard = self.lock();
        let state = &mut *guard;
        state.stats.requests += 1;
        let mut answers = Vec::new();
        for index in 0..state.landmarks.len() {
            if let Some(answer) = state.serve(index, request, position_m) {
                answers.push(answer);
            }
        }
        answers.sort_by(|a, b| a.flash_start_s.total_cmp(&b.flash_start_s));
        let config = &state.config;
        let shutter_time_s = match answers.first() {
            Some(first) => {
                let delay = config.shutter_delay_s + jitter(&mut state.rng, config.jitter_s);
                first.flash_start_s + delay.max(0.0)
            }
            None => request.at + config.answer_timeout_s,
        };
        state.stats.answered += answers.len() as u64;
        let lit = !answers.is_empty();
        TriggerOutcome {
            shutter_time_s,
            answers,
            lit,
        }
    }
}

impl WorldState {
    /// Lets landmark `index` react to a trigger; returns its answer if it came in time.
    fn serve(
        &mut self,
        index: usize,
        request: &TriggerRequest,
        position_m: [f64; 3],
    ) -> Option<LandmarkAnswer> {
        let landmark = self.landmarks[index];
        let config = &self.config;
        if !in_cone(&landmark, position_m, config) {
            return None;
        }
        self.stats.in_range += 1;
        if self.rng.random::<f64>() < config.miss_probability {
            self.stats.missed += 1;
            debug!(
                landmark = landmark.code,
                robot = request.robot_code,
                "simulated landmark missed the trigger"
            );
            return None;
        }
        let arrival_s =
            request.at + (config.ir_latency_s + jitter(&mut self.rng, config.jitter_s)).max(0.0);
        let queue = &mut self.queues[index];
        while queue
            .front()
            .is_some_and(|w| w.end_s + config.turnaround_s <= arrival_s)
        {
            queue.pop_front();
        }
        if queue.len() >= config.queue_capacity {
            self.stats.queue_full += 1;
            debug!(
                landmark = landmark.code,
                robot = request.robot_code,
                "simulated landmark queue full"
            );
            return None;
        }
        let start_s = queue
            .back()
            .map_or(arrival_s, |w| arrival_s.max(w.end_s + config.turnaround_s));
        let end_s = start_s + config.flash_s;
        queue.push_back(Window { end_s });
        if start_s - request.at > config.answer_timeout_s {
            self.stats.late += 1;
            return None;
        }
        Some(LandmarkAnswer {
            landmark_code: landmark.code,
            flash_start_s: start_s,
            flash_end_s: end_s,
        })
    }
}

/// Whether `position_m` lies inside the landmark's downward IR cone.
fn in_cone(landmark: &IrLandmark, position_m: [f64; 3], config: &IrWorldConfig) -> bool {
    let d = [
        position_m[0] - landmark.position_m[0],
        position_m[1] - landmark.position_m[1],
        position_m[2] - landmark.position_m[2],
    ];
    let range = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if d[2] >= 0.0 || range > config.max_range_m {
        return false;
    }
    // Angle from the cone axis (−z): cos θ = −d_z / |d|.
    (-d[2] / range) >= config.cone_half_angle_rad.cos()
}

/// Gaussian jitter with standard deviation `sigma_s`, clamped at ±4σ (Box–Muller).
fn jitter(rng: &mut ChaCha8Rng, sigma_s: f64) -> f64 {
    if sigma_s == 0.0 {
        return 0.0;
    }
    // u1 in (0, 1] so that ln(u1) is finite.
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
    z.clamp(-JITTER_CLAMP_SIGMAS, JITTER_CLAMP_SIGMAS) * sigma_s
}

/// One robot's trigger in a [`IrWorld`].
#[derive(Debug, Clone)]
pub struct IrWorldTrigger {
    world: IrWorld,
    position_m: [f64; 3],
}

impl IrWorldTrigger {
    /// Moves the robot's IR receiver to `position_m` (map frame, metres) for later fires.
    pub fn set_position(&mut self, position_m: [f64; 3]) {
        self.position_m = position_m;
    }

    /// Fires with the receiver at `position_m` (map frame, metres); synchronous, no clock read.
    pub fn fire_from(
        &mut self,
        request: TriggerRequest,
        position_m: [f64; 3],
    ) -> Result<TriggerOutcome, TriggerError> {
        request.validate()?;
        if position_m.iter().any(|v| !v.is_finite()) {
            return Err(TriggerError::invalid(
                "position_m",
                format!("must be finite, got {position_m:?}"),
            ));
        }
        self.position_m = position_m;
        Ok(self.world.fire(&request, position_m))
    }

    /// The world this trigger lives in.
    pub fn world(&self) -> &IrWorld {
        &self.world
    }
}

impl Trigger for IrWorldTrigger {
    async fn fire(&mut self, request: TriggerRequest) -> Result<TriggerOutcome, TriggerError> {
        let position_m = self.position_m;
        self.fire_from(request, position_m)
    }
}

#[cfg(test)]
mod tests;
