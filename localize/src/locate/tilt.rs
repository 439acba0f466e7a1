//! Self-calibration of a camera's residual tilt from the robot's own landmark fixes.
//!
//! A camera whose mount (or principal point) is off by a small rotation δ = (δx about the base x
//! axis, δy about y) turns every bearing of a frame by the same δ, in the robot's frame. One frame
//! alone barely tells δ from a shifted pose (the two differ only through the 1/cos² growth of the
//! shift with the LED's angle off the vertical), but a robot that drives sees its landmarks from
//! many places and headings, where δ stays fixed on the robot and any pose error does not.
//!
//! Per frame with a fix, the residuals r_i = R(θ)·b_i(δ) + t − m_i of its identified LEDs (b_i the
//! LED's horizontal base-frame point from the bearing corrected by the current δ and intersected
//! at the LED's mapped height, m_i its mapped position; weights from the bearing σ and the map's
//! survey σ) are linearized in the pose (3), a scale s of the frame's points about the camera (1)
//! and a change Δ of δ (2); pose and scale are eliminated (Schur complement), leaving the frame's
//! information H̃ and gradient g̃ about Δ. The scale is there because a focal-length error scales
//! every bearing's slope about the optical axis: where the frame's LEDs are centred off the
//! camera's vertical (a pitched mount, or a narrow lens whose field is not round), a tilt's
//! 1/cos² growth has a part that is exactly such a scale, so without the scale a focal error of a
//! few ‰ teaches a tilt of a few mrad that is not there. What the scale takes is what a frame
//! cannot tell from a focal error; the tilt is learned from the rest. The robot's
//! rocking turns a whole frame the same way as δ does, so a frame is worth at most the rocking's
//! information, shared by the frames within its correlation time: the frame information is
//! (H̃⁻¹ + Σ_rock)⁻¹ = (I + H̃Σ_rock)⁻¹H̃. Frames count only after the robot moved, so a robot
//! standing under one landmark cannot talk itself into that landmark's survey error. The estimate
//! is the information-weighted mean over a fading memory, with a zero-mean prior; its covariance
//! is the inverse of the summed information.
//!
//! Pure maths: no I/O. Units: metres and radians; frames as in [`crate::locate`].

use nalgebra::{Matrix2, Matrix2x4, Matrix4, Matrix4x2, Rotation3, Vector2, Vector3, Vector4};

use super::bearing::intersection_jacobian;

/// One identified LED of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltSample {
    /// The LED's mapped position (map frame), metres.
    pub map: Vector3<f64>,
    /// Its bearing (unit, base frame), already corrected by the tilt in use.
    pub bearing: Vector3<f64>,
    /// The bearing's 1-σ angular error, radians.
    pub sigma_rad: f64,
}

/// How the tilt is learned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltParams {
    /// σ of the prior on each tilt axis, radians (the estimate starts at 0). Default 0.01 (0.57°).
    pub prior_sigma_rad: f64,
    /// σ of an LED's mapped position per axis, metres. Default 0.002.
    pub survey_sigma_m: f64,
    /// σ of the robot's rocking per axis, radians. Default 0.
    pub rocking_sigma_rad: f64,
    /// Frames one rocking tilt is shared by (≥ 1). Default 1.
    pub rocking_frames: f64,
    /// A frame counts when the robot moved this far since the last counted one, metres. Default 0.05.
    pub min_move_m: f64,
    /// ... or turned this much, radians. Default 0.05.
    pub min_turn_rad: f64,
    /// Counted frames the memory spans: each new one fades the old information by 1 − 1/this.
    /// Default 2000.
    pub memory_frames: f64,
}

impl Default for TiltParams {
    fn default() -> Self {
        Self {
            prior_sigma_rad: 0.01,
            survey_sigma_m: 0.002,
            rocking_sigma_rad: 0.0,
            rocking_frames: 1.0,
            min_move_m: 0.05,
            min_turn_rad: 0.05,
            memory_frames: 2000.0,
        }
    }
}

/// The learned tilt and what it rests on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltEstimate {
    /// The correction (about base x, about base y), radians: bearings are turned by it.
    pub tilt_rad: Vector2<f64>,
    /// Its covariance, rad².
    pub cov: Matrix2<f64>,
    /// Frames counted (before fading).
    pub frames: u64,
}

