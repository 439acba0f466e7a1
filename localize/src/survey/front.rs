//! The survey's front end: picks keyframes, tracks each robot over the LEDs mapped so far, tells
//! which mapped LED each detection is (colour, then the smallest angle to its predicted bearing)
//! and starts new LEDs, so that the bundle adjustment starts close to the solution.

use asterism_model::Pose2;
use nalgebra::{Matrix3, Vector3};

use super::adjust::Problem;
use super::factors::{BearingFactor, OdometryFactor};
use super::group::{rotate, transform_point};
use super::{SurveyFrame, SurveyParams};

/// An LED the front end is mapping.
#[derive(Debug, Clone)]
pub(super) struct LedTrack {
    /// Palette index.
    pub colour: u16,
    /// World-frame rays (camera position, unit direction) of its sightings.
    rays: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// Current position estimate, metres.
    pub position: Vector3<f64>,
    /// Whether the position comes from an adjustment ([`Front::settle`]) rather than from the
    /// front end's own tracking.
    settled: bool,
}

impl LedTrack {
    /// Whether its position rests on sightings from different places.
    fn mature(&self, min_spread_rad: f64) -> bool {
        self.rays.len() >= 3 && spread(&self.rays) >= min_spread_rad
    }
}

/// Largest angle between the first ray and any other, radians.
fn spread(rays: &[(Vector3<f64>, Vector3<f64>)]) -> f64 {
    let first = rays[0].1;
    rays.iter()
        .map(|(_, d)| first.dot(d).clamp(-1.0, 1.0).acos())
        .fold(0.0, f64::max)
}

/// The front end's output: a problem for the adjustment and what each LED is.
pub(super) struct Front {
    pub problem: Problem,
    pub leds: Vec<LedTrack>,
    /// Per pose, the robot it belongs to.
    pub robots: Vec<usize>,
}

impl Front {
    /// An empty front end: no poses, no LEDs.
    pub fn new() -> Self {
        Self {
            problem: Problem::default(),
            leds: Vec::new(),
            robots: Vec::new(),
        }
    }

    /// Adds robot `robot`'s frames (in time order), its first frame at `start`: keyframes,
    /// their bearings to the LEDs mapped so far (any robot's) and new LEDs.
    pub(crate) fn add_track(
        &mut self,
        robot: usize,
        frames: &[SurveyFrame],
        start: Pose2,
        params: &SurveyParams,
    ) {
        let before = self.problem.poses.len();
        run_track(self, frames, start, params);
        let added = self.problem.poses.len() - before;
        self.robots.extend(std::iter::repeat_n(robot, added));
    }

    /// The LEDs seen at least `min_sightings` times: (position in m, colour).
    pub fn mapped(&self, min_sightings: usize) -> (Vec<Vector3<f64>>, Vec<u16>) {
        self.leds
            .iter()
            .filter(|l| l.rays.len() >= min_sightings)
            .map(|l| (l.position, l.colour))
            .unzip()
    }

    /// Moves the poses and LEDs onto an estimate (`poses`, and `leds[l]` for the LEDs it holds):
    /// each LED's rays are recast from the new poses, so later sightings refine the estimate
    /// instead of pulling back towards the front end's own.
    pub fn settle(&mut self, poses: &[Pose2], leds: &[Option<Vector3<f64>>]) {
        self.problem.poses.copy_from_slice(poses);
        for (track, led) in self.leds.iter_mut().zip(leds) {
            track.rays.clear();
            if let Some(p) = led {
                track.position = *p;
                track.settled = true;
            }
        }
        for (pose, led, f) in &self.problem.bearings {
            let pose = &self.problem.poses[*pose];
            let origin = transform_point(pose, &f.camera);
            let dir = rotate(pose.theta, &f.bearing).normalize();
            self.leds[*led].rays.push((origin, dir));
        }
    }
}

fn run_track(front: &mut Front, frames: &[SurveyFrame], start: Pose2, params: &SurveyParams) {
    let mut last: Option<(usize, Pose2, Pose2)> = None; // (pose index, pose, odometry)
    for frame in frames {
        let (predicted, odometry) = match last {
            None => (start, None),
            Some((_, pose, odo)) => {
                let delta = frame.odometry.relative_to(&odo);
                let moved = delta.x.hypot(delta.y) >= params.keyframe_distance_m
                    || delta.theta.abs() >= params.keyframe_angle_rad;
                if !moved || frame.detections.is_empty() {
                    continue;
                }
                let f = OdometryFactor::new(&odo, &frame.odometry, &params.odometry_noise);
                (pose.compose(&delta), Some(f))
            }
        };
        let pose = correct(front, frame, predicted, odometry.as_ref(), params);
        let index = front.problem.poses.len();
        front.problem.poses.push(pose);
        if let (Some((prev, ..)), Some(f)) = (last, odometry) {
            front.problem.odometry.push((prev, f));
        }
        record(front, frame, index, params);
        last = Some((index, pose, frame.odometry));
    }
}

/// The pose that best explains the frame's bearings of mature LEDs, starting from (and held to)
/// the odometry's prediction. When two or more settled LEDs are in view only they count: a
/// robot placed on an adjusted map follows that map, not the LEDs its own drift placed.
fn correct(
    front: &Front,
    frame: &SurveyFrame,
    predicted: Pose2,
    odometry: Option<&OdometryFactor>,
    params: &SurveyParams,
) -> Pose2 {
    let mut pose = predicted;
    for _ in 0..2 {
        let mut pairs: Vec<(usize, usize)> = associate(front, frame, &pose, params)
            .into_iter()
            .filter(|&(_, l)| front.leds[l].mature(params.min_spread_rad))
            .collect();
        if pairs
            .iter()
            .filter(|&&(_, l)| front.leds[l].settled)
            .count()
            >= 2
        {
            pairs.retain(|&(_, l)| front.leds[l].settled);
        }
        if pairs.len() < 2 {
            return pose;
        }
        pose = refine(front, frame, &pairs, pose, &predicted, odometry);
    }
    pose
}

