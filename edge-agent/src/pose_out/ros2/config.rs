//! `[pose_out.ros2]` in `edge.toml`: the robot-side pose over ROS 2 (DDS). The section's presence
//! turns it on; every field is optional.
//!
//! ```toml
//! [pose_out.ros2]
//! # enabled = true                 # false: the section is kept but nothing joins DDS
//! # domain_id = 0                  # DDS domain (0–232); default ROS_DOMAIN_ID, else 0
//! # namespace = "/robot_0"         # default: the robot id made a ROS name (robot-0 → /robot_0)
//! # pose_topic = "asterism/pose"   # relative names are in the namespace, `/…` are absolute
//! # tf_topic = "tf"                # map → odom (Nav2's multi-robot convention: <ns>/tf)
//! # diagnostics_topic = "/diagnostics"
//! # initialpose_topic = "initialpose"  # RViz "2D Pose Estimate" → the server's operator pose
//! # transform_tolerance_s = 0.1    # map → odom is dated this far ahead (AMCL's setting), 0–10 s
//! # rest_url = "http://127.0.0.1:8080"  # the server's REST API, for /initialpose (none without)
//! # api_key = "ak_…"               # an admin key for it, or ASTERISM_API_KEY
//! ```

use asterism_model::SettingError;
use serde::Deserialize;

/// The largest DDS domain id ROS 2 allows.
pub const MAX_DOMAIN_ID: u16 = 232;
/// Longest topic name or namespace, characters.
pub const MAX_NAME: usize = 128;

/// The `[pose_out.ros2]` section.
#[derive(Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Config {
    /// Whether to join DDS at all. Default true (the section's presence turns ROS 2 on).
    pub enabled: bool,
    /// The DDS domain; `ROS_DOMAIN_ID` (else 0) when absent.
    pub domain_id: Option<u16>,
    /// The namespace of every relative topic; the robot id made a ROS name when absent.
    pub namespace: Option<String>,
    /// `geometry_msgs/PoseWithCovarianceStamped` out. Default `asterism/pose`.
    pub pose_topic: String,
    /// `tf2_msgs/TFMessage` with `map → odom` out. Default `tf`.
    pub tf_topic: String,
    /// `diagnostic_msgs/DiagnosticArray` out. Default `/diagnostics` (where the aggregator and
    /// rqt_robot_monitor listen; the status is named after the robot).
    pub diagnostics_topic: String,
    /// `geometry_msgs/PoseWithCovarianceStamped` in: the operator's pose. Default `initialpose`.
    pub initialpose_topic: String,
    /// How far ahead of the odometry stamp `map → odom` is dated (s), so that TF lookups at the
    /// newest `odom → base_link` find it until the next one (AMCL's `transform_tolerance`).
    /// Default 0.1.
    pub transform_tolerance_s: f64,
    /// The server's REST API (`http://host:port`; no TLS), where `/initialpose` goes as the
    /// operator's pose; without it `/initialpose` is not subscribed.
    pub rest_url: Option<String>,
    /// An admin API key for `rest_url`; `ASTERISM_API_KEY` when absent.
    pub api_key: Option<String>,
}

impl std::fmt::Debug for Ros2Config {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Config")
            .field("enabled", &self.enabled)
            .field("domain_id", &self.domain_id)
            .field("namespace", &self.namespace)
            .field("pose_topic", &self.pose_topic)
            .field("tf_topic", &self.tf_topic)
            .field("diagnostics_topic", &self.diagnostics_topic)
            .field("initialpose_topic", &self.initialpose_topic)
            .field("transform_tolerance_s", &self.transform_tolerance_s)
            .field("rest_url", &self.rest_url)
            .field("api_key", &self.api_key.as_ref().map(|_| "<set>"))
            .finish()
    }
}

impl Default for Ros2Config {
    fn default() -> Self {
        Self {
            enabled: true,
            domain_id: None,
            namespace: None,
            pose_topic: "asterism/pose".into(),
            tf_topic: "tf".into(),
            diagnostics_topic: "/diagnostics".into(),
            initialpose_topic: "initialpose".into(),
            transform_tolerance_s: 0.1,
            rest_url: None,
            api_key: None,
        }
    }
}

