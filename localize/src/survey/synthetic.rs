//! A synthetic site for the survey's tests and its solver benchmark: a grid of three-LED
//! landmarks, lawnmower paths under it, and the frames a robot records there — odometry with a
//! 1 % scale error and heading noise, bearings with σ 1 mrad (fixed seeds).

use asterism_model::Pose2;
use nalgebra::Vector3;

use super::{SurveyFrame, factors};
use crate::locate::{Detection, MapLandmark, MapLed};

/// A fixed-seed generator (xorshift64*) with Gaussian draws.
pub struct Noise(pub u64);

impl Noise {
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal.
    pub(crate) fn gauss(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-12), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// A 5 × 5 grid of landmarks 1.5 m apart at 2.8 m, each of three LEDs with its own colours.
pub fn site() -> Vec<MapLandmark> {
    grid_site(5)
}

/// An `n` × `n` grid of landmarks 1.5 m apart at 2.8 m, each of three LEDs (colours unique up to
/// 32 landmarks, then repeating).
pub fn grid_site(n: usize) -> Vec<MapLandmark> {
    let mut out = Vec::new();
    for i in 0..n * n {
        let (cx, cy) = (1.5 * (i % n) as f64, 1.5 * (i / n) as f64);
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
pub fn path() -> Vec<Pose2> {
    lawnmower(&[0.0, 3.0, 6.0], false)
}

/// A lawnmower path over [`grid_site`]`(n)`: rows 3 m apart from x = −0.5 to 1.5 (n − 1) + 0.5.
pub fn grid_path(n: usize) -> Vec<Pose2> {
    let width = 1.5 * (n.max(2) - 1) as f64;
    let rows: Vec<f64> = (0..)
        .map(|r| 3.0 * f64::from(r))
        .take_while(|y| *y <= width + 1e-9)
        .collect();
    rows_between(&rows, false, -0.5, width + 0.5)
}

/// True poses at 0.5 m/s, 30 Hz along rows at `ys` between x = −0.5 and 6.5 (the first
/// westward if `west_first`), each followed by a sideways step to the next row (the last by
/// 3 m), turning on the way.
pub fn lawnmower(ys: &[f64], west_first: bool) -> Vec<Pose2> {
    rows_between(ys, west_first, -0.5, 6.5)
}

/// [`lawnmower`] between x = `west` and `east`.
fn rows_between(ys: &[f64], west_first: bool, west: f64, east: f64) -> Vec<Pose2> {
    let mut poses = Vec::new();
    let step = 0.5 / 30.0;
    for (row, &y) in ys.iter().enumerate() {
        let (from, to, theta) = if (row % 2 == 0) != west_first {
            (west, east, 0.0)
        } else {
            (east, west, std::f64::consts::PI)
        };
        let n = f64::abs(to - from) / step;
        for k in 0..n as usize {
            let x = from + (to - from) * k as f64 / n;
            poses.push(Pose2::new(x, y, theta));
        }
        let next = ys.get(row + 1).copied().unwrap_or(y + 3.0);
        for k in 0..45 {
            let f = k as f64 / 45.0;
            let (x, turn) = (to, std::f64::consts::PI * f);
            poses.push(Pose2::new(x, y + (next - y) * f, theta + turn));
        }
    }
    poses
}

/// The frames a robot on `truth` records: odometry integrated from increments with 1 % scale
/// error and heading noise, bearings with σ 1 mrad, LEDs within 55° of straight up.
pub fn frames(truth: &[Pose2], landmarks: &[MapLandmark], seed: u64) -> Vec<SurveyFrame> {
    robot_frames(0, Pose2::new(0.0, 0.0, 0.0), truth, landmarks, seed)
}

/// [`frames`] of robot `robot`, whose odometry reads `odometry_origin` at its first frame.
pub(crate) fn robot_frames(
    robot: usize,
    odometry_origin: Pose2,
    truth: &[Pose2],
    landmarks: &[MapLandmark],
    seed: u64,
) -> Vec<SurveyFrame> {
    let mut noise = Noise(seed);
    let camera = Vector3::new(0.1, 0.0, 0.4);
    let mut odo = odometry_origin;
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
            robot,
            odometry: odo,
            camera,
            detections,
        });
    }
    out
}
