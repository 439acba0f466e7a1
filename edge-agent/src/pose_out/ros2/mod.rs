//! The robot-side pose over ROS 2 (DDS through RustDDS; no ROS installation): Asterism as the
//! robot's localizer in place of AMCL (Nav2's localizer contract, REP-105).
//!
//! | topic (default) | type | QoS | |
//! |---|---|---|---|
//! | `<ns>/asterism/pose` | `geometry_msgs/PoseWithCovarianceStamped` | reliable, volatile, 10 | out: `map → base_link`, frame `map` |
//! | `<ns>/tf` | `tf2_msgs/TFMessage` | reliable, volatile, 100 | out: `map → odom` |
//! | `/diagnostics` | `diagnostic_msgs/DiagnosticArray` | reliable, volatile, 10 | out: link and localization state, 1 Hz and on change |
//! | `<ns>/initialpose` | `geometry_msgs/PoseWithCovarianceStamped` | reliable, volatile, 10 | in: the operator's pose (RViz), to the server over REST |
//! | `<ns>/odom` | `nav_msgs/Odometry` | best effort, volatile, 50 | in: the odometry (`[odometry] ros2`) |
//!
//! `<ns>` is the robot id made a ROS name ([`robot_namespace`]). Every pose and transform is
//! stamped with the odometry sample it rests on (`/tf` dated `transform_tolerance_s` ahead, as
//! AMCL does). The settings are `[pose_out.ros2]` ([`Ros2Config`]); without the cargo feature
//! `ros2` only the settings and the message conversions are built.

mod config;
pub mod convert;
#[cfg(feature = "ros2")]
mod imu;
#[cfg(feature = "ros2")]
mod inbound;
pub mod msgs;
#[cfg(feature = "ros2")]
mod node;
#[cfg(feature = "ros2")]
mod odom;
#[cfg(feature = "ros2")]
mod sink;
#[cfg(test)]
mod tests;

pub use config::{MAX_DOMAIN_ID, Ros2Config, full_topic, robot_namespace, ros_name, topic_name};
#[cfg(feature = "ros2")]
pub use imu::IMU_TYPE;
#[cfg(feature = "ros2")]
pub use node::{NODE_NAME, RobotNode, best_effort, reliable};
#[cfg(feature = "ros2")]
pub use odom::ODOMETRY_TYPE;
#[cfg(feature = "ros2")]
pub use sink::{DIAGNOSTICS_PERIOD_S, DIAGNOSTICS_TYPE, POSE_TYPE, TF_TYPE, spawn_ros2};

/// Whether this build speaks ROS 2 (the cargo feature `ros2`).
pub const BUILT: bool = cfg!(feature = "ros2");

/// The robot's `nav_msgs/Odometry` on `topic` (`[odometry] ros2`, relative to the namespace) in
/// the domain and namespace of `config`, as a live odometry source; the error names the setting.
pub fn odometry(
    config: &Ros2Config,
    robot_id: &str,
    topic: &str,
) -> anyhow::Result<crate::agent::LiveOdometry> {
    #[cfg(feature = "ros2")]
    return odom::ros2_odometry(config, robot_id, topic);
    #[cfg(not(feature = "ros2"))]
    {
        let _ = (config, robot_id, topic);
        anyhow::bail!("odometry.ros2: this build has no ROS 2 (the cargo feature `ros2`)")
    }
}

/// The robot's `sensor_msgs/Imu` on `topic` (`[imu] ros2`, relative to the namespace) in the
/// domain and namespace of `config`, as the roll and pitch that level the bearings (a reading
/// holds for `max_age_s`); the error names the setting.
pub fn imu(
    config: &Ros2Config,
    robot_id: &str,
    topic: &str,
    max_age_s: f64,
) -> anyhow::Result<crate::agent::imu::LiveImu> {
    #[cfg(feature = "ros2")]
    return imu::ros2_imu(config, robot_id, topic, max_age_s);
    #[cfg(not(feature = "ros2"))]
    {
        let _ = (config, robot_id, topic, max_age_s);
        anyhow::bail!("imu.ros2: this build has no ROS 2 (the cargo feature `ros2`)")
    }
}