impl Ros2Config {
    /// Checks every field; the error names it (`pose_out.ros2.…`).
    pub fn validate(&self) -> Result<(), SettingError> {
        let bad =
            |field: &str, rule: String| SettingError::new(format!("pose_out.ros2.{field}"), rule);
        if let Some(d) = self.domain_id
            && d > MAX_DOMAIN_ID
        {
            return Err(bad(
                "domain_id",
                format!("must be in [0, {MAX_DOMAIN_ID}], got {d}"),
            ));
        }
        if let Some(ns) = &self.namespace
            && ns != "/"
        {
            let rel = ns
                .strip_prefix('/')
                .ok_or_else(|| bad("namespace", format!("must start with `/`, got `{ns}`")))?;
            ros_name(rel).map_err(|rule| bad("namespace", format!("{rule}, got `{ns}`")))?;
        }
        for (field, topic) in [
            ("pose_topic", &self.pose_topic),
            ("tf_topic", &self.tf_topic),
            ("diagnostics_topic", &self.diagnostics_topic),
            ("initialpose_topic", &self.initialpose_topic),
        ] {
            topic_name(topic).map_err(|rule| bad(field, rule))?;
        }
        let t = self.transform_tolerance_s;
        if !(t.is_finite() && (0.0..=10.0).contains(&t)) {
            return Err(bad(
                "transform_tolerance_s",
                format!("must be in [0, 10] s, got {t}"),
            ));
        }
        // The edge's HTTP client is built without TLS (as for `places`).
        if let Some(url) = &self.rest_url
            && !url.starts_with("http://")
        {
            return Err(bad(
                "rest_url",
                format!(
                    "must be an http:// address (the edge's REST client has no TLS), got `{url}`"
                ),
            ));
        }
        Ok(())
    }

    /// The DDS domain: `domain_id`, else `ROS_DOMAIN_ID`, else 0; the error names the variable.
    pub fn domain(&self) -> Result<u16, String> {
        if let Some(d) = self.domain_id {
            return Ok(d);
        }
        match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if v.trim().is_empty() => Ok(0),
            Ok(v) => v
                .trim()
                .parse::<u16>()
                .ok()
                .filter(|d| *d <= MAX_DOMAIN_ID)
                .ok_or_else(|| {
                    format!(
                        "ROS_DOMAIN_ID must be a number in [0, {MAX_DOMAIN_ID}] (or set \
                         pose_out.ros2.domain_id), got `{v}`"
                    )
                }),
            Err(_) => Ok(0),
        }
    }

    /// The namespace for robot `robot_id`: `namespace`, else [`robot_namespace`].
    pub fn namespace_for(&self, robot_id: &str) -> String {
        self.namespace
            .clone()
            .unwrap_or_else(|| robot_namespace(robot_id))
    }

    /// The API key for `/initialpose`: `api_key`, else `ASTERISM_API_KEY`.
    pub fn api_key(&self) -> Option<String> {
        self.api_key
            .clone()
            .or_else(|| std::env::var("ASTERISM_API_KEY").ok())
            .filter(|k| !k.is_empty())
    }
}

/// The robot id made a ROS namespace: lowercase, every character other than `a-z`, `0-9` and `_`
/// turned into `_`, repeated `_` folded into one (ROS forbids `__`), and `_` put before a
/// leading digit; `robot-0` → `/robot_0`, `AGV 7` → `/agv_7`, `7th` → `/_7th`.
pub fn robot_namespace(robot_id: &str) -> String {
    let mut token = String::with_capacity(robot_id.len() + 1);
    for c in robot_id.chars().flat_map(char::to_lowercase) {
        let c = if c.is_ascii_lowercase() || c.is_ascii_digit() {
            c
        } else {
            '_'
        };
        if !(c == '_' && token.ends_with('_')) {
            token.push(c);
        }
    }
    if token.is_empty() || token.starts_with(|c: char| c.is_ascii_digit()) {
        token.insert(0, '_');
    }
    format!("/{token}")
}

