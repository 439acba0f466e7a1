//! Matching one cluster of detections against the landmarks of one height group: signature lookup,
//! diameter prefilter, LED assignment by backtracking with pairwise distance checks, rigid fit and
//! residual test. Every assignment that passes becomes a [`Hypothesis`]; choosing between them is
//! `select`'s job.

use nalgebra::Vector2;

use super::Detection;
use super::bearing::{PlanePoint, Ray};
use super::cluster::bits;
use super::index::{HeightGroup, LandmarkIndex, SubsetEntry};
use super::params::IdentifyParams;
use super::signature::{MAX_LEDS_PER_LANDMARK, Signature};
use super::solver::{self, Correspondence, Fix};

const MAX: usize = MAX_LEDS_PER_LANDMARK;

/// Everything about one observation that matching reads.
pub(super) struct Scene<'a> {
    pub index: &'a LandmarkIndex,
    pub detections: &'a [Detection],
    /// One entry per detection considered; `None` for refused ones.
    pub rays: &'a [Option<Ray>],
    pub params: &'a IdentifyParams,
}

/// One way to explain some detections as LEDs of one landmark.
#[derive(Debug, Clone)]
pub(super) struct Hypothesis {
    pub landmark: usize,
    /// Detections used (bit per detection index).
    pub dets: u64,
    /// The whole cluster the detections came from.
    pub cluster: u64,
    pub n: usize,
    /// (LED index, detection index) for the first `n` entries.
    pub pairs: [(u8, u8); MAX],
    /// The correspondences behind `fix`, each detection intersected at its own LED's height.
    pub corr: [Correspondence; MAX],
    pub fix: Fix,
}

/// What became of a cluster.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Outcome {
    /// At least one hypothesis was added.
    Matched,
    /// No landmark in the group has a subset with this colour signature.
    UnknownSignature,
    /// Some have, but none fits the measured geometry.
    Geometry,
    /// `max_hypotheses` or more fit: too ambiguous to choose from.
    TooMany,
}

/// Matches the detections in `members` (a subset of `cluster`), seen at `group`'s height as `points`
/// (indexed by detection), against the group's landmarks. Appends fewer than `max_hypotheses`
/// hypotheses, or none and returns [`Outcome::TooMany`].
pub(super) fn match_cluster(
    scene: &Scene,
    group: usize,
    points: &[PlanePoint],
    members: u64,
    cluster: u64,
    out: &mut Vec<Hypothesis>,
) -> Outcome {
    let n = members.count_ones() as usize;
    if n > MAX {
        return Outcome::UnknownSignature;
    }
    let mut dets = [0u8; MAX];
    for (slot, d) in dets.iter_mut().zip(bits(members)) {
        *slot = d as u8;
    }
    let dets = &dets[..n];
    if !areas_alike(scene, dets) {
        return Outcome::Geometry;
    }
    let colours = dets
        .iter()
        .map(|&d| scene.detections[usize::from(d)].colour);
    let Some(sig) = Signature::from_colours(colours) else {
        return Outcome::UnknownSignature;
    };
    if scene.index.subsets(group, &sig).is_empty() {
        return Outcome::UnknownSignature;
    }
    let hg = &scene.index.height_groups()[group];
    let (diameter, tol) = diameter_with_tolerance(scene, hg, points, dets);
    let entries = scene
        .index
        .subsets_by_diameter(group, &sig, diameter - tol, diameter + tol);
    let start = out.len();
    for entry in entries {
        let mut search = Search::new(scene, entry, dets, cluster);
        search.extend(0, 0, out, start);
        if out.len() - start >= scene.params.max_hypotheses {
            break;
        }
    }
    if out.len() - start >= scene.params.max_hypotheses {
        // The list may be incomplete, so no choice made from it could be trusted.
        out.truncate(start);
        return Outcome::TooMany;
    }
    if out.len() > start {
        Outcome::Matched
    } else {
        Outcome::Geometry
    }
}

/// Whether the blobs `dets` are alike enough in area to be one landmark's LEDs (see
/// `IdentifyParams::max_area_ratio`): a lamp's blob beside two LEDs is not.
fn areas_alike(scene: &Scene, dets: &[u8]) -> bool {
    let areas = dets
        .iter()
        .map(|&d| scene.detections[usize::from(d)].area_px);
    let (lo, hi) = areas.fold((f32::INFINITY, 0.0f32), |(lo, hi), a| {
        (lo.min(a), hi.max(a))
    });
    hi <= scene.params.max_area_ratio * lo
}

/// The cluster's diameter at the group height and the tolerance for comparing it with a map diameter.
fn diameter_with_tolerance(
    scene: &Scene,
    hg: &HeightGroup,
    points: &[PlanePoint],
    dets: &[u8],
) -> (f64, f64) {
    let (mut best, mut pair) = (-1.0, (0, 0));
    for (k, &a) in dets.iter().enumerate() {
        for &b in &dets[k + 1..] {
            let d = (points[usize::from(a)].xy - points[usize::from(b)].xy).norm();
            if d > best {
                (best, pair) = (d, (usize::from(a), usize::from(b)));
            }
        }
    }
    let tol = distance_tolerance(&points[pair.0], &points[pair.1], scene.params)
        + height_shift(scene, hg, pair.0, &points[pair.0])
        + height_shift(scene, hg, pair.1, &points[pair.1]);
    (best, tol)
}

