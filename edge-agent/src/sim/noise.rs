//! Random numbers for the simulator: seeded Gaussians for the slow processes, and a fast table-driven
//! Gaussian source for per-pixel sensor noise.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// One standard normal sample by Box–Muller from a seeded ChaCha generator.
pub fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]: ln stays finite
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Number of precomputed normal samples (a power of two, indexed by 16 random bits).
const TABLE_LEN: usize = 1 << 16;

/// Fast standard-normal source for sensor noise: 65 536 Box–Muller samples drawn once, then picked by
/// a xorshift generator reseeded every frame. Each pixel's marginal is the table's (normal to within
/// sampling error); neighbouring pixels and frames are independent draws.
pub struct PixelNoise {
    table: Vec<f32>,
    state: u64,
    buffered: u64,
    left: u32,
}

impl PixelNoise {
    /// Builds the table from `rng`.
    pub fn new(rng: &mut ChaCha8Rng) -> Self {
        let mut table: Vec<f32> = (0..TABLE_LEN).map(|_| gaussian(rng) as f32).collect();
        // Centre and scale the table exactly so the noise statistics match the configured σ.
        let n = TABLE_LEN as f64;
        let mean = table.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = table
            .iter()
            .map(|&v| (v as f64 - mean).powi(2))
            .sum::<f64>()
            / n;
        let sd = var.sqrt();
        for v in &mut table {
            *v = ((*v as f64 - mean) / sd) as f32;
        }
        Self {
            table,
            state: 0x9E37_79B9_7F4A_7C15,
            buffered: 0,
            left: 0,
        }
    }

    /// Restarts the index generator from a seed (use one per frame).
    pub fn reseed(&mut self, seed: u64) {
        self.state = seed ^ 0x9E37_79B9_7F4A_7C15;
        if self.state == 0 {
            self.state = 1;
        }
        self.left = 0;
    }

    /// The next standard normal sample.
    #[inline]
    pub fn sample(&mut self) -> f32 {
        if self.left == 0 {
            // xorshift64*
            self.state ^= self.state >> 12;
            self.state ^= self.state << 25;
            self.state ^= self.state >> 27;
            self.buffered = self.state.wrapping_mul(0x2545_F491_4F6C_DD1D);
            self.left = 4;
        }
        let idx = (self.buffered & 0xFFFF) as usize;
        self.buffered >>= 16;
        self.left -= 1;
        self.table[idx]
    }
}
