//! A synthetic robot: drives a known trajectory under a landmark map and
//! produces the observations an edge agent would stream — cumulative wheel
//! odometry with drift and the calibrated bearings of the LEDs in view, with
//! angular noise. It keeps the ground truth, so tests and the demo can compare
//! what the server serves with where the robot really is.
//!
//! Frames as everywhere: map x, y on the floor, z up; base x forward, y left.

use std::f64::consts::PI;

use asterism_edge::agent::HelloBuilder;
use asterism_model::Pose2;
use asterism_model::map::MapDocument;
use asterism_proto::v1 as pb;
use nalgebra::{Rotation2, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How the synthetic robot moves and measures.
#[derive(Debug, Clone)]
pub struct SynthParams {
    /// Centre of the circular path, map frame, metres.
    pub centre: Vector2<f64>,
    /// Radius of the path, metres.
    pub radius_m: f64,
    /// Forward speed, m/s.
    pub speed_m_s: f64,
    /// Starting angle on the circle, radians.
    pub phase_rad: f64,
    /// Frame period, seconds.
    pub frame_period_s: f64,
    /// Camera optical centre in the base frame, metres.
    pub camera_offset: Vector3<f64>,
    /// Half-angle of the camera's field of view from straight up, radians.
    pub fov_half_angle_rad: f64,
    /// One-sigma bearing noise, radians.
    pub bearing_sigma_rad: f64,
    /// Relative odometry distance error (wheel-radius mismatch), unitless.
    pub odom_scale_error: f64,
    /// Heading drift per metre driven (track-width mismatch), rad/m.
    pub odom_heading_drift_rad_per_m: f64,
    /// Random odometry noise per metre, one sigma: metres per √metre.
    pub odom_noise_m_per_sqrt_m: f64,
    /// Random heading noise per metre, one sigma: radians per √metre.
    pub odom_noise_rad_per_sqrt_m: f64,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Default for SynthParams {
    fn default() -> Self {
        Self {
            centre: Vector2::new(3.0, 2.0),
            radius_m: 1.5,
            speed_m_s: 0.5,
            phase_rad: 0.0,
            frame_period_s: 1.0 / 30.0,
            camera_offset: Vector3::new(0.1, 0.0, 0.4),
            fov_half_angle_rad: 35f64.to_radians(),
            bearing_sigma_rad: 0.0015,
            odom_scale_error: 0.02,
            odom_heading_drift_rad_per_m: 0.01,
            odom_noise_m_per_sqrt_m: 0.01,
            odom_noise_rad_per_sqrt_m: 0.005,
            seed: 7,
        }
    }
}

/// A landmark LED as the robot sees it: colour name and map position.
#[derive(Debug, Clone)]
struct Led {
    colour: String,
    position: Vector3<f64>,
}

/// A robot on a circular path producing observations frame by frame.
pub struct SynthRobot {
    params: SynthParams,
    leds: Vec<Led>,
    rng: ChaCha8Rng,
    frame: u64,
    start_ns: i64,
    odom: Vector3<f64>,
    odom_var: [f64; 3],
    truth: Pose2,
}

/// Standard normal sample (Box–Muller).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

impl SynthRobot {
    /// A robot under `map`, starting at UNIX time `start_ns`.
    pub fn new(map: &MapDocument, params: SynthParams, start_ns: i64) -> Self {
        let leds = map
            .landmarks
            .iter()
            .flat_map(|l| l.leds.iter())
            .map(|d| Led {
                colour: d.colour.clone(),
                position: Vector3::new(d.x, d.y, d.z),
            })
            .collect();
        let rng = ChaCha8Rng::seed_from_u64(params.seed);
        let mut robot = Self {
            params,
            leds,
            rng,
            frame: 0,
            start_ns,
            odom: Vector3::zeros(),
            odom_var: [0.0; 3],
            truth: Pose2::default(),
        };
        robot.truth = robot.truth_at(0.0);
        robot
    }

    /// The true pose (x, y, θ) at `t` seconds after the start.
    pub fn truth_at(&self, t: f64) -> Pose2 {
        let p = &self.params;
        let angle = p.phase_rad + p.speed_m_s * t / p.radius_m;
        let x = p.centre.x + p.radius_m * angle.cos();
        let y = p.centre.y + p.radius_m * angle.sin();
        let heading = asterism_model::wrap_angle(angle + PI / 2.0);
        Pose2::new(x, y, heading)
    }

    /// Carries the robot elsewhere without its wheels noticing (a kidnapped
    /// robot): the path jumps ahead by `angle_rad` around the circle while
    /// the odometry goes on from where it was.
    pub fn kidnap(&mut self, angle_rad: f64) {
        self.params.phase_rad += angle_rad;
        let t = self.frame as f64 * self.params.frame_period_s;
        self.truth = self.truth_at(t);
    }

    /// The true pose at the last observation.
    pub fn truth(&self) -> Pose2 {
        self.truth
    }

    /// Capture time of frame `k`, UNIX ns.
    fn stamp_ns(&self, k: u64) -> i64 {
        self.start_ns + asterism_model::time::s_to_ns(k as f64 * self.params.frame_period_s)
    }

    /// The next observation (sequence numbers start at 1).
    pub fn next_observation(&mut self) -> pb::Observation {
        self.frame += 1;
        let t = self.frame as f64 * self.params.frame_period_s;
        let prev = self.truth;
        self.truth = self.truth_at(t);
        self.advance_odometry(&prev);
        let leds = self.detections();
        let ns = self.stamp_ns(self.frame);
        pb::Observation {
            seq: self.frame,
            capture_time: Some(asterism_proto::timestamp_from_ns(ns)),
            wheel_odometry: Some(self.odometry()),
            leds,
            visual_odometry: None,
            visual_odometry_stats: None,
            words: None,
        }
    }

    /// Integrates the true increment, distorted by the odometry error model,
    /// into the cumulative odometry pose.
    fn advance_odometry(&mut self, prev: &Pose2) {
        let p = self.params.clone();
        let d_map = Vector2::new(self.truth.x - prev.x, self.truth.y - prev.y);
        let body = Rotation2::new(-prev.theta) * d_map;
        let ds = body.norm();
        let dtheta = asterism_model::wrap_angle(self.truth.theta - prev.theta);
        let scale = 1.0 + p.odom_scale_error;
        let noise_s = p.odom_noise_m_per_sqrt_m * ds.sqrt() * gaussian(&mut self.rng);
        let noise_t = p.odom_noise_rad_per_sqrt_m * ds.sqrt() * gaussian(&mut self.rng);
        let along = if ds > 0.0 {
            body / ds
        } else {
            Vector2::zeros()
        };
        let step = body * scale + along * noise_s;
        let world = Rotation2::new(self.odom.z) * step;
        self.odom.x += world.x;
        self.odom.y += world.y;
        self.odom.z = asterism_model::wrap_angle(
            self.odom.z + dtheta + p.odom_heading_drift_rad_per_m * ds + noise_t,
        );
        // Reported as a random walk per metre; the systematic parts are
        // folded in so the covariance is honest about them.
        let var_s = (p.odom_noise_m_per_sqrt_m.powi(2) + p.odom_scale_error.powi(2)) * ds;
        let var_t =
            (p.odom_noise_rad_per_sqrt_m.powi(2) + p.odom_heading_drift_rad_per_m.powi(2)) * ds;
        self.odom_var[0] += var_s;
        self.odom_var[1] += var_s;
        self.odom_var[2] += var_t;
    }

    fn odometry(&self) -> pb::Odometry {
        let v = &self.odom_var;
        pb::Odometry {
            x: self.odom.x,
            y: self.odom.y,
            theta: self.odom.z,
            covariance: vec![v[0], 0.0, 0.0, 0.0, v[1], 0.0, 0.0, 0.0, v[2]],
        }
    }

    /// The bearings of every LED inside the field of view, with noise.
    fn detections(&mut self) -> Vec<pb::LedDetection> {
        let p = self.params.clone();
        let rot = Rotation2::new(self.truth.theta);
        let cam_xy = Vector2::new(self.truth.x, self.truth.y) + rot * p.camera_offset.xy();
        let mut out = Vec::new();
        for i in 0..self.leds.len() {
            let led = &self.leds[i];
            let d_map = Vector2::new(led.position.x - cam_xy.x, led.position.y - cam_xy.y);
            let d_base = rot.inverse() * d_map;
            let up = led.position.z - p.camera_offset.z;
            let dir = Vector3::new(d_base.x, d_base.y, up).normalize();
            if up <= 0.0 || dir.z.acos() > p.fov_half_angle_rad {
                continue;
            }
            let colour = led.colour.clone();
            let noisy = self.perturb(dir, p.bearing_sigma_rad);
            out.push(pb::LedDetection {
                bearing_x: noisy.x,
                bearing_y: noisy.y,
                bearing_z: noisy.z,
                colour,
                area_px: 40.0,
                sigma: p.bearing_sigma_rad.max(1e-4),
            });
        }
        out
    }

    /// Rotates a unit vector by a random small angle with one-sigma `sigma`
    /// per tangent axis.
    fn perturb(&mut self, dir: Vector3<f64>, sigma: f64) -> Vector3<f64> {
        let helper = if dir.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let t1 = dir.cross(&helper).normalize();
        let t2 = dir.cross(&t1);
        let a = sigma * gaussian(&mut self.rng);
        let b = sigma * gaussian(&mut self.rng);
        (dir + t1 * a + t2 * b).normalize()
    }

    /// The hello this robot sends.
    pub fn hello(&self, robot_id: &str) -> pb::Hello {
        let o = self.params.camera_offset;
        let mounting = pb::Mounting {
            camera_x: o.x,
            camera_y: o.y,
            camera_z: o.z,
            roll: 0.0,
            pitch: 0.0,
        };
        HelloBuilder::new(robot_id, mounting)
            .camera(pb::CameraSummary {
                width_px: 640,
                height_px: 480,
                distortion_model: "plumb_bob".into(),
                fx_px: 460.0,
                fy_px: 460.0,
                frame_rate_hz: 1.0 / self.params.frame_period_s,
            })
            .session(self.params.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15))
            .build()
    }
}

/// A hall like [`demo_map`]'s whose every landmark has a colour signature of its own, so a robot
/// that knows nothing of its pose identifies each landmark it sees (the benchmarks' fleets). The
/// palette grows (up to 12 colours, 364 signatures) until the 3-LED multisets cover the grid.
pub fn unique_map(id: &str, columns: usize, rows: usize, spacing_m: f64) -> MapDocument {
    const COLOURS: [&str; 12] = [
        "red", "green", "blue", "yellow", "cyan", "magenta", "white", "orange", "violet", "pink",
        "lime", "amber",
    ];
    let wanted = columns * rows;
    let n = (3..=COLOURS.len())
        .find(|&n| n * (n + 1) * (n + 2) / 6 >= wanted)
        .unwrap_or(COLOURS.len());
    // The sorted 3-colour multisets of the first n colours, in order.
    let mut signatures = Vec::new();
    for a in 0..n {
        for b in a..n {
            for c in b..n {
                signatures.push([a, b, c]);
            }
        }
    }
    let mut map = demo_map(id, columns, rows, spacing_m);
    map.palette = COLOURS[..n].iter().map(|s| (*s).into()).collect();
    for (k, landmark) in map.landmarks.iter_mut().enumerate() {
        let sig = signatures[k % signatures.len()];
        for (led, c) in landmark.leds.iter_mut().zip(sig) {
            led.colour = COLOURS[c].into();
        }
    }
    map
}

/// A demo map: a grid of three-LED landmarks (red, green, blue in varying
/// orders and mixes so their colour signatures differ) under a 2.8 m ceiling.
pub fn demo_map(id: &str, columns: usize, rows: usize, spacing_m: f64) -> MapDocument {
    use asterism_model::map::{Landmark, Led as MapLed};
    let palette = ["red", "green", "blue", "yellow"];
    let mut landmarks = Vec::new();
    for r in 0..rows {
        for c in 0..columns {
            let k = r * columns + c;
            let (x0, y0) = (c as f64 * spacing_m, r as f64 * spacing_m);
            let colours = [
                palette[k % 4],
                palette[(k / 4 + 1) % 4],
                palette[(k / 16 + 2) % 4],
            ];
            let offsets = [(0.0, 0.0), (0.2, 0.0), (0.0, 0.12)];
            let leds = colours
                .iter()
                .zip(offsets)
                .map(|(col, (dx, dy))| MapLed {
                    colour: (*col).into(),
                    x: x0 + dx,
                    y: y0 + dy,
                    z: 2.8,
                })
                .collect();
            landmarks.push(Landmark {
                id: format!("scl-{k:02}"),
                leds,
            });
        }
    }
    MapDocument {
        id: id.into(),
        name: "Demo hall".into(),
        palette: palette.iter().map(|s| (*s).into()).collect(),
        max_led_spread_m: 0.5,
        survey_sigma_m: None,
        landmarks,
    }
}
