//! Test helpers: a tiny renderer of Gaussian LED spots with shot and read noise, and the path of the
//! shared real data.

use nalgebra::Vector2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Folder of the shared real data (`../shared/data` relative to the project root).
pub fn shared_data_dir() -> std::path::PathBuf {
    std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data"))
}

/// A Gaussian LED spot: centre (pixels), σ (pixels), peak (DN, may exceed 255 to clip) and the
/// relative gain of each channel.
#[derive(Debug, Clone, Copy)]
pub struct Spot {
    pub centre: Vector2<f64>,
    pub sigma_px: f64,
    pub peak: f64,
    pub colour: [f64; 3],
}

/// Linear RGB canvas in DN (before noise and quantisation).
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub dn: Vec<f64>,
}

impl Canvas {
    pub fn new(width: usize, height: usize, background: f64) -> Self {
        Self {
            width,
            height,
            dn: vec![background; width * height * 3],
        }
    }

    /// Adds a spot, evaluated at pixel centres within 5σ.
    pub fn spot(&mut self, s: &Spot) {
        let r = (5.0 * s.sigma_px).ceil() as i64;
        let (cx, cy) = (s.centre.x.round() as i64, s.centre.y.round() as i64);
        for y in (cy - r).max(0)..=(cy + r).min(self.height as i64 - 1) {
            for x in (cx - r).max(0)..=(cx + r).min(self.width as i64 - 1) {
                let d2 = (x as f64 - s.centre.x).powi(2) + (y as f64 - s.centre.y).powi(2);
                let v = s.peak * (-d2 / (2.0 * s.sigma_px * s.sigma_px)).exp();
                let i = (y as usize * self.width + x as usize) * 3;
                for (d, c) in self.dn[i..i + 3].iter_mut().zip(s.colour) {
                    *d += v * c;
                }
            }
        }
    }

    /// Adds a filled rectangle (a lamp) of the given DN per channel.
    pub fn rect(&mut self, x0: usize, y0: usize, w: usize, h: usize, dn: [f64; 3]) {
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                let i = (y * self.width + x) * 3;
                for (d, v) in self.dn[i..i + 3].iter_mut().zip(dn) {
                    *d += v;
                }
            }
        }
    }

    /// Quantises to 8 bits, optionally with shot noise (σ² = gain·DN) and read noise (σ in DN).
    pub fn to_u8(&self, noise: Option<(f64, f64, u64)>) -> Vec<u8> {
        let mut rng = noise.map(|(_, _, seed)| ChaCha8Rng::seed_from_u64(seed));
        self.dn
            .iter()
            .map(|&v| {
                let v = match (&mut rng, noise) {
                    (Some(rng), Some((gain, read, _))) => {
                        let sigma = (gain * v.max(0.0) + read * read).sqrt();
                        v + sigma * gaussian(rng)
                    }
                    _ => v,
                };
                v.round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }
}

/// Default sensor noise of the tests: gain 0.5 DN per electron, read noise 2 DN.
pub const NOISE_GAIN: f64 = 0.5;
/// Read noise, DN.
pub const NOISE_READ: f64 = 2.0;

/// Standard normal sample (Box–Muller).
pub fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// `n` spot centres on a jittered grid (at least 40 px apart), fixed seed.
pub fn spot_centres(width: usize, height: usize, n: usize, seed: u64) -> Vec<Vector2<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cols = 8;
    (0..n)
        .map(|i| {
            let (gx, gy) = ((i % cols) as f64, (i / cols) as f64);
            let x =
                40.0 + gx * (width as f64 - 80.0) / (cols - 1) as f64 + rng.random_range(-5.0..5.0);
            let y = 40.0 + gy * 60.0 + rng.random_range(-5.0..5.0);
            assert!(y < height as f64 - 20.0);
            Vector2::new(x, y)
        })
        .collect()
}
