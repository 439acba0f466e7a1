//! Ceiling visual odometry: corners tracked from frame to frame, their motion on the ceiling plane,
//! and a cumulative pose with its covariance (the optical-flow paper, Rusdinar & Kim 2013, §2–3).
//!
//! One [`VisualOdometry::step`] per frame:
//! 1. The grey frame's pyramid is built once ([`Pyramid`]); saturated pixels (LEDs, lamps) and their
//!    surroundings are masked out of corner detection ([`texture_mask`]): they are not ceiling texture,
//!    and they flash or flicker.
//! 2. The previous frame's corners are tracked by pyramidal Lucas–Kanade with a forward–backward check
//!    ([`LkTracker::track_checked`]).
//! 3. Each tracked pair is undistorted through the camera model, turned into a base-frame bearing by the
//!    mounting and intersected with the ceiling plane `h` above the camera, giving metric points in the
//!    robot frame before and after the step. Their rigid motion, fitted robustly (RANSAC, then least
//!    squares on the inliers: [`estimate_motion`]), is the robot's motion in the previous robot frame,
//!    with a covariance from the residuals. `h` comes from the identified landmarks when the server
//!    reports them ([`VisualOdometry::set_ceiling_height`]), from the configuration otherwise.
//! 4. The motion is composed onto the cumulative pose. A step that cannot be measured (too few tracks,
//!    too few inliers, a textureless or changing ceiling) is *degraded*: the pose is carried on at the
//!    last measured velocity, with a variance as large as the robot's top speed allows, so a filter
//!    leans on its other sources instead of believing it.
//! 5. Corners are detected again when the tracks thin out, away from the surviving ones.
//!
//! The cumulative covariance is propagated with the Jacobian of the composition, which is the one
//! the server's filter uses to recover each increment's noise (`F` of eq. 17 with the whole
//! displacement `d`, forward and sideways), so what the server subtracts is exactly the step
//! noise added here.

use nalgebra::{Matrix2, Matrix3, Rotation2, Vector2, Vector3};

use super::corners::{Corner, CornerDetector, GrayView, HarrisParams, texture_mask};
use super::flow::{LkParams, LkTracker, Pyramid, Track, TrackStatus};
use super::motion::{MotionEstimate, MotionQuality, RansacParams, estimate_motion};
use crate::vision::VisionError;
use crate::vision::camera::{CameraModel, Projection};
use asterism_model::{CameraMount, Pose2};

mod params;

pub use params::VoParams;

/// Smallest distance between the two points of a RANSAC sample, in ceiling heights.
const MIN_SAMPLE_SEPARATION: f64 = 0.02;
/// Smallest narrow-axis spread of the inliers, in ceiling heights.
const MIN_SPREAD: f64 = 0.008;

/// The focal length of `model` in pixels (the mean of fx and fy): the pixels per radian near the
/// optical axis.
pub fn focal_px(model: &CameraModel) -> f64 {
    let k = model.k();
    0.5 * (k[(0, 0)] + k[(1, 1)])
}

/// The rigid fit's settings on the ceiling plane `height_m` above the camera. Every threshold
/// scales with the height, and the pixel ones with the lens: a pixel spans about `h / f` metres
/// there. So the same image evidence is accepted or refused whatever the height and the lens,
/// and the metric scale enters only through the points themselves.
pub fn ceiling_ransac(params: &VoParams, height_m: f64, focal_px: f64) -> RansacParams {
    let m_per_px = height_m / focal_px;
    RansacParams {
        inlier_threshold_m: params.inlier_threshold_px * m_per_px,
        min_inliers: params.min_inliers,
        min_sample_separation_m: MIN_SAMPLE_SEPARATION * height_m,
        min_spread_m: MIN_SPREAD * height_m,
        min_noise_m: params.min_point_sigma_px * m_per_px,
        ..RansacParams::default()
    }
}

/// Covariance factor of a rigid fit with a weakness (see [`MotionQuality`]).
pub const WEAK_FIT_INFLATION: f64 = 4.0;

/// A cumulative visual-odometry pose: (x m, y m, θ rad) in the VO's own frame, which starts at the
/// origin at the first frame, and its covariance (m², m·rad, rad²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoPose {
    /// Position and heading.
    pub pose: Pose2,
    /// Cumulative covariance over (x, y, θ).
    pub cov: Matrix3<f64>,
}

/// How one step went.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VoStats {
    /// Points tracked from the previous frame (after the forward–backward check).
    pub tracked: usize,
    /// Of those, inliers of the rigid fit.
    pub inliers: usize,
    /// RMS residual of the inliers on the ceiling plane, m.
    pub rms_residual_m: f64,
    /// Ceiling height used, m.
    pub ceiling_height_m: f64,
    /// True when the step was not measured and the pose was carried with inflated covariance.
    pub degraded: bool,
    /// Why the step was degraded, for logs.
    pub reason: Option<&'static str>,
}

