//! Survey: a landmark map built from the robots' own detections instead of a tape survey (pure
//! maths: no I/O).
//!
//! Robots drive through the site streaming odometry and LED bearings with colour. The front end
//! ([`front`]) picks keyframes, tracks the robots over the LEDs mapped so far and starts new
//! ones; the bundle adjustment ([`adjust`]) then estimates every keyframe pose and every LED
//! position jointly from all bearings and odometry increments (robust Huber loss on the
//! bearings). LEDs closer than a landmark's spread become landmarks ([`group`]). The frame is the
//! first robot's start, or — when reference landmarks are given and found — the map's: the built
//! landmarks that match the references by colours and shape fix the planar transform, and the
//! references' LEDs then enter the adjustment as priors.

pub mod adjust;
pub mod factors;
mod front;
pub mod group;
pub mod health;

#[cfg(test)]
mod tests;

use asterism_model::Pose2;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use crate::locate::{Detection, MapLandmark};
pub use adjust::{AdjustError, AdjustParams, Adjusted};
pub use factors::OdometryNoise;

/// One camera frame of a surveying robot.
#[derive(Debug, Clone, PartialEq)]
pub struct SurveyFrame {
    /// Which robot (index into the survey's robots).
    pub robot: usize,
    /// Cumulative odometry at the frame (the robot's odometry frame).
    pub odometry: Pose2,
    /// The camera's optical centre in the base frame, metres.
    pub camera: Vector3<f64>,
    /// The LEDs detected, bearings in the base frame.
    pub detections: Vec<Detection>,
}

/// How a survey is estimated.
#[derive(Debug, Clone, PartialEq)]
pub struct SurveyParams {
    /// A new keyframe after this much driving, metres.
    pub keyframe_distance_m: f64,
    /// ... or this much turning, radians.
    pub keyframe_angle_rad: f64,
    /// Largest angle between a detection and a mapped LED's predicted bearing for the two to be
    /// the same LED, radians.
    pub gate_rad: f64,
    /// Ceiling height where a new LED is first placed, metres above the floor (the adjustment
    /// finds the true height from parallax).
    pub height_guess_m: f64,
    /// Smallest angle between an LED's sightings before its position is triangulated, radians.
    pub min_spread_rad: f64,
    /// LEDs seen fewer times are left out of the result.
    pub min_sightings: usize,
    /// The odometry's error model.
    pub odometry_noise: OdometryNoise,
    /// LEDs closer than this are one landmark, metres (the map's `max_led_spread_m`).
    pub landmark_spread_m: f64,
    /// Largest pairwise-distance mismatch of a built landmark with a reference one, metres.
    pub shape_tolerance_m: f64,
    /// σ of a reference LED's surveyed position, metres.
    pub reference_sigma_m: f64,
    /// σ of the prior on each robot's camera tilt, radians; each robot's tilt is estimated with
    /// the map when > 0.
    pub tilt_sigma_rad: f64,
    /// The adjustment's settings.
    pub adjust: AdjustParams,
}

impl Default for SurveyParams {
    fn default() -> Self {
        Self {
            keyframe_distance_m: 0.05,
            keyframe_angle_rad: 0.05,
            gate_rad: 0.03,
            height_guess_m: 3.0,
            min_spread_rad: 0.03,
            min_sightings: 5,
            odometry_noise: OdometryNoise::default(),
            landmark_spread_m: 0.5,
            shape_tolerance_m: 0.03,
            reference_sigma_m: 0.002,
            tilt_sigma_rad: 0.01,
            adjust: AdjustParams::default(),
        }
    }
}

/// One surveyed LED.
#[derive(Debug, Clone, PartialEq)]
pub struct SurveyedLed {
    /// Palette index.
    pub colour: u16,
    /// Position (map frame), metres.
    pub position: Vector3<f64>,
    /// Its marginal covariance, m².
    pub covariance: Matrix3<f64>,
    /// Bearings of it that the estimate used.
    pub sightings: usize,
}

/// One surveyed landmark.
#[derive(Debug, Clone, PartialEq)]
pub struct SurveyedLandmark {
    /// Its LEDs (indices into [`Survey::leds`]).
    pub leds: Vec<usize>,
    /// The reference landmark it was matched to, if any (index into the references).
    pub reference: Option<usize>,
}