/// The full topic name of `topic` in namespace `ns` (`/` for none): an absolute `topic` as it
/// is, a relative one under `ns`.
pub fn full_topic(ns: &str, topic: &str) -> String {
    if topic.starts_with('/') {
        topic.to_owned()
    } else if ns == "/" {
        format!("/{topic}")
    } else {
        format!("{ns}/{topic}")
    }
}

/// Checks a topic name (relative or `/`-absolute): see [`ros_name`].
pub fn topic_name(topic: &str) -> Result<(), String> {
    ros_name(topic.strip_prefix('/').unwrap_or(topic))
        .map_err(|rule| format!("{rule}, got `{topic}`"))
}

/// Checks a relative ROS name: 1 to [`MAX_NAME`] characters, tokens of ASCII letters, digits
/// and `_` separated by single `/`, none empty or starting with a digit, no `__`.
pub fn ros_name(name: &str) -> Result<(), &'static str> {
    if name.is_empty() || name.len() > MAX_NAME {
        return Err("must have 1 to 128 characters");
    }
    for token in name.split('/') {
        if token.is_empty() {
            return Err("must not have an empty part (`//` or a trailing `/`)");
        }
        if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err("may hold only ASCII letters, digits, `_` and `/`");
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Err("must not have a part that starts with a digit");
        }
        if token.contains("__") {
            return Err("must not hold `__`");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_ids_become_ros_namespaces() {
        let cases = [
            ("robot-0", "/robot_0"),
            ("wheelchair-1", "/wheelchair_1"),
            ("AGV 7", "/agv_7"),
            ("lab-2f.scl--07", "/lab_2f_scl_07"),
            ("7th", "/_7th"),
            ("-7", "/_7"),
            ("", "/_"),
        ];
        for (id, ns) in cases {
            assert_eq!(robot_namespace(id), ns, "{id}");
            assert!(ros_name(&ns[1..]).is_ok(), "{ns} is a ROS name");
        }
        assert_eq!(
            full_topic("/robot_0", "asterism/pose"),
            "/robot_0/asterism/pose"
        );
        assert_eq!(full_topic("/robot_0", "/diagnostics"), "/diagnostics");
        assert_eq!(full_topic("/", "tf"), "/tf");
    }

    fn parse(text: &str) -> Result<Ros2Config, String> {
        let c: Ros2Config = toml::from_str(text).map_err(|e| e.to_string())?;
        c.validate().map(|()| c).map_err(|e| e.to_string())
    }

    #[test]
    fn defaults_load_and_each_bad_field_is_named() {
        let c = parse("").unwrap();
        assert_eq!(c, Ros2Config::default());
        assert!(c.enabled);
        assert_eq!(c.namespace_for("robot-0"), "/robot_0");
        assert_eq!(parse("domain_id = 7").unwrap().domain().unwrap(), 7);
        let cases = [
            ("domain_id = 233", "pose_out.ros2.domain_id"),
            ("namespace = \"robot_0\"", "pose_out.ros2.namespace"),
            ("namespace = \"/robot__0\"", "pose_out.ros2.namespace"),
            ("pose_topic = \"a//b\"", "pose_out.ros2.pose_topic"),
            ("tf_topic = \"tf/\"", "pose_out.ros2.tf_topic"),
            (
                "diagnostics_topic = \"\"",
                "pose_out.ros2.diagnostics_topic",
            ),
            (
                "initialpose_topic = \"1pose\"",
                "pose_out.ros2.initialpose_topic",
            ),
            (
                "transform_tolerance_s = -1",
                "pose_out.ros2.transform_tolerance_s",
            ),
            ("rest_url = \"127.0.0.1:8080\"", "pose_out.ros2.rest_url"),
            ("rest_url = \"https://fleet:8443\"", "no TLS"),
            ("qos = 1", "qos"),
        ];
        for (body, field) in cases {
            let err = parse(body).unwrap_err();
            assert!(err.contains(field), "{body}: {err}");
        }
        let shown = format!("{:?}", parse("api_key = \"ak_secret\"").unwrap());
        assert!(!shown.contains("ak_secret"), "{shown}");
    }
}
