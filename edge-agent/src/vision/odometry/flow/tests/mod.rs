//! Tests of the pyramidal Lucas–Kanade tracker: exact synthetic motion, forward–backward and
//! border handling, the errors and a property test of sub-pixel shifts in [`synthetic`]; the
//! OpenCV fixtures (`vision/odometry/testdata/opencv/lk_*.json`, made by
//! `tools/opencv/lk_fixtures.py`) in [`opencv`].
//!
//! Tolerances:
//! - Synthetic motion on a smooth analytic texture (sum of sinusoids, sampled at the moved
//!   positions, quantised to 8 bits): median and max error < 0.05 px over a grid of points, all of
//!   which are well textured (every point's gradient matrix passes `min_eigen` by a wide margin).
//! - OpenCV fixtures: status agrees for ≥ 95 % of points, and ≥ 95 % of the points both trackers
//!   keep agree within 0.05 px (the tracker uses OpenCV's fixed point, but OpenCV rounds its sums to
//!   `f32`, so a few weakly textured or oscillating points can stop at a different iteration and
//!   differ by more).
//! - graf1 → graf3 (large viewpoint change): the fraction of points tracked within 1 px of H·p
//!   must be at least OpenCV's own fraction (stored in the fixture) minus one point.

mod opencv;
mod synthetic;

use super::{GrayView, Pyramid};

fn pyramid(data: &[u8], width: usize, height: usize) -> Pyramid {
    let mut p = Pyramid::new(width, height, 4).expect("pyramid");
    p.build(&GrayView {
        data,
        width,
        height,
    })
    .expect("build");
    p
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}
