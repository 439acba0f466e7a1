//! Per-observation landmark identification (SCL §3.2 cluster filter, LED identification, localization).
//!
//! For every ceiling height of the map ([`LandmarkIndex::height_groups`]) the bearings are intersected
//! with that height and the points are clustered by single linkage (threshold: the group's largest
//! landmark spread + `link_margin_m` + the worst shift from LED heights within the group). Each cluster
//! of two or more is matched by colour signature, allowing a subset of a landmark's LEDs, and by
//! inter-LED distances (each detection re-intersected at its candidate LED's own height); every LED
//! assignment whose rigid fit passes the residual test is a hypothesis. A cluster that fails whole is
//! retried without each one of its detections in turn (a stray blob such as a lamp next to a landmark);
//! blobs whose areas differ by more than `max_area_ratio` are not one landmark's LEDs;
//! one that fits `max_hypotheses` or more is refused as ambiguous.
//!
//! Hypotheses are then settled (see `select`): one explaining a strict subset of another's detections
//! is dropped; competing ones need the predicted pose (Mahalanobis gate plus gap and ratio tests) or
//! are refused; with a prediction, a lone two-LED match must also pass the gate. Detections that are
//! alone at every height are identified as single LEDs by gating against the prediction, unless
//! their blob is many times the frame's landmark LEDs' (a lamp). Finally one
//! rigid fit over the LEDs of all sightings gives the combined fix.
//!
//! Every considered detection ends up in exactly one place: a sighting, a point sighting, or one count
//! of [`RejectCounts`]. Cost per call: a few small vectors sized by the detection count; map look-ups
//! go through the index (hash + binary search), never over the whole map, except that a lone LED is
//! gated against every map LED of its colour.

use asterism_model::CameraMount;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use super::Detection;
use super::bearing::{PlanePoint, Ray};
use super::cluster::{bits, single_linkage};
use super::index::LandmarkIndex;
use super::matching::{self, Hypothesis, Outcome, Scene};
use super::params::{IdentifyParams, MAX_DETECTIONS};
use super::point::{PointOutcome, PointSighting, identify_point};
use super::select::{self, Prediction};
use super::signature::MAX_LEDS_PER_LANDMARK;
use super::solver::{self, Correspondence, Fix};

/// A landmark identified from two or more of its LEDs.
#[derive(Debug, Clone, PartialEq)]
pub struct Sighting {
    /// Landmark index in the [`LandmarkIndex`].
    pub landmark: usize,
    /// (LED index within the landmark, detection index in the input slice), one per LED used.
    pub pairs: Vec<(usize, usize)>,
    /// The pose fix from this landmark alone (eqs. 1–3 for two LEDs, least squares for more).
    pub fix: Fix,
}

/// Detections not used, by the reason that decided their fate (each counted once), plus one flag.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectCounts {
    /// Beyond `max_detections`.
    pub over_limit: usize,
    /// Blob area outside [`min_area_px`, `max_area_px`] or not finite, or a lone blob more than
    /// `max_area_ratio` times the largest LED blob of the frame's landmarks (stray light).
    pub bad_area: usize,
    /// Bearing refused (not finite, not unit, not upward, bad σ) or no ceiling height above the camera.
    pub bad_bearing: usize,
    /// In a cluster whose colour signature matches no landmark (or subset of one).
    pub unknown_signature: usize,
    /// In a cluster whose signature matches but whose distances or fit residual do not.
    pub geometry: usize,
    /// In a two-LED match (fewer than `min_leds_ungated`) whose fix contradicts the prediction.
    pub gated: usize,
    /// Could be explained in more than one way and the prediction could not (or was absent to) decide.
    pub ambiguous: usize,
    /// A stray blob left out of an identified cluster.
    pub outlier: usize,
    /// Alone and not identified as a single LED (no prediction, or no LED of its colour in the gate).
    pub lone: usize,
    /// The combined fit was refused because its rms exceeded `max_combined_rms_m`.
    pub combined_inconsistent: bool,
}

