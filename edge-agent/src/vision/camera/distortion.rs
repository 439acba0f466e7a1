//! Lens distortion models of the ROS `camera_calibration` format and their inversion.
//!
//! Both models act on *normalized* image coordinates (x/z, y/z for plumb_bob; the fisheye angle for
//! equidistant). Inversion is by Newton iteration followed by a round-trip check.
//!
//! # Convergence limits
//! - **plumb_bob**: the radial map r ↦ r·(1 + k1r² + k2r⁴ + k3r⁶) is only invertible while its
//!   derivative 1 + 3k1r² + 5k2r⁴ + 7k3r⁶ stays positive. The model's valid field is the undistorted
//!   radius up to the first zero of that derivative (searched up to r = 20, i.e. 87° off axis);
//!   beyond it `project` and `unproject` return `None`. Within it, damped Newton on the 2-D map
//!   (tangential terms included) converges in a handful of iterations for the coefficients of real
//!   lenses; a result whose re-distortion misses the input by more than 1e-9 is rejected.
//! - **equidistant**: θd = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸) is inverted on [0, θmax], θmax the first
//!   zero of its derivative in (0, π) (or π). The scalar Newton step is safeguarded by bisection, so
//!   it always converges inside the valid field; rays beyond 90° (z ≤ 0) are valid for a fisheye as
//!   long as θ < θmax.

use nalgebra::{Matrix2, Vector2, Vector3};

/// A lens distortion model with its coefficients (dimensionless, on normalized coordinates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distortion {
    /// OpenCV/ROS radial-tangential model (`plumb_bob`, OpenCV's default 5 coefficients).
    PlumbBob {
        /// Radial r² coefficient.
        k1: f64,
        /// Radial r⁴ coefficient.
        k2: f64,
        /// First tangential coefficient.
        p1: f64,
        /// Second tangential coefficient.
        p2: f64,
        /// Radial r⁶ coefficient.
        k3: f64,
    },
    /// Fisheye model (`equidistant`, OpenCV `cv::fisheye`): θd = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸).
    Equidistant {
        /// θ² coefficient.
        k1: f64,
        /// θ⁴ coefficient.
        k2: f64,
        /// θ⁶ coefficient.
        k3: f64,
        /// θ⁸ coefficient.
        k4: f64,
    },
}

/// Largest undistorted normalized radius searched for the plumb_bob valid field (87° off axis).
const PLUMB_BOB_MAX_RADIUS: f64 = 20.0;
/// Newton iterations before giving up.
const MAX_ITERATIONS: usize = 50;
/// Accepted round-trip residual, in normalized units (≈1e-6 px for a 1000 px focal length).
const ROUND_TRIP_TOLERANCE: f64 = 1e-9;

impl Distortion {
    /// No distortion (a plumb_bob model with all coefficients zero).
    pub const NONE: Distortion = Distortion::PlumbBob {
        k1: 0.0,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
    };

    /// The coefficients are all finite.
    pub fn is_finite(&self) -> bool {
        match *self {
            Distortion::PlumbBob { k1, k2, p1, p2, k3 } => [k1, k2, p1, p2, k3],
            Distortion::Equidistant { k1, k2, k3, k4 } => [k1, k2, k3, k4, 0.0],
        }
        .iter()
        .all(|c| c.is_finite())
    }

    /// Limit of the valid field: the largest undistorted normalized radius (plumb_bob) or the
    /// largest off-axis angle θ in radians (equidistant). See the module docs.
    pub fn field_limit(&self) -> f64 {
        match *self {
            Distortion::PlumbBob { k1, k2, k3, .. } => {
                let d = |r: f64| {
                    let s = r * r;
                    1.0 + s * (3.0 * k1 + s * (5.0 * k2 + s * 7.0 * k3))
                };
                first_zero(d, PLUMB_BOB_MAX_RADIUS)
            }
            Distortion::Equidistant { k1, k2, k3, k4 } => {
                let d = |t: f64| {
                    let s = t * t;
                    1.0 + s * (3.0 * k1 + s * (5.0 * k2 + s * (7.0 * k3 + s * 9.0 * k4)))
                };
                first_zero(d, std::f64::consts::PI)
            }
        }
    }

    /// Distorted normalized coordinates of a camera-frame ray, `None` outside the valid field
    /// (`limit` from [`Distortion::field_limit`]).
    pub fn distort(&self, ray: &Vector3<f64>, limit: f64) -> Option<Vector2<f64>> {
        if !ray.iter().all(|c| c.is_finite()) {
            return None;
        }
        match *self {
            Distortion::PlumbBob { .. } => {
                if ray.z <= 0.0 {
                    return None;
                }
                let p = Vector2::new(ray.x / ray.z, ray.y / ray.z);
                if p.norm() > limit {
                    return None;
                }
                Some(self.plumb_bob(&p).0)
            }
            Distortion::Equidistant { .. } => {
                let r = ray.x.hypot(ray.y);
                let theta = r.atan2(ray.z);
                if theta >= limit || !(r > 0.0 || ray.z > 0.0) {
                    return None;
                }
                if r <= 1e-12 * ray.z.abs() {
                    return Some(Vector2::new(ray.x / ray.z, ray.y / ray.z));
                }
                Some(Vector2::new(ray.x, ray.y) * (self.theta_d(theta).0 / r))
            }
        }
    }

