//! The robot-side pose over ROS 2: every pose of the output to `<ns>/asterism/pose`,
//! `map → odom` to `<ns>/tf` on every correction and re-dated in between ([`tf_due`]), the state to `/diagnostics` (once a second and on every change of
//! status), and RViz's `<ns>/initialpose` to the server's operator pose over REST. Modelled on the
//! UDP sink: it ends by itself when the pose output stops; a failure is logged, never fatal.

use std::sync::Arc;
use std::time::Duration;

use futures::StreamExt;
use ros2_client::dds::{Publisher, Subscription};
use tokio::sync::{broadcast, oneshot};
use tokio::task::JoinHandle;

use super::config::Ros2Config;
use super::convert::{
    TfSent, diagnostics_message, operator_pose, pose_message, tf_due, tf_message,
};
use super::msgs::{DiagnosticArray, PoseWithCovarianceStamped, TfMessage};
use super::node::{RobotNode, reliable};
use crate::pose_out::{FrameIds, PoseStatus, RobotPose};

/// The DDS type of the pose and of `/initialpose`.
pub const POSE_TYPE: (&str, &str) = ("geometry_msgs", "PoseWithCovarianceStamped");
/// The DDS type of `/tf`.
pub const TF_TYPE: (&str, &str) = ("tf2_msgs", "TFMessage");
/// The DDS type of `/diagnostics`.
pub const DIAGNOSTICS_TYPE: (&str, &str) = ("diagnostic_msgs", "DiagnosticArray");
/// Seconds (odometry time) between two diagnostics without a change of status.
pub const DIAGNOSTICS_PERIOD_S: f64 = 1.0;
/// Publish failures logged in full before the log thins out to one in this many.
const LOG_EVERY: u64 = 1000;
/// Longest wait for the server's answer to an operator's pose.
const REST_TIMEOUT: Duration = Duration::from_secs(10);

/// The publishers of one robot.
struct Outputs {
    pose: Publisher<PoseWithCovarianceStamped>,
    tf: Publisher<TfMessage>,
    diagnostics: Publisher<DiagnosticArray>,
    robot_id: String,
    frames: FrameIds,
    tolerance_s: f64,
    /// What the last `/tf` rested on.
    last_tf: Option<TfSent>,
    /// The stamp and status of the last diagnostics sent.
    last_diagnostics: Option<(f64, PoseStatus)>,
    failures: u64,
}

/// Publishes every pose of `poses` (robot `robot_id`, these frame ids) over ROS 2 as `config`
/// says, and forwards `/initialpose` to the server when `config.rest_url` is set, until the pose
/// output stops. Needs a tokio runtime; the error names the setting.
pub fn spawn_ros2(
    config: &Ros2Config,
    robot_id: &str,
    frames: FrameIds,
    poses: broadcast::Receiver<RobotPose>,
) -> anyhow::Result<JoinHandle<()>> {
    let node = RobotNode::of(config, robot_id)?;
    let outputs = Outputs {
        pose: node.publisher(
            "pose_out.ros2.pose_topic",
            &config.pose_topic,
            POSE_TYPE,
            &reliable(10),
        )?,
        tf: node.publisher(
            "pose_out.ros2.tf_topic",
            &config.tf_topic,
            TF_TYPE,
            &reliable(100),
        )?,
        diagnostics: node.publisher(
            "pose_out.ros2.diagnostics_topic",
            &config.diagnostics_topic,
            DIAGNOSTICS_TYPE,
            &reliable(10),
        )?,
        robot_id: robot_id.to_owned(),
        frames: frames.clone(),
        tolerance_s: config.transform_tolerance_s,
        last_tf: None,
        last_diagnostics: None,
        failures: 0,
    };
    let (stop, stopped) = oneshot::channel::<()>();
    match operator_target(config, robot_id)? {
        Some(target) => {
            let sub = node.subscription(
                "pose_out.ros2.initialpose_topic",
                &config.initialpose_topic,
                POSE_TYPE,
                &reliable(10),
            )?;
            tracing::info!(topic = %config.initialpose_topic, url = %target.url, "/initialpose goes to the server as the operator's pose");
            tokio::spawn(forward_initial_poses(sub, target, frames.map, stopped));
        }
        None => tracing::info!("pose_out.ros2.rest_url is not set: /initialpose is not subscribed"),
    }
    tracing::info!(
        domain = node.domain(),
        namespace = node.namespace(),
        "robot-side poses go out over ROS 2"
    );
    Ok(tokio::spawn(publish_all(node, outputs, poses, stop)))
}

