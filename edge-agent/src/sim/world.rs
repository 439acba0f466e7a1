//! The simulation loop: steps the robot at its controller rate, and at each camera frame yields the
//! truth pose, the odometry reading, the landmarks' flash windows, and (optionally) the rendered frame.
//!
//! Frame `n` fires the robot's IR trigger at `n/rate` (on the world clock: the simulation's time plus
//! its clock offset). When `[leds.flash]` is synchronised the trigger goes into a
//! [`IrWorld`] — the simulation's own, or one shared by several robots, whose landmarks then queue
//! them first-in first-out — and the frame exposes over `[shutter, shutter + exposure_s]` from the
//! handshake's outcome, lit by the landmarks that answered. Free-running landmarks flash on their own
//! period and the exposure opens at `n/rate`. With `difference_image` a second, dark frame is exposed
//! right after the lit one (the trigger is not fired for it). Truth, odometry and tilt are taken at the
//! middle of the lit exposure (the measurement's time of validity). The body's rocking is a first-order
//! Gauss–Markov process per axis (σ = `camera.mount.tilt_sigma_rad`, τ = `tilt_time_constant_s`),
//! sampled once per frame and held over the exposure.

use super::camera::camera_model;
use super::noise::gaussian;
use super::odometry::{OdometryReading, WheelOdometry};
use super::pose::Twist;
use super::render::{Frame, Interval, RenderError, RenderTruth, Renderer};
use super::robot::RobotSim;
use super::scenario::Scenario;
use crate::trigger::{IrLandmark, IrWorld, IrWorldTrigger, TriggerError, TriggerRequest};
use crate::vision::CalibError;
use crate::vision::Projection;
use asterism_model::Pose2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Options of a simulation run.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// Render frames (false: truth, odometry and LED truth only, for fast runs). Default true.
    pub render: bool,
    /// The IR world this robot's trigger fires into, shared with other robots; `None` (the default)
    /// gives the simulation a world of its own built by [`ir_world`].
    pub shared_ir: Option<SharedIr>,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            render: true,
            shared_ir: None,
        }
    }
}

