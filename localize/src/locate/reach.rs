//! Which landmarks a robot's IR trigger can light. A landmark flashes only for the triggers it
//! receives: its IR link covers a cone pointing straight down from it, `range_m` long and
//! `cone_half_angle_rad` wide. A landmark whose cone cannot hold the robot's receiver stays dark
//! however well the camera sees it, so a blob there is not one of its LEDs (a lamp beside it, a
//! reflection). The robot declares the reach in its hello.
//!
//! The receiver's position is only predicted, so the test is generous by `margin_m`: a landmark
//! counts as possibly lit when some point within `margin_m` (horizontally) of the predicted
//! receiver lies in its cone. With h the horizontal distance from the prediction to the landmark's
//! centre and Δz its height over the receiver, h' = max(h − margin, 0) must satisfy
//! √(h'² + Δz²) ≤ range and atan2(h', Δz) ≤ half-angle.

use nalgebra::{Vector2, Vector3};

use super::MapLandmark;

/// How far a robot's IR trigger reaches the landmarks, as its hello declares it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IrReach {
    /// Slant range of the IR link, metres (> 0).
    pub range_m: f64,
    /// Half-angle of each landmark's downward IR cone, radians, in (0, π/2].
    pub cone_half_angle_rad: f64,
}

impl IrReach {
    /// Whether a landmark centred at `landmark_m` (map frame, m) can be lit by a receiver at
    /// `receiver_m` (map frame, m), give or take `margin_m` horizontally.
    pub(crate) fn may_light(
        &self,
        receiver_m: &Vector3<f64>,
        landmark_m: &Vector3<f64>,
        margin_m: f64,
    ) -> bool {
        let dz = landmark_m.z - receiver_m.z;
        if dz <= 0.0 {
            return false;
        }
        let h = (landmark_m.xy() - receiver_m.xy()).norm();
        let h = (h - margin_m.max(0.0)).max(0.0);
        h.hypot(dz) <= self.range_m && h.atan2(dz) <= self.cone_half_angle_rad
    }
}

/// A landmark's centre: the mean of its LEDs' positions (map frame, m).
pub fn centre(landmark: &MapLandmark) -> Vector3<f64> {
    let n = landmark.leds.len().max(1) as f64;
    landmark
        .leds
        .iter()
        .fold(Vector3::zeros(), |s, l| s + l.position)
        / n
}

/// The reach test of one prediction: the receiver's predicted position and the margin its
/// uncertainty asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct ReachTest {
    pub reach: IrReach,
    /// Predicted receiver position (the robot's x, y; the camera's height), map frame, m.
    pub receiver_m: Vector3<f64>,
    /// Horizontal margin, m.
    pub margin_m: f64,
}

/// Margin over the prediction's position σ: 3σ of its larger axis plus this, metres (the
/// receiver need not sit exactly under the camera, and a cone's edge is not sharp).
pub(crate) const REACH_MARGIN_M: f64 = 0.25;

impl ReachTest {
    /// The test for a robot predicted at `xy` with position covariance largest eigenvalue
    /// `max_var_m2` (m²) and its camera `camera_height_m` above the floor.
    pub fn new(reach: IrReach, xy: Vector2<f64>, max_var_m2: f64, camera_height_m: f64) -> Self {
        Self {
            reach,
            receiver_m: Vector3::new(xy.x, xy.y, camera_height_m),
            margin_m: 3.0 * max_var_m2.max(0.0).sqrt() + REACH_MARGIN_M,
        }
    }

    /// Whether a landmark centred at `centre_m` (map frame, m; [`centre`]) may be lit.
    pub(crate) fn may_light(&self, centre_m: &Vector3<f64>) -> bool {
        self.reach
            .may_light(&self.receiver_m, centre_m, self.margin_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::locate::MapLed;

    const SIXTY: f64 = std::f64::consts::FRAC_PI_3;

    fn reach() -> IrReach {
        IrReach {
            range_m: 10.0,
            cone_half_angle_rad: SIXTY,
        }
    }

    #[test]
    fn a_landmark_is_lit_inside_its_cone_and_range_only() {
        let r = Vector3::new(0.0, 0.0, 0.5);
        // 5 m above the receiver: the 60° cone reaches 5·tan 60° = 8.660 m sideways.
        assert!(reach().may_light(&r, &Vector3::new(8.6, 0.0, 5.5), 0.0));
        assert!(!reach().may_light(&r, &Vector3::new(8.7, 0.0, 5.5), 0.0));
        // Straight above but beyond the range.
        assert!(!reach().may_light(&r, &Vector3::new(0.0, 0.0, 11.0), 0.0));
        assert!(reach().may_light(&r, &Vector3::new(0.0, 0.0, 10.5), 0.0));
        // Not above the receiver at all.
        assert!(!reach().may_light(&r, &Vector3::new(0.0, 0.0, 0.5), 0.0));
    }

    #[test]
    fn the_range_binds_before_the_cone_on_a_low_ceiling_far_off() {
        // 2 m up, 60° reaches 3.464 m sideways, but a 3 m range only √(3² − 2²) = 2.236 m.
        let short = IrReach {
            range_m: 3.0,
            cone_half_angle_rad: SIXTY,
        };
        let r = Vector3::zeros();
        assert!(short.may_light(&r, &Vector3::new(2.2, 0.0, 2.0), 0.0));
        assert!(!short.may_light(&r, &Vector3::new(0.0, 2.3, 2.0), 0.0));
    }

    #[test]
    fn the_margin_moves_the_receiver_towards_the_landmark() {
        let r = Vector3::new(0.0, 0.0, 0.5);
        let far = Vector3::new(9.0, 0.0, 5.5);
        assert!(!reach().may_light(&r, &far, 0.3));
        assert!(reach().may_light(&r, &far, 0.35));
        // A margin beyond the distance puts the receiver right below it.
        assert!(reach().may_light(&r, &Vector3::new(1.0, 0.0, 5.5), 5.0));
    }

    #[test]
    fn the_test_widens_with_the_predictions_uncertainty() {
        let landmark = MapLandmark {
            id: "far".into(),
            leds: vec![
                MapLed {
                    colour: 0,
                    position: Vector3::new(9.4, 0.1, 5.5),
                },
                MapLed {
                    colour: 1,
                    position: Vector3::new(9.6, -0.1, 5.5),
                },
            ],
        };
        assert_eq!(centre(&landmark), Vector3::new(9.5, 0.0, 5.5));
        // 9.5 m off, 8.660 m reached: 0.84 m to make up; 0.25 m fixed + 3σ.
        let sure = ReachTest::new(reach(), Vector2::zeros(), 0.01f64.powi(2), 0.5);
        assert!((sure.margin_m - 0.28).abs() < 1e-12);
        assert!(!sure.may_light(&centre(&landmark)));
        let lost = ReachTest::new(reach(), Vector2::zeros(), 0.2f64.powi(2), 0.5);
        assert!(lost.may_light(&centre(&landmark)));
    }
}
