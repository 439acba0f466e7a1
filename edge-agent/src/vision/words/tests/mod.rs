//! Tests of the visual words: the descriptors and attention windows in [`descriptors`], the edge's
//! use of the vocabulary in [`vocab`]; images shared by both here.

mod descriptors;
mod vocab;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A `w × h` RGB8 image of one colour.
fn uniform(w: usize, h: usize, rgb: [u8; 3]) -> Vec<u8> {
    rgb.repeat(w * h)
}

/// Sets pixel `(x, y)` of a `w`-wide RGB8 image.
fn put(img: &mut [u8], w: usize, x: usize, y: usize, rgb: [u8; 3]) {
    img[3 * (y * w + x)..3 * (y * w + x) + 3].copy_from_slice(&rgb);
}

/// A seeded 32 × 32 ceiling-like patch: grey tiles, a T-bar, dark and coloured rectangles, a disc
/// and a saturated lamp corner; asymmetric, so no orientation or quadrant ties.
fn textured_patch(seed: u64) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut img = uniform(32, 32, [90, 90, 95]);
    for _ in 0..5 {
        let (x0, y0) = (rng.random_range(0..28), rng.random_range(0..28));
        let (w, h) = (rng.random_range(3..14), rng.random_range(3..14));
        let c = [rng.random::<u8>(), rng.random::<u8>(), rng.random::<u8>()];
        for y in y0..(y0 + h).min(32) {
            for x in x0..(x0 + w).min(32) {
                put(&mut img, 32, x, y, c);
            }
        }
    }
    let (cx, cy, r) = (
        rng.random_range(8.0..24.0f32),
        rng.random_range(8.0..24.0f32),
        5.0,
    );
    for y in 0..32 {
        for x in 0..32 {
            if (x as f32 - cx).hypot(y as f32 - cy) < r {
                put(&mut img, 32, x, y, [40, 40, 40]);
            }
            if x < 6 && y > 25 {
                put(&mut img, 32, x, y, [255, 255, 250]);
            }
        }
    }
    img
}
