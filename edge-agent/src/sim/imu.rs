//! The simulated IMU: what the robot's inertial unit reports of the body's rocking at each
//! exposure (`[imu]` in a scenario, [`crate::sim::scenario::Imu`]), for the edge's tilt
//! compensation. The rocking exists at the frames (the world's Gauss–Markov process); between two
//! frames it is taken as linear. The reading the edge has at an exposure is the newest one the IMU
//! took `latency_s` before it, on its own `rate_hz` clock, plus its bias and a fresh noise draw.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::noise::gaussian;
use super::scenario::Imu;

/// The IMU of one simulated robot.
#[derive(Debug, Clone)]
pub struct ImuModel {
    params: Imu,
    rng: ChaCha8Rng,
    /// The previous frame's time (s) and rocking (roll, pitch; rad).
    prev: Option<(f64, (f64, f64))>,
}

impl ImuModel {
    /// An IMU with `params` whose noise comes from `seed`.
    pub fn new(params: Imu, seed: u64) -> Self {
        Self {
            params,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x1a0_5eed),
            prev: None,
        }
    }

    /// The roll and pitch (rad) the edge has for an exposure at `t_s` (s) when the body's true
    /// rocking then is `tilt`; frames must come in time order.
    pub fn measure(&mut self, t_s: f64, tilt: (f64, f64)) -> (f64, f64) {
        let p = &self.params;
        // the newest reading taken at least `latency_s` before the exposure
        let stamp = ((t_s - p.latency_s) * p.rate_hz).floor() / p.rate_hz;
        let truth = match self.prev {
            Some((tp, xp)) if stamp < t_s && t_s > tp => {
                let w = ((stamp - tp) / (t_s - tp)).clamp(0.0, 1.0);
                (xp.0 + w * (tilt.0 - xp.0), xp.1 + w * (tilt.1 - xp.1))
            }
            _ => tilt,
        };
        self.prev = Some((t_s, tilt));
        let n = p.noise_sigma_rad;
        (
            truth.0 + p.bias_rad[0] + n * gaussian(&mut self.rng),
            truth.1 + p.bias_rad[1] + n * gaussian(&mut self.rng),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reading_is_the_rocking_a_latency_earlier_plus_its_bias() {
        let imu = Imu {
            rate_hz: 1000.0,
            noise_sigma_rad: 0.0,
            bias_rad: [0.001, -0.002],
            latency_s: 0.01,
        };
        let mut m = ImuModel::new(imu, 7);
        // the first frame has nothing before it: the rocking itself, biased
        let (r, p) = m.measure(1.0, (0.0, 0.0));
        assert!((r - 0.001).abs() < 1e-12 && (p + 0.002).abs() < 1e-12);
        // 0.1 s later the rocking went 0 → 0.01 rad in roll; the reading is from 0.01 s before:
        // 0.09 of the way along, 0.009 rad
        let (r, _) = m.measure(1.1, (0.01, 0.0));
        assert!((r - (0.009 + 0.001)).abs() < 1e-9, "{r}");
    }

    #[test]
    fn the_noise_has_its_sigma() {
        let imu = Imu {
            bias_rad: [0.0, 0.0],
            ..Imu::default()
        };
        let mut m = ImuModel::new(imu, 3);
        let n = 20_000;
        let var: f64 = (0..n)
            .map(|k| m.measure(f64::from(k) / 30.0, (0.0, 0.0)).0.powi(2))
            .sum::<f64>()
            / f64::from(n);
        let sigma = var.sqrt();
        assert!((sigma / imu.noise_sigma_rad - 1.0).abs() < 0.03, "{sigma}");
    }
}
