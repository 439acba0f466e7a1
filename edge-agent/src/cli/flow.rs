//! `asterism-edge flow IMG1 IMG2 [--calibration FILE] --json`: the visual-odometry kernels on one
//! image pair, for inspecting them and comparing them with other tools (OpenCV's
//! `goodFeaturesToTrack` and `calcOpticalFlowPyrLK`).
//!
//! Prints the Harris corners of the first image, where pyramidal Lucas–Kanade tracked each into the
//! second (with its status, error and forward–backward distance), and the motion: a rigid fit in
//! pixels and the paper's three-ROI estimate always, and with a calibration the robot's motion on the
//! ceiling plane (metres, through the undistortion, the mounting and the ceiling height).

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::vision::CameraModel;
use crate::vision::gray::{GrayView, rgb_to_gray};
use crate::vision::odometry::corners::{Corner, CornerDetector, HarrisParams, texture_mask};
use crate::vision::odometry::flow::{LkParams, LkTracker, Pyramid, Track, TrackStatus};
use crate::vision::odometry::motion::{
    MotionEstimate, RansacParams, ThreeRoiParams, estimate_motion, three_roi_motion,
};
use crate::vision::odometry::vo::{VoParams, ceiling_point_within, ceiling_ransac, focal_px};
use asterism_model::CameraMount;

/// `asterism-edge flow`.
#[derive(Debug, clap::Args)]
pub struct FlowArgs {
    /// The earlier image (PNG or JPEG).
    pub first: PathBuf,
    /// The later image, same size.
    pub second: PathBuf,
    /// Camera calibration; with it, the robot's motion on the ceiling plane in metres.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// The camera's tilt on the robot.
    #[command(flatten)]
    pub tilt: super::TiltArgs,
    /// Ceiling height above the camera, metres.
    #[arg(long, default_value_t = 2.5)]
    pub ceiling_height_m: f64,
    /// Most corners to track.
    #[arg(long, default_value_t = 300)]
    pub max_corners: usize,
    /// Lucas–Kanade window side, pixels (odd).
    #[arg(long, default_value_t = 21)]
    pub window: usize,
    /// Pyramid levels (OpenCV's maxLevel + 1).
    #[arg(long, default_value_t = 4)]
    pub levels: usize,
    /// Mask pixels at or above this value from corner detection (0: no mask).
    #[arg(long, default_value_t = 250)]
    pub saturation: u8,
    /// Print JSON (the only format).
    #[arg(long)]
    pub json: bool,
}

/// Prints the [`FlowReport`] of the pair as JSON.
pub fn run(args: FlowArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.ceiling_height_m.is_finite() && args.ceiling_height_m > 0.0,
        "--ceiling-height-m must be positive"
    );
    let opts = FlowOptions {
        calibration: args.calibration,
        mounting: args.tilt.mount(),
        ceiling_height_m: args.ceiling_height_m,
        harris: HarrisParams {
            max_corners: args.max_corners,
            ..HarrisParams::default()
        },
        lk: LkParams {
            window_px: args.window,
            levels: args.levels,
            ..LkParams::default()
        },
        saturation_dn: args.saturation,
    };
    let report = flow(&args.first, &args.second, &opts)?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

/// What to run the kernels with.
#[derive(Debug, Clone)]
pub struct FlowOptions {
    /// ROS/OpenCV calibration YAML; without it only pixel motion is reported.
    pub calibration: Option<PathBuf>,
    /// Camera mounting (roll and pitch matter for the ceiling-plane motion).
    pub mounting: CameraMount,
    /// Ceiling height above the camera, m.
    pub ceiling_height_m: f64,
    /// Corner detection.
    pub harris: HarrisParams,
    /// Tracking.
    pub lk: LkParams,
    /// Pixels at or above this value are masked from corner detection (LEDs, lamps); 255 masks
    /// only saturated pixels, 0 disables the mask.
    pub saturation_dn: u8,
}

/// One corner of the first image and where it went.
#[derive(Debug, Serialize)]
pub struct TrackReport {
    /// Corner in the first image, pixels (origin at the top-left pixel's centre).
    pub from_px: [f32; 2],
    /// Harris response at the corner.
    pub response: f32,
    /// Tracked position in the second image, pixels.
    pub to_px: [f32; 2],
    /// `tracked` or why the track was lost.
    pub status: String,
    /// Mean absolute intensity difference over the window, DN.
    pub error: f32,
    /// Distance between the corner and its back-tracked position, pixels (absent when the forward
    /// track was already lost).
    pub fb_px: Option<f32>,
}

