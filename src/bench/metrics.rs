//! Error statistics for the accuracy benchmark.
//!
//! Pure maths, no I/O: summary statistics of a set of error magnitudes and
//! pairwise pose errors between estimated and ground-truth planar poses.

use serde::{Deserialize, Serialize};

/// Summary statistics of a set of non-negative error magnitudes.
///
/// All fields other than `n` share the unit of the input values (for
/// example metres for position errors, degrees for orientation errors).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    /// Number of values used (NaN values are skipped and not counted).
    pub n: usize,
    /// Arithmetic mean of the values.
    pub mean: f64,
    /// Root mean square of the values: `sqrt(sum(v²) / n)`.
    pub rms: f64,
    /// 95th percentile by the nearest-rank method: `sorted[ceil(0.95 n) - 1]`.
    pub p95: f64,
    /// Largest value.
    pub max: f64,
}

impl ErrorStats {
    /// Computes the statistics of `values`, skipping NaN entries.
    ///
    /// Returns `None` when no non-NaN value remains. Infinite values are
    /// kept and propagate into the statistics.
    pub fn of(values: &[f64]) -> Option<ErrorStats> {
        let mut sorted: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
        if sorted.is_empty() {
            return None;
        }
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let count = n as f64;
        let mean = sorted.iter().sum::<f64>() / count;
        let rms = (sorted.iter().map(|v| v * v).sum::<f64>() / count).sqrt();
        Some(ErrorStats {
            n,
            mean,
            rms,
            p95: sorted[nearest_rank_index(n, 95)],
            max: sorted[n - 1],
        })
    }
}

/// Zero-based index of the nearest-rank `percent`-th percentile in a sorted
/// slice of length `n >= 1`: `ceil(percent / 100 * n) - 1`, computed in
/// integers so that e.g. `n = 20, percent = 95` gives exactly index 18.
fn nearest_rank_index(n: usize, percent: usize) -> usize {
    let rank = (percent * n).div_ceil(100);
    rank.clamp(1, n) - 1
}

/// Absolute difference between two angles `a` and `b` (radians), wrapped to
/// `[0, π]` radians, so that e.g. `angle_error(3.1, -3.1) == 2π - 6.2`.
///
/// Returns NaN when either input is NaN or infinite.
pub fn angle_error(a: f64, b: f64) -> f64 {
    asterism_model::wrap_angle(a - b).abs()
}

/// Position and orientation error statistics between estimated and true
/// planar poses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseErrors {
    /// Statistics of the Euclidean position error, in metres; `None` when
    /// there are no pose pairs.
    pub position_m: Option<ErrorStats>,
    /// Statistics of the wrapped heading error, in degrees within
    /// `[0, 180]`; `None` when there are no pose pairs.
    pub orientation_deg: Option<ErrorStats>,
}