/// The robot's motion over one step, in the previous robot frame, and its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// (dx m, dy m, dθ rad).
    pub delta: Vector3<f64>,
    /// Covariance of `delta`.
    pub cov: Matrix3<f64>,
}

/// The visual odometry of one camera; buffers are allocated once for its image size.
pub struct VisualOdometry {
    params: VoParams,
    model: CameraModel,
    mounting: CameraMount,
    detector: CornerDetector,
    tracker: LkTracker,
    pyramids: [Pyramid; 2],
    /// Which of `pyramids` holds the previous frame.
    prev: usize,
    has_prev: bool,
    mask: Vec<u8>,
    points: Vec<[f32; 2]>,
    /// Each point's image motion over the last step, px: the next step's initial guess, so
    /// Lucas–Kanade converges around the motion instead of creeping up to it from zero (which
    /// would stop `epsilon_px` short, always on the same side).
    flows: Vec<[f32; 2]>,
    guesses: Vec<[f32; 2]>,
    kept_flows: Vec<[f32; 2]>,
    tracks: Vec<Track>,
    corners: Vec<Corner>,
    src: Vec<[f64; 2]>,
    dst: Vec<[f64; 2]>,
    kept: Vec<[f32; 2]>,
    pose: VoPose,
    last_t_s: Option<f64>,
    /// Last measured velocity in the robot frame: (vx m/s, vy m/s, ω rad/s).
    velocity: Vector3<f64>,
    landmark_height: Option<(f64, f64)>,
}

impl VisualOdometry {
    /// Visual odometry for frames of `model`'s size seen through `mounting`; `params` are checked.
    pub fn new(
        model: CameraModel,
        mounting: CameraMount,
        params: VoParams,
    ) -> Result<Self, VisionError> {
        params.validate()?;
        let (w, h) = (model.width() as usize, model.height() as usize);
        let lk = LkParams::default();
        Ok(Self {
            params,
            detector: CornerDetector::new(w, h)?,
            tracker: LkTracker::new(lk)?,
            pyramids: [
                Pyramid::new(w, h, lk.levels)?,
                Pyramid::new(w, h, lk.levels)?,
            ],
            model,
            mounting,
            prev: 0,
            has_prev: false,
            mask: vec![255; w * h],
            points: Vec::with_capacity(params.max_tracks),
            flows: Vec::with_capacity(params.max_tracks),
            guesses: Vec::with_capacity(params.max_tracks),
            kept_flows: Vec::with_capacity(params.max_tracks),
            tracks: Vec::with_capacity(params.max_tracks),
            corners: Vec::with_capacity(params.max_tracks),
            src: Vec::with_capacity(params.max_tracks),
            dst: Vec::with_capacity(params.max_tracks),
            kept: Vec::with_capacity(params.max_tracks),
            pose: VoPose {
                pose: Pose2::default(),
                cov: Matrix3::zeros(),
            },
            last_t_s: None,
            velocity: Vector3::zeros(),
            landmark_height: None,
        })
    }

    /// The cumulative pose after the last step.
    pub fn pose(&self) -> VoPose {
        self.pose
    }

    /// The settings.
    pub fn params(&self) -> &VoParams {
        &self.params
    }

    /// The corners currently tracked, pixels (for inspection).
    pub fn points(&self) -> &[[f32; 2]] {
        &self.points
    }

    /// Records a ceiling height above the camera (m) measured from identified landmarks at `t_s`.
    /// Non-positive or non-finite heights are ignored.
    pub fn set_ceiling_height(&mut self, height_m: f64, t_s: f64) {
        if height_m.is_finite() && height_m > 0.0 {
            self.landmark_height = Some((height_m, t_s));
        }
    }

    /// The ceiling height above the camera at `t_s`: the landmarks' while fresh, else the configured.
    pub fn ceiling_height(&self, t_s: f64) -> f64 {
        match self.landmark_height {
            Some((h, t)) if (t_s - t).abs() <= self.params.ceiling_height_max_age_s => h,
            _ => self.params.ceiling_height_m,
        }
    }
}