/// A rigid motion fit.
#[derive(Debug, Serialize)]
pub struct RigidReport {
    /// Robot motion in the first frame: forward, left (pixels or metres) and turn (degrees).
    pub dx: f64,
    /// Sideways component (left positive).
    pub dy: f64,
    /// Heading change, degrees (counter-clockwise positive).
    pub dtheta_deg: f64,
    /// Inliers of the fit.
    pub inliers: usize,
    /// RMS residual of the inliers (pixels or metres).
    pub rms_residual: f64,
    /// Covariance of (dx, dy, dθ in rad), row-major.
    pub covariance: [f64; 9],
    /// Quality flag of the fit.
    pub quality: String,
}

/// The paper's three-ROI estimate (eqs. 5–10).
#[derive(Debug, Serialize)]
pub struct ThreeRoiReport {
    /// Angular velocity from the three ROIs, degrees per frame (image rotation).
    pub omega_deg: f64,
    /// Translation of the centre point after removing the rotation, pixels.
    pub translation_px: [f64; 2],
    /// Its length l (eq. 10), pixels.
    pub l_px: f64,
}

/// Everything printed for one pair.
#[derive(Debug, Serialize)]
pub struct FlowReport {
    /// The two files.
    pub images: [String; 2],
    /// Width and height, pixels.
    pub size_px: [usize; 2],
    /// Corners found in the first image.
    pub corners: usize,
    /// Of those, tracked into the second image (forward–backward checked).
    pub tracked: usize,
    /// Every corner's track.
    pub tracks: Vec<TrackReport>,
    /// Rigid fit of the tracks in image coordinates (pixels; image x right, y down), the motion of
    /// the image content; `null` when it failed (see `errors`).
    pub pixel_motion: Option<RigidReport>,
    /// Robot motion on the ceiling plane, metres (with `--calibration`).
    pub ceiling_motion: Option<RigidReport>,
    /// The three-ROI estimate; `null` when an ROI had too few tracks.
    pub three_roi: Option<ThreeRoiReport>,
    /// Why an estimate is missing.
    pub errors: Vec<String>,
}

