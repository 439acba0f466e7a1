//! The survey's measurement models: an LED bearing seen from a robot pose, and the odometry
//! increment between two poses of one robot. Residuals are whitened (divided by their σ), so
//! a residual of 1 is one standard deviation.

use asterism_model::{Pose2, wrap_angle};
use nalgebra::{Rotation3, SMatrix, SVector, Vector2, Vector3};

/// One LED bearing from one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BearingFactor {
    /// Unit bearing in the robot's base frame (z up).
    pub bearing: Vector3<f64>,
    /// The camera's optical centre in the base frame, metres.
    pub camera: Vector3<f64>,
    /// 1-σ angular error of the bearing, radians.
    pub sigma_rad: f64,
    /// Two unit vectors spanning the plane perpendicular to `bearing`.
    tangent: [Vector3<f64>; 2],
}

impl BearingFactor {
    /// A factor for a unit `bearing` (base frame) from a camera at `camera` (base frame, m).
    pub fn new(bearing: Vector3<f64>, camera: Vector3<f64>, sigma_rad: f64) -> Self {
        let b = bearing.normalize();
        // Any axis not parallel to b gives a tangent basis; take the one most perpendicular.
        let axis = if b.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = b.cross(&axis).normalize();
        let e2 = b.cross(&e1);
        Self {
            bearing: b,
            camera,
            sigma_rad,
            tangent: [e1, e2],
        }
    }

    /// The direction, in the base frame, from the camera of a robot at `pose` (map frame) to
    /// `led` (map frame, m); `None` when the LED is at the camera.
    pub fn predicted(&self, pose: &Pose2, led: &Vector3<f64>) -> Option<Vector3<f64>> {
        let camera = super::group::transform_point(pose, &self.camera);
        let v = super::group::rotate(-pose.theta, &(led - camera));
        let n = v.norm();
        (n > 1e-9).then(|| v / n)
    }

    /// Whitened residual: the predicted direction's components across the measured bearing,
    /// over σ (for small errors, the angular error per axis in σ). A large fixed value when the
    /// LED sits at the camera.
    pub fn residual(&self, pose: &Pose2, led: &Vector3<f64>) -> Vector2<f64> {
        match self.predicted(pose, led) {
            Some(u) => {
                Vector2::new(self.tangent[0].dot(&u), self.tangent[1].dot(&u)) / self.sigma_rad
            }
            None => Vector2::repeat(1.0 / self.sigma_rad),
        }
    }

    /// Whitened residual when the camera's bearings need the tilt correction `tilt` (about base x,
    /// then y, radians; as `locate::tilt`): the measured bearing is the corrected one turned back.
    pub(crate) fn residual_tilted(
        &self,
        pose: &Pose2,
        led: &Vector3<f64>,
        tilt: &Vector2<f64>,
    ) -> Vector2<f64> {
        match self.predicted(pose, led) {
            Some(u) => {
                let seen = Rotation3::from_euler_angles(tilt.x, tilt.y, 0.0).inverse() * u;
                Vector2::new(self.tangent[0].dot(&seen), self.tangent[1].dot(&seen))
                    / self.sigma_rad
            }
            None => Vector2::repeat(1.0 / self.sigma_rad),
        }
    }

    /// [`BearingFactor::residual_tilted`] and its Jacobian with respect to (x, y, θ, led x, led y,
    /// led z, tilt x, tilt y), by central differences.
    pub(crate) fn linearize_tilted(
        &self,
        pose: &Pose2,
        led: &Vector3<f64>,
        tilt: &Vector2<f64>,
    ) -> (Vector2<f64>, SMatrix<f64, 2, 8>) {
        let r = self.residual_tilted(pose, led, tilt);
        let params = SVector::<f64, 8>::from_column_slice(&[
            pose.x, pose.y, pose.theta, led.x, led.y, led.z, tilt.x, tilt.y,
        ]);
        let eval = |p: &SVector<f64, 8>| {
            self.residual_tilted(
                &Pose2::new(p[0], p[1], p[2]),
                &Vector3::new(p[3], p[4], p[5]),
                &Vector2::new(p[6], p[7]),
            )
        };
        (r, central_jacobian(&params, eval))
    }

