//! A simulated robot's agent: the simulator renders each frame, the vision
//! pipeline turns it into bearings through the *believed* calibration (the
//! scenario's calibration error included), and the builder makes the
//! observation the robot would stream. The colour palette is learned first
//! from labelled frames, as the `calibrate-colors` step does on a robot.

use asterism_proto::v1 as pb;
use nalgebra::Vector2;

use super::{ObservationBuilder, OdometryMode};
use crate::sim::camera::camera_model;
use crate::sim::pose::Twist;
use crate::sim::render::{Frame, Interval, RenderError, Renderer};
use crate::sim::scenario::Scenario;
use crate::sim::world::{FrameStep, SharedIr, SimError, SimOptions, Simulation, StepError};
use crate::vision::gray::{GrayView, rgb_to_gray};
use crate::vision::odometry::{VisualOdometry, VoParams, VoPose, VoStats};
use crate::vision::{
    CalibError, DetectorParams, LabelledFrame, LabelledLed, LedBearing, Palette, PaletteError,
    PaletteParams, Pipeline, PipelineParams, VisionError, learn_palette,
};
use asterism_model::CameraMount;
use asterism_model::Pose2;

/// Where the robot is parked relative to each landmark's centre while the
/// palette is learned: (dx m, dy m, θ rad).
const CALIBRATION_POSES: [(f64, f64, f64); 3] =
    [(-0.3, 0.0, 0.0), (0.2, 0.3, 1.5), (0.1, -0.4, -2.5)];

