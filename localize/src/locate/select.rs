//! Choosing between hypotheses that compete for the same detections: look-alike landmarks (shared
//! signatures), symmetric LED assignments, or one blob set explained at two ceiling heights.
//!
//! A hypothesis whose detections are a strict subset of another's is dropped: the other explains more
//! of what was seen. The rest that share a detection, directly or through a chain, form a conflict group. A group of
//! one is accepted. A larger group needs the predicted pose: each hypothesis's fix gets the squared
//! Mahalanobis distance d² = Δᵀ (P + C_fix)⁻¹ Δ to the prediction, and the best is accepted only when
//! d²₁ ≤ `gate_chi2`, d²₂ ≥ d²₁ + `ambiguity_gap` and d²₂ ≥ `ambiguity_ratio` · d²₁. Otherwise the whole
//! group is ambiguous. A lone hypothesis with fewer than `min_leds_ungated` LEDs must also pass
//! `gate_chi2` when there is a prediction (a lamp beside an LED can mimic another two-LED pair);
//! stronger lone hypotheses are accepted whatever the prediction says, so the filter can recover.

use nalgebra::{Matrix3, Vector3};

use super::index::{LandmarkIndex, LandmarkInfo};
use super::matching::Hypothesis;
use super::params::IdentifyParams;
use super::reach::{IrReach, ReachTest};
use super::solver::{Fix, symmetrize};
use asterism_model::wrap_angle;

/// A validated predicted pose (x m, y m, θ rad) with its covariance.
#[derive(Debug, Clone, Copy)]
pub(super) struct Prediction {
    pub pose: Vector3<f64>,
    pub cov: Matrix3<f64>,
    /// Which landmarks the robot's IR trigger can light from there, when it declared its reach.
    pub reach: Option<ReachTest>,
}

impl Prediction {
    /// `None` when the pose or covariance is not finite or a variance is negative.
    pub fn new(pose: &Vector3<f64>, cov: &Matrix3<f64>) -> Option<Self> {
        let finite = pose.iter().chain(cov.iter()).all(|v| v.is_finite());
        if !finite || (0..3).any(|i| cov[(i, i)] < 0.0) {
            return None;
        }
        let pose = Vector3::new(pose.x, pose.y, wrap_angle(pose.z));
        Some(Self {
            pose,
            cov: symmetrize(cov),
            reach: None,
        })
    }

    /// This prediction with the reach test of `reach` for a camera `camera_height_m` above the
    /// floor (the receiver is taken at the camera).
    pub(crate) fn with_reach(mut self, reach: Option<IrReach>, camera_height_m: f64) -> Self {
        self.reach = reach.map(|r| {
            let xy = self.cov.fixed_view::<2, 2>(0, 0).into_owned();
            let max_var = xy.symmetric_eigenvalues().max();
            ReachTest::new(r, self.pose.xy(), max_var, camera_height_m)
        });
        self
    }

    /// Whether the landmark of `info` may be lit from here (always, without a declared reach).
    pub(crate) fn may_light(&self, info: &LandmarkInfo) -> bool {
        self.reach.is_none_or(|r| r.may_light(&info.centre_m))
    }

    /// d² = Δᵀ (P + C_fix)⁻¹ Δ with Δθ wrapped; `None` when P + C_fix is not positive definite.
    pub fn mahalanobis2(&self, fix: &Fix) -> Option<f64> {
        let mut delta = fix.pose - self.pose;
        delta.z = wrap_angle(delta.z);
        let s = self.cov + fix.cov;
        let chol = s.cholesky()?;
        Some(delta.dot(&chol.solve(&delta)))
    }
}

/// Detections refused by [`resolve`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Refused {
    /// In conflict groups without a clear winner.
    pub ambiguous: u64,
    /// In weak hypotheses (fewer than `min_leds_ungated` LEDs) that contradict the prediction.
    pub gated: u64,
}

/// Appends to `accepted` the indices of the hypotheses that win their conflict groups and returns the
/// detections of the groups that were refused.
pub(super) fn resolve(
    index: &LandmarkIndex,
    hyps: &[Hypothesis],
    prediction: Option<&Prediction>,
    params: &IdentifyParams,
    accepted: &mut Vec<usize>,
) -> Refused {
    // A hypothesis whose detections are a strict subset of another's is explained better by that one
    // (typically a retry without one blob at a wrong ceiling height).
    let dominated = |h: &Hypothesis| {
        hyps.iter()
            .any(|a| a.dets & h.dets == h.dets && a.dets != h.dets)
    };
    let alive: Vec<bool> = hyps.iter().map(|h| !dominated(h)).collect();
    let mut parent: Vec<usize> = (0..hyps.len()).collect();
    for i in (0..hyps.len()).filter(|&i| alive[i]) {
        for j in (0..i).filter(|&j| alive[j]) {
            if hyps[i].dets & hyps[j].dets != 0 {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let roots: Vec<usize> = (0..hyps.len()).map(|i| find(&mut parent, i)).collect();
    let mut refused = Refused::default();
    for root in (0..hyps.len()).filter(|&i| alive[i] && roots[i] == i) {
        let members = (root..hyps.len()).filter(|&i| alive[i] && roots[i] == root);
        let dets = members.clone().fold(0, |m, i| m | hyps[i].dets);
        match choose(index, hyps, members, prediction, params) {
            Choice::Winner(w) => accepted.push(w),
            Choice::Ambiguous => refused.ambiguous |= dets,
            Choice::Gated => refused.gated |= dets,
        }
    }
    refused
}

enum Choice {
    Winner(usize),
    Ambiguous,
    Gated,
}

/// The winner of one conflict group, if there is a clear one.
fn choose(
    index: &LandmarkIndex,
    hyps: &[Hypothesis],
    members: impl Iterator<Item = usize> + Clone,
    prediction: Option<&Prediction>,
    params: &IdentifyParams,
) -> Choice {
    let mut ranked = members.clone();
    let (Some(first), second) = (ranked.next(), ranked.next()) else {
        return Choice::Ambiguous;
    };
    // A landmark the robot's trigger cannot light from the prediction is dark: a match to it
    // (of blobs that are something else) is as far off as can be.
    let d2 = |i: usize, p: &Prediction| {
        if p.may_light(index.info(hyps[i].landmark)) {
            p.mahalanobis2(&hyps[i].fix).unwrap_or(f64::INFINITY)
        } else {
            f64::INFINITY
        }
    };
    if second.is_none() {
        // Two LEDs check a single distance: a stray blob can pair with an LED to mimic another
        // landmark, so such a weak match must not contradict the prediction.
        return match prediction {
            Some(p)
                if hyps[first].n < params.min_leds_ungated && d2(first, p) > params.gate_chi2 =>
            {
                Choice::Gated
            }
            _ => Choice::Winner(first),
        };
    }
    let Some(prediction) = prediction else {
        return Choice::Ambiguous;
    };
    let (mut best, mut d2_best, mut d2_second) = (first, f64::INFINITY, f64::INFINITY);
    for i in members {
        let d = d2(i, prediction);
        if d < d2_best {
            (best, d2_second, d2_best) = (i, d2_best, d);
        } else if d < d2_second {
            d2_second = d;
        }
    }
    let clear = d2_best <= params.gate_chi2
        && d2_second >= d2_best + params.ambiguity_gap
        && d2_second >= params.ambiguity_ratio * d2_best;
    if clear {
        Choice::Winner(best)
    } else {
        Choice::Ambiguous
    }
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}