/// A survey's estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Survey {
    /// The LEDs found.
    pub leds: Vec<SurveyedLed>,
    /// The LEDs grouped into landmarks.
    pub landmarks: Vec<SurveyedLandmark>,
    /// Keyframe poses (robot, pose in the map frame), in the order given.
    pub poses: Vec<(usize, Pose2)>,
    /// Bearings used.
    pub bearings: usize,
    /// RMS whitened bearing residual (≈ 1 when the bearings' σ is right).
    pub rms_bearing: f64,
    /// Bearings more than 3 σ off.
    pub outliers: usize,
    /// Adjustment iterations, over all rounds.
    pub iterations: usize,
    /// Reference landmarks that anchor the frame; 0 when it is the first robot's start.
    pub anchored_to: usize,
    /// Each robot's camera tilt correction (about base x, then y, radians) with its covariance
    /// (rad²); empty when tilts are not estimated.
    pub tilts: Vec<(Vector2<f64>, Matrix2<f64>)>,
}

/// Why a survey could not be estimated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SurveyError {
    /// The adjustment failed.
    #[error(transparent)]
    Adjust(#[from] AdjustError),
    /// A robot other than the first has no start pose.
    #[error("robot {0} has no start pose; only the first robot may start at the survey's origin")]
    NoStart(usize),
}

/// Estimates the map surveyed by `frames` (each robot's in time order). `starts[r]` is robot
/// `r`'s start pose when known (robot 0's defaults to the origin); `references` are landmarks
/// whose positions are known.
pub fn survey(
    frames: &[SurveyFrame],
    starts: &[Option<Pose2>],
    references: &[MapLandmark],
    params: &SurveyParams,
) -> Result<Survey, SurveyError> {
    let robots = frames.iter().map(|f| f.robot + 1).max().unwrap_or(0);
    let tracks: Vec<Vec<SurveyFrame>> = (0..robots)
        .map(|r| frames.iter().filter(|f| f.robot == r).cloned().collect())
        .collect();
    let mut start_poses = Vec::with_capacity(robots);
    for r in 0..robots {
        match (starts.get(r).copied().flatten(), r) {
            (Some(p), _) => start_poses.push(p),
            (None, 0) => start_poses.push(Pose2::new(0.0, 0.0, 0.0)),
            (None, r) => return Err(SurveyError::NoStart(r)),
        }
    }
    let slices: Vec<&[SurveyFrame]> = tracks.iter().map(Vec::as_slice).collect();
    let built = front::build(&slices, &start_poses, params);
    let robots = built.robots.clone();
    let (mut problem, colours) = prune(built, params);
    // Each robot's first keyframe is held at its start until references hold the frame.
    problem.pose_priors = (0..robots.len())
        .filter(|&k| k == 0 || robots[k] != robots[k - 1])
        .map(|k| (k, start_poses[robots[k]], 1e-4, 1e-4))
        .collect();
    add_height_priors(&mut problem, params);
    if params.tilt_sigma_rad > 0.0 {
        problem.pose_robot.clone_from(&robots);
        problem.tilts = vec![Vector2::zeros(); start_poses.len()];
        problem.tilt_sigma_rad = params.tilt_sigma_rad;
    }
    let mut adjusted = adjust::adjust(&mut problem, &params.adjust)?;
    let mut iterations = adjusted.iterations;
    let mut groups = group::landmarks(&problem.leds, params.landmark_spread_m);
    let matches = group::match_references(
        &groups,
        &colours,
        &problem.leds,
        references,
        params.shape_tolerance_m,
    );
    if let Some(t) = anchor(&matches, &problem.leds, references) {
        reanchor(&mut problem, &t, &matches, references, params);
        adjusted = adjust::adjust(&mut problem, &params.adjust)?;
        iterations += adjusted.iterations;
        groups = group::landmarks(&problem.leds, params.landmark_spread_m);
    }
    let matched: Vec<(usize, usize)> = group::match_references(
        &groups,
        &colours,
        &problem.leds,
        references,
        params.shape_tolerance_m,
    )
    .into_iter()
    .map(|m| (m.group, m.reference))
    .collect();
    let estimate = Estimate {
        problem: &problem,
        colours: &colours,
        robots: &robots,
        adjusted: &adjusted,
    };
    Ok(estimate.result(groups, &matched, iterations))
}