impl VisualOdometry {
    /// One frame (8-bit grey, the camera's size) exposed at `t_s` (s, any monotonic clock): tracks the
    /// ceiling, updates the cumulative pose and returns how the step went. The first frame only
    /// detects corners.
    pub fn step(&mut self, gray: &GrayView, t_s: f64) -> Result<VoStats, VisionError> {
        let (w, h) = (self.model.width() as usize, self.model.height() as usize);
        if gray.width != w || gray.height != h || gray.data.len() != w * h {
            return Err(VisionError::FrameSize {
                name: "gray",
                expected: w * h,
                got: gray.data.len(),
                width: w as u32,
                height: h as u32,
                channels: 1,
            });
        }
        let cur = 1 - self.prev;
        self.pyramids[cur].build(gray)?;
        if self.params.saturation_dn > 0 {
            texture_mask(
                gray,
                self.params.saturation_dn,
                self.params.mask_margin_px,
                &mut self.mask,
            )?;
        } else {
            self.mask.fill(255);
        }
        let height = self.ceiling_height(t_s);
        let dt = self.last_t_s.map(|t0| t_s - t0);
        let mut stats = VoStats {
            ceiling_height_m: height,
            ..VoStats::default()
        };
        if self.has_prev
            && let Some(dt) = dt.filter(|d| *d > 0.0)
        {
            let step = self.measure(cur, height, &mut stats);
            let step = match step {
                Some(s) => {
                    self.velocity = s.delta / dt;
                    s
                }
                None => self.degraded_step(dt),
            };
            self.compose(&step);
        } else {
            self.points.clear();
            self.flows.clear();
        }
        self.refill(gray)?;
        self.prev = cur;
        self.has_prev = true;
        self.last_t_s = Some(t_s);
        Ok(stats)
    }

    /// Tracks the previous corners into pyramid `cur` and fits their motion; `None` (with the reason
    /// in `stats`) when the step cannot be measured.
    fn measure(&mut self, cur: usize, height: f64, stats: &mut VoStats) -> Option<Step> {
        let (prev, next) = (&self.pyramids[self.prev], &self.pyramids[cur]);
        self.guesses.clear();
        self.guesses.extend(
            self.points
                .iter()
                .zip(&self.flows)
                .map(|(p, f)| [p[0] + f[0], p[1] + f[1]]),
        );
        if self
            .tracker
            .track_checked(
                prev,
                next,
                &self.points,
                Some(&self.guesses),
                &mut self.tracks,
            )
            .is_err()
        {
            return self.fail(stats, "tracking failed");
        }
        self.src.clear();
        self.dst.clear();
        self.kept.clear();
        self.kept_flows.clear();
        let min_cos = self.params.max_zenith_deg.to_radians().cos();
        for (p, t) in self.points.iter().zip(&self.tracks) {
            if t.status != TrackStatus::Tracked {
                continue;
            }
            let at = |q| ceiling_point_within(&self.model, &self.mounting, q, height, min_cos);
            let (Some(a), Some(b)) = (at(*p), at(t.point)) else {
                continue;
            };
            self.src.push(a);
            self.dst.push(b);
            self.kept.push(t.point);
            self.kept_flows.push([t.point[0] - p[0], t.point[1] - p[1]]);
        }
        stats.tracked = self.kept.len();
        std::mem::swap(&mut self.points, &mut self.kept);
        std::mem::swap(&mut self.flows, &mut self.kept_flows);
        if stats.tracked < self.params.min_inliers {
            return self.fail(stats, "too few tracks");
        }
        let ransac = ceiling_ransac(&self.params, height, focal_px(&self.model));
        match estimate_motion(&self.src, &self.dst, &ransac) {
            Ok(m) => Some(self.accept(&m, stats)),
            Err(e) => {
                tracing::debug!(error = %e, "visual odometry step not measured");
                self.fail(stats, "rigid fit failed")
            }
        }
    }

    /// A measured step; a fit with a weakness ([`MotionQuality`] other than `Good`: few inliers, a
    /// low inlier ratio, a high residual, a narrow spread) keeps its motion with its covariance
    /// multiplied by [`WEAK_FIT_INFLATION`].
    fn accept(&self, m: &MotionEstimate, stats: &mut VoStats) -> Step {
        stats.inliers = m.inliers.len();
        stats.rms_residual_m = m.rms_residual_m;
        let inflation = if m.quality == MotionQuality::Good {
            1.0
        } else {
            WEAK_FIT_INFLATION
        };
        let delta = m.motion.to_vector();
        let (d, turn) = (delta.xy().norm(), delta.z.abs());
        let p = &self.params;
        let allowance = Vector3::new(
            p.var_xy_per_m * d,
            p.var_xy_per_m * d,
            p.var_theta_per_m * d + p.var_theta_per_rad * turn,
        );
        Step {
            delta,
            cov: m.covariance * inflation + Matrix3::from_diagonal(&allowance),
        }
    }

    fn fail(&self, stats: &mut VoStats, reason: &'static str) -> Option<Step> {
        stats.degraded = true;
        stats.reason = Some(reason);
        None
    }

