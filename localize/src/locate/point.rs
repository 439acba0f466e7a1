//! Identifying a lone LED by the predicted pose.
//!
//! For every map LED of the detection's colour, the bearing is intersected at that LED's height (b, C)
//! and compared with where the prediction puts the LED in the base frame, b̂ = R(θ̂)ᵀ (m − t̂). With
//! H = ∂b̂/∂(x, y, θ) = [−Rᵀ | ∂Rᵀ/∂θ (m − t̂)], the innovation covariance is S = H P Hᵀ + C and the
//! gate is νᵀ S⁻¹ ν ≤ `point_gate_chi2`, ν = b − b̂. The detection is identified only when exactly one
//! LED passes the gate. When the robot declared its IR reach, the LEDs of landmarks its trigger
//! cannot light from the prediction ([`super::reach`]) are no candidates: they are dark.

use nalgebra::{Matrix2, Matrix2x3, Vector2};

use super::bearing::Ray;
use super::index::LandmarkIndex;
use super::params::IdentifyParams;
use super::select::Prediction;
use super::solver::rotation;

/// A lone LED identified by the predicted pose; the filter can fuse it as a point measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointSighting {
    /// Landmark index in the [`LandmarkIndex`].
    pub landmark: usize,
    /// LED index within the landmark.
    pub led: usize,
    /// Detection index in the input slice.
    pub detection: usize,
    /// The LED's horizontal map position, metres.
    pub map_xy: Vector2<f64>,
    /// The LED's measured horizontal base-frame position (bearing at the LED's height), metres.
    pub base_xy: Vector2<f64>,
    /// Covariance of `base_xy`, m².
    pub cov: Matrix2<f64>,
}

/// What became of a lone detection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum PointOutcome {
    /// Exactly one LED of its colour passes the gate.
    Found(PointSighting),
    /// Several LEDs pass the gate.
    Ambiguous,
    /// None does.
    NoMatch,
}

/// Gates detection `detection` (colour `colour`, ray `ray`) against every map LED of its colour.
pub(super) fn identify_point(
    index: &LandmarkIndex,
    detection: usize,
    colour: u16,
    ray: &Ray,
    prediction: &Prediction,
    params: &IdentifyParams,
) -> PointOutcome {
    let t = prediction.pose.xy();
    let (s, c) = prediction.pose.z.sin_cos();
    let rot_t = rotation(prediction.pose.z).transpose();
    // ∂Rᵀ/∂θ
    let d_rot_t = Matrix2::new(-s, c, -c, -s);
    let mut found: Option<PointSighting> = None;
    for r in index.leds_with_colour(colour) {
        let (landmark, led) = (r.landmark as usize, usize::from(r.led));
        if !prediction.may_light(index.info(landmark)) {
            continue;
        }
        let m = index.landmark(landmark).leds[led].position;
        let Ok(p) = ray.at_height(m.z, &params.bearing) else {
            continue;
        };
        let rel = m.xy() - t;
        let predicted: Vector2<f64> = rot_t * rel;
        let lever = d_rot_t * rel;
        let h = Matrix2x3::new(
            -rot_t[(0, 0)],
            -rot_t[(0, 1)],
            lever.x,
            -rot_t[(1, 0)],
            -rot_t[(1, 1)],
            lever.y,
        );
        let innovation_cov = h * prediction.cov * h.transpose() + p.cov;
        let nu = p.xy - predicted;
        let Some(chol) = innovation_cov.cholesky() else {
            continue;
        };
        if nu.dot(&chol.solve(&nu)) > params.point_gate_chi2 {
            continue;
        }
        if found.is_some() {
            return PointOutcome::Ambiguous;
        }
        found = Some(PointSighting {
            landmark,
            led,
            detection,
            map_xy: m.xy(),
            base_xy: p.xy,
            cov: p.cov,
        });
    }
    found.map_or(PointOutcome::NoMatch, PointOutcome::Found)
}