/// A weak prior on every LED's height (σ 1 m about the guess): it only matters for an LED seen
/// with almost no parallax, whose depth the bearings leave open.
fn add_height_priors(problem: &mut adjust::Problem, params: &SurveyParams) {
    let prior = Vector3::new(0.0, 0.0, params.height_guess_m);
    let sigma = Vector3::new(1e4, 1e4, 1.0);
    problem.led_priors = (0..problem.leds.len()).map(|l| (l, prior, sigma)).collect();
}

/// Drops LEDs seen fewer than `min_sightings` times and renumbers the rest.
fn prune(built: front::Front, params: &SurveyParams) -> (adjust::Problem, Vec<u16>) {
    let mut problem = built.problem;
    let mut count = vec![0usize; built.leds.len()];
    for (_, l, _) in &problem.bearings {
        count[*l] += 1;
    }
    let mut renumber = vec![usize::MAX; built.leds.len()];
    let mut leds = Vec::new();
    let mut colours = Vec::new();
    for (l, track) in built.leds.iter().enumerate() {
        if count[l] >= params.min_sightings {
            renumber[l] = leds.len();
            leds.push(track.position);
            colours.push(track.colour);
        }
    }
    problem.leds = leds;
    problem.bearings = problem
        .bearings
        .into_iter()
        .filter(|(_, l, _)| renumber[*l] != usize::MAX)
        .map(|(a, l, f)| (a, renumber[l], f))
        .collect();
    (problem, colours)
}

/// The planar transform from the survey's frame to the references', from every matched LED.
fn anchor(
    matches: &[group::ReferenceMatch],
    leds: &[Vector3<f64>],
    references: &[MapLandmark],
) -> Option<Pose2> {
    let (mut from, mut to) = (Vec::new(), Vec::new());
    for m in matches {
        for &(built, r) in &m.pairs {
            from.push(leds[built]);
            to.push(references[m.reference].leds[r].position);
        }
    }
    group::rigid_2d(&from, &to)
}

/// Moves the estimate into the references' frame and replaces the start priors by priors on the
/// matched LEDs at their surveyed positions.
fn reanchor(
    problem: &mut adjust::Problem,
    t: &Pose2,
    matches: &[group::ReferenceMatch],
    references: &[MapLandmark],
    params: &SurveyParams,
) {
    for pose in &mut problem.poses {
        *pose = t.compose(pose);
    }
    for led in &mut problem.leds {
        *led = group::transform_point(t, led);
    }
    problem.pose_priors.clear();
    let sigma = Vector3::repeat(params.reference_sigma_m);
    for m in matches {
        for &(built, r) in &m.pairs {
            let p = references[m.reference].leds[r].position;
            problem.led_priors.push((built, p, sigma));
        }
    }
}

/// What the adjustment reached, to be reported.
struct Estimate<'a> {
    problem: &'a adjust::Problem,
    colours: &'a [u16],
    robots: &'a [usize],
    adjusted: &'a Adjusted,
}

impl Estimate<'_> {
    fn result(
        &self,
        groups: Vec<Vec<usize>>,
        matched: &[(usize, usize)],
        iterations: usize,
    ) -> Survey {
        let problem = self.problem;
        let mut sightings = vec![0usize; problem.leds.len()];
        for (_, l, _) in &problem.bearings {
            sightings[*l] += 1;
        }
        Survey {
            leds: (0..problem.leds.len())
                .map(|l| SurveyedLed {
                    colour: self.colours[l],
                    position: problem.leds[l],
                    covariance: self.adjusted.led_covariances[l],
                    sightings: sightings[l],
                })
                .collect(),
            landmarks: groups
                .into_iter()
                .enumerate()
                .map(|(g, leds)| SurveyedLandmark {
                    leds,
                    reference: matched.iter().find(|(mg, _)| *mg == g).map(|(_, r)| *r),
                })
                .collect(),
            poses: self
                .robots
                .iter()
                .copied()
                .zip(problem.poses.iter().copied())
                .collect(),
            bearings: problem.bearings.len(),
            rms_bearing: self.adjusted.rms_bearing,
            outliers: self.adjusted.outliers,
            iterations,
            anchored_to: matched.len(),
            tilts: problem
                .tilts
                .iter()
                .copied()
                .zip(self.adjusted.tilt_covariances.iter().copied())
                .collect(),
        }
    }
}
