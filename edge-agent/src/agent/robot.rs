//! A robot's agent: frames from a camera (a live device or a recording),
//! cumulative odometry from its source interpolated at each frame's capture
//! time, bearings through the calibration and mounting. Drives the same
//! observation builder as the simulator, so a recording replays exactly what
//! the robot would stream.

use asterism_proto::v1 as pb;
use nalgebra::Matrix3;

use super::ObservationBuilder;
use super::odometry::OdometrySource;
use crate::camera::{Camera, CameraError, PixelFormat};
use crate::vision::gray::{GrayView, rgb_to_gray};
use crate::vision::odometry::{VisualOdometry, VoParams, VoPose, VoStats};
use crate::vision::{DetectorParams, LedBearing, Palette, Pipeline, PipelineParams};
use asterism_model::CameraMount;

/// What one step of a [`RobotAgent`] produced.
#[derive(Debug, Clone, PartialEq)]
pub enum Next {
    /// An observation and its capture time (UNIX-epoch s).
    Observation(Box<pb::Observation>, f64),
    /// A frame was captured at this time (UNIX-epoch s) but had no odometry, so nothing is
    /// sent.
    Dropped(f64),
    /// The camera has no more frames (a recording's end).
    End,
}

/// A robot: its camera, odometry source and vision pipeline.
pub struct RobotAgent {
    camera: Box<dyn Camera + Send>,
    pipeline: Pipeline,
    odometry: Option<OdometrySource>,
    vo: Option<VisualOdometry>,
    builder: ObservationBuilder,
    bearings: Vec<LedBearing>,
    format: PixelFormat,
    gray: Vec<u8>,
    words: Option<super::WordsSource>,
    /// How the last frame's visual-odometry step went (`None` before one, or without VO).
    last_visual: Option<VoStats>,
    /// The IMU that levels the bearings, and how many frames it had no reading for.
    imu: Option<(super::imu::LiveImu, u64)>,
}

