//! A surveyed site from synthetic bearings: a robot drives a lawnmower path under a grid of
//! three-LED landmarks with noisy odometry and noisy bearings; the survey must find every
//! landmark once, at the right place.

use super::*;
use crate::locate::MapLed;

/// A fixed-seed generator (xorshift64*) with Gaussian draws.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn gauss(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-12), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// A 5 × 5 grid of landmarks 1.5 m apart at 2.8 m, each of three LEDs with its own colours.
fn site() -> Vec<MapLandmark> {
    let mut out = Vec::new();
    for i in 0..25 {
        let (cx, cy) = (1.5 * (i % 5) as f64, 1.5 * (i / 5) as f64);
        let turn = 0.4 * i as f64;
        let (s, c) = f64::sin_cos(turn);
        let offsets = [(0.0, 0.0), (0.16, 0.0), (0.0, 0.1)];
        let colours = [
            (i % 4) as u16,
            ((i / 4) % 4) as u16 + 4,
            ((i / 16) % 2) as u16 + 8,
        ];
        out.push(MapLandmark {
            id: format!("lm-{i}"),
            leds: offsets
                .iter()
                .zip(colours)
                .map(|((ox, oy), colour)| MapLed {
                    colour,
                    position: Vector3::new(cx + c * ox - s * oy, cy + s * ox + c * oy, 2.8),
                })
                .collect(),
        });
    }
    out
}

/// True poses of a lawnmower path over the grid at 0.5 m/s, 30 Hz: three rows 3 m apart.
fn path() -> Vec<Pose2> {
    let mut poses = Vec::new();
    let step = 0.5 / 30.0;
    for row in 0..3 {
        let y = 3.0 * row as f64;
        let (from, to, theta) = if row % 2 == 0 {
            (-0.5, 6.5, 0.0)
        } else {
            (6.5, -0.5, std::f64::consts::PI)
        };
        let n = f64::abs(to - from) / step;
        for k in 0..n as usize {
            let x = from + (to - from) * k as f64 / n;
            poses.push(Pose2::new(x, y, theta));
        }
        // A sideways step to the next row, turning on the way.
        for k in 0..45 {
            let f = k as f64 / 45.0;
            let x = to;
            poses.push(Pose2::new(x, y + 3.0 * f, theta + std::f64::consts::PI * f));
        }
    }
    poses
}

/// The frames a robot on `truth` records: odometry integrated from increments with 1 % scale
/// error and heading noise, bearings with σ 1 mrad, LEDs within 55° of straight up.
fn frames(truth: &[Pose2], landmarks: &[MapLandmark], seed: u64) -> Vec<SurveyFrame> {
    let mut noise = Noise(seed);
    let camera = Vector3::new(0.1, 0.0, 0.4);
    let mut odo = Pose2::new(0.0, 0.0, 0.0);
    let mut out = Vec::new();
    for (k, pose) in truth.iter().enumerate() {
        if k > 0 {
            let d = pose.relative_to(&truth[k - 1]);
            let scale = 1.01;
            let noisy = Pose2::new(
                d.x * scale + 0.0005 * noise.gauss(),
                d.y * scale + 0.0005 * noise.gauss(),
                d.theta * 1.005 + 0.0005 * noise.gauss(),
            );
            odo = odo.compose(&noisy);
        }
        let mut detections = Vec::new();
        for led in landmarks.iter().flat_map(|l| &l.leds) {
            let f = factors::BearingFactor::new(Vector3::z(), camera, 1.0);
            let Some(u) = f.predicted(pose, &led.position) else {
                continue;
            };
            if u.z < 55f64.to_radians().cos() {
                continue;
            }
            let tilt = Vector3::new(noise.gauss(), noise.gauss(), noise.gauss()) * 1e-3;
            let b = (u + tilt - u * u.dot(&tilt)).normalize();
            detections.push(Detection {
                bearing: b,
                colour: led.colour,
                area_px: 20.0,
                sigma_rad: 1e-3,
            });
        }
        out.push(SurveyFrame {
            robot: 0,
            odometry: odo,
            camera,
            detections,
        });
    }
    out
}

/// For each true LED, the distance to the surveyed LED of its colour nearest to it, after the
/// planar rigid transform that best fits the survey onto the truth ("after anchoring": what is
/// left is the map's shape error, not where its frame sits).
fn errors(truth: &[MapLandmark], survey: &Survey) -> Vec<f64> {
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
    pairs
        .iter()
        .map(|(s, t)| (group::transform_point(&fit, s) - t).norm())
        .collect()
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

#[test]
fn a_second_robot_needs_a_start() {
    let frame = SurveyFrame {
        robot: 1,
        odometry: Pose2::new(0.0, 0.0, 0.0),
        camera: Vector3::zeros(),
        detections: Vec::new(),
    };
    let err = survey(&[frame], &[None, None], &[], &SurveyParams::default()).unwrap_err();
    assert_eq!(err, SurveyError::NoStart(1));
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
    assert!(cov[(0, 0)].sqrt() < 3e-4 && cov[(1, 1)].sqrt() < 3e-4, "{cov:?}");
    let e = errors(&site, &survey);
    assert!(rms(&e) < 0.01, "shape RMS {} m", rms(&e));
}