async fn publish_all(
    node: Arc<RobotNode>,
    mut out: Outputs,
    mut poses: broadcast::Receiver<RobotPose>,
    _stop: oneshot::Sender<()>,
) {
    loop {
        match poses.recv().await {
            Ok(p) => out.publish(&p).await,
            Err(broadcast::error::RecvError::Lagged(n)) => {
                tracing::warn!(skipped = n, "ROS 2 pose output fell behind; poses skipped");
            }
            Err(broadcast::error::RecvError::Closed) => break,
        }
    }
    drop(out);
    drop(node);
}

impl Outputs {
    /// Publishes one pose once initialized, `/tf` and diagnostics when due.
    async fn publish(&mut self, p: &RobotPose) {
        let mut errors = Vec::new();
        if let Some(m) = pose_message(p, &self.frames)
            && let Err(e) = self.pose.async_publish(m).await
        {
            errors.push(format!("pose: {e:?}"));
        }
        if tf_due(p, self.last_tf.as_ref(), self.tolerance_s)
            && let Some(m) = tf_message(p, &self.frames, self.tolerance_s)
        {
            self.last_tf = TfSent::of(p);
            if let Err(e) = self.tf.async_publish(m).await {
                errors.push(format!("tf: {e:?}"));
            }
        }
        let due = self.last_diagnostics.is_none_or(|(t, status)| {
            status != p.status || p.stamp_s - t >= DIAGNOSTICS_PERIOD_S || p.stamp_s < t
        });
        if due {
            self.last_diagnostics = Some((p.stamp_s, p.status));
            let m = diagnostics_message(p, &self.robot_id);
            if let Err(e) = self.diagnostics.async_publish(m).await {
                errors.push(format!("diagnostics: {e:?}"));
            }
        }
        if !errors.is_empty() {
            if self.failures.is_multiple_of(LOG_EVERY) {
                tracing::warn!(failures = self.failures, errors = ?errors, "ROS 2 pose not published");
            }
            self.failures += 1;
        }
    }
}

/// Where an operator's pose goes: the server's REST API.
#[derive(Clone)]
struct OperatorTarget {
    client: reqwest::Client,
    /// `POST` here.
    url: String,
    key: String,
}

/// The target of `/initialpose` for robot `robot_id`, when `rest_url` is set; the error names
/// the missing key.
fn operator_target(config: &Ros2Config, robot_id: &str) -> anyhow::Result<Option<OperatorTarget>> {
    let Some(base) = &config.rest_url else {
        return Ok(None);
    };
    let key = config.api_key().ok_or_else(|| {
        anyhow::anyhow!(
            "pose_out.ros2.rest_url is set but pose_out.ros2.api_key is not, nor ASTERISM_API_KEY \
             (an admin key sets the operator's pose)"
        )
    })?;
    let client = reqwest::Client::builder()
        .timeout(REST_TIMEOUT)
        .build()
        .map_err(|e| anyhow::anyhow!("pose_out.ros2.rest_url: HTTP client: {e}"))?;
    Ok(Some(OperatorTarget {
        client,
        url: format!("{}/v1/robots/{robot_id}/pose", base.trim_end_matches('/')),
        key,
    }))
}

/// Sends every `/initialpose` to the server until `stopped` (the pose sink ended).
async fn forward_initial_poses(
    sub: Subscription<PoseWithCovarianceStamped>,
    target: OperatorTarget,
    map_frame: String,
    mut stopped: oneshot::Receiver<()>,
) {
    let stream = sub.async_stream();
    futures::pin_mut!(stream);
    loop {
        let message = tokio::select! {
            m = stream.next() => m,
            _ = &mut stopped => return,
        };
        match message {
            Some(Ok((m, _))) => match operator_pose(&m, &map_frame) {
                Ok(pose) => post_operator_pose(&target, &pose).await,
                Err(why) => tracing::warn!(why, "/initialpose ignored"),
            },
            Some(Err(e)) => tracing::warn!(error = ?e, "/initialpose not read"),
            None => return,
        }
    }
}

/// Posts one operator's pose; the outcome is logged.
async fn post_operator_pose(target: &OperatorTarget, pose: &super::convert::OperatorPose) {
    let answer = target
        .client
        .post(&target.url)
        .bearer_auth(&target.key)
        .json(pose)
        .send()
        .await;
    match answer {
        Ok(r) if r.status().is_success() => tracing::info!(
            x_m = pose.x,
            y_m = pose.y,
            theta_rad = pose.theta,
            "/initialpose set as the operator's pose"
        ),
        Ok(r) => {
            let status = r.status();
            let body: String = r
                .text()
                .await
                .unwrap_or_default()
                .chars()
                .take(300)
                .collect();
            tracing::warn!(%status, body, url = %target.url, "the server refused the /initialpose");
        }
        Err(e) => {
            tracing::warn!(error = %e, url = %target.url, "/initialpose not sent to the server");
        }
    }
}