/// Why a simulated agent could not start or step.
#[derive(Debug, thiserror::Error)]
pub enum SimAgentError {
    /// The scenario's camera is not a valid model.
    #[error("camera: {0}")]
    Camera(#[from] CalibError),
    /// Rendering failed.
    #[error("render: {0}")]
    Render(#[from] RenderError),
    /// The simulation could not start.
    #[error("simulation: {0}")]
    Sim(#[from] SimError),
    /// A simulation step failed.
    #[error("simulation: {0}")]
    Step(#[from] StepError),
    /// The detector failed.
    #[error("vision: {0}")]
    Vision(#[from] VisionError),
    /// No palette could be learned.
    #[error("colour calibration: {0}")]
    Palette(#[from] PaletteError),
}

/// One simulated frame: the observation and the simulator's ground truth.
#[derive(Debug, Clone)]
pub struct SimFrame {
    /// What the robot streams.
    pub observation: pb::Observation,
    /// The simulator's truth for this frame.
    pub step: FrameStep,
}

/// A simulated robot producing observations.
pub struct SimAgent {
    sim: Simulation,
    pipeline: Pipeline,
    builder: ObservationBuilder,
    bearings: Vec<LedBearing>,
    start_unix_ns: i64,
    mounting: CameraMount,
    mode: OdometryMode,
    vo: Option<VisualOdometry>,
    vo_last: Option<(VoPose, VoStats)>,
    gray: Vec<u8>,
    words: Option<super::WordsSource>,
    /// The IMU whose roll and pitch level the bearings (`[imu]` in the scenario).
    imu: Option<crate::sim::imu::ImuModel>,
}

impl SimAgent {
    /// An agent for `scenario` whose time zero is `start_unix_ns`, alone in
    /// its IR world; learns its palette first ([`calibrate_colours`]).
    pub fn new(scenario: &Scenario, start_unix_ns: i64) -> Result<Self, SimAgentError> {
        Self::with_ir(scenario, start_unix_ns, None)
    }

    /// An agent whose trigger fires into `shared` (several robots near one
    /// landmark queue there first-in first-out); `None` gives it a world of
    /// its own.
    pub fn with_ir(
        scenario: &Scenario,
        start_unix_ns: i64,
        shared: Option<SharedIr>,
    ) -> Result<Self, SimAgentError> {
        Self::with_palette(
            scenario,
            start_unix_ns,
            shared,
            calibrate_colours(scenario)?,
        )
    }

    /// An agent with an already learned `palette` (several robots of one
    /// scenario need only one colour calibration).
    pub fn with_palette(
        scenario: &Scenario,
        start_unix_ns: i64,
        shared: Option<SharedIr>,
        palette: Palette,
    ) -> Result<Self, SimAgentError> {
        let believed = scenario.camera.believed();
        let m = &believed.mount;
        let mounting = m.camera_mount();
        let names = palette.classes.iter().map(|c| c.name.clone()).collect();
        let detector = DetectorParams {
            palette: Some(palette),
            ..DetectorParams::default()
        };
        let pipeline = Pipeline::new(
            camera_model(&believed)?,
            mounting,
            detector,
            PipelineParams::default(),
        )?;
        Ok(Self {
            sim: Simulation::from_scenario(
                scenario,
                SimOptions {
                    render: true,
                    shared_ir: shared,
                },
            )?,
            pipeline,
            builder: ObservationBuilder::new(names),
            bearings: Vec::new(),
            start_unix_ns,
            mounting,
            mode: OdometryMode::Wheels,
            vo: None,
            vo_last: None,
            gray: Vec::new(),
            words: None,
            imu: scenario
                .imu
                .map(|i| crate::sim::imu::ImuModel::new(i, scenario.seed)),
        })
    }

    /// Sends the visual words of every `every`-th frame in `vocabulary` (place recognition).
    pub fn with_words(
        mut self,
        vocabulary: crate::vision::words::Vocabulary,
        every: u32,
    ) -> Result<Self, crate::vision::words::WordsError> {
        let f = self.sim.frame();
        self.words = Some(super::WordsSource::new(
            vocabulary,
            f.width as usize,
            f.height as usize,
            every,
        )?);
        Ok(self)
    }

    /// Chooses the odometry the agent streams; with visual odometry, the rendered frames are tracked
    /// with `params` through the camera model and mounting the robot believes in.
    pub fn with_odometry(
        mut self,
        mode: OdometryMode,
        params: VoParams,
    ) -> Result<Self, SimAgentError> {
        self.mode = mode;
        self.vo = match mode.visual() {
            true => Some(VisualOdometry::new(
                self.pipeline.model.clone(),
                self.mounting,
                params,
            )?),
            false => None,
        };
        Ok(self)
    }

    /// The ceiling height above the camera (m) the server measured from landmarks at `t_s` (s,
    /// scenario time), for the visual odometry's scale.
    pub fn set_ceiling_height(&mut self, height_m: f64, t_s: f64) {
        if let Some(vo) = &mut self.vo {
            vo.set_ceiling_height(height_m, t_s);
        }
    }

    /// The last visual-odometry pose and step statistics, if the agent runs visual odometry.
    pub fn visual_odometry(&self) -> Option<&(VoPose, VoStats)> {
        self.vo_last.as_ref()
    }

    /// The camera mounting the agent believes in (for the hello).
    pub fn mounting(&self) -> &CameraMount {
        &self.mounting
    }

    /// The next frame, or `None` when the scenario's duration is over.
    pub fn next_frame(&mut self) -> Result<Option<SimFrame>, SimAgentError> {
        let Some(step) = self.sim.step()? else {
            return Ok(None);
        };
        let lit = &self.sim.frame().data;
        if step.has_dark_frame {
            let dark = &self.sim.dark_frame().data;
            self.pipeline
                .process_difference(lit, dark, &mut self.bearings)?;
        } else {
            self.pipeline.process(lit, &mut self.bearings)?;
        }
        if let Some(imu) = &mut self.imu {
            let (roll, pitch) = imu.measure(step.time_s, step.tilt);
            for b in &mut self.bearings {
                b.bearing = super::imu::level_bearing(&b.bearing, roll, pitch);
            }
        }
        if let Some(vo) = &mut self.vo {
            rgb_to_gray(lit, &mut self.gray);
            let f = self.sim.frame();
            let view = GrayView {
                data: &self.gray,
                width: f.width as usize,
                height: f.height as usize,
            };
            let stats = vo.step(&view, step.time_s)?;
            if let Some(reason) = stats.reason {
                tracing::debug!(t_s = step.time_s, reason, "visual odometry step degraded");
            }
            self.vo_last = Some((vo.pose(), stats));
        }
        let capture_ns = self.start_unix_ns + asterism_model::time::s_to_ns(step.time_s);
        let o = &step.odometry;
        let wheels = self
            .mode
            .wheels()
            .then_some(([o.pose.x, o.pose.y, o.pose.theta], &o.covariance));
        let mut observation =
            self.builder
                .build(capture_ns, wheels, self.vo_last.as_ref(), &self.bearings);
        if let Some(w) = &mut self.words {
            observation.words = w.next(&self.sim.frame().data).map_err(|e| {
                SimAgentError::Vision(VisionError::InvalidParam {
                    field: "words",
                    reason: e.to_string(),
                })
            })?;
        }
        Ok(Some(SimFrame { observation, step }))
    }
}

/// Learns the palette from frames of known landmarks — the
/// colour-calibration step: the robot is parked under each landmark of the
/// map in turn (at a few offsets), each frame is labelled with the LEDs the
/// simulator drew, and the palette is learned from those pixels (from the
/// difference lit − dark when the scenario detects in difference images).
pub fn calibrate_colours(scenario: &Scenario) -> Result<Palette, SimAgentError> {
    let camera = camera_model(&scenario.camera)?;
    let mut renderer = Renderer::new(scenario, Box::new(camera));
    let (w, h) = (scenario.camera.width, scenario.camera.height);
    let mut frame = Frame::new(w, h);
    let exposure = Interval {
        start: 0.0,
        end: scenario.camera.exposure_s,
    };
    let flashes = vec![Some(exposure); scenario.map_document.landmarks.len()];
    let mut frames: Vec<(Vec<u8>, Vec<LabelledLed>)> = Vec::new();
    for landmark in &scenario.map_document.landmarks {
        let n = landmark.leds.len().max(1) as f64;
        let cx = landmark.leds.iter().map(|l| l.x).sum::<f64>() / n;
        let cy = landmark.leds.iter().map(|l| l.y).sum::<f64>() / n;
        for (dx, dy, theta) in CALIBRATION_POSES {
            let pose = Pose2 {
                x: cx + dx,
                y: cy + dy,
                theta,
            };
            let truth = renderer.render(
                &pose,
                &Twist::default(),
                (0.0, 0.0),
                exposure,
                &flashes,
                &mut frame,
            )?;
            let leds: Vec<LabelledLed> = truth
                .leds
                .iter()
                .filter(|l| l.lit)
                .map(|l| LabelledLed {
                    position_px: Vector2::new(l.pixel[0], l.pixel[1]),
                    colour: l.colour.clone(),
                })
                .collect();
            if leds.is_empty() {
                continue;
            }
            if scenario.leds.flash.difference_image {
                // Learn the colours the detector will see: lit minus dark.
                let mut dark = Frame::new(w, h);
                let none = vec![None; flashes.len()];
                let after = Interval {
                    start: exposure.end,
                    end: 2.0 * exposure.end - exposure.start,
                };
                renderer.render(
                    &pose,
                    &Twist::default(),
                    (0.0, 0.0),
                    after,
                    &none,
                    &mut dark,
                )?;
                let diff = frame.data.iter().zip(&dark.data);
                frames.push((diff.map(|(l, d)| l.saturating_sub(*d)).collect(), leds));
            } else {
                frames.push((frame.data.clone(), leds));
            }
        }
    }
    let labelled: Vec<LabelledFrame<'_>> = frames
        .iter()
        .map(|(rgb, leds)| LabelledFrame {
            rgb,
            width: w,
            height: h,
            leds: leds.clone(),
        })
        .collect();
    Ok(learn_palette(&labelled, &PaletteParams::default())?)
}