    /// Residual and its Jacobian with respect to (x, y, θ, led x, led y, led z), by central
    /// differences (steps of 1 µm and 1 µrad).
    pub(crate) fn linearize(
        &self,
        pose: &Pose2,
        led: &Vector3<f64>,
    ) -> (Vector2<f64>, SMatrix<f64, 2, 6>) {
        let r = self.residual(pose, led);
        let params = SVector::<f64, 6>::new(pose.x, pose.y, pose.theta, led.x, led.y, led.z);
        let eval = |p: &SVector<f64, 6>| {
            self.residual(
                &Pose2::new(p[0], p[1], p[2]),
                &Vector3::new(p[3], p[4], p[5]),
            )
        };
        (r, central_jacobian(&params, eval))
    }
}

/// How odometry's error grows with motion, 1-σ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryNoise {
    /// Position error per metre driven (m/m).
    pub per_m: f64,
    /// Position error of any increment, metres.
    pub floor_m: f64,
    /// Heading error per radian turned (rad/rad).
    pub theta_per_rad: f64,
    /// Heading error per metre driven (rad/m).
    pub theta_per_m: f64,
    /// Heading error of any increment, radians.
    pub theta_floor_rad: f64,
}

impl Default for OdometryNoise {
    /// Wheel odometry of an ordinary indoor robot: 2 % of the distance, 1 % of the turn plus
    /// 0.01 rad per metre.
    fn default() -> Self {
        Self {
            per_m: 0.02,
            floor_m: 0.001,
            theta_per_rad: 0.01,
            theta_per_m: 0.01,
            theta_floor_rad: 0.001,
        }
    }
}

/// The odometry increment between two consecutive poses of one robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryFactor {
    /// The measured increment, in the first pose's frame.
    pub delta: Pose2,
    /// 1-σ of the increment's x and y, metres.
    pub sigma_xy: f64,
    /// 1-σ of its θ, radians.
    pub sigma_theta: f64,
}

impl OdometryFactor {
    /// The factor of the odometry readings `from` and `to` (cumulative, the robot's odometry
    /// frame).
    pub fn new(from: &Pose2, to: &Pose2, noise: &OdometryNoise) -> Self {
        let delta = to.relative_to(from);
        let delta = Pose2::new(delta.x, delta.y, wrap_angle(delta.theta));
        let dist = delta.x.hypot(delta.y);
        Self {
            delta,
            sigma_xy: noise.floor_m + noise.per_m * dist,
            sigma_theta: noise.theta_floor_rad
                + noise.theta_per_rad * delta.theta.abs()
                + noise.theta_per_m * dist,
        }
    }

    /// Whitened residual of the poses `a` then `b` (map frame).
    pub fn residual(&self, a: &Pose2, b: &Pose2) -> Vector3<f64> {
        let d = b.relative_to(a);
        Vector3::new(
            (d.x - self.delta.x) / self.sigma_xy,
            (d.y - self.delta.y) / self.sigma_xy,
            wrap_angle(d.theta - self.delta.theta) / self.sigma_theta,
        )
    }

    /// Residual and its Jacobian with respect to (a x, a y, a θ, b x, b y, b θ).
    pub(crate) fn linearize(&self, a: &Pose2, b: &Pose2) -> (Vector3<f64>, SMatrix<f64, 3, 6>) {
        let r = self.residual(a, b);
        let params = SVector::<f64, 6>::new(a.x, a.y, a.theta, b.x, b.y, b.theta);
        let eval = |p: &SVector<f64, 6>| {
            self.residual(&Pose2::new(p[0], p[1], p[2]), &Pose2::new(p[3], p[4], p[5]))
        };
        (r, central_jacobian(&params, eval))
    }
}

