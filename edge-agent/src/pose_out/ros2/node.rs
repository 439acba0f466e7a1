//! The DDS side: one participant per domain in the process (as rclcpp's default context), one
//! ROS 2 node `asterism` per robot namespace, shared by the robot's pose sink and its odometry
//! subscription, and the QoS profiles Nav2 uses.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, Weak};

use ros2_client::dds::{Context, ContextOptions, Node, Publisher, Subscription};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::config::{Ros2Config, full_topic};

/// The node's name in every robot's namespace.
pub const NODE_NAME: &str = "asterism";

/// One robot's ROS 2 node: its namespace and domain, and the node itself (kept until the last
/// handle is dropped).
pub struct RobotNode {
    node: Mutex<Node>,
    namespace: String,
    domain: u16,
}

/// The live nodes by (domain, namespace), so a robot's sink and its odometry share one.
type Registry = Mutex<HashMap<(u16, String), Weak<RobotNode>>>;

fn registry() -> &'static Registry {
    static NODES: std::sync::OnceLock<Registry> = std::sync::OnceLock::new();
    NODES.get_or_init(Registry::default)
}

/// The process's DDS participant on `domain` (made on first use, kept for the process).
fn context(domain: u16) -> anyhow::Result<Context> {
    static CONTEXTS: std::sync::OnceLock<Mutex<HashMap<u16, Context>>> = std::sync::OnceLock::new();
    let mut contexts = CONTEXTS
        .get_or_init(Mutex::default)
        .lock()
        .unwrap_or_else(|p| p.into_inner());
    if let Some(c) = contexts.get(&domain) {
        return Ok(c.clone());
    }
    let c = Context::with_options(ContextOptions::new().domain_id(domain)).map_err(|e| {
        anyhow::anyhow!("pose_out.ros2: cannot join DDS domain {domain} (pose_out.ros2.domain_id or ROS_DOMAIN_ID): {e:?}")
    })?;
    contexts.insert(domain, c.clone());
    Ok(c)
}

impl RobotNode {
    /// The node of robot `robot_id` under `config` (made when no live one exists); the error
    /// names the setting.
    pub fn of(config: &Ros2Config, robot_id: &str) -> anyhow::Result<Arc<Self>> {
        let domain = config.domain().map_err(anyhow::Error::msg)?;
        let namespace = config.namespace_for(robot_id);
        let mut nodes = registry().lock().unwrap_or_else(|p| p.into_inner());
        let key = (domain, namespace.clone());
        if let Some(node) = nodes.get(&key).and_then(Weak::upgrade) {
            return Ok(node);
        }
        let name = NodeName::new(&namespace, NODE_NAME).map_err(|e| {
            anyhow::anyhow!("pose_out.ros2.namespace `{namespace}` is not a ROS namespace: {e:?}")
        })?;
        // No parameters to serve (the settings are edge.toml's) and no rosout: per robot, a
        // dozen DDS endpoints fewer.
        let options = NodeOptions::new()
            .enable_rosout(false)
            .start_parameter_services(false);
        // No spinner: it serves parameters, the sim clock and graph events, none of which the
        // node uses, and each spinner reads every `ros_discovery_info` update of every node in
        // the participant (all of the process's robots), a cost that grows with the square of
        // the robots. Publishers and subscriptions are DDS endpoints that work without it; the
        // context still announces the node on `ros_discovery_info` for `ros2 node list`.
        let node = context(domain)?.new_node(name, options).map_err(|e| {
            anyhow::anyhow!("pose_out.ros2: ROS 2 node {namespace}/{NODE_NAME}: {e:?}")
        })?;
        tracing::info!(domain, %namespace, "ROS 2 node {namespace}/{NODE_NAME} started");
        let node = Arc::new(Self {
            node: Mutex::new(node),
            namespace,
            domain,
        });
        nodes.retain(|_, n| n.strong_count() > 0);
        nodes.insert(key, Arc::downgrade(&node));
        Ok(node)
    }

    /// The namespace (`/robot_0`).
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// The DDS domain.
    pub fn domain(&self) -> u16 {
        self.domain
    }

    /// The full name of `topic` in this node's namespace; the error names `field`.
    pub fn topic_name(&self, field: &str, topic: &str) -> anyhow::Result<Name> {
        let full = full_topic(&self.namespace, topic);
        Name::parse(&full)
            .map_err(|e| anyhow::anyhow!("{field} `{topic}` is not a ROS topic name: {e:?}"))
    }

    /// A publisher of `package/msg/type_name` on `topic` with `qos`.
    pub fn publisher<M: Serialize>(
        &self,
        field: &str,
        topic: &str,
        (package, type_name): (&str, &str),
        qos: &QosProfile,
    ) -> anyhow::Result<Publisher<M>> {
        let name = self.topic_name(field, topic)?;
        let mut node = self.node.lock().unwrap_or_else(|p| p.into_inner());
        let t = node
            .create_topic(&name, MessageTypeName::new(package, type_name), qos)
            .map_err(|e| anyhow::anyhow!("{field} {name}: {e:?}"))?;
        node.create_publisher(&t, None)
            .map_err(|e| anyhow::anyhow!("{field} {name}: {e:?}"))
    }

    /// A subscription of `package/msg/type_name` on `topic` with `qos`.
    pub fn subscription<M: DeserializeOwned + 'static>(
        &self,
        field: &str,
        topic: &str,
        (package, type_name): (&str, &str),
        qos: &QosProfile,
    ) -> anyhow::Result<Subscription<M>> {
        let name = self.topic_name(field, topic)?;
        let mut node = self.node.lock().unwrap_or_else(|p| p.into_inner());
        let t = node
            .create_topic(&name, MessageTypeName::new(package, type_name), qos)
            .map_err(|e| anyhow::anyhow!("{field} {name}: {e:?}"))?;
        node.create_subscription(&t, None)
            .map_err(|e| anyhow::anyhow!("{field} {name}: {e:?}"))
    }
}

/// Reliable, volatile, the last `depth` kept: a ROS 2 publisher's default (the pose, RViz's
/// `/initialpose`, diagnostics; `/tf` with depth 100 as tf2's broadcaster). The pose is not
/// transient-local as AMCL's `amcl_pose` is: it comes with every odometry sample, so a late
/// subscriber has the next within one odometry period, and a latched writer with no reader yet
/// would hand it every pose since its start.
pub fn reliable(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
}

/// Best effort, volatile, the last `depth` kept: a subscriber that matches both reliable and
/// best-effort publishers (odometry drivers use either).
pub fn best_effort(depth: usize) -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .history(History::KeepLast { depth })
}
