//! The descriptor half of the binary features: the intensity-centroid orientation, the test
//! pattern and the steered tests on box means from an integral image.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{BINARY_BYTES, PATCH_RADIUS};
use crate::vision::gray::GrayView;

/// Seed of the ChaCha8 generator that draws the test pattern. It is part of the descriptor's
/// definition: vocabularies trained on descriptors of one pattern only fit that pattern.
pub const PATTERN_SEED: u64 = 0x4153_5442_5249_4546;

/// Test points lie within this radius of the corner (px of the level), so every rotation of the
/// pattern stays inside the orientation disc.
const PATTERN_RADIUS: f32 = 12.0;

/// Standard deviation of the test points' offsets (px): BRIEF's isotropic Gaussian "G II" with
/// σ = S/5 for a patch of side S = 31.
const PATTERN_SIGMA: f32 = 31.0 / 5.0;

/// Half-side of the box averaged around each test point (px): 5 × 5 boxes, as ORB.
const BOX_RADIUS: usize = 2;

/// The 256 test pairs `(p_x, p_y, q_x, q_y)`, offsets from the corner in pixels of its level.
///
/// The pattern is turned by each corner's own angle, not by the nearest of a few precomputed
/// angles (ORB's 12° steps): on rendered rooms, 11.25° steps cost 2–5 points of held-out frames,
/// since a robot's headings fall anywhere between them.
#[derive(Debug, Clone, PartialEq)]
pub struct Pattern {
    /// One pair per bit.
    pub pairs: Vec<[f32; 4]>,
}

/// The test pattern: 256 pairs of points drawn from an isotropic Gaussian (σ = 6.2 px) with the
/// ChaCha8 generator seeded with [`PATTERN_SEED`] (Box–Muller), each point within 12 px of the
/// corner, the two points of a pair at least 2 px apart (a closer pair compares overlapping boxes
/// and is mostly noise).
pub fn pattern() -> Pattern {
    let mut rng = ChaCha8Rng::seed_from_u64(PATTERN_SEED);
    let mut point = || loop {
        let (u, v): (f32, f32) = (rng.random_range(f32::EPSILON..1.0), rng.random());
        let r = PATTERN_SIGMA * (-2.0 * u.ln()).sqrt();
        let (s, c) = (std::f32::consts::TAU * v).sin_cos();
        if r <= PATTERN_RADIUS {
            return [r * c, r * s];
        }
    };
    let mut pairs = Vec::with_capacity(BINARY_BYTES * 8);
    while pairs.len() < BINARY_BYTES * 8 {
        let (p, q) = (point(), point());
        if (p[0] - q[0]).hypot(p[1] - q[1]) >= 2.0 {
            pairs.push([p[0], p[1], q[0], q[1]]);
        }
    }
    Pattern { pairs }
}

impl Pattern {
    /// The descriptor of the corner at (`x`, `y`) of a level whose integral image is `integral`,
    /// with the pattern rotated by `angle` (rad). The corner must lie at least
    /// [`super::BORDER_PX`] from every edge.
    pub fn describe(
        &self,
        integral: &Integral,
        x: usize,
        y: usize,
        angle: f32,
    ) -> [u8; BINARY_BYTES] {
        let (s, c) = angle.sin_cos();
        // Rounded half away from zero by an offset and a truncating cast (what `f32::round`
        // does, without its library call).
        let round = |v: f32| (v + 0.5f32.copysign(v)) as isize;
        let at = |dx: f32, dy: f32| {
            let px = x as isize + round(c * dx - s * dy);
            let py = y as isize + round(s * dx + c * dy);
            integral.box_sum(px as usize, py as usize)
        };
        let mut out = [0u8; BINARY_BYTES];
        for (i, p) in self.pairs.iter().enumerate() {
            if at(p[0], p[1]) < at(p[2], p[3]) {
                out[i / 8] |= 1 << (i % 8);
            }
        }
        out
    }
}

/// Orientation of the corner at (`x`, `y`): atan2(m01, m10) of the intensity moments over the
/// disc of radius [`PATCH_RADIUS`] (rad, from +x towards +y); 0 for a flat disc. The corner must
/// lie at least `PATCH_RADIUS` from every edge.
pub fn orientation(img: &GrayView, x: usize, y: usize) -> f32 {
    let r = PATCH_RADIUS as isize;
    let (mut m10, mut m01) = (0i64, 0i64);
    for dy in -r..=r {
        let half = ((r * r - dy * dy) as f64).sqrt() as isize;
        let row = (y as isize + dy) as usize * img.width;
        for dx in -half..=half {
            let v = i64::from(img.data[row + (x as isize + dx) as usize]);
            m10 += dx as i64 * v;
            m01 += dy as i64 * v;
        }
    }
    (m01 as f32).atan2(m10 as f32)
}

/// Integral image of one level, `(width + 1) × (height + 1)` sums, for the 5 × 5 box sums of the
/// tests. The sums wrap modulo 2³², which leaves every box sum exact (a box holds < 2³²).
#[derive(Debug, Clone)]
pub struct Integral {
    width: usize,
    sums: Vec<u32>,
}

impl Integral {
    /// Buffers for a `width × height` level.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            sums: vec![0; (width + 1) * (height + 1)],
        }
    }

    /// Fills the sums from `img` (the size given to `new`).
    pub fn fill(&mut self, img: &GrayView) {
        let stride = self.width + 1;
        for y in 0..img.height {
            let mut run = 0u32;
            for x in 0..img.width {
                run = run.wrapping_add(u32::from(img.data[y * img.width + x]));
                self.sums[(y + 1) * stride + x + 1] =
                    self.sums[y * stride + x + 1].wrapping_add(run);
            }
        }
    }

    /// Sum of the 5 × 5 box centred on (`x`, `y`), which must lie at least 2 px inside the level.
    pub fn box_sum(&self, x: usize, y: usize) -> u32 {
        let stride = self.width + 1;
        let (x0, y0) = (x - BOX_RADIUS, y - BOX_RADIUS);
        let (x1, y1) = (x + BOX_RADIUS + 1, y + BOX_RADIUS + 1);
        self.sums[y1 * stride + x1]
            .wrapping_add(self.sums[y0 * stride + x0])
            .wrapping_sub(self.sums[y0 * stride + x1])
            .wrapping_sub(self.sums[y1 * stride + x0])
    }
}