/// Reads an image as 8-bit grey (colour through OpenCV's BT.601 weights).
fn read_gray(path: &Path) -> anyhow::Result<(Vec<u8>, usize, usize)> {
    let img = image::open(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let rgb = img.to_rgb8();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    let mut gray = Vec::new();
    rgb_to_gray(rgb.as_raw(), &mut gray);
    Ok((gray, w, h))
}

/// Runs corners, tracking and the motion fits on one pair.
pub fn flow(first: &Path, second: &Path, opts: &FlowOptions) -> anyhow::Result<FlowReport> {
    let (a, w, h) = read_gray(first)?;
    let (b, w2, h2) = read_gray(second)?;
    anyhow::ensure!(
        (w, h) == (w2, h2),
        "{} is {w2}×{h2} but {} is {w}×{h}: the pair must have one size",
        second.display(),
        first.display()
    );
    let model = calibration(opts, (w, h))?;
    let (va, vb) = (
        GrayView {
            data: &a,
            width: w,
            height: h,
        },
        GrayView {
            data: &b,
            width: w,
            height: h,
        },
    );
    let corners = detect(&va, opts)?;
    let mut pa = Pyramid::new(w, h, opts.lk.levels)?;
    let mut pb = Pyramid::new(w, h, opts.lk.levels)?;
    pa.build(&va)?;
    pb.build(&vb)?;
    let points: Vec<[f32; 2]> = corners.iter().map(|c| [c.x, c.y]).collect();
    let mut tracks = Vec::new();
    LkTracker::new(opts.lk)?.track_checked(&pa, &pb, &points, None, &mut tracks)?;
    let mut report = FlowReport {
        images: [first.display().to_string(), second.display().to_string()],
        size_px: [w, h],
        corners: corners.len(),
        tracked: tracks
            .iter()
            .filter(|t| t.status == TrackStatus::Tracked)
            .count(),
        tracks: track_reports(&corners, &tracks),
        pixel_motion: None,
        ceiling_motion: None,
        three_roi: None,
        errors: Vec::new(),
    };
    let good: Vec<([f32; 2], [f32; 2])> = points
        .iter()
        .zip(&tracks)
        .filter(|(_, t)| t.status == TrackStatus::Tracked)
        .map(|(p, t)| (*p, t.point))
        .collect();
    motions(&mut report, &good, model.as_ref(), (w, h), opts);
    Ok(report)
}

/// The camera model of `--calibration`, which must be for images of `size` (w, h).
fn calibration(opts: &FlowOptions, size: (usize, usize)) -> anyhow::Result<Option<CameraModel>> {
    let Some(p) = &opts.calibration else {
        return Ok(None);
    };
    let m = CameraModel::from_yaml_file(p)
        .map_err(|e| anyhow::anyhow!("calibration {}: {e}", p.display()))?;
    let (w, h) = size;
    anyhow::ensure!(
        (m.width() as usize, m.height() as usize) == (w, h),
        "calibration is for {}×{} but the images are {w}×{h}",
        m.width(),
        m.height()
    );
    Ok(Some(m))
}

/// Each corner and where it was tracked.
fn track_reports(corners: &[Corner], tracks: &[Track]) -> Vec<TrackReport> {
    corners
        .iter()
        .zip(tracks)
        .map(|(c, t)| TrackReport {
            from_px: [c.x, c.y],
            response: c.response,
            to_px: t.point,
            status: format!("{:?}", t.status).to_lowercase(),
            error: t.error,
            fb_px: t.fb_distance_px,
        })
        .collect()
}

fn detect(img: &GrayView, opts: &FlowOptions) -> anyhow::Result<Vec<Corner>> {
    let mut detector = CornerDetector::new(img.width, img.height)?;
    let mut mask = vec![255u8; img.width * img.height];
    let mask = if opts.saturation_dn > 0 {
        texture_mask(img, opts.saturation_dn, 6, &mut mask)?;
        Some(mask.as_slice())
    } else {
        None
    };
    let mut corners = Vec::new();
    detector.detect(img, mask, &opts.harris, &mut corners)?;
    Ok(corners)
}

/// Fills the pixel, ceiling and three-ROI estimates of `report` from the tracked pairs.
fn motions(
    report: &mut FlowReport,
    good: &[([f32; 2], [f32; 2])],
    model: Option<&CameraModel>,
    size: (usize, usize),
    opts: &FlowOptions,
) {
    let px = |p: [f32; 2]| [f64::from(p[0]), f64::from(p[1])];
    let (src, dst): (Vec<[f64; 2]>, Vec<[f64; 2]>) =
        good.iter().map(|(a, b)| (px(*a), px(*b))).unzip();
    let pixel_ransac = RansacParams {
        inlier_threshold_m: 1.0,
        min_sample_separation_m: 10.0,
        min_spread_m: 5.0,
        min_noise_m: 0.1,
        ..RansacParams::default()
    };
    match estimate_motion(&src, &dst, &pixel_ransac) {
        // The content's motion is reported as the point transform, not the robot's.
        Ok(m) => report.pixel_motion = Some(rigid(&m, true)),
        Err(e) => report.errors.push(format!("pixel motion: {e}")),
    }
    let roi = three_roi_motion(
        &src,
        &dst,
        (size.0 as u32, size.1 as u32),
        &ThreeRoiParams::default(),
    );
    match roi {
        Ok(r) => {
            report.three_roi = Some(ThreeRoiReport {
                omega_deg: r.omega_rad.to_degrees(),
                translation_px: r.translation_px,
                l_px: r.l_px,
            })
        }
        Err(e) => report.errors.push(format!("three-ROI: {e}")),
    }
    let Some(model) = model else { return };
    let h = opts.ceiling_height_m;
    // As the visual odometry does: rays far from the vertical are left out (near a fisheye's rim a
    // fraction of a pixel is a long way on the ceiling), and the thresholds follow h and the lens.
    let vo = VoParams::default();
    let min_cos = vo.max_zenith_deg.to_radians().cos();
    let at = |p| ceiling_point_within(model, &opts.mounting, p, h, min_cos);
    let (cs, cd): (Vec<[f64; 2]>, Vec<[f64; 2]>) = good
        .iter()
        .filter_map(|(a, b)| Some((at(*a)?, at(*b)?)))
        .unzip();
    let ransac = ceiling_ransac(&vo, h, focal_px(model));
    match estimate_motion(&cs, &cd, &ransac) {
        Ok(m) => report.ceiling_motion = Some(rigid(&m, false)),
        Err(e) => report.errors.push(format!("ceiling motion: {e}")),
    }
}

fn rigid(m: &MotionEstimate, points: bool) -> RigidReport {
    let (dx, dy, dth) = if points {
        let t = &m.point_transform;
        (t.translation_m[0], t.translation_m[1], t.rotation_rad)
    } else {
        (m.motion.dx_m, m.motion.dy_m, m.motion.dtheta_rad)
    };
    let c = &m.covariance;
    RigidReport {
        dx,
        dy,
        dtheta_deg: dth.to_degrees(),
        inliers: m.inliers.len(),
        rms_residual: m.rms_residual_m,
        covariance: std::array::from_fn(|i| c[(i / 3, i % 3)]),
        quality: format!("{:?}", m.quality),
    }
}