/// What [`TiltCalibration`] has learned, as plain numbers to store and restore.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TiltState {
    /// Summed information, `[xx, xy, yy]`, rad⁻².
    pub info: [f64; 3],
    /// Summed information-weighted tilt, rad⁻¹.
    pub weighted: [f64; 2],
    /// Frames counted.
    pub frames: u64,
    /// Pose of the last counted frame (x m, y m, θ rad).
    pub last_pose: Option<[f64; 3]>,
    /// The camera mount the tilt was learned with: offset x, y, z (m), roll, pitch, yaw (rad);
    /// `None` when not known (states stored before it was kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mount: Option<[f64; 6]>,
}

/// The running self-calibration of one robot's camera.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TiltCalibration {
    /// Summed frame information about the tilt, rad⁻².
    info: Matrix2<f64>,
    /// Summed information-weighted tilt, rad⁻¹.
    weighted: Vector2<f64>,
    frames: u64,
    /// The pose of the last counted frame (x m, y m, θ rad).
    last_pose: Option<Vector3<f64>>,
}

/// The rotation of the tilt correction `tilt_rad` (about base x, then y), radians.
pub fn rotation(tilt_rad: &Vector2<f64>) -> Rotation3<f64> {
    Rotation3::from_euler_angles(tilt_rad.x, tilt_rad.y, 0.0)
}

/// Turns `bearing` (base frame) by the tilt correction `tilt_rad` (about x, then y), radians.
pub fn corrected(bearing: &Vector3<f64>, tilt_rad: &Vector2<f64>) -> Vector3<f64> {
    rotation(tilt_rad) * bearing
}

/// A tilt (rad) and its covariance (rad²) in degrees: (roll, pitch) and their 1-σ.
pub fn degrees(tilt_rad: &Vector2<f64>, cov: &Matrix2<f64>) -> ([f64; 2], [f64; 2]) {
    (
        [tilt_rad.x.to_degrees(), tilt_rad.y.to_degrees()],
        [0, 1].map(|i| cov[(i, i)].max(0.0).sqrt().to_degrees()),
    )
}

impl TiltCalibration {
    /// What it has learned, to store.
    pub fn state(&self) -> TiltState {
        TiltState {
            info: [self.info[(0, 0)], self.info[(0, 1)], self.info[(1, 1)]],
            weighted: [self.weighted.x, self.weighted.y],
            frames: self.frames,
            last_pose: self.last_pose.map(|p| [p.x, p.y, p.z]),
            mount: None,
        }
    }

    /// The calibration that had learned `s`; `None` when `s` is not finite or its information
    /// is not positive semi-definite (a damaged row).
    pub fn from_state(s: &TiltState) -> Option<Self> {
        let [xx, xy, yy] = s.info;
        let finite = s.info.iter().chain(&s.weighted).all(|v| v.is_finite())
            && s.last_pose.is_none_or(|p| p.iter().all(|v| v.is_finite()));
        if !finite || xx < 0.0 || yy < 0.0 || xx * yy < xy * xy {
            return None;
        }
        Some(Self {
            info: Matrix2::new(xx, xy, xy, yy),
            weighted: Vector2::new(s.weighted[0], s.weighted[1]),
            frames: s.frames,
            last_pose: s.last_pose.map(Vector3::from),
        })
    }

    /// The current estimate under `params`' prior.
    pub fn estimate(&self, params: &TiltParams) -> TiltEstimate {
        let prior = Matrix2::identity() / params.prior_sigma_rad.powi(2);
        let cov = (self.info + prior)
            .try_inverse()
            .unwrap_or_else(|| Matrix2::identity() * params.prior_sigma_rad.powi(2));
        TiltEstimate {
            tilt_rad: cov * self.weighted,
            cov,
            frames: self.frames,
        }
    }

