//! The conversions between the model's types and their protobuf messages, in one place: both
//! ends of the edge link use them.

use asterism_model::{CameraMount, time};
use nalgebra::Vector3;

use crate::Timestamp;
use crate::v1 as pb;

/// The protobuf `Timestamp` of UNIX-epoch nanoseconds.
pub fn timestamp_from_ns(ns: i64) -> Timestamp {
    let (seconds, nanos) = time::split_ns(ns);
    Timestamp { seconds, nanos }
}

/// UNIX-epoch nanoseconds of a protobuf `Timestamp`; `None` when `nanos` is outside `[0, 1e9)`
/// or the time does not fit an `i64` of nanoseconds.
pub fn ns_from_timestamp(t: &Timestamp) -> Option<i64> {
    time::join_ns(t.seconds, t.nanos)
}

/// The hello's `Mounting` of a camera mount (the yaw is not sent: the edge removes the whole
/// rotation from its bearings, and the server logs only the tilt).
pub fn mounting_message(m: &CameraMount) -> pb::Mounting {
    pb::Mounting {
        camera_x: m.offset_m.x,
        camera_y: m.offset_m.y,
        camera_z: m.offset_m.z,
        roll: m.roll_rad,
        pitch: m.pitch_rad,
    }
}

/// The camera mount a hello's `Mounting` describes (yaw 0, see [`mounting_message`]).
pub fn mount_from_message(m: &pb::Mounting) -> CameraMount {
    CameraMount {
        offset_m: Vector3::new(m.camera_x, m.camera_y, m.camera_z),
        roll_rad: m.roll,
        pitch_rad: m.pitch,
        yaw_rad: 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_round_trip_nanoseconds() {
        let t = timestamp_from_ns(1_800_000_000_123_456_789);
        assert_eq!((t.seconds, t.nanos), (1_800_000_000, 123_456_789));
        assert_eq!(ns_from_timestamp(&t), Some(1_800_000_000_123_456_789));
        let bad = Timestamp {
            seconds: 1,
            nanos: 1_000_000_000,
        };
        assert_eq!(ns_from_timestamp(&bad), None);
    }

    #[test]
    fn mounting_round_trips_offset_and_tilt() {
        let m = CameraMount {
            offset_m: Vector3::new(0.1, -0.2, 0.9),
            roll_rad: 0.01,
            pitch_rad: -0.02,
            yaw_rad: 0.0,
        };
        assert_eq!(mount_from_message(&mounting_message(&m)), m);
    }
}
