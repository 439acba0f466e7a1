//! The robot's `sensor_msgs/Imu` (`[imu] ros2 = "imu"`) as the roll and pitch that level the
//! bearings: each message becomes one reading of a [`LiveImu`], exactly as a UDP IMU line does.

use ros2_client::dds::Subscription;

use super::config::Ros2Config;
use super::convert::imu_sample;
use super::inbound::{Taken, receive_each};
use super::msgs::Imu;
use super::node::{RobotNode, best_effort};
use crate::agent::imu::{ImuFeed, LiveImu};

/// The DDS type of the IMU's messages.
pub const IMU_TYPE: (&str, &str) = ("sensor_msgs", "Imu");
/// Messages the subscription keeps while the edge is busy (0.5 s at 200 Hz).
const DEPTH: usize = 100;

/// Subscribes `topic` (relative to the robot's namespace, e.g. `imu`) in the ROS 2 setup of
/// `[pose_out.ros2]` and feeds every message into the returned source (a reading holds for
/// `max_age_s`) until the process ends or the source is dropped; the error names the setting.
pub fn ros2_imu(
    config: &Ros2Config,
    robot_id: &str,
    topic: &str,
    max_age_s: f64,
) -> anyhow::Result<LiveImu> {
    let node = RobotNode::of(config, robot_id)?;
    let sub = node.subscription("imu.ros2", topic, IMU_TYPE, &best_effort(DEPTH))?;
    let (live, feed) = LiveImu::fed(max_age_s);
    let name = super::config::full_topic(node.namespace(), topic);
    tracing::info!(topic = %name, domain = node.domain(), "IMU roll and pitch from ROS 2");
    tokio::spawn(async move {
        receive(sub, feed, &name).await;
        drop(node);
    });
    Ok(live)
}

async fn receive(sub: Subscription<Imu>, feed: ImuFeed, topic: &str) {
    receive_each(sub, topic, "IMU", |m| {
        if feed.is_closed() {
            return Taken::Closed;
        }
        match imu_sample(m) {
            Ok(sample) if feed.push(sample) => Taken::Used,
            Ok(_) => Taken::Refused("time does not increase"),
            Err(why) => Taken::Refused(why),
        }
    })
    .await;
}