impl RejectCounts {
    /// Total detections not used.
    pub fn total(&self) -> usize {
        self.over_limit
            + self.bad_area
            + self.bad_bearing
            + self.unknown_signature
            + self.geometry
            + self.gated
            + self.ambiguous
            + self.outlier
            + self.lone
    }
}

/// The result of identifying one observation.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Identification {
    /// Landmarks identified from two or more LEDs.
    pub sightings: Vec<Sighting>,
    /// Lone LEDs identified by the prediction (not part of `combined`).
    pub points: Vec<PointSighting>,
    /// One rigid fit over all LEDs of all `sightings` (eqs. 1–3 if that is exactly two LEDs).
    pub combined: Option<Fix>,
    /// What was not used, and why.
    pub rejected: RejectCounts,
}

/// Why a detection was not used, in increasing priority: a later, stronger reason replaces a weaker.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Reason {
    BadArea,
    BadBearing,
    Lone,
    UnknownSignature,
    Geometry,
    Gated,
    Ambiguous,
    Outlier,
}

fn mark(reasons: &mut [Option<Reason>], mask: u64, reason: Reason) {
    for i in bits(mask) {
        reasons[i] = reasons[i].max(Some(reason));
    }
}

/// Identifies the landmarks seen in one observation. `detections` are the blobs of one frame,
/// `mount` the camera's position on the robot, `prediction` the filter's predicted pose (x m, y m,
/// θ rad) and covariance, if any. `params` should have passed [`IdentifyParams::validate`].
pub fn identify(
    index: &LandmarkIndex,
    detections: &[Detection],
    mount: &CameraMount,
    prediction: Option<(&Vector3<f64>, &Matrix3<f64>)>,
    params: &IdentifyParams,
) -> Identification {
    let n = detections
        .len()
        .min(params.max_detections)
        .min(MAX_DETECTIONS);
    let mut out = Identification::default();
    out.rejected.over_limit = detections.len() - n;
    let detections = &detections[..n];
    let prediction = prediction
        .and_then(|(p, c)| Prediction::new(p, c))
        .map(|p| p.with_reach(params.ir_reach, mount.offset_m.z));
    let mut reasons = vec![None; n];
    let rays = prepare_rays(detections, mount, params, &mut reasons);
    let scene = Scene {
        index,
        detections,
        rays: &rays,
        params,
    };
    let mut hyps = Vec::new();
    let (usable, clustered) = scan_heights(&scene, &mut hyps, &mut reasons);
    let mut accepted = Vec::new();
    let refused = select::resolve(index, &hyps, prediction.as_ref(), params, &mut accepted);
    mark(&mut reasons, refused.ambiguous, Reason::Ambiguous);
    mark(&mut reasons, refused.gated, Reason::Gated);
    drop_repeated_landmarks(&hyps, &mut accepted, &mut reasons);
    let mut used = take_sightings(&hyps, &accepted, &mut out, &mut reasons);
    if let Some(pred) = &prediction {
        used |= take_points(
            &scene,
            usable & !clustered & !used,
            pred,
            &mut out,
            &mut reasons,
        );
    }
    out.combined = combine(&hyps, &accepted, params, &mut out.rejected);
    tally(&reasons, used, usable, &mut out.rejected);
    out
}

/// Validates every detection; refused ones get their final reason.
fn prepare_rays(
    detections: &[Detection],
    mount: &CameraMount,
    params: &IdentifyParams,
    reasons: &mut [Option<Reason>],
) -> Vec<Option<Ray>> {
    let area_ok = |a: f32| a.is_finite() && a >= params.min_area_px && a <= params.max_area_px;
    detections
        .iter()
        .zip(reasons.iter_mut())
        .map(|(d, reason)| {
            if !area_ok(d.area_px) {
                *reason = Some(Reason::BadArea);
                return None;
            }
            let ray = Ray::new(&d.bearing, d.sigma_rad, &mount.offset_m, &params.bearing).ok();
            if ray.is_none() {
                *reason = Some(Reason::BadBearing);
            }
            ray
        })
        .collect()
}