/// Five Gauss–Newton steps over the pose alone, the LEDs held fixed.
fn refine(
    front: &Front,
    frame: &SurveyFrame,
    pairs: &[(usize, usize)],
    mut pose: Pose2,
    predicted: &Pose2,
    odometry: Option<&OdometryFactor>,
) -> Pose2 {
    let (s_xy, s_t) = odometry.map_or((0.5, 0.5), |f| (f.sigma_xy * 3.0, f.sigma_theta * 3.0));
    let inv = Vector3::new(1.0 / s_xy, 1.0 / s_xy, 1.0 / s_t);
    for _ in 0..5 {
        let mut h = Matrix3::from_diagonal(&inv.component_mul(&inv));
        let d = Vector3::new(
            pose.x - predicted.x,
            pose.y - predicted.y,
            asterism_model::wrap_angle(pose.theta - predicted.theta),
        );
        let mut g = d.component_mul(&inv).component_mul(&inv);
        for &(det, led) in pairs {
            let f = factor(frame, det);
            let (r, j) = f.linearize(&pose, &front.leds[led].position);
            let jp = j.fixed_columns::<3>(0);
            let w = super::factors::huber_weight(r.norm(), 2.0);
            h += jp.tr_mul(&jp) * w;
            g += jp.tr_mul(&r) * w;
        }
        let Some(step) = h.cholesky().map(|c| -c.solve(&g)) else {
            break;
        };
        pose = Pose2::new(pose.x + step.x, pose.y + step.y, pose.theta + step.z);
        if step.norm() < 1e-7 {
            break;
        }
    }
    pose
}

pub(super) fn factor(frame: &SurveyFrame, det: usize) -> BearingFactor {
    let d = &frame.detections[det];
    BearingFactor::new(d.bearing, frame.camera, d.sigma_rad)
}

/// The world ray (camera position, unit direction) of detection `det` from `pose`.
fn ray(frame: &SurveyFrame, det: usize, pose: &Pose2) -> (Vector3<f64>, Vector3<f64>) {
    let origin = transform_point(pose, &frame.camera);
    let dir = rotate(pose.theta, &frame.detections[det].bearing).normalize();
    (origin, dir)
}

/// (detection, LED) pairs: each detection with the LED of its colour whose predicted bearing
/// is nearest, within the gate, one to one (closest pairs first).
fn associate(
    front: &Front,
    frame: &SurveyFrame,
    pose: &Pose2,
    params: &SurveyParams,
) -> Vec<(usize, usize)> {
    let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
    for (det, d) in frame.detections.iter().enumerate() {
        let (origin, dir) = ray(frame, det, pose);
        for (l, led) in front.leds.iter().enumerate() {
            if led.colour != d.colour {
                continue;
            }
            let to = led.position - origin;
            let n = to.norm();
            if n < 1e-6 {
                continue;
            }
            let angle = (to / n).dot(&dir).clamp(-1.0, 1.0).acos();
            if angle <= params.gate_rad {
                candidates.push((angle, det, l));
            }
        }
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut used_det, mut used_led) = (Vec::new(), Vec::new());
    let mut pairs = Vec::new();
    for (_, det, l) in candidates {
        if !used_det.contains(&det) && !used_led.contains(&l) {
            used_det.push(det);
            used_led.push(l);
            pairs.push((det, l));
        }
    }
    pairs
}

/// Adds the frame's bearings at pose `index`: to the LEDs they are, or to new LEDs.
fn record(front: &mut Front, frame: &SurveyFrame, index: usize, params: &SurveyParams) {
    let pose = front.problem.poses[index];
    let pairs = associate(front, frame, &pose, params);
    for det in 0..frame.detections.len() {
        let (origin, dir) = ray(frame, det, &pose);
        let led = match pairs.iter().find(|(d, _)| *d == det) {
            Some(&(_, l)) => l,
            None => {
                let depth = (params.height_guess_m - origin.z).max(0.3);
                front.leds.push(LedTrack {
                    colour: frame.detections[det].colour,
                    rays: Vec::new(),
                    position: origin + dir * (depth / dir.z.max(0.1)),
                    settled: false,
                });
                front.leds.len() - 1
            }
        };
        let track = &mut front.leds[led];
        track.rays.push((origin, dir));
        if let Some(p) = triangulate(&track.rays, params.min_spread_rad) {
            track.position = p;
        }
        front
            .problem
            .bearings
            .push((index, led, factor(frame, det)));
    }
}

/// The point nearest to every ray in the least-squares sense, once the rays spread enough.
fn triangulate(rays: &[(Vector3<f64>, Vector3<f64>)], min_spread_rad: f64) -> Option<Vector3<f64>> {
    if rays.len() < 2 || spread(rays) < min_spread_rad {
        return None;
    }
    let (mut a, mut b) = (Matrix3::zeros(), Vector3::zeros());
    for (o, d) in rays {
        let p = Matrix3::identity() - d * d.transpose();
        a += p;
        b += p * o;
    }
    a.cholesky().map(|c| c.solve(&b))
}
