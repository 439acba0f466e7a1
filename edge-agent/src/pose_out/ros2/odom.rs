//! The robot's `nav_msgs/Odometry` (`[odometry] ros2 = "odom"`) as a live odometry source: each
//! message becomes one sample of a [`LiveOdometry`], exactly as a UDP odometry line does, so the
//! frames' odometry and the robot-side pose both run on it.

use ros2_client::dds::Subscription;

use super::config::Ros2Config;
use super::convert::odom_sample;
use super::inbound::{Taken, receive_each};
use super::msgs::Odometry;
use super::node::{RobotNode, best_effort};
use crate::agent::{LiveOdometry, OdometryFeed};

/// The DDS type of the odometry.
pub const ODOMETRY_TYPE: (&str, &str) = ("nav_msgs", "Odometry");
/// Messages the subscription keeps while the edge is busy (1 s at 50 Hz).
const DEPTH: usize = 50;

/// Subscribes `topic` (relative to the robot's namespace, e.g. `odom`) in the ROS 2 setup of
/// `[pose_out.ros2]` and feeds every message into the returned source until the process ends
/// or the source is dropped; the error names the setting.
pub fn ros2_odometry(
    config: &Ros2Config,
    robot_id: &str,
    topic: &str,
) -> anyhow::Result<LiveOdometry> {
    let node = RobotNode::of(config, robot_id)?;
    let sub = node.subscription("odometry.ros2", topic, ODOMETRY_TYPE, &best_effort(DEPTH))?;
    let (live, feed) = LiveOdometry::fed();
    let name = super::config::full_topic(node.namespace(), topic);
    tracing::info!(topic = %name, domain = node.domain(), "odometry from ROS 2");
    tokio::spawn(async move {
        receive(sub, feed, &name).await;
        drop(node);
    });
    Ok(live)
}

async fn receive(sub: Subscription<Odometry>, feed: OdometryFeed, topic: &str) {
    receive_each(sub, topic, "odometry", |m| {
        if feed.is_closed() {
            return Taken::Closed;
        }
        match odom_sample(m) {
            Ok(sample) if feed.push(sample) => Taken::Used,
            Ok(_) => Taken::Refused("time does not increase"),
            Err(why) => Taken::Refused(why),
        }
    })
    .await;
}