    /// Counts one frame fixed at `pose` (x m, y m, θ rad) from the camera at `camera` (base frame,
    /// m) with its identified LEDs, whose bearings were corrected by `applied` (rad). Returns
    /// whether it counted (the robot moved since the last counted frame and the frame informs).
    pub fn add_frame(
        &mut self,
        pose: &Vector3<f64>,
        camera: &Vector3<f64>,
        samples: &[TiltSample],
        applied: &Vector2<f64>,
        params: &TiltParams,
    ) -> bool {
        if let Some(last) = self.last_pose {
            let moved = (pose.xy() - last.xy()).norm() >= params.min_move_m
                || asterism_model::wrap_angle(pose.z - last.z).abs() >= params.min_turn_rad;
            if !moved {
                return false;
            }
        }
        let Some((h, g)) = frame_information(pose, camera, samples, params.survey_sigma_m) else {
            return false;
        };
        let rock = Matrix2::identity() * params.rocking_sigma_rad.powi(2) * params.rocking_frames;
        let Some(shrink) = (Matrix2::identity() + h * rock).try_inverse() else {
            return false;
        };
        let fade = 1.0 - 1.0 / params.memory_frames.max(1.0);
        let info = shrink * h;
        self.info = self.info * fade + info;
        self.weighted = self.weighted * fade + info * applied + shrink * g;
        self.frames += 1;
        self.last_pose = Some(*pose);
        true
    }
}

/// One frame's information H̃ (rad⁻²) and gradient g̃ about a change of the tilt, with the pose
/// and the scale of the frame about the camera eliminated; `None` when fewer than three LEDs can
/// be used (two fix the pose and scale and leave nothing about the tilt) or that block is
/// singular.
pub(crate) fn frame_information(
    pose: &Vector3<f64>,
    camera: &Vector3<f64>,
    samples: &[TiltSample],
    survey_sigma_m: f64,
) -> Option<(Matrix2<f64>, Vector2<f64>)> {
    let (s, c) = pose.z.sin_cos();
    let rot = Matrix2::new(c, -s, s, c);
    let rot_d = Matrix2::new(-s, -c, c, -s);
    let (mut hpp, mut hpd, mut hdd) = (Matrix4::zeros(), Matrix4x2::zeros(), Matrix2::zeros());
    let (mut gp, mut gd) = (Vector4::zeros(), Vector2::zeros());
    let mut used = 0;
    for smp in samples {
        let u = smp.bearing;
        let d = smp.map.z - camera.z;
        if d < 0.1 || u.z < 0.1 || !smp.sigma_rad.is_finite() || smp.sigma_rad <= 0.0 {
            continue;
        }
        let (a, b) = (u.x / u.z, u.y / u.z);
        let base = camera.xy() + Vector2::new(a, b) * d;
        let r = rot * base + pose.xy() - smp.map.xy();
        let k = (smp.sigma_rad * d / u.z).powi(2);
        let bearing_cov = Matrix2::new(1.0 + a * a, a * b, a * b, 1.0 + b * b) * k;
        let cov =
            rot * bearing_cov * rot.transpose() + Matrix2::identity() * survey_sigma_m.powi(2);
        let w = cov.try_inverse()?;
        // Pose (x, y, θ) and the scale of the point about the camera.
        let mut jp = Matrix2x4::zeros();
        jp.fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&Matrix2::identity());
        jp.set_column(2, &(rot_d * base));
        jp.set_column(3, &(rot * (base - camera.xy())));
        // ∂(R_δ u)/∂δ at δ = 0: e_x × u and e_y × u.
        let du = nalgebra::Matrix3x2::new(0.0, u.z, -u.z, 0.0, u.y, -u.x);
        let jd = rot * intersection_jacobian(&u, d) * du;
        hpp += jp.transpose() * w * jp;
        hpd += jp.transpose() * w * jd;
        hdd += jd.transpose() * w * jd;
        gp -= jp.transpose() * w * r;
        gd -= jd.transpose() * w * r;
        used += 1;
    }
    if used < 3 {
        return None;
    }
    let hpp_inv = hpp.try_inverse()?;
    let h = hdd - hpd.transpose() * hpp_inv * hpd;
    let g = gd - hpd.transpose() * hpp_inv * gp;
    Some(((h + h.transpose()) * 0.5, g))
}

#[cfg(test)]
mod mount_tests;
#[cfg(test)]
mod tests;
