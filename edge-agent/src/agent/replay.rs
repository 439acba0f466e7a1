//! A recorded robot: frames from an image sequence, cumulative odometry from
//! a CSV file interpolated at each frame's capture time, bearings through the
//! calibration and mounting. Drives the same observation builder as the
//! simulator, so a recording replays exactly what the robot would stream.

use std::path::Path;

use asterism_proto::v1 as pb;
use nalgebra::Matrix3;

use super::ObservationBuilder;
use crate::camera::{Camera, CameraError, ImageSequence, PixelFormat};
use crate::vision::{DetectorParams, LedBearing, Mounting, Palette, Pipeline, PipelineParams};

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

/// Reads `t_s,x,y,theta,var_x,var_y,var_theta` rows (a header line and `#`
/// comments are skipped); times must increase.
pub fn read_odometry(path: &Path) -> anyhow::Result<Vec<OdomSample>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("odometry {}: {e}", path.display()))?;
    let mut out: Vec<OdomSample> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with("t_s") {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|f| f.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| anyhow::anyhow!("odometry {} line {}: {e}", path.display(), i + 1))?;
        anyhow::ensure!(
            v.len() == 7 && v.iter().all(|x| x.is_finite()),
            "odometry {} line {}: expected 7 finite numbers",
            path.display(),
            i + 1
        );
        let s = OdomSample {
            t_s: v[0],
            pose: [v[1], v[2], v[3]],
            var: [v[4], v[5], v[6]],
        };
        anyhow::ensure!(
            out.last().is_none_or(|p| s.t_s > p.t_s),
            "odometry {} line {}: times must increase",
            path.display(),
            i + 1
        );
        out.push(s);
    }
    anyhow::ensure!(!out.is_empty(), "odometry {}: no samples", path.display());
    Ok(out)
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

/// A recording played back as a robot.
pub struct ReplayAgent {
    camera: ImageSequence,
    pipeline: Pipeline,
    odometry: Vec<OdomSample>,
    builder: ObservationBuilder,
    bearings: Vec<LedBearing>,
    format: PixelFormat,
}

impl ReplayAgent {
    /// An agent over `camera` with its calibration, mounting, palette
    /// (`None`: monochrome) and odometry samples.
    pub fn new(
        camera: ImageSequence,
        format: PixelFormat,
        model: crate::vision::CameraModel,
        mounting: Mounting,
        palette: Option<Palette>,
        odometry: Vec<OdomSample>,
    ) -> anyhow::Result<Self> {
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
            builder: ObservationBuilder::new(names),
            bearings: Vec::new(),
            format,
        })
    }

    /// The next observation and its capture time (s), `None` at the end.
    /// An unreadable frame is reported and skipped.
    pub fn next_observation(&mut self) -> anyhow::Result<Option<(pb::Observation, f64)>> {
        loop {
            let frame = match self.camera.capture() {
                Ok(Some(f)) => f,
                Ok(None) => return Ok(None),
                Err(e @ CameraError::Unreadable { .. })
                | Err(e @ CameraError::Inconsistent { .. }) => {
                    tracing::warn!(error = %e, "frame skipped");
                    continue;
                }
            };
            match self.format {
                PixelFormat::Rgb8 => self.pipeline.process(&frame.data, &mut self.bearings)?,
                PixelFormat::Gray8 => self
                    .pipeline
                    .process_gray(&frame.data, &mut self.bearings)?,
            }
            let o = odometry_at(&self.odometry, frame.capture_time_s);
            let cov = Matrix3::from_diagonal(&o.var.into());
            let ns = (frame.capture_time_s * 1e9).round() as i64;
            return Ok(Some((
                self.builder.build(ns, o.pose, &cov, &self.bearings),
                frame.capture_time_s,
            )));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