impl PoseErrors {
    /// Compares `estimates[i]` with `truths[i]`, each pose `(x m, y m, θ rad)`.
    ///
    /// Mismatched lengths never panic: only the first `min(len)` pairs are
    /// used. Pairs whose error is NaN are skipped by [`ErrorStats::of`].
    pub fn between(estimates: &[(f64, f64, f64)], truths: &[(f64, f64, f64)]) -> PoseErrors {
        let (position, orientation): (Vec<f64>, Vec<f64>) = estimates
            .iter()
            .zip(truths)
            .map(|(e, t)| {
                let dist = (e.0 - t.0).hypot(e.1 - t.1);
                (dist, angle_error(e.2, t.2).to_degrees())
            })
            .unzip();
        PoseErrors {
            position_m: ErrorStats::of(&position),
            orientation_deg: ErrorStats::of(&orientation),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{PI, TAU};

    const EPS: f64 = 1e-12;

    #[test]
    fn empty_and_all_nan_give_none() {
        assert_eq!(ErrorStats::of(&[]), None);
        assert_eq!(ErrorStats::of(&[f64::NAN, f64::NAN]), None);
    }

    #[test]
    fn two_values() {
        let s = ErrorStats::of(&[3.0, 4.0]).unwrap();
        assert_eq!(s.n, 2);
        assert_eq!(s.mean, 3.5);
        assert_eq!(s.rms, 12.5f64.sqrt());
        assert_eq!(s.p95, 4.0);
        assert_eq!(s.max, 4.0);
    }

    #[test]
    fn single_value() {
        let s = ErrorStats::of(&[2.0]).unwrap();
        assert_eq!(
            s,
            ErrorStats {
                n: 1,
                mean: 2.0,
                rms: 2.0,
                p95: 2.0,
                max: 2.0
            }
        );
    }

    #[test]
    fn one_to_twenty_p95_is_19() {
        let v: Vec<f64> = (1..=20).rev().map(f64::from).collect();
        let s = ErrorStats::of(&v).unwrap();
        assert_eq!(s.n, 20);
        assert_eq!(s.mean, 10.5);
        // sum of squares 1..=20 is 2870.
        assert_eq!(s.rms, (2870.0f64 / 20.0).sqrt());
        assert_eq!(s.p95, 19.0);
        assert_eq!(s.max, 20.0);
    }

    #[test]
    fn nearest_rank_boundaries() {
        // ceil(0.95 * 21) = 20 -> index 19; ceil(0.95 * 10) = 10 -> index 9.
        assert_eq!(nearest_rank_index(21, 95), 19);
        assert_eq!(nearest_rank_index(10, 95), 9);
        assert_eq!(nearest_rank_index(100, 95), 94);
        assert_eq!(nearest_rank_index(1, 95), 0);
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(ErrorStats::of(&v).unwrap().p95, 95.0);
    }

    #[test]
    fn nan_values_are_skipped() {
        let s = ErrorStats::of(&[f64::NAN, 3.0, f64::NAN, 4.0]).unwrap();
        assert_eq!(s, ErrorStats::of(&[3.0, 4.0]).unwrap());
    }

    #[test]
    fn angle_error_wraps() {
        assert_eq!(angle_error(3.1, -3.1), TAU - 6.2);
        assert_eq!(angle_error(-3.1, 3.1), TAU - 6.2);
        assert_eq!(angle_error(0.5, 0.25), 0.25);
        assert_eq!(angle_error(1.0, 1.0), 0.0);
        assert!((angle_error(0.0, PI) - PI).abs() < EPS);
        assert!((angle_error(0.1, 0.1 + 4.0 * PI)).abs() < 1e-9);
        assert!((angle_error(0.0, 3.0 * PI) - PI).abs() < 1e-9);
        assert!(angle_error(f64::NAN, 0.0).is_nan());
    }

    #[test]
    fn angle_error_in_range() {
        for i in -50..50 {
            let a = f64::from(i) * 0.37;
            let e = angle_error(a, -a * 1.3);
            assert!((0.0..=PI).contains(&e), "{a} -> {e}");
        }
    }

    #[test]
    fn pose_errors_hand_checked() {
        let est = [(3.0, 4.0, 0.1), (1.0, 1.0, 3.1)];
        let truth = [(0.0, 0.0, 0.0), (1.0, 1.0, -3.1)];
        let pe = PoseErrors::between(&est, &truth);
        let pos = pe.position_m.unwrap();
        assert_eq!(pos.n, 2);
        assert_eq!(pos.mean, 2.5);
        assert_eq!(pos.rms, 12.5f64.sqrt());
        assert_eq!(pos.p95, 5.0);
        assert_eq!(pos.max, 5.0);
        let ori = pe.orientation_deg.unwrap();
        let d1 = 0.1f64.to_degrees();
        let d2 = (TAU - 6.2).to_degrees();
        assert!((ori.mean - (d1 + d2) / 2.0).abs() < EPS);
        assert!((ori.max - d2.max(d1)).abs() < EPS);
    }

    #[test]
    fn pose_errors_mismatched_lengths_use_shorter() {
        let est = [(1.0, 0.0, 0.0), (9.0, 9.0, 1.0), (7.0, 7.0, 2.0)];
        let truth = [(0.0, 0.0, 0.0)];
        let pe = PoseErrors::between(&est, &truth);
        let pos = pe.position_m.unwrap();
        assert_eq!((pos.n, pos.max), (1, 1.0));
        assert_eq!(pe.orientation_deg.unwrap().max, 0.0);
        let swapped = PoseErrors::between(&truth, &est);
        assert_eq!(swapped.position_m.unwrap().n, 1);
    }

    #[test]
    fn pose_errors_empty() {
        let pe = PoseErrors::between(&[], &[(0.0, 0.0, 0.0)]);
        assert_eq!(pe.position_m, None);
        assert_eq!(pe.orientation_deg, None);
    }
}
