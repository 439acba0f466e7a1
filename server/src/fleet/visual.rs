//! Visual odometry beside the wheels, and the ceiling height the edge's visual odometry scales with.
//!
//! A robot chooses its odometry in its edge configuration: wheels, visual odometry (ceiling optical
//! flow) or both. The observation says which it sent. With one source, the filter predicts with its
//! increments. With both, the wheels predict and the visual increment over the same interval is
//! fused into the control input as a measurement of it ([`MotionInput::fuse`]).

use asterism_localize::filter::{
    DEFAULT_FUSION_GATE, FusionOutcome, MotionInput, MotionParams, OdomReading,
};
use asterism_localize::locate::LandmarkIndex;

/// The odometry an observation's prediction comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OdomSource {
    /// Wheel odometry (`wheel_odometry`), possibly with visual odometry beside it.
    Wheels,
    /// Visual odometry alone (`visual_odometry`).
    Visual,
}

impl OdomSource {
    /// The observation field the source's readings arrive in.
    pub fn field(self) -> &'static str {
        match self {
            OdomSource::Wheels => "wheel_odometry",
            OdomSource::Visual => "visual_odometry",
        }
    }
}

/// The previous visual-odometry reading of a robot that also sends wheel odometry.
#[derive(Debug, Default)]
pub(super) struct VisualBaseline {
    last: Option<OdomReading>,
}

impl VisualBaseline {
    /// Forgets the baseline (new session, odometry jump).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Moves the baseline to `cur` without fusing (the first reading of a stream).
    pub fn set(&mut self, cur: Option<&OdomReading>) {
        self.last = cur.copied();
    }

    /// Moves the baseline to `cur` and returns `u` with the visual increment since the previous
    /// reading fused in. Without a previous reading, or when the visual increment is unusable (a
    /// step larger than `params` allow), `u` is returned unchanged.
    pub fn fuse(
        &mut self,
        robot: &str,
        seq: u64,
        u: MotionInput,
        cur: Option<&OdomReading>,
        params: &MotionParams,
    ) -> MotionInput {
        let prev = std::mem::replace(&mut self.last, cur.copied());
        let (Some(prev), Some(cur)) = (prev, cur) else {
            return u;
        };
        let visual = match MotionInput::from_odometry_with(&prev, cur, params) {
            Ok(v) => v,
            Err(e) => {
                tracing::debug!(robot, seq, error = %e, "visual odometry increment unusable; wheels alone");
                return u;
            }
        };
        let (fused, outcome) = u.fuse(&visual, DEFAULT_FUSION_GATE);
        if let FusionOutcome::Disagreed { mahalanobis2 } = outcome {
            tracing::debug!(
                robot,
                seq,
                mahalanobis2,
                wheels_s = u.s,
                visual_s = visual.s,
                wheels_omega = u.omega,
                visual_omega = visual.omega,
                "wheel and visual odometry disagree; wheels kept with widened noise"
            );
        }
        fused
    }
}

/// Mean height of the LEDs of the landmarks `ids` above a camera `camera_z_m` above the floor, m;
/// `None` without landmarks or when the result is not above the camera.
pub(super) fn ceiling_height(
    index: &LandmarkIndex,
    ids: impl Iterator<Item = usize>,
    camera_z_m: f64,
) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for i in ids {
        for led in &index.landmark(i).leds {
            sum += led.position.z;
            n += 1;
        }
    }
    let h = sum / n as f64 - camera_z_m;
    (n > 0 && h.is_finite() && h > 0.0).then_some(h)
}
