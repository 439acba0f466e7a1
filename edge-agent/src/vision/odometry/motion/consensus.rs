//! RANSAC internals of [`super::estimate_motion`]: 2-point hypotheses, consensus and inlier
//! selection.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{MotionError, Point2, RansacParams, Rigid2, fit_rigid, norm2, sub};

/// Best 2-point hypothesis: most inliers, ties broken by the smaller sum of squared inlier residuals.
pub(super) fn ransac(
    src: &[Point2],
    dst: &[Point2],
    params: &RansacParams,
) -> Result<Rigid2, MotionError> {
    let n = src.len();
    let pairs = n * (n - 1) / 2;
    let exhaustive = pairs <= params.iterations;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut best: Option<(usize, f64, Rigid2)> = None;
    let tries = if exhaustive { pairs } else { params.iterations };
    // Exhaustive enumeration walks (a, b), a < b, lexicographically from (0, 1).
    let (mut a, mut b) = (0, 0);
    for _ in 0..tries {
        if exhaustive {
            b += 1;
            if b >= n {
                a += 1;
                b = a + 1;
            }
        } else {
            a = rng.random_range(0..n);
            b = rng.random_range(0..n - 1);
            b += usize::from(b >= a);
        }
        let Some(model) = sample_model(src, dst, a, b, params) else {
            continue;
        };
        let score = consensus(src, dst, &model, params.inlier_threshold_m);
        if best.is_none_or(|(k, e, _)| score.0 > k || (score.0 == k && score.1 < e)) {
            best = Some((score.0, score.1, model));
        }
    }
    best.map(|(_, _, m)| m)
        .ok_or(MotionError::NoValidSample { tried: tries })
}

/// The rigid transform through pairs `a` and `b`, or `None` if they are too close together or their
/// distances differ by more than twice the inlier threshold (no rigid motion can map them).
fn sample_model(
    src: &[Point2],
    dst: &[Point2],
    a: usize,
    b: usize,
    params: &RansacParams,
) -> Option<Rigid2> {
    let ds = norm2(sub(src[a], src[b])).sqrt();
    let dd = norm2(sub(dst[a], dst[b])).sqrt();
    let sep = params.min_sample_separation_m;
    if ds < sep || dd < sep || (ds - dd).abs() > 2.0 * params.inlier_threshold_m {
        return None;
    }
    fit_rigid(&[src[a], src[b]], &[dst[a], dst[b]], None)
}

/// Inlier count and sum of squared inlier residuals (m²) of `model`.
fn consensus(src: &[Point2], dst: &[Point2], model: &Rigid2, threshold_m: f64) -> (usize, f64) {
    let t2 = threshold_m * threshold_m;
    src.iter()
        .zip(dst)
        .map(|(&s, &d)| norm2(sub(d, model.apply(s))))
        .filter(|&r2| r2 < t2)
        .fold((0, 0.0), |(k, e), r2| (k + 1, e + r2))
}

/// Indices (ascending) of pairs whose residual under `model` is below `threshold_m`.
pub(super) fn select_inliers(
    src: &[Point2],
    dst: &[Point2],
    model: &Rigid2,
    threshold_m: f64,
) -> Vec<usize> {
    let t2 = threshold_m * threshold_m;
    (0..src.len())
        .filter(|&i| norm2(sub(dst[i], model.apply(src[i]))) < t2)
        .collect()
}

/// Least-squares fit on a subset of the pairs.
pub(super) fn fit_subset(src: &[Point2], dst: &[Point2], idx: &[usize]) -> Option<Rigid2> {
    let s: Vec<Point2> = idx.iter().map(|&i| src[i]).collect();
    let d: Vec<Point2> = idx.iter().map(|&i| dst[i]).collect();
    fit_rigid(&s, &d, None)
}
