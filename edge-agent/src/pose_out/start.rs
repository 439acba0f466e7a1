//! Starting a robot's pose output beside its edge link: the tracker's task, the UDP sink when
//! `[pose_out] udp` is set, the ROS 2 sink with `[pose_out.ros2]`, and the odometry feed of the
//! robot's source.

use super::udp::{UdpLabels, spawn_udp};
use super::{FrameFeed, OdometrySourceKind, PoseOutConfig, PoseOutput, frame_feed};
use crate::agent::{OdometryMode, OdometrySource};
use crate::link::EdgeLink;

/// Starts the pose output of robot `robot_id` (streaming `mode`, its wheel odometry from
/// `source`) on `link`'s server poses and state; returns it with the feed the run loop calls for
/// every frame.
pub async fn start(
    config: &PoseOutConfig,
    robot_id: &str,
    mode: OdometryMode,
    source: Option<&OdometrySource>,
    link: &EdgeLink,
) -> anyhow::Result<(PoseOutput, FrameFeed)> {
    let output = PoseOutput::spawn(config.params(), link.poses.clone(), link.status.clone());
    if let Some(target) = config.udp {
        let labels = UdpLabels {
            robot_id: robot_id.to_owned(),
            frames: config.frames(),
            odometry: OdometrySourceKind::of(mode),
        };
        // The sink ends by itself when the output stops.
        drop(spawn_udp(target, labels, output.subscribe()).await?);
    }
    #[cfg(feature = "ros2")]
    if let Some(ros2) = config.ros2_enabled() {
        // Ends by itself too.
        drop(super::ros2::spawn_ros2(
            ros2,
            robot_id,
            config.frames(),
            output.subscribe(),
        )?);
    }
    let feed = frame_feed(source, mode, &output);
    Ok((output, feed))
}
