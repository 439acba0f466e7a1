//! The robot-side subscriber of the DDS runs: a DDS participant of its own (not the edges'), on a
//! domain of the bench's own, with one subscription per robot to its
//! `geometry_msgs/PoseWithCovarianceStamped` on `<ns>/asterism/pose` (the QoS Nav2's subscribers
//! use: reliable, volatile). A pose message carries no server sequence number, so each robot's
//! pose output is also watched in the process: the stamp of every pose it publishes tells which
//! server pose that pose rests on, and a message is known by its stamp.

use std::collections::HashMap;
use std::time::Instant;

use anyhow::Context as _;
use asterism_edge::pose_out::RobotPose;
use asterism_edge::pose_out::ros2::convert::ros_time;
use asterism_edge::pose_out::ros2::msgs::{PoseWithCovarianceStamped, Time};
use asterism_edge::pose_out::ros2::{POSE_TYPE, Ros2Config, full_topic, reliable};
use asterism_server::store::now_ns;
use futures::StreamExt;
use ros2_client::{Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions};
use tokio::sync::broadcast;
use tokio::task::JoinHandle;

use super::udp_fleet::Arrival;

/// A pose message as the subscriber saw it: (host clock at reception, its header stamp), UNIX ns.
pub type Received = (i64, i64);

/// The DDS domain of the bench's runs: `ROS_DOMAIN_ID` + 1 when set, else one from the process id
/// in 101..=200, so that a demo on the usual domain (0) is neither heard nor disturbed.
pub fn bench_domain() -> u16 {
    match std::env::var("ROS_DOMAIN_ID")
        .ok()
        .and_then(|d| d.parse::<u16>().ok())
    {
        Some(d) if d < asterism_edge::pose_out::ros2::MAX_DOMAIN_ID => d + 1,
        _ => 101 + (std::process::id() % 100) as u16,
    }
}

/// The pose sink's settings of a bench robot on `domain`: no `/initialpose` (no REST URL).
pub fn sink_config(domain: u16) -> Ros2Config {
    Ros2Config {
        domain_id: Some(domain),
        rest_url: None,
        ..Ros2Config::default()
    }
}

/// The subscriber's node, in a participant of its own.
pub struct Probe {
    node: Node,
    domain: u16,
}

impl Probe {
    /// Joins `domain` with a new participant and makes its node (no spinner: the probe needs
    /// none of its services, as the edge's nodes do not).
    pub fn new(domain: u16) -> anyhow::Result<Self> {
        let context = Context::with_options(ContextOptions::new().domain_id(domain))
            .map_err(|e| anyhow::anyhow!("joining DDS domain {domain}: {e:?}"))?;
        let name = NodeName::new("/", "asterism_bench_probe")
            .map_err(|e| anyhow::anyhow!("probe node name: {e:?}"))?;
        let options = NodeOptions::new()
            .enable_rosout(false)
            .start_parameter_services(false);
        let node = context
            .new_node(name, options)
            .map_err(|e| anyhow::anyhow!("probe node: {e:?}"))?;
        Ok(Self { node, domain })
    }

    /// The DDS domain.
    pub fn domain(&self) -> u16 {
        self.domain
    }

    /// Every pose message of robot `robot_id` (its namespace and pose topic from `config`) until
    /// `until`.
    pub fn subscribe(
        &mut self,
        config: &Ros2Config,
        robot_id: &str,
        until: Instant,
    ) -> anyhow::Result<JoinHandle<Vec<Received>>> {
        let topic = full_topic(&config.namespace_for(robot_id), &config.pose_topic);
        let name = Name::parse(&topic).map_err(|e| anyhow::anyhow!("{topic}: {e:?}"))?;
        let t = self
            .node
            .create_topic(
                &name,
                MessageTypeName::new(POSE_TYPE.0, POSE_TYPE.1),
                &reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("{topic}: {e:?}"))?;
        let sub = self
            .node
            .create_subscription::<PoseWithCovarianceStamped>(&t, None)
            .map_err(|e| anyhow::anyhow!("{topic}: {e:?}"))
            .context("subscribing the robot's pose")?;
        Ok(tokio::spawn(async move {
            let mut out = Vec::new();
            let stream = sub.async_stream();
            futures::pin_mut!(stream);
            while let Ok(Some(m)) = tokio::time::timeout_at(until.into(), stream.next()).await {
                if let Ok((m, _)) = m {
                    out.push((now_ns(), time_ns(m.header.stamp)));
                }
            }
            out
        }))
    }
}

/// A ROS time as UNIX ns.
pub fn time_ns(t: Time) -> i64 {
    i64::from(t.sec) * 1_000_000_000 + i64::from(t.nanosec)
}

/// The server pose each robot-side pose of `poses` rests on, by its ROS stamp (UNIX ns), until
/// `until` (poses before the first server pose rest on none: 0).
pub fn seq_by_stamp(
    mut poses: broadcast::Receiver<RobotPose>,
    until: Instant,
) -> JoinHandle<HashMap<i64, u64>> {
    tokio::spawn(async move {
        let mut out = HashMap::new();
        loop {
            match tokio::time::timeout_at(until.into(), poses.recv()).await {
                Ok(Ok(p)) => {
                    let seq = p.estimate.as_ref().map_or(0, |e| e.server_seq);
                    out.insert(time_ns(ros_time(p.stamp_s)), seq);
                }
                Ok(Err(broadcast::error::RecvError::Lagged(_))) => continue,
                _ => return out,
            }
        }
    })
}

/// The messages of `received` as arrivals, each with the server pose it rests on (messages whose
/// stamp the pose output did not publish are left out).
pub fn arrivals(received: &[Received], seqs: &HashMap<i64, u64>) -> Vec<Arrival> {
    received
        .iter()
        .filter_map(|&(at_ns, stamp_ns)| {
            seqs.get(&stamp_ns).map(|&seq| Arrival {
                at_ns,
                stamp_ns,
                seq,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ros_time_is_its_seconds_and_nanoseconds_in_ns() {
        let t = Time {
            sec: 1_700_000_000,
            nanosec: 250_000_001,
        };
        assert_eq!(time_ns(t), 1_700_000_000_250_000_001);
        assert_eq!(time_ns(Time::default()), 0);
    }

    #[test]
    fn messages_are_known_by_their_stamp_and_unknown_ones_left_out() {
        let seqs = HashMap::from([(100, 0), (200, 7), (300, 8)]);
        let got = arrivals(&[(150, 100), (260, 200), (999, 250), (330, 300)], &seqs);
        let seq: Vec<(i64, u64)> = got.iter().map(|a| (a.at_ns, a.seq)).collect();
        assert_eq!(seq, vec![(150, 0), (260, 7), (330, 8)]);
        assert!(got.iter().all(|a| seqs.contains_key(&a.stamp_ns)));
    }

    #[test]
    fn the_bench_domain_is_a_valid_domain_away_from_the_demos() {
        let d = bench_domain();
        assert!(d > 0 && d < asterism_edge::pose_out::ros2::MAX_DOMAIN_ID);
    }
}