/// How far a point intersected at the group height can lie from where it would be at the height of
/// the LED it belongs to (the group's LEDs are within `max_deviation_m` of its height), metres.
pub(super) fn height_shift(scene: &Scene, hg: &HeightGroup, det: usize, p: &PlanePoint) -> f64 {
    let Some(ray) = scene.rays[det] else {
        return 0.0;
    };
    // The lowest LED of the group may sit barely above the camera; keep the ratio finite.
    let floor = scene.params.bearing.min_plane_above_camera_m;
    let above = (hg.height_m - ray.camera_z() - hg.max_deviation_m).max(floor);
    hg.max_deviation_m / above * (p.xy - ray.camera().xy()).norm()
}

/// Tolerance on the distance between two measured points versus a map distance: the absolute
/// tolerance plus `dist_sigma_factor` σ of the measured distance (σ² = uᵀ(C_a + C_b)u).
pub(super) fn distance_tolerance(a: &PlanePoint, b: &PlanePoint, params: &IdentifyParams) -> f64 {
    let d = b.xy - a.xy;
    let n = d.norm();
    let u = if n > 1e-12 { d / n } else { Vector2::x() };
    let var = (u.transpose() * (a.cov + b.cov) * u)[(0, 0)];
    params.dist_tol_m + params.dist_sigma_factor * var.max(0.0).sqrt()
}

/// Backtracking search for detection → LED assignments within one subset entry.
struct Search<'s, 'a> {
    scene: &'s Scene<'a>,
    landmark: usize,
    dets: &'s [u8],
    cluster: u64,
    /// The subset's LED indices.
    leds: [u8; MAX],
    /// LED index (into the landmark) assigned to the k-th detection.
    assigned: [u8; MAX],
    /// The k-th detection intersected at its assigned LED's height.
    points: [PlanePoint; MAX],
}

impl<'s, 'a> Search<'s, 'a> {
    fn new(scene: &'s Scene<'a>, entry: &SubsetEntry, dets: &'s [u8], cluster: u64) -> Self {
        let mut leds = [0u8; MAX];
        for (slot, led) in leds.iter_mut().zip(bits(u64::from(entry.leds))) {
            *slot = led as u8;
        }
        let zero = PlanePoint {
            xy: Vector2::zeros(),
            cov: nalgebra::Matrix2::zeros(),
        };
        Self {
            scene,
            landmark: entry.landmark as usize,
            dets,
            cluster,
            leds,
            assigned: [0; MAX],
            points: [zero; MAX],
        }
    }

    /// Assigns detection `k` onwards; `used` marks the subset slots taken so far.
    fn extend(&mut self, k: usize, used: u16, out: &mut Vec<Hypothesis>, start: usize) {
        if out.len() - start >= self.scene.params.max_hypotheses {
            return;
        }
        if k == self.dets.len() {
            self.finish(out);
            return;
        }
        let lm = self.scene.index.landmark(self.landmark);
        let det = usize::from(self.dets[k]);
        let colour = self.scene.detections[det].colour;
        let Some(ray) = self.scene.rays[det] else {
            return;
        };
        for slot in 0..self.dets.len() {
            let led = usize::from(self.leds[slot]);
            if used & (1 << slot) != 0 || lm.leds[led].colour != colour {
                continue;
            }
            let Ok(p) = ray.at_height(lm.leds[led].position.z, &self.scene.params.bearing) else {
                continue;
            };
            if self.consistent(k, led, &p) {
                self.assigned[k] = led as u8;
                self.points[k] = p;
                self.extend(k + 1, used | (1 << slot), out, start);
            }
        }
    }

    /// Whether detection `k` at `p`, as LED `led`, keeps its distances to the earlier assignments.
    fn consistent(&self, k: usize, led: usize, p: &PlanePoint) -> bool {
        let info = self.scene.index.info(self.landmark);
        (0..k).all(|j| {
            let q = &self.points[j];
            let measured = (p.xy - q.xy).norm();
            let expected = info.distance_m(led, usize::from(self.assigned[j]));
            (measured - expected).abs() <= distance_tolerance(q, p, self.scene.params)
        })
    }

    /// Fits the complete assignment and keeps it when the residual passes.
    fn finish(&self, out: &mut Vec<Hypothesis>) {
        let n = self.dets.len();
        let lm = self.scene.index.landmark(self.landmark);
        let mut corr = [Correspondence {
            map_xy: Vector2::zeros(),
            base_xy: Vector2::zeros(),
            cov: nalgebra::Matrix2::identity(),
        }; MAX];
        let mut pairs = [(0u8, 0u8); MAX];
        let mut dets = 0u64;
        let mut trace = 0.0;
        for k in 0..n {
            let led = usize::from(self.assigned[k]);
            corr[k] = Correspondence {
                map_xy: lm.leds[led].position.xy(),
                base_xy: self.points[k].xy,
                cov: self.points[k].cov,
            };
            pairs[k] = (self.assigned[k], self.dets[k]);
            dets |= 1 << self.dets[k];
            trace += self.points[k].cov.trace();
        }
        let Ok(fix) = solver::solve(&corr[..n], &self.scene.params.solver) else {
            return;
        };
        let params = self.scene.params;
        let sigma = (trace / (2 * n) as f64).sqrt();
        if fix.rms_residual_m <= params.max_rms_residual_m + params.rms_sigma_factor * sigma {
            out.push(Hypothesis {
                landmark: self.landmark,
                dets,
                cluster: self.cluster,
                n,
                pairs,
                corr,
                fix,
            });
        }
    }
}
