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

/// One cumulative odometry sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomSample {
    /// Time, UNIX-epoch seconds (the camera's clock).
    pub t_s: f64,
    /// Pose in the odometry frame (x m, y m, θ rad).
    pub pose: [f64; 3],
    /// Variances of x, y, θ.
    pub var: [f64; 3],
}

/// Odometry at time `t_s`: linear between the samples around it (the
/// heading along the shorter arc), clamped to the first and last samples.
pub fn odometry_at(samples: &[OdomSample], t_s: f64) -> OdomSample {
    let k = samples.partition_point(|s| s.t_s <= t_s);
    if k == 0 {
        return samples[0];
    }
    if k == samples.len() {
        return samples[k - 1];
    }
    let (a, b) = (samples[k - 1], samples[k]);
    let f = (t_s - a.t_s) / (b.t_s - a.t_s);
    let lerp = |x: f64, y: f64| x + f * (y - x);
    let dtheta = (b.pose[2] - a.pose[2] + std::f64::consts::PI)
        .rem_euclid(2.0 * std::f64::consts::PI)
        - std::f64::consts::PI;
    OdomSample {
        t_s,
        pose: [
            lerp(a.pose[0], b.pose[0]),
            lerp(a.pose[1], b.pose[1]),
            a.pose[2] + f * dtheta,
        ],
        var: [
            lerp(a.var[0], b.var[0]),
            lerp(a.var[1], b.var[1]),
            lerp(a.var[2], b.var[2]),
        ],
    }
}

/// What one step of a [`RobotAgent`] produced.
#[derive(Debug, Clone, PartialEq)]
pub enum Next {
    /// An observation and its capture time (UNIX-epoch s).
    Observation(Box<pb::Observation>, f64),
    /// A frame was captured but had no odometry, so nothing is sent.
    Dropped,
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
                        return Ok(Next::Dropped);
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
        Ok(Some((vo.pose(), stats)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::read_odometry;

    fn s(t: f64, x: f64, th: f64) -> OdomSample {
        OdomSample {
            t_s: t,
            pose: [x, 0.0, th],
            var: [t, 0.0, 0.0],
        }
    }

    #[test]
    fn odometry_interpolates_and_clamps() {
        let samples = [s(1.0, 0.0, 3.0), s(2.0, 1.0, -3.0)];
        let mid = odometry_at(&samples, 1.5);
        assert!((mid.pose[0] - 0.5).abs() < 1e-12 && (mid.var[0] - 1.5).abs() < 1e-12);
        // 3.0 → −3.0 rad is 0.283 rad the short way round, through π.
        let expected = 3.0 + 0.5 * (2.0 * std::f64::consts::PI - 6.0);
        assert!((mid.pose[2] - expected).abs() < 1e-12, "{}", mid.pose[2]);
        assert_eq!(odometry_at(&samples, 0.0).pose, samples[0].pose);
        assert_eq!(odometry_at(&samples, 9.0).pose, samples[1].pose);
    }

    #[test]
    fn bad_odometry_files_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("odometry.csv");
        std::fs::write(
            &p,
            "t_s,x,y,theta,var_x,var_y,var_theta\n1,0,0,0,0,0,0\n2,0,0,zero,0,0,0\n",
        )
        .unwrap();
        let e = read_odometry(&p).unwrap_err().to_string();
        assert!(e.contains("line 3"), "{e}");
        std::fs::write(&p, "1,0,0,0,0,0,0\n1,0,0,0,0,0,0\n").unwrap();
        assert!(
            read_odometry(&p)
                .unwrap_err()
                .to_string()
                .contains("increase")
        );
        std::fs::write(&p, "# only a comment\n").unwrap();
        assert!(
            read_odometry(&p)
                .unwrap_err()
                .to_string()
                .contains("no samples")
        );
        std::fs::write(&p, "1,0,0,0,0,0\n").unwrap();
        assert!(
            read_odometry(&p)
                .unwrap_err()
                .to_string()
                .contains("7 finite")
        );
    }
}