/// ∂f/∂p by central differences with a step of 1e-6 per parameter.
fn central_jacobian<const M: usize, const N: usize>(
    params: &SVector<f64, N>,
    f: impl Fn(&SVector<f64, N>) -> SVector<f64, M>,
) -> SMatrix<f64, M, N> {
    const H: f64 = 1e-6;
    let mut j = SMatrix::<f64, M, N>::zeros();
    for i in 0..N {
        let (mut up, mut down) = (*params, *params);
        up[i] += H;
        down[i] -= H;
        j.set_column(i, &((f(&up) - f(&down)) / (2.0 * H)));
    }
    j
}

/// Huber weight of a whitened residual of norm `r` with threshold `k` (σ): 1 inside, k / r
/// beyond, so a gross outlier pulls like a residual of k.
pub(crate) fn huber_weight(r: f64, k: f64) -> f64 {
    if r <= k { 1.0 } else { k / r }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bearing_straight_up_at_the_led_has_no_residual() {
        // Robot at (1, 2) facing +y, camera 0.1 m ahead, 0.5 m up; LED 2 m above the camera.
        let pose = Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        let camera = Vector3::new(0.1, 0.0, 0.5);
        let led = Vector3::new(1.0, 2.1, 2.5);
        let f = BearingFactor::new(Vector3::z(), camera, 0.01);
        assert!(f.residual(&pose, &led).norm() < 1e-12);
        // 1 cm sideways at 2 m is 5 mrad, half a σ of 10 mrad.
        let off = Vector3::new(1.01, 2.1, 2.5);
        let r = f.residual(&pose, &off);
        assert!((r.norm() - 0.5).abs() < 1e-4, "{r}");
    }

    #[test]
    fn the_bearing_jacobian_matches_a_hand_derivative() {
        // Straight up from the origin to an LED 2 m above: moving the LED by δx in the map
        // turns the direction by δx / 2 about the tangent axis; moving the robot does the opposite.
        let f = BearingFactor::new(Vector3::z(), Vector3::zeros(), 1.0);
        let (_, j) = f.linearize(&Pose2::new(0.0, 0.0, 0.0), &Vector3::new(0.0, 0.0, 2.0));
        let col = |i: usize| j.column(i).norm();
        assert!((col(0) - 0.5).abs() < 1e-6 && (col(3) - 0.5).abs() < 1e-6);
        assert!((j.column(0) + j.column(3)).norm() < 1e-6);
        // Turning on the spot about the LED's vertical does not move it.
        assert!(col(2) < 1e-6 && col(5) < 1e-6);
    }

    #[test]
    fn odometry_residuals_are_the_increment_error_over_sigma() {
        let noise = OdometryNoise {
            per_m: 0.0,
            floor_m: 0.01,
            theta_per_rad: 0.0,
            theta_per_m: 0.0,
            theta_floor_rad: 0.1,
        };
        let f = OdometryFactor::new(
            &Pose2::new(5.0, 5.0, 0.0),
            &Pose2::new(6.0, 5.0, 0.0),
            &noise,
        );
        let a = Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        // Driving 1 m "forward" from a pose facing +y ends at (0, 1).
        assert!(
            f.residual(&a, &Pose2::new(0.0, 1.0, std::f64::consts::FRAC_PI_2))
                .norm()
                < 1e-12
        );
        let r = f.residual(
            &a,
            &Pose2::new(0.0, 1.02, std::f64::consts::FRAC_PI_2 + 0.05),
        );
        assert!((r - Vector3::new(2.0, 0.0, 0.5)).norm() < 1e-9, "{r}");
    }

    #[test]
    fn huber_caps_the_pull_of_outliers() {
        assert_eq!(huber_weight(1.0, 2.0), 1.0);
        assert_eq!(huber_weight(8.0, 2.0), 0.25);
    }
}
