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

/// Values per block of [`PixelNoise::apply`] (a multiple of 4: one generator word per 4 values).
const BLOCK: usize = 64;

/// A sensor value (DN) rounded and saturated to 0..=255 (NaN → 0), in a form that vectorises.
#[inline]
pub fn quantize(v: f32) -> u8 {
    (v.clamp(0.0, 255.0) + 0.5) as i32 as u8
}

/// [`quantize`] for noisy values, in vector registers (no saturating conversion): rounds half to
/// even where `quantize` rounds half up, which differs only for values exactly halfway (≤ 1 DN, on a
/// set of measure zero of the noise).
#[inline]
fn round_noisy(v: f32) -> u8 {
    let v = if v > 0.0 { v } else { 0.0 }; // NaN → 0
    let v = if v < 255.0 { v } else { 255.0 };
    // 2²³ + v has an ulp of 1: its low mantissa bits are v rounded to the nearest integer
    ((v + 8_388_608.0).to_bits() & 0xFF) as u8
}

/// Fast standard-normal source for sensor noise: 65 536 Box–Muller samples drawn once, then picked by
/// a xorshift generator reseeded every frame. Each pixel's marginal is the table's (normal to within
/// sampling error); neighbouring pixels and frames are independent draws.
pub struct PixelNoise {
    table: Box<[f32; TABLE_LEN]>,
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
            table: table.try_into().expect("TABLE_LEN samples"),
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
            self.buffered = self.next_word();
            self.left = 4;
        }
        let idx = (self.buffered & 0xFFFF) as usize;
        self.buffered >>= 16;
        self.left -= 1;
        self.table[idx]
    }

    /// Advances the xorshift64* generator: 64 bits, four 16-bit table indices (low bits first).
    #[inline]
    fn next_word(&mut self) -> u64 {
        self.state ^= self.state >> 12;
        self.state ^= self.state << 25;
        self.state ^= self.state >> 27;
        self.state.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Sensor output of each signal value: `out[i] = round(clamp(gain·s + σ·N(0, 1), 0, 255))` with
    /// s = `signal[i]` (DN at gain 1, ≥ 0) and σ = √(`shot_var`·s + `read_var`) (DN at the output;
    /// `shot_var` = gain²/k in DN, `read_var` = σ_read² in DN²). Draws the same samples, in the same
    /// order, as calling [`PixelNoise::sample`] per value.
    pub fn apply(
        &mut self,
        signal: &[f32],
        gain: f32,
        shot_var: f32,
        read_var: f32,
        out: &mut [u8],
    ) {
        let one = |s: f32, n: f32| round_noisy(gain * s + (shot_var * s + read_var).sqrt() * n);
        let head = (self.left as usize).min(signal.len());
        for (o, &s) in out[..head].iter_mut().zip(&signal[..head]) {
            *o = one(s, self.sample());
        }
        let (signal, out) = (&signal[head..], &mut out[head..]);
        let body = signal.len() / BLOCK * BLOCK;
        let mut n = [0.0f32; BLOCK];
        for (s, o) in signal[..body]
            .chunks_exact(BLOCK)
            .zip(out[..body].chunks_exact_mut(BLOCK))
        {
            for w in n.chunks_exact_mut(4) {
                let r = self.next_word();
                for (j, v) in w.iter_mut().enumerate() {
                    *v = self.table[((r >> (16 * j)) & 0xFFFF) as usize];
                }
            }
            let s: &[f32; BLOCK] = s.try_into().expect("a block");
            let o: &mut [u8; BLOCK] = o.try_into().expect("a block");
            for i in 0..BLOCK {
                o[i] = one(s[i], n[i]);
            }
        }
        for (o, &s) in out[body..].iter_mut().zip(&signal[body..]) {
            *o = one(s, self.sample());
        }
    }
}
