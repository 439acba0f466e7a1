//! One robot's MQTT session: its own client, so the broker's last will (`CONNECTIONBROKEN` on the
//! robot's `connection` topic) speaks for that robot when the server vanishes. It publishes
//! `visualization` at the configured rate and `connection` whenever the robot's link state
//! changes (retained), and again after each reconnection to the broker. Publishing never waits:
//! a message the client cannot queue is dropped, so a broker outage never reaches localization.

use std::sync::Arc;
use std::time::Duration;

use rumqttc::{AsyncClient, Event, EventLoop, LastWill, Packet, QoS};
use tokio::sync::{mpsc, watch};

use super::Settings;
use super::messages::{self, Header};
use crate::clock::Clock;
use crate::fleet::{ConnectionState, RobotLink};

/// Requests the client may queue before it refuses more.
const QUEUE: usize = 64;
/// Longest wait between reconnection attempts to the broker.
const MAX_BACKOFF: Duration = Duration::from_secs(30);

/// Per-topic header ids and what the last visualization saw (for the velocity).
struct Publisher {
    client: AsyncClient,
    settings: Arc<Settings>,
    robot: String,
    visualization_id: u64,
    connection_id: u64,
    last: Option<(asterism_model::Pose2, i64)>,
}

impl Publisher {
    fn header(&self, header_id: u64, now_ns: i64) -> Header<'_> {
        Header {
            header_id,
            now_ns,
            version: self.settings.version,
            manufacturer: &self.settings.config.manufacturer,
            serial_number: &self.robot,
        }
    }

    fn publish(
        &self,
        leaf: &str,
        header_id: u64,
        now_ns: i64,
        body: &serde_json::Value,
        retain: bool,
    ) {
        let h = self.header(header_id, now_ns);
        let topic = messages::topic(&self.settings.config.interface_name, &h, leaf);
        let qos = if retain {
            QoS::AtLeastOnce
        } else {
            QoS::AtMostOnce
        };
        if let Err(e) = self
            .client
            .try_publish(topic, qos, retain, body.to_string())
        {
            tracing::debug!(robot = %self.robot, leaf, error = %e, "VDA 5050 message dropped");
        }
    }

    fn visualization(&mut self, pose: &crate::fleet::PoseSnapshot, now_ns: i64) {
        let stamp = pose.stamp_ns.unwrap_or(now_ns);
        let velocity = match self.last {
            Some((before, t)) if pose.initialized && stamp > t => {
                let dt = asterism_model::time::ns_to_s(stamp - t);
                Some(messages::velocity(&before, &pose.pose, dt))
            }
            _ => None,
        };
        if pose.initialized {
            self.last = Some((pose.pose, stamp));
        }
        self.visualization_id += 1;
        let h = self.header(self.visualization_id, now_ns);
        let body = messages::visualization(&h, pose, velocity);
        self.publish("visualization", self.visualization_id, now_ns, &body, false);
    }

    fn connection(&mut self, state: ConnectionState, now_ns: i64) {
        self.connection_id += 1;
        let body = messages::connection(&self.header(self.connection_id, now_ns), state);
        self.publish("connection", self.connection_id, now_ns, &body, true);
    }
}

/// Runs `link`'s session until `stop` turns true (shutdown, or the robot was deleted): then the
/// robot is reported `OFFLINE` and the client disconnects.
pub async fn run(
    link: RobotLink,
    settings: Arc<Settings>,
    clock: Arc<dyn Clock>,
    mut stop: watch::Receiver<bool>,
) {
    let robot = link.record.id.clone();
    let will = {
        let h = Header {
            header_id: 0,
            now_ns: clock.now_ns(),
            version: settings.version,
            manufacturer: &settings.config.manufacturer,
            serial_number: &robot,
        };
        let body = messages::connection(&h, ConnectionState::ConnectionBroken);
        let topic = messages::topic(&settings.config.interface_name, &h, "connection");
        LastWill::new(topic, body.to_string(), QoS::AtLeastOnce, true)
    };
    let (client, events) = AsyncClient::new(settings.options(&robot, will), QUEUE);
    let (connected_tx, mut connected) = mpsc::channel(4);
    let poll = tokio::spawn(poll(events, robot.clone(), connected_tx));
    let mut p = Publisher {
        client,
        settings: settings.clone(),
        robot,
        visualization_id: 0,
        connection_id: 0,
        last: None,
    };
    let mut conn = link.connection.subscribe();
    let mut tick = tokio::time::interval(settings.visualization_period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = tick.tick() => p.visualization(&link.pose.borrow().clone(), clock.now_ns()),
            Some(()) = connected.recv() => p.connection(conn.borrow().state, clock.now_ns()),
            changed = conn.changed() => {
                if changed.is_err() { break; }
                let state = conn.borrow_and_update().state;
                p.connection(state, clock.now_ns());
            }
            _ = stop.changed() => break,
        }
    }
    p.connection(ConnectionState::Offline, clock.now_ns());
    let _ = p.client.try_disconnect();
    // Let the event loop send the last word and the disconnect.
    let _ = tokio::time::timeout(Duration::from_secs(2), poll).await;
}

/// Drives the client's event loop: reconnects after errors with a growing back-off, and tells
/// the publisher each time the broker accepts the connection.
async fn poll(mut events: EventLoop, robot: String, connected: mpsc::Sender<()>) {
    let mut backoff = Duration::from_millis(500);
    loop {
        match events.poll().await {
            Ok(Event::Incoming(Packet::ConnAck(_))) => {
                tracing::info!(robot = %robot, "VDA 5050: connected to the MQTT broker");
                backoff = Duration::from_millis(500);
                let _ = connected.try_send(());
            }
            Ok(Event::Outgoing(rumqttc::Outgoing::Disconnect)) => return,
            Ok(_) => {}
            Err(e) => {
                tracing::warn!(robot = %robot, error = %e, retry_s = backoff.as_secs_f64(), "VDA 5050: MQTT broker unreachable");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(MAX_BACKOFF);
            }
        }
    }
}
