//! Synthetic ground truth: exact (or seeded-noisy) bearings from a known pose to known map LEDs.

use asterism_model::CameraMount;
use nalgebra::{Matrix2, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::locate::{Detection, Identification, MapLandmark, MapLed};

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Standard normal sample (Box–Muller).
pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A 2-D sample with covariance `cov`.
pub fn sample2(rng: &mut ChaCha8Rng, cov: &Matrix2<f64>) -> Vector2<f64> {
    let l = cov
        .cholesky()
        .expect("test covariance is positive definite")
        .l();
    l * Vector2::new(normal(rng), normal(rng))
}

pub fn mount(x: f64, y: f64, z: f64) -> CameraMount {
    CameraMount::at(Vector3::new(x, y, z))
}

/// The LED's position in the base frame of a robot at `pose` (x, y, θ).
pub fn to_base(pose: &Vector3<f64>, p: &Vector3<f64>) -> Vector3<f64> {
    let (s, c) = pose.z.sin_cos();
    let (dx, dy) = (p.x - pose.x, p.y - pose.y);
    Vector3::new(c * dx + s * dy, -s * dx + c * dy, p.z)
}

/// Exact unit bearing from the camera of a robot at `pose` to the map point `p`.
pub fn bearing_to(pose: &Vector3<f64>, mount: &CameraMount, p: &Vector3<f64>) -> Vector3<f64> {
    (to_base(pose, p) - mount.offset_m).normalize()
}

/// `u` perturbed in its tangent plane by σ per axis, renormalised.
pub fn perturb(rng: &mut ChaCha8Rng, u: &Vector3<f64>, sigma: f64) -> Vector3<f64> {
    let helper = if u.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = u.cross(&helper).normalize();
    let e2 = u.cross(&e1);
    (u + e1 * (sigma * normal(rng)) + e2 * (sigma * normal(rng))).normalize()
}

pub fn detection(bearing: Vector3<f64>, colour: u16, sigma: f64) -> Detection {
    Detection {
        bearing,
        colour,
        area_px: 40.0,
        sigma_rad: sigma,
    }
}

/// Detections of the given map points seen from `pose`; noisy when `noise` holds a generator.
pub fn observe(
    pose: &Vector3<f64>,
    mount: &CameraMount,
    leds: &[&MapLed],
    sigma: f64,
    mut noise: Option<&mut ChaCha8Rng>,
) -> Vec<Detection> {
    leds.iter()
        .map(|led| {
            let mut u = bearing_to(pose, mount, &led.position);
            if let Some(rng) = noise.as_deref_mut() {
                u = perturb(rng, &u, sigma);
            }
            detection(u, led.colour, sigma)
        })
        .collect()
}

/// A landmark centred at (x, y) with LEDs (colour, dx, dy) at height `z`.
pub fn landmark(id: &str, x: f64, y: f64, z: f64, leds: &[(u16, f64, f64)]) -> MapLandmark {
    let leds = leds
        .iter()
        .map(|&(colour, dx, dy)| MapLed {
            colour,
            position: Vector3::new(x + dx, y + dy, z),
        })
        .collect();
    MapLandmark {
        id: id.to_string(),
        leds,
    }
}

/// A triangle of three LEDs of distinct colours used by many tests (sides 0.20, 0.25, 0.32 m).
pub const TRIANGLE: [(f64, f64); 3] = [(0.0, 0.0), (0.20, 0.0), (0.05, 0.25)];

pub fn triangle(id: &str, x: f64, y: f64, z: f64, colours: [u16; 3]) -> MapLandmark {
    let leds: Vec<(u16, f64, f64)> = colours
        .iter()
        .zip(TRIANGLE)
        .map(|(&c, (dx, dy))| (c, dx, dy))
        .collect();
    landmark(id, x, y, z, &leds)
}

pub fn assert_pose(actual: &Vector3<f64>, expected: &Vector3<f64>, tol_m: f64, tol_rad: f64) {
    let dth = asterism_model::wrap_angle(actual.z - expected.z);
    assert!(
        (actual.xy() - expected.xy()).norm() <= tol_m && dth.abs() <= tol_rad,
        "pose {actual:?} differs from {expected:?}"
    );
}

/// Every detection is used once or counted once.
pub fn assert_accounted(id: &Identification, detections: usize) {
    let used: usize = id.sightings.iter().map(|s| s.pairs.len()).sum::<usize>() + id.points.len();
    assert_eq!(used + id.rejected.total(), detections, "{:?}", id.rejected);
}
