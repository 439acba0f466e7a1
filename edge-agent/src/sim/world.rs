//! The simulation loop: steps the robot at its controller rate, and at each camera frame yields the
//! truth pose, the odometry reading, the landmarks' flash windows, and (optionally) the rendered frame.
//!
//! Frame `n` exposes over `[n/rate, n/rate + exposure_s]`; truth, odometry and tilt are taken at the
//! middle of the exposure (the measurement's time of validity). The body's rocking is a first-order
//! Gauss–Markov process per axis (σ = `camera.mount.tilt_sigma_rad`, τ = `tilt_time_constant_s`),
//! sampled once per frame and held over the exposure.

use super::camera::camera_model;
use super::noise::gaussian;
use super::odometry::{OdometryReading, WheelOdometry};
use super::pose::{Pose, Twist};
use super::render::{Frame, Interval, RenderError, RenderTruth, Renderer};
use super::robot::RobotSim;
use super::scenario::Scenario;
use crate::vision::CalibError;
use crate::vision::Projection;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Options of a simulation run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimOptions {
    /// Render frames (false: truth, odometry and LED truth only, for fast runs). Default true.
    pub render: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self { render: true }
    }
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
    pub truth: Pose,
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
}

/// A running simulation of one robot.
pub struct Simulation {
    scenario: Scenario,
    robot: RobotSim,
    odometry: WheelOdometry,
    renderer: Option<Renderer>,
    frame: Frame,
    rng: ChaCha8Rng,
    tilt: (f64, f64),
    /// Free-running flash phase of each landmark (s), for unsynchronised runs.
    free_phase: Vec<f64>,
    index: u64,
    end_s: f64,
}

impl Simulation {
    /// A simulation that renders through the scenario's own (true) camera
    /// model; fails when the camera's calibration is not a valid model.
    pub fn from_scenario(scenario: &Scenario, options: SimOptions) -> Result<Self, CalibError> {
        let camera = Box::new(camera_model(&scenario.camera)?);
        Ok(Self::with_projection(scenario, camera, options))
    }

    /// A simulation that renders through `projection` (its size sets the frame size).
    pub fn with_projection(
        scenario: &Scenario,
        projection: Box<dyn Projection>,
        options: SimOptions,
    ) -> Self {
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
        Self {
            robot: RobotSim::new(&scenario.robot),
            odometry: WheelOdometry::new(
                &scenario.robot,
                &scenario.odometry,
                scenario.seed ^ 0x0D0,
            ),
            renderer: options.render.then(|| Renderer::new(scenario, projection)),
            frame: Frame::new(w, h),
            scenario: scenario.clone(),
            rng,
            tilt,
            free_phase,
            index: 0,
            end_s,
        }
    }

    /// The robot being simulated (phase, waypoint progress).
    pub fn robot(&self) -> &RobotSim {
        &self.robot
    }

    /// The last rendered frame (black before the first, or when rendering is off).
    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// End of the run (s): `duration_s`, or the path-time estimate when that is 0.
    pub fn end_s(&self) -> f64 {
        self.end_s
    }

    /// Advances to the next frame; `Ok(None)` once the run's end is reached.
    pub fn step(&mut self) -> Result<Option<FrameStep>, RenderError> {
        let rate = self.scenario.frame_rate_hz;
        let t0 = self.index as f64 / rate;
        if t0 > self.end_s {
            return Ok(None);
        }
        let exposure = Interval {
            start: t0,
            end: t0 + self.scenario.camera.exposure_s,
        };
        let mid = 0.5 * (exposure.start + exposure.end);
        while self.robot.time_s() + 0.5 * self.scenario.robot.step_s < mid {
            let (ds, dth) = self.robot.step();
            self.odometry.update(ds, dth);
        }
        if self.index > 0 {
            self.advance_tilt(1.0 / rate);
        }
        let truth = self.robot.pose();
        let twist = self.robot.twist();
        let flashes = self.flashes(&truth, exposure);
        let render = match &mut self.renderer {
            Some(r) => Some(r.render(
                &truth,
                &twist,
                self.tilt,
                exposure,
                &flashes,
                &mut self.frame,
            )?),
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
        };
        self.index += 1;
        Ok(Some(step))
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

    /// The flash window of each landmark for this exposure.
    fn flashes(&mut self, truth: &Pose, exposure: Interval) -> Vec<Option<Interval>> {
        let f = self.scenario.leds.flash.clone();
        let doc = &self.scenario.map_document;
        let mut out = Vec::with_capacity(doc.landmarks.len());
        for (i, lm) in doc.landmarks.iter().enumerate() {
            if !f.synchronized {
                // the free-running flash nearest the exposure
                let k = ((exposure.start - self.free_phase[i]) / f.free_period_s).floor();
                let best = [k, k + 1.0]
                    .map(|k| self.free_phase[i] + k * f.free_period_s)
                    .map(|s| Interval {
                        start: s,
                        end: s + f.length_s,
                    })
                    .into_iter()
                    .max_by(|a, b| exposure.overlap(a).total_cmp(&exposure.overlap(b)));
                out.push(best);
                continue;
            }
            let n = lm.leds.len() as f64;
            let cx = lm.leds.iter().map(|l| l.x).sum::<f64>() / n;
            let cy = lm.leds.iter().map(|l| l.y).sum::<f64>() / n;
            let in_range = (cx - truth.x).hypot(cy - truth.y) <= f.trigger_range_m;
            let missed = f.miss_probability > 0.0 && self.rng.random::<f64>() < f.miss_probability;
            out.push((in_range && !missed).then(|| {
                let start = exposure.start + f.delay_s + f.jitter_sigma_s * gaussian(&mut self.rng);
                Interval {
                    start,
                    end: start + f.length_s,
                }
            }));
        }
        out
    }
}
