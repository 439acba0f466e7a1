//! Wheel odometry with systematic and random errors, and a covariance that reflects them.
//!
//! Each controller step the true body motion (ds, dθ) is turned into what the wheels really did:
//! the unseen load yaw is removed (`dθ_w = dθ − β·|ds|`), the ground distance of each wheel follows from
//! the *true* track `b(1 + e_b)`, slip adds `σ·√|g|·N(0,1)` per wheel, and the wheel turns by
//! `g / (r(1 + e_w))`. Encoders count ticks of the cumulative angle; odometry integrates the tick
//! differences with the *nominal* radius and track along exact arcs, in the odometry frame (the start
//! pose is the origin), once per controller step.
//!
//! Covariance = random part + systematic allowance:
//! - random: per step `P ← F P Fᵀ + G diag(σ²|s_L|, σ²|s_R|) Gᵀ` (slip variance grows with distance);
//! - systematic: the sensitivity `J = ∂pose/∂(e_L, e_R, e_b, β)` is propagated exactly
//!   (`J ← F J + B D`) and `P_sys = J diag(σ_r², σ_r², σ_b², σ_β²) Jᵀ` with the `[odometry.allowance]`
//!   σs, so it grows with distance as systematic errors do. Encoder quantization (≤ 1 tick at the end of
//!   the run, ≈ 0.5 mm by default) is not included.

use super::noise::gaussian;
use super::scenario::{Odometry, Robot};
use asterism_model::Pose2;
use nalgebra::{Matrix2, Matrix3, Matrix3x2, SMatrix, Vector4};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

/// Cumulative odometry at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryReading {
    /// Pose in the odometry frame (starts at the origin, θ = 0).
    pub pose: Pose2,
    /// Covariance of (x, y, θ) (m², m·rad, rad²), row-major, random part plus systematic allowance.
    pub covariance: Matrix3<f64>,
    /// Total distance the odometry believes it travelled (m), always increasing.
    pub distance_m: f64,
}

/// Wheel encoders plus the odometry integrator.
#[derive(Debug, Clone)]
pub struct WheelOdometry {
    radius: f64,
    track: f64,
    true_radius: [f64; 2],
    true_track: f64,
    cfg: Odometry,
    /// Cumulative true wheel angle (rad), left and right.
    angle: [f64; 2],
    /// Angle the encoder reported at the last update (rad).
    reported: [f64; 2],
    pose: Pose2,
    p_random: Matrix3<f64>,
    sensitivity: SMatrix<f64, 3, 4>,
    distance: f64,
    rng: ChaCha8Rng,
}

impl WheelOdometry {
    /// Odometry for `robot`'s nominal wheels with the errors in `cfg`; `seed` drives the slip noise.
    pub fn new(robot: &Robot, cfg: &Odometry, seed: u64) -> Self {
        let r = robot.wheel_radius_m;
        Self {
            radius: r,
            track: robot.track_m,
            true_radius: [
                r * (1.0 + cfg.left_radius_error),
                r * (1.0 + cfg.right_radius_error),
            ],
            true_track: robot.track_m * (1.0 + cfg.track_error),
            cfg: cfg.clone(),
            angle: [0.0; 2],
            reported: [0.0; 2],
            pose: Pose2::default(),
            p_random: Matrix3::zeros(),
            sensitivity: SMatrix::zeros(),
            distance: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Feeds one step of true body motion: arc length `ds` (m) and heading change `dtheta` (rad).
    pub fn update(&mut self, ds: f64, dtheta: f64) {
        let dth_wheels = dtheta - self.cfg.load_yaw_bias_rad_per_m * ds.abs();
        let half = 0.5 * dth_wheels * self.true_track;
        let ground = [ds - half, ds + half];
        for (w, g) in ground.into_iter().enumerate() {
            let slip = if self.cfg.slip_sigma_m_per_sqrt_m > 0.0 && g != 0.0 {
                self.cfg.slip_sigma_m_per_sqrt_m * g.abs().sqrt() * gaussian(&mut self.rng)
            } else {
                0.0
            };
            self.angle[w] += (g + slip) / self.true_radius[w];
        }
        let seen = [self.encoder(0), self.encoder(1)];
        let s = [
            self.radius * (seen[0] - self.reported[0]),
            self.radius * (seen[1] - self.reported[1]),
        ];
        self.reported = seen;
        self.integrate(s[0], s[1]);
    }

    /// The encoder's reading of wheel `w`'s cumulative angle (rad), quantized to ticks.
    fn encoder(&self, w: usize) -> f64 {
        match self.cfg.ticks_per_rev {
            0 => self.angle[w],
            n => {
                let per_tick = TAU / n as f64;
                (self.angle[w] / per_tick).floor() * per_tick
            }
        }
    }

    /// Integrates measured wheel distances `sl`, `sr` (m) and propagates both covariance parts.
    fn integrate(&mut self, sl: f64, sr: f64) {
        let ds = 0.5 * (sl + sr);
        let dth = (sr - sl) / self.track;
        let phi = self.pose.theta + 0.5 * dth;
        let (sin, cos) = phi.sin_cos();
        // F = ∂f/∂(x, y, θ) of the mid-point motion model
        let f = Matrix3::new(1.0, 0.0, -ds * sin, 0.0, 1.0, ds * cos, 0.0, 0.0, 1.0);
        // B = ∂f/∂(Δs, Δθ)
        let b = Matrix3x2::new(cos, -0.5 * ds * sin, sin, 0.5 * ds * cos, 0.0, 1.0);
        // W = ∂(Δs, Δθ)/∂(s_L, s_R)
        let w = Matrix2::new(0.5, 0.5, -1.0 / self.track, 1.0 / self.track);
        let g = b * w;
        let sigma2 = self.cfg.slip_sigma_m_per_sqrt_m.powi(2);
        let q = Matrix2::new(sigma2 * sl.abs(), 0.0, 0.0, sigma2 * sr.abs());
        // P ← F P Fᵀ + G Q Gᵀ
        self.p_random = f * self.p_random * f.transpose() + g * q * g.transpose();
        // D = ∂(Δs, Δθ)/∂(e_L, e_R, e_b, β)
        #[rustfmt::skip]
        let d = SMatrix::<f64, 2, 4>::new(
            0.5 * sl,         0.5 * sr,        0.0,  0.0,
            -sl / self.track, sr / self.track, -dth, ds.abs(),
        );
        // J ← F J + B D
        self.sensitivity = f * self.sensitivity + b * d;
        self.pose = self.pose.advance(ds, dth);
        self.distance += ds.abs();
    }

    /// The cumulative reading now.
    pub fn reading(&self) -> OdometryReading {
        let a = &self.cfg.allowance;
        let s = Vector4::new(
            a.radius_sigma.powi(2),
            a.radius_sigma.powi(2),
            a.track_sigma.powi(2),
            a.yaw_bias_sigma_rad_per_m.powi(2),
        );
        let j = &self.sensitivity;
        let p_sys = j * SMatrix::<f64, 4, 4>::from_diagonal(&s) * j.transpose();
        let mut covariance = self.p_random + p_sys;
        // symmetrise: the two products are symmetric only up to rounding
        covariance = 0.5 * (covariance + covariance.transpose());
        OdometryReading {
            pose: self.pose,
            covariance,
            distance_m: self.distance,
        }
    }
}

#[cfg(test)]
mod tests;
