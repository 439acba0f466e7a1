//! `[imu]`: an inertial unit on the robot's body that measures its rocking, for the edge's tilt
//! compensation (`crate::agent::imu`). Absent: no IMU.

use serde::Deserialize;

use super::{ScenarioError, invalid};

/// `[imu]`: the IMU's sample rate and its errors.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Imu {
    /// Readings per second. Default 100.
    pub rate_hz: f64,
    /// White noise of each reading, per axis, rad. Default 0.0003 (0.017°): a MEMS unit's fused
    /// attitude.
    pub noise_sigma_rad: f64,
    /// Constant roll and pitch bias, rad. Default `[0.0002, -0.0002]`.
    pub bias_rad: [f64; 2],
    /// How much older than the exposure the newest reading available at it is, s (filtering and
    /// transport). Default 0.005.
    pub latency_s: f64,
}

impl Default for Imu {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            noise_sigma_rad: 0.0003,
            bias_rad: [0.0002, -0.0002],
            latency_s: 0.005,
        }
    }
}

impl Imu {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        let checks = [
            ("imu.rate_hz", self.rate_hz, 1.0, 2000.0),
            ("imu.noise_sigma_rad", self.noise_sigma_rad, 0.0, 0.05),
            ("imu.bias_rad", self.bias_rad[0], -0.05, 0.05),
            ("imu.bias_rad", self.bias_rad[1], -0.05, 0.05),
            ("imu.latency_s", self.latency_s, 0.0, 0.5),
        ];
        for (field, v, lo, hi) in checks {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(invalid(field, &format!("must be in [{lo}, {hi}]")));
            }
        }
        Ok(())
    }

    /// The tilt error left after compensation, per axis, rad (what a robot with this IMU declares
    /// as its rocking): the noise, the bias and how far a rocking of `rocking_sigma_rad` with
    /// correlation time `tau_s` moves over the reading's age (the latency plus half a sample
    /// period on average; `2 σ² Δt / τ` for the Gauss–Markov rocking).
    pub fn residual_sigma_rad(&self, rocking_sigma_rad: f64, tau_s: f64) -> f64 {
        let age = self.latency_s + 0.5 / self.rate_hz;
        let drift2 = 2.0 * rocking_sigma_rad.powi(2) * (age / tau_s.max(1e-6)).min(1.0);
        let bias2 = (self.bias_rad[0].powi(2) + self.bias_rad[1].powi(2)) / 2.0;
        (self.noise_sigma_rad.powi(2) + bias2 + drift2).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_residual_adds_noise_bias_and_the_rocking_over_the_readings_age() {
        let imu = Imu {
            rate_hz: 100.0,
            noise_sigma_rad: 0.0003,
            bias_rad: [0.0004, 0.0],
            latency_s: 0.005,
        };
        // age 0.005 + 0.005 = 0.01 s; 2 · 0.002² · 0.01 / 0.5 = 1.6e-7; bias² / 2 = 8e-8; noise² 9e-8
        let want = (9e-8f64 + 8e-8 + 1.6e-7).sqrt();
        assert!((imu.residual_sigma_rad(0.002, 0.5) - want).abs() < 1e-15);
        assert!(imu.validate().is_ok());
        let bad = Imu {
            latency_s: -0.1,
            ..imu
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("imu.latency_s")
        );
    }
}