    /// Unit camera-frame ray of distorted normalized coordinates; `None` outside the valid field or
    /// when the inversion does not converge.
    pub fn undistort(&self, pd: &Vector2<f64>, limit: f64) -> Option<Vector3<f64>> {
        if !pd.iter().all(|c| c.is_finite()) {
            return None;
        }
        match *self {
            Distortion::PlumbBob { .. } => {
                let p = self.invert_plumb_bob(pd)?;
                if p.norm() > limit {
                    return None;
                }
                Some(Vector3::new(p.x, p.y, 1.0).normalize())
            }
            Distortion::Equidistant { .. } => {
                let theta_d = pd.norm();
                if theta_d < 1e-15 {
                    return Some(Vector3::new(pd.x, pd.y, 1.0).normalize());
                }
                let theta = self.invert_theta(theta_d, limit)?;
                let s = theta.sin() / theta_d;
                Some(Vector3::new(pd.x * s, pd.y * s, theta.cos()))
            }
        }
    }

    /// plumb_bob map and its Jacobian at undistorted normalized point `p`.
    fn plumb_bob(&self, p: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let Distortion::PlumbBob { k1, k2, p1, p2, k3 } = *self else {
            unreachable!("plumb_bob called on another model")
        };
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        // ∂radial/∂(r²)
        let dr = k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3);
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let cross = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y;
        let j = Matrix2::new(
            radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x,
            cross,
            cross,
            radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x,
        );
        (Vector2::new(xd, yd), j)
    }

    /// Damped Newton on the 2-D plumb_bob map, started at the distorted point.
    fn invert_plumb_bob(&self, pd: &Vector2<f64>) -> Option<Vector2<f64>> {
        let mut p = *pd;
        let (mut f, mut j) = self.plumb_bob(&p);
        let mut residual = (f - pd).norm();
        for _ in 0..MAX_ITERATIONS {
            if residual < 1e-14 {
                break;
            }
            // Newton step: Δ = −J⁻¹ (f(p) − pd)
            let step = j.try_inverse()? * (pd - f);
            let mut scale = 1.0;
            loop {
                let candidate = p + step * scale;
                let (fc, jc) = self.plumb_bob(&candidate);
                let rc = (fc - pd).norm();
                if rc < residual || scale < 1e-6 {
                    (p, f, j, residual) = (candidate, fc, jc, rc);
                    break;
                }
                scale *= 0.5;
            }
        }
        (residual < ROUND_TRIP_TOLERANCE).then_some(p)
    }

    /// Equidistant θd(θ) and its derivative.
    fn theta_d(&self, theta: f64) -> (f64, f64) {
        let Distortion::Equidistant { k1, k2, k3, k4 } = *self else {
            unreachable!("theta_d called on another model")
        };
        let s = theta * theta;
        let poly = 1.0 + s * (k1 + s * (k2 + s * (k3 + s * k4)));
        let deriv = 1.0 + s * (3.0 * k1 + s * (5.0 * k2 + s * (7.0 * k3 + s * 9.0 * k4)));
        (theta * poly, deriv)
    }

    /// Newton safeguarded by bisection on [0, limit] for θd(θ) = `theta_d`.
    fn invert_theta(&self, theta_d: f64, limit: f64) -> Option<f64> {
        if theta_d > self.theta_d(limit).0 {
            return None;
        }
        let (mut lo, mut hi) = (0.0, limit);
        let mut t = theta_d.min(limit);
        for _ in 0..MAX_ITERATIONS * 2 {
            let (f, d) = self.theta_d(t);
            let err = f - theta_d;
            if err.abs() < 1e-15 {
                break;
            }
            if err > 0.0 {
                hi = t
            } else {
                lo = t
            }
            let newton = t - err / d;
            t = if d > 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
        }
        let ok = (self.theta_d(t).0 - theta_d).abs() < ROUND_TRIP_TOLERANCE && t < limit;
        ok.then_some(t)
    }
}

/// First zero of `d` on (0, max], found by scanning then bisecting; `max` if `d` stays positive.
fn first_zero(d: impl Fn(f64) -> f64, max: f64) -> f64 {
    const STEPS: usize = 20_000;
    let step = max / STEPS as f64;
    let mut prev = 0.0;
    for i in 1..=STEPS {
        let x = step * i as f64;
        if d(x) <= 0.0 {
            let (mut lo, mut hi) = (prev, x);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if d(mid) > 0.0 { lo = mid } else { hi = mid }
            }
            return lo;
        }
        prev = x;
    }
    max
}
