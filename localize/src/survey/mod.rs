//! Survey: a landmark map built from the robots' own detections instead of a tape survey (pure
//! maths: no I/O).
//!
//! One or more robots drive through the site streaming odometry and LED bearings with colour.
//! The front end ([`front`]) picks keyframes, tracks each robot over the LEDs mapped so far (by
//! any robot: a second robot's sightings of an LED the first mapped are bearings of that one
//! LED) and starts new ones; the bundle adjustment ([`adjust`]) then estimates every keyframe
//! pose and every LED position jointly from all bearings and each robot's odometry increments
//! (robust Huber loss on the bearings). LEDs closer than a landmark's spread become landmarks
//! ([`group`]).
//!
//! The frame is the first robot's start, or — when reference landmarks are given and found —
//! the map's: the built landmarks that match the references by colours and shape fix the planar
//! transform, and the references' LEDs then enter the adjustment as priors. Another robot starts
//! where it is told to, or else is relocalized ([`relocate`]): its frames are scanned in time
//! order until one sees whole landmarks of the map built so far (colours and shape, through the
//! localizer's identification), the pose of that frame is carried back to its first frame
//! through its odometry, and its track joins the front end. A frame whose landmarks disagree on
//! the pose is passed over; a robot that never relocalizes is left out and reported.

pub mod adjust;
pub mod checks;
mod factors;
mod front;
pub mod group;
pub mod health;
mod loops;
mod relocate;
pub mod synthetic;

#[cfg(test)]
mod tests;

use asterism_model::Pose2;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use crate::locate::{Detection, MapLandmark};
pub use adjust::AdjustParams;
pub use adjust::{AdjustError, Adjusted};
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
    /// Farthest a landmark mapped a second time may lie from its first copy to be merged into it
    /// (loop closure), metres.
    pub loop_radius_m: f64,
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
            loop_radius_m: 1.0,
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
    /// Keyframe poses (robot, pose in the map frame): robot by robot in the order they were
    /// placed (known starts first), each robot's in time order.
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
    /// Robots with frames but no known start that never relocalized on the map: their frames
    /// are left out of the estimate.
    pub unplaced_robots: Vec<usize>,
    /// Each robot's camera tilt correction (about base x, then y, radians) with its covariance
    /// (rad²); empty when tilts are not estimated.
    pub tilts: Vec<(Vector2<f64>, Matrix2<f64>)>,
}

/// Why a survey could not be estimated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SurveyError {
    /// The adjustment failed (also when no robot with a start recorded anything).
    #[error(transparent)]
    Adjust(#[from] AdjustError),
}

/// Estimates the map surveyed by `frames` (each robot's in time order). `starts[r]` is robot
/// `r`'s start pose when known (robot 0's defaults to the origin; any other robot without one is
/// relocalized on the map, or reported in [`Survey::unplaced_robots`]); `references` are
/// landmarks whose positions are known.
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
    let known: Vec<Option<Pose2>> = (0..robots)
        .map(|r| match (starts.get(r).copied().flatten(), r) {
            (None, 0) => Some(Pose2::new(0.0, 0.0, 0.0)),
            (start, _) => start,
        })
        .collect();
    let (built, unplaced_robots, settling) = place_robots(&tracks, &known, params);
    let robots = built.robots.clone();
    let (mut problem, colours, _) = problem_of(&built, &known, params);
    let adjusted = adjust::adjust(&mut problem, &params.adjust)?;
    let (mut adjusted, colours, closing) = close_loops(&mut problem, colours, adjusted, params)?;
    let mut iterations = settling + closing;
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
    let mut result = estimate.result(groups, &matched, iterations);
    result.unplaced_robots = unplaced_robots;
    Ok(result)
}

/// Runs the front end over every robot that can be placed: first those with a known start (in
/// robot order), then, one at a time, any other robot that relocalizes on the map built so far
/// (the lowest-numbered that does, again until none does). Before each relocalization the front
/// end is settled onto the adjustment of what it holds, so that the next robot is placed and
/// tracked in a map whose scale is the odometry's, not the front end's drift. Returns the front
/// end, the robots with frames that were never placed, and the settling adjustments' iterations.
fn place_robots(
    tracks: &[Vec<SurveyFrame>],
    known: &[Option<Pose2>],
    params: &SurveyParams,
) -> (front::Front, Vec<usize>, usize) {
    let mut built = front::Front::new();
    let mut waiting = Vec::new();
    for (r, track) in tracks.iter().enumerate() {
        match known[r] {
            Some(start) => built.add_track(r, track, start, params),
            None if !track.is_empty() => waiting.push(r),
            None => {}
        }
    }
    let mut iterations = 0;
    while !waiting.is_empty() {
        iterations += settle(&mut built, known, params);
        let (positions, colours) = built.mapped(params.min_sightings);
        let placed = waiting.iter().enumerate().find_map(|(i, &r)| {
            relocate::relocalize(&positions, &colours, &tracks[r], params).map(|s| (i, s))
        });
        let Some((i, start)) = placed else {
            break;
        };
        let r = waiting.remove(i);
        built.add_track(r, &tracks[r], start, params);
    }
    (built, waiting, iterations)
}