/// Clusters and matches at every height group. Returns the detections that met at least one usable
/// height, and those that were in a cluster of two or more at some height.
fn scan_heights(
    scene: &Scene,
    hyps: &mut Vec<Hypothesis>,
    reasons: &mut [Option<Reason>],
) -> (u64, u64) {
    let n = scene.rays.len();
    let zero = PlanePoint {
        xy: Vector2::zeros(),
        cov: Matrix2::zeros(),
    };
    let (mut points, mut xy, mut shift) = (vec![zero; n], vec![Vector2::zeros(); n], vec![0.0; n]);
    let mut clusters = Vec::new();
    let (mut usable, mut clustered) = (0u64, 0u64);
    for (g, hg) in scene.index.height_groups().iter().enumerate() {
        let mut here = 0u64;
        for (i, ray) in scene.rays.iter().enumerate() {
            if let Some(p) = ray.and_then(|r| r.at_height(hg.height_m, &scene.params.bearing).ok())
            {
                (points[i], xy[i]) = (p, p.xy);
                shift[i] = matching::height_shift(scene, hg, i, &p);
                here |= 1 << i;
            }
        }
        usable |= here;
        clusters.clear();
        let link = hg.max_spread_m + scene.params.link_margin_m;
        single_linkage(&xy, here, |i, j| link + shift[i] + shift[j], &mut clusters);
        for &c in clusters.iter().filter(|c| c.count_ones() >= 2) {
            clustered |= c;
            match_with_fallback(scene, g, &points, c, hyps, reasons);
        }
    }
    (usable, clustered)
}

/// Matches a cluster; if it fails whole, retries it without each one of its detections.
fn match_with_fallback(
    scene: &Scene,
    group: usize,
    points: &[PlanePoint],
    cluster: u64,
    hyps: &mut Vec<Hypothesis>,
    reasons: &mut [Option<Reason>],
) {
    let outcome = matching::match_cluster(scene, group, points, cluster, cluster, hyps);
    let reason = match outcome {
        Outcome::Matched => return,
        Outcome::UnknownSignature => Reason::UnknownSignature,
        Outcome::Geometry => Reason::Geometry,
        Outcome::TooMany => {
            mark(reasons, cluster, Reason::Ambiguous);
            return;
        }
    };
    // The weaker reason stands unless a retry's hypothesis wins or turns out ambiguous.
    mark(reasons, cluster, reason);
    let size = cluster.count_ones() as usize;
    if (3..=MAX_LEDS_PER_LANDMARK + 1).contains(&size) {
        for d in bits(cluster) {
            matching::match_cluster(scene, group, points, cluster & !(1 << d), cluster, hyps);
        }
    }
}

/// Refuses, as ambiguous, a landmark that won in two conflict groups (two disjoint clusters).
fn drop_repeated_landmarks(
    hyps: &[Hypothesis],
    accepted: &mut Vec<usize>,
    reasons: &mut [Option<Reason>],
) {
    let repeated = |h: usize, all: &[usize]| {
        all.iter()
            .any(|&o| o != h && hyps[o].landmark == hyps[h].landmark)
    };
    let all = accepted.clone();
    accepted.retain(|&h| {
        let keep = !repeated(h, &all);
        if !keep {
            mark(reasons, hyps[h].dets, Reason::Ambiguous);
        }
        keep
    });
}

/// Turns the accepted hypotheses into sightings; returns the detections they use.
fn take_sightings(
    hyps: &[Hypothesis],
    accepted: &[usize],
    out: &mut Identification,
    reasons: &mut [Option<Reason>],
) -> u64 {
    let mut used = 0u64;
    for &h in accepted {
        let hyp = &hyps[h];
        let pairs = hyp.pairs[..hyp.n]
            .iter()
            .map(|&(l, d)| (usize::from(l), usize::from(d)))
            .collect();
        out.sightings.push(Sighting {
            landmark: hyp.landmark,
            pairs,
            fix: hyp.fix,
        });
        used |= hyp.dets;
        mark(reasons, hyp.cluster & !hyp.dets, Reason::Outlier);
    }
    used
}

