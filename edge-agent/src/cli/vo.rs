//! `asterism-edge vo --images DIR [--calibration F] [--roll-deg/--pitch-deg] [--ceiling-height-m H]
//! --json`: the visual odometry over a recorded sequence, the way a user checks it on their own
//! recording. Prints every step (motion, tracks, inliers, residual, whether it was measured and why
//! not) and the cumulative pose with its covariance. The frames go through the same robot agent
//! as `asterism-edge run`'s, and the figures are read from the observations it would send, so
//! the two cannot disagree.

use std::path::{Path, PathBuf};

use asterism_proto::v1 as pb;
use serde::Serialize;

use crate::agent::{Next, RobotAgent};
use crate::camera::{ImageSequence, PixelFormat};
use crate::vision::CameraModel;
use crate::vision::odometry::VoParams;

/// `asterism-edge vo`.
#[derive(Debug, clap::Args)]
pub struct VoArgs {
    /// Folder of frames (PNG or JPEG, in name order; `timestamps.txt` optional, one time in
    /// seconds per frame).
    #[arg(long)]
    pub images: PathBuf,
    /// Frame rate when there is no `timestamps.txt`, Hz.
    #[arg(long, default_value_t = 30.0)]
    pub rate_hz: f64,
    /// Camera calibration (ROS camera_calibration or OpenCV YAML). Without it: an undistorted
    /// pinhole with `--focal-px`.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Focal length of the pinhole used without `--calibration`, px (default: the image width).
    #[arg(long)]
    pub focal_px: Option<f64>,
    /// The camera's tilt on the robot.
    #[command(flatten)]
    pub tilt: super::TiltArgs,
    /// Ceiling height above the camera, m.
    #[arg(long, default_value_t = 2.5)]
    pub ceiling_height_m: f64,
    /// Pixels at or above this value are not ceiling texture (0: nothing is masked, for a ceiling
    /// whose only texture is its lights).
    #[arg(long, default_value_t = 250)]
    pub saturation: u8,
    /// Print JSON (the only format).
    #[arg(long)]
    pub json: bool,
}

/// One step of the sequence.
#[derive(Debug, Serialize)]
pub struct StepReport {
    /// Index of the later frame.
    pub frame: usize,
    /// Its time, s.
    pub t_s: f64,
    /// The motion in the previous robot frame: forward, left (m) and the turn (rad).
    pub dx_m: f64,
    /// See `dx_m`.
    pub dy_m: f64,
    /// See `dx_m`.
    pub dtheta_rad: f64,
    /// Points tracked from the previous frame.
    pub tracked: usize,
    /// Inliers of the rigid fit.
    pub inliers: usize,
    /// RMS residual of the inliers on the ceiling plane, m.
    pub rms_residual_m: f64,
    /// Whether the step was measured (false: carried on at the last velocity).
    pub measured: bool,
    /// Why not.
    pub reason: Option<&'static str>,
}

/// The whole run.
#[derive(Debug, Serialize)]
pub struct VoReport {
    /// Frames read.
    pub frames: usize,
    /// Steps measured, of `frames − 1`.
    pub measured: usize,
    /// Path length of the cumulative pose, m.
    pub path_m: f64,
    /// The cumulative pose at the last frame: x, y (m), θ (rad), in the frame of the first.
    pub pose: [f64; 3],
    /// Its covariance, row-major (m², m·rad, rad²).
    pub covariance: [f64; 9],
    /// Every step.
    pub steps: Vec<StepReport>,
}

/// Prints the [`VoReport`] of the sequence as JSON.
pub fn run(args: VoArgs) -> anyhow::Result<()> {
    let report = vo(&args)?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

fn camera(args: &VoArgs, width: u32, height: u32) -> anyhow::Result<CameraModel> {
    if let Some(path) = &args.calibration {
        let m = CameraModel::from_yaml_file(path)
            .map_err(|e| anyhow::anyhow!("--calibration {}: {e}", path.display()))?;
        anyhow::ensure!(
            (m.width(), m.height()) == (width, height),
            "--calibration is for {}×{} px, the frames are {width}×{height} px",
            m.width(),
            m.height()
        );
        return Ok(m);
    }
    let f = args.focal_px.unwrap_or(f64::from(width));
    anyhow::ensure!(f.is_finite() && f > 0.0, "--focal-px must be positive");
    let (cx, cy) = (f64::from(width - 1) / 2.0, f64::from(height - 1) / 2.0);
    CameraModel::pinhole(width, height, f, f, cx, cy).map_err(|e| anyhow::anyhow!("{e}"))
}

/// Runs the visual odometry over `args.images` through the robot agent that `run` streams with
/// (a visual-odometry robot without wheels), so what it reports is what the server is sent: each
/// step is read back from the observation's cumulative `visual_odometry` pose.
pub fn vo(args: &VoArgs) -> anyhow::Result<VoReport> {
    let frames = open(&args.images, args.rate_hz)?;
    let (width, height) = frames
        .frame_size()
        .map_err(|e| anyhow::anyhow!("--images {}: {e}", args.images.display()))?;
    let params = VoParams {
        ceiling_height_m: args.ceiling_height_m,
        saturation_dn: args.saturation,
        ..VoParams::default()
    };
    let model = camera(args, width, height)?;
    let mut agent = RobotAgent::new(
        Box::new(frames),
        PixelFormat::Gray8,
        model,
        args.tilt.mount(),
        None,
        None,
        Some(params),
    )?;
    let mut steps = Vec::new();
    let (mut n, mut path_m, mut last) = (0, 0.0, None::<pb::Odometry>);
    loop {
        let (obs, t_s) = match agent.next_observation(None)? {
            Next::Observation(obs, t) => (obs, t),
            Next::Dropped(_) => continue,
            Next::End => break,
        };
        let pose = obs
            .visual_odometry
            .clone()
            .ok_or_else(|| anyhow::anyhow!("the agent sent no visual odometry"))?;
        let stats = agent.last_visual_step().copied().unwrap_or_default();
        if let Some(prev) = &last {
            let (c, s) = (prev.theta.cos(), prev.theta.sin());
            let (gx, gy) = (pose.x - prev.x, pose.y - prev.y);
            path_m += gx.hypot(gy);
            steps.push(StepReport {
                frame: n,
                t_s,
                dx_m: c * gx + s * gy,
                dy_m: -s * gx + c * gy,
                dtheta_rad: asterism_model::wrap_angle(pose.theta - prev.theta),
                tracked: stats.tracked,
                inliers: stats.inliers,
                rms_residual_m: stats.rms_residual_m,
                measured: !stats.degraded,
                reason: stats.reason,
            });
        }
        last = Some(pose);
        n += 1;
    }
    let end = last.ok_or_else(|| anyhow::anyhow!("no frames"))?;
    Ok(VoReport {
        frames: n,
        measured: steps.iter().filter(|s| s.measured).count(),
        path_m,
        pose: [end.x, end.y, end.theta],
        covariance: std::array::from_fn(|i| end.covariance.get(i).copied().unwrap_or(f64::NAN)),
        steps,
    })
}

fn open(dir: &Path, rate_hz: f64) -> anyhow::Result<ImageSequence> {
    anyhow::ensure!(
        rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0,
        "--rate-hz must be in (0, 1000]"
    );
    ImageSequence::open(dir, PixelFormat::Gray8, 0.0, rate_hz)
        .map_err(|e| anyhow::anyhow!("--images {}: {e}", dir.display()))
}

#[cfg(test)]
mod tests;