/// Adjusts what the front end holds and moves it onto the estimate; returns the iterations (0
/// when the adjustment fails: the front end is then left as it was).
fn settle(built: &mut front::Front, known: &[Option<Pose2>], params: &SurveyParams) -> usize {
    let (mut problem, _, kept) = problem_of(built, known, params);
    let Ok(adjusted) = adjust::adjust(&mut problem, &params.adjust) else {
        return 0;
    };
    let leds: Vec<Option<Vector3<f64>>> = kept.iter().map(|k| k.map(|l| problem.leds[l])).collect();
    built.settle(&problem.poses, &leds);
    adjusted.iterations
}

/// The adjustment's problem from the front end: LEDs seen fewer than `min_sightings` times
/// dropped, each known start holding its robot's first keyframe (a relocalized robot is held by
/// the LEDs it shares with the others), a weak height prior on every LED. Returns it, its LEDs'
/// colours, and for each front-end LED its index in the problem.
fn problem_of(
    built: &front::Front,
    known: &[Option<Pose2>],
    params: &SurveyParams,
) -> (adjust::Problem, Vec<u16>, Vec<Option<usize>>) {
    let (mut problem, colours, kept) = prune(built, params);
    let robots = &built.robots;
    problem.pose_priors = (0..robots.len())
        .filter(|&k| k == 0 || robots[k] != robots[k - 1])
        .filter_map(|k| known[robots[k]].map(|start| (k, start, 1e-4, 1e-4)))
        .collect();
    add_height_priors(&mut problem, params);
    if params.tilt_sigma_rad > 0.0 {
        // Each robot's camera tilt is solved with the map.
        problem.pose_robot.clone_from(robots);
        problem.tilts = vec![Vector2::zeros(); known.len()];
        problem.tilt_sigma_rad = params.tilt_sigma_rad;
    }
    (problem, colours, kept)
}

/// The problem the adjustment starts from for one robot's `frames` (its start the origin): the
/// front end's keyframes and LEDs with the priors [`survey`] gives them, for benchmarks of the
/// adjustment's solver.
pub fn initial_problem(frames: &[SurveyFrame], params: &SurveyParams) -> adjust::Problem {
    let known = [Some(Pose2::new(0.0, 0.0, 0.0))];
    let track: Vec<SurveyFrame> = frames.iter().filter(|f| f.robot == 0).cloned().collect();
    let (built, _, _) = place_robots(&[track], &known, params);
    problem_of(&built, &known, params).0
}

/// Merges landmarks the front end mapped twice (see [`loops`]) and adjusts again, up to three
/// rounds; returns the adjustment, the LEDs' colours and the iterations run.
fn close_loops(
    problem: &mut adjust::Problem,
    mut colours: Vec<u16>,
    mut adjusted: Adjusted,
    params: &SurveyParams,
) -> Result<(Adjusted, Vec<u16>, usize), SurveyError> {
    let mut iterations = adjusted.iterations;
    let p = loops::LoopParams {
        radius_m: params.loop_radius_m,
        tolerance_m: params.shape_tolerance_m,
        spread_m: params.landmark_spread_m,
    };
    for _ in 0..3 {
        let pairs = loops::copies(problem, &colours, &p);
        if pairs.is_empty() {
            break;
        }
        colours = loops::merge(problem, &colours, &pairs);
        add_height_priors(problem, params);
        adjusted = adjust::adjust(problem, &params.adjust)?;
        iterations += adjusted.iterations;
    }
    Ok((adjusted, colours, iterations))
}

/// A weak prior on every LED's height (σ 1 m about the guess): it only matters for an LED seen
/// with almost no parallax, whose depth the bearings leave open.
fn add_height_priors(problem: &mut adjust::Problem, params: &SurveyParams) {
    let prior = Vector3::new(0.0, 0.0, params.height_guess_m);
    let sigma = Vector3::new(1e4, 1e4, 1.0);
    problem.led_priors = (0..problem.leds.len()).map(|l| (l, prior, sigma)).collect();
}

/// Drops LEDs seen fewer than `min_sightings` times and renumbers the rest; returns the problem,
/// its LEDs' colours and each front-end LED's new index.
fn prune(
    built: &front::Front,
    params: &SurveyParams,
) -> (adjust::Problem, Vec<u16>, Vec<Option<usize>>) {
    let mut problem = built.problem.clone();
    let mut count = vec![0usize; built.leds.len()];
    for (_, l, _) in &problem.bearings {
        count[*l] += 1;
    }
    let mut renumber = vec![None; built.leds.len()];
    let mut leds = Vec::new();
    let mut colours = Vec::new();
    for (l, track) in built.leds.iter().enumerate() {
        if count[l] >= params.min_sightings {
            renumber[l] = Some(leds.len());
            leds.push(track.position);
            colours.push(track.colour);
        }
    }
    problem.leds = leds;
    problem.bearings = std::mem::take(&mut problem.bearings)
        .into_iter()
        .filter_map(|(a, l, f)| renumber[l].map(|l| (a, l, f)))
        .collect();
    (problem, colours, renumber)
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
            unplaced_robots: Vec::new(),
            tilts: problem
                .tilts
                .iter()
                .copied()
                .zip(self.adjusted.tilt_covariances.iter().copied())
                .collect(),
        }
    }
}