/// Why a simulation step failed.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    /// The frame could not be rendered.
    #[error("render: {0}")]
    Render(#[from] RenderError),
    /// The trigger refused the request.
    #[error("IR trigger: {0}")]
    Trigger(#[from] TriggerError),
}

/// A robot's place in a shared IR world.
#[derive(Debug, Clone)]
pub struct SharedIr {
    /// The world (from [`ir_world`] on the same map).
    pub world: IrWorld,
    /// This robot's IR trigger code.
    pub robot_code: u16,
    /// The world clock at this simulation's time zero (s), so robots started at different times
    /// fire in one time line.
    pub clock_offset_s: f64,
}

/// Why a simulation could not start.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The scenario's camera is not a valid model.
    #[error("camera: {0}")]
    Camera(#[from] CalibError),
    /// The IR world could not be built from the scenario.
    #[error("IR trigger: {0}")]
    Trigger(#[from] TriggerError),
}

/// The IR world of a scenario's map: landmark `i` of the map document gets code `i + 1` and sits at
/// the centroid of its LEDs; the parameters come from `[leds.flash]`.
pub fn ir_world(scenario: &Scenario, seed: u64) -> Result<IrWorld, TriggerError> {
    let landmarks = scenario
        .map_document
        .landmarks
        .iter()
        .enumerate()
        .map(|(i, lm)| {
            let n = lm.leds.len().max(1) as f64;
            let mean =
                |f: fn(&asterism_model::map::Led) -> f64| lm.leds.iter().map(f).sum::<f64>() / n;
            IrLandmark {
                code: u16::try_from(i + 1).unwrap_or(u16::MAX),
                position_m: [mean(|l| l.x), mean(|l| l.y), mean(|l| l.z)],
            }
        })
        .collect();
    IrWorld::new(landmarks, scenario.leds.flash.trigger_config(), seed)
}

/// Everything the simulator knows about one camera frame.
#[derive(Debug, Clone)]
pub struct FrameStep {
    /// Frame number from 0.
    pub index: u64,
    /// Time of validity (s): the middle of the exposure.
    pub time_s: f64,
    /// The exposure window.
    pub exposure: Interval,
    /// True robot pose in the map at `time_s`.
    pub truth: Pose2,
    /// True body twist at `time_s`.
    pub twist: Twist,
    /// Rocking (roll, pitch) in rad.
    pub tilt: (f64, f64),
    /// Wheel odometry at `time_s` (odometry frame, cumulative).
    pub odometry: OdometryReading,
    /// Flash window of each landmark of the map document, `None` where it stayed dark.
    pub flashes: Vec<Option<Interval>>,
    /// Render ground truth (LEDs in view); `None` when rendering is off.
    pub render: Option<RenderTruth>,
    /// Whether a dark frame was rendered too (`difference_image`), see [`Simulation::dark_frame`].
    pub has_dark_frame: bool,
}

/// A running simulation of one robot.
pub struct Simulation {
    scenario: Scenario,
    robot: RobotSim,
    odometry: WheelOdometry,
    renderer: Option<Renderer>,
    frame: Frame,
    dark: Frame,
    trigger: Option<(IrWorldTrigger, u16)>,
    clock_offset_s: f64,
    rng: ChaCha8Rng,
    tilt: (f64, f64),
    /// Free-running flash phase of each landmark (s), for unsynchronised runs.
    free_phase: Vec<f64>,
    index: u64,
    end_s: f64,
}

impl Simulation {
    /// A simulation that renders through the scenario's own (true) camera model; fails when the
    /// camera's calibration is not a valid model or the IR world cannot be built.
    pub fn from_scenario(scenario: &Scenario, options: SimOptions) -> Result<Self, SimError> {
        let camera = Box::new(camera_model(&scenario.camera)?);
        Self::with_projection(scenario, camera, options)
    }

    /// A simulation that renders through `projection` (its size sets the frame size).
    pub fn with_projection(
        scenario: &Scenario,
        projection: Box<dyn Projection>,
        options: SimOptions,
    ) -> Result<Self, SimError> {
        let (w, h) = projection.size();
        let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed ^ 0x51_u64);
        let sigma = scenario.camera.mount.tilt_sigma_rad;
        let tilt = (sigma * gaussian(&mut rng), sigma * gaussian(&mut rng));
        let period = scenario.leds.flash.free_period_s;
        let free_phase = (0..scenario.map_document.landmarks.len())
            .map(|_| period * rng.random::<f64>())
            .collect();
        let end_s = if scenario.duration_s > 0.0 {
            scenario.duration_s
        } else {
            RobotSim::path_time_estimate(&scenario.robot)
        };
        let shared = match options.shared_ir {
            Some(shared) => shared,
            None => SharedIr {
                world: ir_world(scenario, scenario.seed ^ 0x1F)?,
                robot_code: 1,
                clock_offset_s: 0.0,
            },
        };
        let trigger = scenario
            .leds
            .flash
            .synchronized
            .then(|| (shared.world.trigger(), shared.robot_code));
        let dark_size = if scenario.leds.flash.difference_image {
            (w, h)
        } else {
            (0, 0)
        };
        Ok(Self {
            robot: RobotSim::new(&scenario.robot),
            odometry: WheelOdometry::new(
                &scenario.robot,
                &scenario.odometry,
                scenario.seed ^ 0x0D0,
            ),
            renderer: options.render.then(|| Renderer::new(scenario, projection)),
            frame: Frame::new(w, h),
            dark: Frame::new(dark_size.0, dark_size.1),
            trigger,
            clock_offset_s: shared.clock_offset_s,
            scenario: scenario.clone(),
            rng,
            tilt,
            free_phase,
            index: 0,
            end_s,
        })
    }

    /// The robot being simulated (phase, waypoint progress).
    pub fn robot(&self) -> &RobotSim {
        &self.robot
    }

    /// The last rendered frame (black before the first, or when rendering is off).
    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// The dark frame exposed right after the last lit one (`difference_image`; empty otherwise).
    pub fn dark_frame(&self) -> &Frame {
        &self.dark
    }

    /// End of the run (s): `duration_s`, or the path-time estimate when that is 0.
    pub fn end_s(&self) -> f64 {
        self.end_s
    }

    /// Advances to the next frame; `Ok(None)` once the run's end is reached.
    pub fn step(&mut self) -> Result<Option<FrameStep>, StepError> {
        let rate = self.scenario.frame_rate_hz;
        let t0 = self.index as f64 / rate;
        if t0 > self.end_s {
            return Ok(None);
        }
        self.advance_robot_to(t0);
        let (exposure, flashes) = self.handshake(t0)?;
        let mid = 0.5 * (exposure.start + exposure.end);
        self.advance_robot_to(mid);
        if self.index > 0 {
            self.advance_tilt(1.0 / rate);
        }
        let truth = self.robot.pose();
        let twist = self.robot.twist();
        let mut has_dark_frame = false;
        let render = match &mut self.renderer {
            Some(r) => {
                let truth_lit = r.render(
                    &truth,
                    &twist,
                    self.tilt,
                    exposure,
                    &flashes,
                    &mut self.frame,
                )?;
                if self.scenario.leds.flash.difference_image {
                    // The dark half: exposed right after the lit one, no landmark flashing.
                    let gap = self.scenario.leds.flash.shutter_delay_s;
                    let dark = Interval {
                        start: exposure.end + gap,
                        end: exposure.end + gap + (exposure.end - exposure.start),
                    };
                    let none = vec![None; flashes.len()];
                    r.render(&truth, &twist, self.tilt, dark, &none, &mut self.dark)?;
                    has_dark_frame = true;
                }
                Some(truth_lit)
            }
            None => None,
        };
        let step = FrameStep {
            index: self.index,
            time_s: mid,
            exposure,
            truth,
            twist,
            tilt: self.tilt,
            odometry: self.odometry.reading(),
            flashes,
            render,
            has_dark_frame,
        };
        self.index += 1;
        Ok(Some(step))
    }

    /// Steps the robot (and its odometry) until its clock is nearest `t_s`.
    fn advance_robot_to(&mut self, t_s: f64) {
        while self.robot.time_s() + 0.5 * self.scenario.robot.step_s < t_s {
            let (ds, dth) = self.robot.step();
            self.odometry.update(ds, dth);
        }
    }

    /// Fires the trigger at `t0` (synchronised) or finds the free-running flashes: the exposure
    /// window and each map landmark's flash window (`None` where it stayed dark).
    fn handshake(&mut self, t0: f64) -> Result<(Interval, Vec<Option<Interval>>), StepError> {
        let exposure_s = self.scenario.camera.exposure_s;
        let n = self.scenario.map_document.landmarks.len();
        let Some((trigger, robot_code)) = &mut self.trigger else {
            let exposure = Interval {
                start: t0,
                end: t0 + exposure_s,
            };
            return Ok((exposure, self.free_running_flashes(exposure)));
        };
        let pose = self.robot.pose();
        let receiver = [pose.x, pose.y, self.scenario.camera.mount.offset_m[2]];
        let offset = self.clock_offset_s;
        let request = TriggerRequest {
            robot_code: *robot_code,
            exposure_s,
            at: offset + t0,
        };
        let outcome = trigger.fire_from(request, receiver)?;
        let start = outcome.shutter_time_s - offset;
        let mut flashes = vec![None; n];
        for answer in &outcome.answers {
            let index = usize::from(answer.landmark_code).wrapping_sub(1);
            if let Some(slot) = flashes.get_mut(index) {
                *slot = Some(Interval {
                    start: answer.flash_start_s - offset,
                    end: answer.flash_end_s - offset,
                });
            }
        }
        let exposure = Interval {
            start,
            end: start + exposure_s,
        };
        Ok((exposure, flashes))
    }

    /// AR(1) update of the rocking over `dt` seconds.
    fn advance_tilt(&mut self, dt: f64) {
        let m = &self.scenario.camera.mount;
        let a = (-dt / m.tilt_time_constant_s).exp();
        let s = m.tilt_sigma_rad * (1.0 - a * a).sqrt();
        self.tilt = (
            a * self.tilt.0 + s * gaussian(&mut self.rng),
            a * self.tilt.1 + s * gaussian(&mut self.rng),
        );
    }

    /// The free-running flash nearest `exposure` of each landmark (unsynchronised landmarks).
    fn free_running_flashes(&self, exposure: Interval) -> Vec<Option<Interval>> {
        let f = &self.scenario.leds.flash;
        self.free_phase
            .iter()
            .map(|phase| {
                let k = ((exposure.start - phase) / f.free_period_s).floor();
                [k, k + 1.0]
                    .map(|k| phase + k * f.free_period_s)
                    .map(|s| Interval {
                        start: s,
                        end: s + f.length_s,
                    })
                    .into_iter()
                    .max_by(|a, b| exposure.overlap(a).total_cmp(&exposure.overlap(b)))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests;