impl RobotAgent {
    /// An agent over `camera` with its calibration, mounting, palette
    /// (`None`: monochrome), wheel odometry (`None`: visual odometry only)
    /// and visual odometry settings (`None`: wheels only).
    pub fn new(
        camera: Box<dyn Camera + Send>,
        format: PixelFormat,
        model: crate::vision::CameraModel,
        mounting: CameraMount,
        palette: Option<Palette>,
        odometry: Option<OdometrySource>,
        visual: Option<VoParams>,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            odometry.is_some() || visual.is_some(),
            "odometry: a robot needs wheel odometry, visual odometry or both"
        );
        let vo = visual
            .map(|p| VisualOdometry::new(model.clone(), mounting, p))
            .transpose()?;
        let names = palette
            .iter()
            .flat_map(|p| p.classes.iter().map(|c| c.name.clone()))
            .collect();
        let detector = DetectorParams {
            palette,
            ..DetectorParams::default()
        };
        let pipeline = Pipeline::new(model, mounting, detector, PipelineParams::default())?;
        Ok(Self {
            camera,
            pipeline,
            odometry,
            vo,
            builder: ObservationBuilder::new(names),
            bearings: Vec::new(),
            format,
            gray: Vec::new(),
            words: None,
            last_visual: None,
            imu: None,
        })
    }

    /// Sends the visual words of every `every`-th frame in `vocabulary` (RGB cameras only).
    pub fn with_words(
        mut self,
        vocabulary: crate::vision::words::Vocabulary,
        every: u32,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            self.format == PixelFormat::Rgb8,
            "places: visual words need camera.format = \"rgb\""
        );
        let (w, h) = (
            self.pipeline.model.width() as usize,
            self.pipeline.model.height() as usize,
        );
        self.words = Some(super::WordsSource::new(vocabulary, w, h, every)?);
        Ok(self)
    }

    /// Levels every frame's bearings by `imu`'s roll and pitch at its exposure (`super::imu`).
    pub fn with_imu(mut self, imu: super::imu::LiveImu) -> Self {
        self.imu = Some((imu, 0));
        self
    }

    /// How the visual odometry's step of the last observation went (with the reason a degraded
    /// step was not measured), `None` without visual odometry.
    pub fn last_visual_step(&self) -> Option<&VoStats> {
        self.last_visual.as_ref()
    }

    /// The ceiling height above the camera (m) the server measured from landmarks at `t_s`
    /// (UNIX-epoch s), for the visual odometry's scale.
    pub fn set_ceiling_height(&mut self, height_m: f64, t_s: f64) {
        if let Some(vo) = &mut self.vo {
            vo.set_ceiling_height(height_m, t_s);
        }
    }

    /// The next observation and its capture time (UNIX-epoch s), or why
    /// there is none. `exposure_mid_s` is the middle of the exposure
    /// when the trigger reported it (more exact than the camera's own stamp).
    /// An unreadable frame is reported and skipped; a frame without odometry
    /// (the live feed has not started or went stale) is reported and dropped.
    pub fn next_observation(&mut self, exposure_mid_s: Option<f64>) -> anyhow::Result<Next> {
        loop {
            let frame = match self.camera.capture() {
                Ok(Some(f)) => f,
                Ok(None) => return Ok(Next::End),
                Err(e @ CameraError::Unreadable { .. })
                | Err(e @ CameraError::Inconsistent { .. }) => {
                    tracing::warn!(error = %e, "frame skipped");
                    continue;
                }
            };
            let t = exposure_mid_s.unwrap_or(frame.capture_time_s);
            let wheels = match &self.odometry {
                Some(source) => match source.at(t) {
                    Some(o) => Some(o),
                    None => {
                        tracing::warn!(capture_time_s = t, "frame dropped: no odometry for it");
                        return Ok(Next::Dropped(t));
                    }
                },
                None => None,
            };
            match self.format {
                PixelFormat::Rgb8 => self.pipeline.process(&frame.data, &mut self.bearings)?,
                PixelFormat::Gray8 => self
                    .pipeline
                    .process_gray(&frame.data, &mut self.bearings)?,
            }
            self.level(t);
            let visual = self.visual_step(&frame.data, t)?;
            let cov = wheels.map(|o| Matrix3::from_diagonal(&o.var.into()));
            let wheels = wheels.zip(cov.as_ref()).map(|(o, c)| (o.pose, c));
            let ns = asterism_model::time::s_to_ns(t);
            let mut observation = self
                .builder
                .build(ns, wheels, visual.as_ref(), &self.bearings);
            if let Some(w) = &mut self.words {
                observation.words = w.next(&frame.data)?;
            }
            return Ok(Next::Observation(Box::new(observation), t));
        }
    }
}

impl RobotAgent {
    /// Levels the frame's bearings by the IMU's roll and pitch at `t_s`; without a reading for
    /// it (the IMU stopped or lags more than its `max_age_s`) they go unlevelled, and that is
    /// logged (the first time, then every 100th).
    fn level(&mut self, t_s: f64) {
        let Some((imu, missed)) = &mut self.imu else {
            return;
        };
        match imu.at(t_s) {
            Some((roll, pitch)) => {
                for b in &mut self.bearings {
                    b.bearing = super::imu::level_bearing(&b.bearing, roll, pitch);
                }
            }
            None => {
                if *missed % 100 == 0 {
                    tracing::warn!(
                        capture_time_s = t_s,
                        frames = *missed + 1,
                        "no IMU reading for the frame: its bearings are sent unlevelled"
                    );
                }
                *missed += 1;
            }
        }
    }

    /// The visual-odometry step of a frame (`data` in the camera's pixel format) exposed at `t_s`.
    fn visual_step(&mut self, data: &[u8], t_s: f64) -> anyhow::Result<Option<(VoPose, VoStats)>> {
        let Some(vo) = &mut self.vo else {
            return Ok(None);
        };
        let gray = match self.format {
            PixelFormat::Gray8 => data,
            PixelFormat::Rgb8 => {
                rgb_to_gray(data, &mut self.gray);
                &self.gray
            }
        };
        let (w, h) = (
            self.pipeline.model.width() as usize,
            self.pipeline.model.height() as usize,
        );
        let view = GrayView {
            data: gray,
            width: w,
            height: h,
        };
        let stats = vo.step(&view, t_s)?;
        if let Some(reason) = stats.reason {
            tracing::debug!(t_s, reason, "visual odometry step degraded");
        }
        self.last_visual = Some(stats);
        Ok(Some((vo.pose(), stats)))
    }
}