/// Identifies lone detections by the prediction; returns the detections used. An LED claimed by two
/// detections, or already part of a sighting, is given to neither (ambiguous).
fn take_points(
    scene: &Scene,
    lone: u64,
    prediction: &Prediction,
    out: &mut Identification,
    reasons: &mut [Option<Reason>],
) -> u64 {
    let mut found: Vec<PointSighting> = Vec::new();
    // A lone blob many times larger than every LED of the frame's landmarks is stray light.
    let largest_led = out
        .sightings
        .iter()
        .flat_map(|s| s.pairs.iter().map(|&(_, d)| scene.detections[d].area_px))
        .fold(None, |m: Option<f32>, a| Some(m.map_or(a, |m| m.max(a))));
    for i in bits(lone) {
        if largest_led
            .is_some_and(|l| scene.detections[i].area_px > scene.params.max_area_ratio * l)
        {
            mark(reasons, 1 << i, Reason::BadArea);
            continue;
        }
        let Some(ray) = &scene.rays[i] else { continue };
        let colour = scene.detections[i].colour;
        match identify_point(scene.index, i, colour, ray, prediction, scene.params) {
            PointOutcome::Found(p) => found.push(p),
            PointOutcome::Ambiguous => mark(reasons, 1 << i, Reason::Ambiguous),
            PointOutcome::NoMatch => mark(reasons, 1 << i, Reason::Lone),
        }
    }
    let in_sighting = |p: &PointSighting| {
        let same = |s: &&Sighting| s.landmark == p.landmark;
        out.sightings
            .iter()
            .filter(same)
            .any(|s| s.pairs.iter().any(|&(l, _)| l == p.led))
    };
    let mut used = 0u64;
    for p in &found {
        let claims = found
            .iter()
            .filter(|o| (o.landmark, o.led) == (p.landmark, p.led))
            .count();
        if claims == 1 && !in_sighting(p) {
            used |= 1 << p.detection;
            out.points.push(*p);
        } else {
            mark(reasons, 1 << p.detection, Reason::Ambiguous);
        }
    }
    used
}

/// One fit over every LED of every accepted landmark.
fn combine(
    hyps: &[Hypothesis],
    accepted: &[usize],
    params: &IdentifyParams,
    rejected: &mut RejectCounts,
) -> Option<Fix> {
    let corr: Vec<Correspondence> = accepted
        .iter()
        .flat_map(|&h| hyps[h].corr[..hyps[h].n].iter().copied())
        .collect();
    if corr.is_empty() {
        return None;
    }
    let fix = solver::solve(&corr, &params.solver).ok()?;
    if fix.rms_residual_m > params.max_combined_rms_m {
        rejected.combined_inconsistent = true;
        return None;
    }
    Some(fix)
}

/// Counts every unused detection once, by its strongest reason.
fn tally(reasons: &[Option<Reason>], used: u64, usable: u64, counts: &mut RejectCounts) {
    for (i, reason) in reasons.iter().enumerate() {
        if used & (1 << i) != 0 {
            continue;
        }
        let reason = reason.unwrap_or(if usable & (1 << i) != 0 {
            Reason::Lone
        } else {
            Reason::BadBearing
        });
        let slot = match reason {
            Reason::BadArea => &mut counts.bad_area,
            Reason::BadBearing => &mut counts.bad_bearing,
            Reason::Lone => &mut counts.lone,
            Reason::UnknownSignature => &mut counts.unknown_signature,
            Reason::Geometry => &mut counts.geometry,
            Reason::Gated => &mut counts.gated,
            Reason::Ambiguous => &mut counts.ambiguous,
            Reason::Outlier => &mut counts.outlier,
        };
        *slot += 1;
    }
}