    /// The step carried at the last measured velocity, with a one-sigma uncertainty of the robot's
    /// top speed (and turn rate) over `dt` in every direction.
    fn degraded_step(&mut self, dt: f64) -> Step {
        let sigma_xy = self.params.max_speed_m_s * dt;
        let sigma_th = self.params.max_turn_rate_rad_s * dt;
        Step {
            delta: self.velocity * dt,
            cov: Matrix3::from_diagonal(&Vector3::new(
                sigma_xy * sigma_xy,
                sigma_xy * sigma_xy,
                sigma_th * sigma_th,
            )),
        }
    }

    /// Composes `step` (previous robot frame) onto the cumulative pose.
    fn compose(&mut self, step: &Step) {
        let VoPose { pose, cov } = self.pose;
        let theta = pose.theta;
        let r = Rotation2::new(theta);
        let d = r * Vector2::new(step.delta.x, step.delta.y);
        // F = ∂(pose ⊕ step)/∂pose: the displacement d turns with θ
        #[rustfmt::skip]
        let f = Matrix3::new(
            1.0, 0.0, -d.y,
            0.0, 1.0, d.x,
            0.0, 0.0, 1.0,
        );
        // G rotates the step's (dx, dy) into the odometry frame
        let mut g = Matrix3::identity();
        g.fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&Matrix2::from(*r.matrix()));
        self.pose = VoPose {
            pose: Pose2::new(pose.x + d.x, pose.y + d.y, theta + step.delta.z),
            // Σ_c = F Σ_p Fᵀ + G Q Gᵀ
            cov: f * cov * f.transpose() + g * step.cov * g.transpose(),
        };
    }

    /// Detects new corners away from the surviving tracks when they are fewer than
    /// `params.redetect_below`, up to `params.max_tracks` in all.
    fn refill(&mut self, gray: &GrayView) -> Result<(), VisionError> {
        if self.points.len() >= self.params.redetect_below {
            return Ok(());
        }
        let w = gray.width;
        let r = self.params.min_corner_distance_px.ceil() as isize;
        for p in &self.points {
            let (cx, cy) = (p[0].round() as isize, p[1].round() as isize);
            for y in (cy - r).max(0)..(cy + r + 1).min(gray.height as isize) {
                let row = &mut self.mask[y as usize * w..(y as usize + 1) * w];
                let (x0, x1) = (
                    (cx - r).max(0) as usize,
                    (cx + r + 1).min(w as isize) as usize,
                );
                if x0 < x1 {
                    row[x0..x1].fill(0);
                }
            }
        }
        let harris = HarrisParams {
            k: self.params.harris_k,
            min_distance_px: self.params.min_corner_distance_px,
            max_corners: self.params.max_tracks.saturating_sub(self.points.len()),
            ..HarrisParams::default()
        };
        self.detector
            .detect(gray, Some(&self.mask), &harris, &mut self.corners)?;
        let guess = median_flow(&self.flows);
        self.points.extend(self.corners.iter().map(|c| [c.x, c.y]));
        self.flows.resize(self.points.len(), guess);
        Ok(())
    }
}

/// The ceiling point (m, robot base frame, horizontal) seen at `pixel`, for a ceiling plane `height_m`
/// above the optical centre; `None` where the lens model cannot be inverted or the ray does not rise.
pub fn ceiling_point(
    model: &CameraModel,
    mounting: &CameraMount,
    pixel: [f32; 2],
    height_m: f64,
) -> Option<[f64; 2]> {
    ceiling_point_within(model, mounting, pixel, height_m, 1e-3)
}

/// [`ceiling_point`] for rays whose vertical component is at least `min_cos` (the cosine of the
/// largest zenith angle).
pub fn ceiling_point_within(
    model: &CameraModel,
    mounting: &CameraMount,
    pixel: [f32; 2],
    height_m: f64,
    min_cos: f64,
) -> Option<[f64; 2]> {
    let ray = model.unproject(&Vector2::new(f64::from(pixel[0]), f64::from(pixel[1])))?;
    let b = mounting.bearing(&ray);
    if b.z < min_cos {
        return None;
    }
    let t = height_m / b.z;
    Some([mounting.offset_m.x + t * b.x, mounting.offset_m.y + t * b.y])
}

/// Component-wise median of `flows` (px); zero without any.
fn median_flow(flows: &[[f32; 2]]) -> [f32; 2] {
    if flows.is_empty() {
        return [0.0, 0.0];
    }
    let mut xs: Vec<f32> = flows.iter().map(|f| f[0]).collect();
    let mut ys: Vec<f32> = flows.iter().map(|f| f[1]).collect();
    xs.sort_by(f32::total_cmp);
    ys.sort_by(f32::total_cmp);
    [xs[xs.len() / 2], ys[ys.len() / 2]]
}

#[cfg(test)]
mod tests;
