//! A surveyed site from synthetic bearings: a robot drives a lawnmower path under a grid of
//! three-LED landmarks with noisy odometry and noisy bearings; the survey must find every
//! landmark once, at the right place.

use super::synthetic::{frames, lawnmower, path, robot_frames, site};
use super::*;
use crate::locate::MapLed;

/// For each true LED, the distance to the surveyed LED of its colour nearest to it, after the
/// planar rigid transform that best fits the survey onto the truth ("after anchoring": what is
/// left is the map's shape error, not where its frame sits).
fn errors(truth: &[MapLandmark], survey: &Survey) -> Vec<f64> {
    fitted_errors(truth, survey).1
}

/// [`errors`] and the planar transform from the survey's frame onto the truth's.
fn fitted_errors(truth: &[MapLandmark], survey: &Survey) -> (Pose2, Vec<f64>) {
    let pairs: Vec<(Vector3<f64>, Vector3<f64>)> = truth
        .iter()
        .flat_map(|l| &l.leds)
        .filter_map(|t| {
            survey
                .leds
                .iter()
                .filter(|s| s.colour == t.colour)
                .map(|s| s.position)
                .min_by(|a, b| (a - t.position).norm().total_cmp(&(b - t.position).norm()))
                .map(|s| (s, t.position))
        })
        .collect();
    let (from, to): (Vec<_>, Vec<_>) = pairs.iter().copied().unzip();
    let fit = group::rigid_2d(&from, &to).expect("enough LEDs");
    let e = pairs
        .iter()
        .map(|(s, t)| (group::transform_point(&fit, s) - t).norm())
        .collect();
    (fit, e)
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn a_site_surveyed_from_one_reference_landmark_is_found_within_a_centimetre() {
    let site = site();
    let truth = path();
    // The robot starts somewhere unknown; only landmark 12 (the middle) is surveyed by hand.
    let frames = frames(&truth, &site, 7);
    let references = vec![site[12].clone()];
    let params = SurveyParams {
        landmark_spread_m: 0.3,
        ..SurveyParams::default()
    };
    let survey = survey(&frames, &[None], &references, &params).unwrap();
    assert_eq!(survey.anchored_to, 1, "the reference landmark is found");
    assert_eq!(
        survey.leds.len(),
        75,
        "every LED once: none split, none merged"
    );
    assert_eq!(survey.landmarks.len(), 25);
    assert!(survey.landmarks.iter().all(|l| l.leds.len() == 3));
    let e = errors(&site, &survey);
    let (rms_m, worst) = (rms(&e), e.iter().copied().fold(0.0, f64::max));
    assert!(
        rms_m < 0.01 && worst < 0.03,
        "RMS {rms_m} m, worst {worst} m"
    );
    // The bearings' residuals are their noise: the associations are right.
    assert!(survey.rms_bearing < 1.3, "{}", survey.rms_bearing);
    assert!(
        survey
            .leds
            .iter()
            .all(|l| l.covariance.trace() > 0.0 && l.sightings >= 5)
    );
}

#[test]
fn without_references_the_map_is_in_the_first_robots_start_frame() {
    let site = site();
    let truth = path();
    let frames = frames(&truth, &site, 11);
    let params = SurveyParams {
        landmark_spread_m: 0.3,
        ..SurveyParams::default()
    };
    let survey = survey(&frames, &[None], &[], &params).unwrap();
    assert_eq!((survey.anchored_to, survey.leds.len()), (0, 75));
    // The true site seen from the true start: moved into the start's frame it matches.
    let start = truth[0];
    let in_start: Vec<MapLandmark> = site
        .iter()
        .map(|l| MapLandmark {
            id: l.id.clone(),
            leds: l
                .leds
                .iter()
                .map(|d| {
                    let p = Pose2::new(d.position.x, d.position.y, 0.0).relative_to(&start);
                    MapLed {
                        colour: d.colour,
                        position: Vector3::new(p.x, p.y, d.position.z),
                    }
                })
                .collect(),
        })
        .collect();
    // Without a reference nothing but the odometry (1 % long here) gives the scale: the map
    // comes out about 1 % large, a few centimetres at the edge of a 6 m site.
    let e = errors(&in_start, &survey);
    assert!(rms(&e) < 0.05, "RMS {} m", rms(&e));
    let span = |a: &Vector3<f64>, b: &Vector3<f64>| (a - b).xy().norm();
    let (first, last) = (
        &survey.leds[0].position,
        &survey.leds[survey.leds.len() - 1].position,
    );
    let truth_span = {
        let find = |p: &Vector3<f64>, colour| {
            in_start
                .iter()
                .flat_map(|l| &l.leds)
                .filter(|d| d.colour == colour)
                .min_by(|a, b| (a.position - p).norm().total_cmp(&(b.position - p).norm()))
                .unwrap()
                .position
        };
        span(
            &find(first, survey.leds[0].colour),
            &find(last, survey.leds[survey.leds.len() - 1].colour),
        )
    };
    let scale = span(first, last) / truth_span;
    assert!((scale - 1.01).abs() < 0.004, "scale {scale}");
}

/// How far a surveyed pose (moved by `fit`) is from the nearest of `truth`: metres, and radians
/// to that nearest pose's heading.
fn pose_error(fit: &Pose2, pose: &Pose2, truth: &[Pose2]) -> (f64, f64) {
    let p = fit.compose(pose);
    let near = truth
        .iter()
        .min_by(|a, b| {
            (a.x - p.x)
                .hypot(a.y - p.y)
                .total_cmp(&(b.x - p.x).hypot(b.y - p.y))
        })
        .expect("a true path");
    let d = (near.x - p.x).hypot(near.y - p.y);
    (d, asterism_model::wrap_angle(p.theta - near.theta).abs())
}

#[test]
fn a_second_robot_with_an_unknown_start_is_relocalized_and_shares_the_leds() {
    let site = site();
    // Robot 0 drives the south rows, robot 1 the north ones the other way; the middle row is
    // seen by both. Robot 1's odometry has its own, arbitrary origin.
    let (truth0, truth1) = (lawnmower(&[0.0, 1.5], false), lawnmower(&[6.0, 4.5], true));
    let mut frames = frames(&truth0, &site, 7);
    frames.extend(robot_frames(
        1,
        Pose2::new(-12.0, 40.0, 2.3),
        &truth1,
        &site,
        13,
    ));
    let params = SurveyParams {
        landmark_spread_m: 0.3,
        ..SurveyParams::default()
    };
    let t = std::time::Instant::now();
    let survey = survey(&frames, &[None, None], &[site[12].clone()], &params).unwrap();
    let solve_s = t.elapsed().as_secs_f64();
    assert!(survey.unplaced_robots.is_empty());
    assert_eq!(survey.anchored_to, 1);
    // One physical LED is one surveyed LED, whichever robots saw it.
    assert_eq!(survey.leds.len(), 75, "every LED once");
    assert_eq!(survey.landmarks.len(), 25);
    assert!(survey.landmarks.iter().all(|l| l.leds.len() == 3));
    let (fit, e) = fitted_errors(&site, &survey);
    let (rms_m, worst) = (rms(&e), e.iter().copied().fold(0.0, f64::max));
    let mut keyframes = [0usize; 2];
    let (mut worst_pose, mut worst_turn) = (0.0f64, 0.0f64);
    for (robot, pose) in &survey.poses {
        keyframes[*robot] += 1;
        let truth = if *robot == 0 { &truth0 } else { &truth1 };
        let (d, turn) = pose_error(&fit, pose, truth);
        (worst_pose, worst_turn) = (worst_pose.max(d), worst_turn.max(turn));
    }
    let first1 = survey.poses.iter().find(|(r, _)| *r == 1).unwrap().1;
    let start = fit.compose(&first1);
    let start_error = (start.x - truth1[0].x).hypot(start.y - truth1[0].y);
    eprintln!(
        "two robots: LED RMS {:.1} mm, worst {:.1} mm (shape), keyframes {keyframes:?}, worst pose \
         {:.1} mm / {:.1} mrad, robot 1 start off by {:.1} mm, rms bearing {:.2}, {solve_s:.1} s",
        rms_m * 1e3,
        worst * 1e3,
        worst_pose * 1e3,
        worst_turn * 1e3,
        start_error * 1e3,
        survey.rms_bearing
    );
    // As good as one robot over the whole site (1 cm RMS, 3 cm worst), with a margin.
    assert!(
        rms_m < 0.012 && worst < 0.035,
        "RMS {rms_m} m, worst {worst} m"
    );
    assert!(survey.rms_bearing < 1.3, "{}", survey.rms_bearing);
    assert!(keyframes[1] > 100, "{keyframes:?}");
    assert!(
        worst_pose < 0.03 && worst_turn < 0.02,
        "{worst_pose} m, {worst_turn} rad"
    );
    assert!(start_error < 0.03, "robot 1 starts {start_error} m off");
}

#[test]
fn a_robot_that_never_sees_a_mapped_landmark_is_left_out_and_reported() {
    let site = site();
    let truth0: Vec<Pose2> = lawnmower(&[0.0], false).into_iter().take(200).collect();
    // Robot 1 drives under landmarks of the same colours but another shape, far away.
    let elsewhere: Vec<MapLandmark> = site
        .iter()
        .map(|l| MapLandmark {
            id: l.id.clone(),
            leds: l
                .leds
                .iter()
                .enumerate()
                .map(|(i, d)| MapLed {
                    colour: d.colour,
                    position: d.position
                        + Vector3::new(100.0 + 0.1 * i as f64, 0.1 * i as f64, 0.0),
                })
                .collect(),
        })
        .collect();
    let truth1: Vec<Pose2> = truth0
        .iter()
        .map(|p| Pose2::new(p.x + 100.0, p.y, p.theta))
        .collect();
    let mut frames = frames(&truth0, &site, 3);
    frames.extend(robot_frames(
        1,
        Pose2::new(5.0, 5.0, 1.0),
        &truth1,
        &elsewhere,
        5,
    ));
    let params = SurveyParams {
        landmark_spread_m: 0.3,
        ..SurveyParams::default()
    };
    let survey = survey(&frames, &[None, None], &[], &params).unwrap();
    assert_eq!(survey.unplaced_robots, vec![1]);
    assert!(survey.poses.iter().all(|(r, _)| *r == 0));
}

/// The frames as a camera tilted against its believed mount records them: every bearing turned
/// back by the correction `tilt` (about base x, then y, radians) that would undo it.
fn tilted(mut frames: Vec<SurveyFrame>, tilt: Vector2<f64>) -> Vec<SurveyFrame> {
    let back = nalgebra::Rotation3::from_euler_angles(tilt.x, tilt.y, 0.0).inverse();
    for d in frames.iter_mut().flat_map(|f| &mut f.detections) {
        d.bearing = back * d.bearing;
    }
    frames
}

#[test]
fn a_robots_camera_tilt_is_estimated_with_the_map() {
    let site = site();
    let truth = Vector2::new(2.0e-3, -1.5e-3);
    let frames = tilted(frames(&path(), &site, 7), truth);
    let params = SurveyParams {
        landmark_spread_m: 0.3,
        ..SurveyParams::default()
    };
    let survey = survey(&frames, &[None], &[site[12].clone()], &params).unwrap();
    assert_eq!((survey.leds.len(), survey.landmarks.len()), (75, 25));
    let (tilt, cov) = survey.tilts[0];
    assert!(
        (tilt - truth).norm() < 3e-4,
        "estimated {tilt:?} for {truth:?}"
    );
    assert!(
        cov[(0, 0)].sqrt() < 3e-4 && cov[(1, 1)].sqrt() < 3e-4,
        "{cov:?}"
    );
    let e = errors(&site, &survey);
    assert!(rms(&e) < 0.01, "shape RMS {} m", rms(&e));
}
