//! VDA 5050 over MQTT against a real broker (Debian's mosquitto, started by the test on a free
//! port and stopped by its process id): a simulated robot's `visualization` messages arrive at
//! the configured rate and validate against the standard's JSON schemas in
//! `../shared/data/vda5050/`; the `connection` topic turns broken when the edge goes silent; the
//! publisher survives a broker restart.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rumqttc::{AsyncClient, Event, MqttOptions, Packet, QoS};
use serde_json::Value;
use tokio::task::JoinHandle;

use crate::harness::{TestApp, spawn_app_with_config, synth_robot};
use crate::services::{Service, free_port, python};

/// A mosquitto broker of the test, with its configuration folder; killed when dropped.
struct Broker {
    service: Service,
    _dir: tempfile::TempDir,
}

impl Broker {
    fn port(&self) -> u16 {
        self.service.port
    }
}

fn mosquitto() -> PathBuf {
    ["/usr/sbin/mosquitto", "/usr/bin/mosquitto"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists())
        .unwrap_or_else(|| PathBuf::from("mosquitto"))
}

/// Starts a broker on `port` (a free one when 0) and waits until it accepts connections.
async fn broker(port: u16) -> Broker {
    let port = if port == 0 { free_port() } else { port };
    let dir = tempfile::tempdir().unwrap();
    let conf = dir.path().join("mosquitto.conf");
    std::fs::write(
        &conf,
        format!("listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n"),
    )
    .unwrap();
    let service = Service::start(
        Command::new(mosquitto()).arg("-c").arg(&conf),
        port,
        "Debian: apt-get install mosquitto",
    )
    .await;
    Broker { service, _dir: dir }
}

/// Every message received on `uagv/#`: (topic, JSON, arrival).
type Inbox = Arc<Mutex<Vec<(String, Value, Instant)>>>;

async fn subscribe(port: u16, inbox: Inbox) -> JoinHandle<()> {
    let mut opts = MqttOptions::new(format!("test-fleet-manager-{port}"), "127.0.0.1", port);
    opts.set_keep_alive(Duration::from_secs(5));
    let (client, mut events) = AsyncClient::new(opts, 100);
    client.subscribe("uagv/#", QoS::AtLeastOnce).await.unwrap();
    tokio::spawn(async move {
        let _client = client;
        while let Ok(e) = events.poll().await {
            if let Event::Incoming(Packet::Publish(p)) = e {
                let v: Value = serde_json::from_slice(&p.payload).expect("JSON payload");
                inbox
                    .lock()
                    .unwrap()
                    .push((p.topic.clone(), v, Instant::now()));
            }
        }
    })
}

/// A synthetic robot streaming at 30 Hz while `sending` is set (the link stays open otherwise).
fn drive(
    app: &TestApp,
    map: &asterism_model::map::MapDocument,
    token: &str,
    sending: Arc<AtomicBool>,
) -> JoinHandle<()> {
    let (grpc, mut robot, token) = (app.grpc, synth_robot(map, 9), token.to_owned());
    tokio::spawn(async move {
        let mut link = asterism::link::open(grpc, &token, robot.hello("amr-1"))
            .await
            .unwrap();
        loop {
            tokio::time::sleep(Duration::from_millis(33)).await;
            if sending.load(Ordering::Relaxed) {
                link.observe(robot.next_observation()).await.unwrap();
                let _ = link.answers().await;
            }
        }
    })
}

/// Waits up to `secs` for a message matching `want`; returns it.
async fn wait_for(inbox: &Inbox, secs: u64, want: impl Fn(&str, &Value) -> bool) -> Value {
    for _ in 0..secs * 20 {
        if let Some((_, v, _)) = inbox
            .lock()
            .unwrap()
            .iter()
            .rev()
            .find(|(t, v, _)| want(t, v))
        {
            return v.clone();
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!(
        "no such message within {secs} s: {:#?}",
        inbox
            .lock()
            .unwrap()
            .iter()
            .map(|(t, v, _)| (t, v))
            .collect::<Vec<_>>()
    );
}

/// Validates every message against the VDA 5050 schema of its topic's leaf with Python's
/// jsonschema (draft 2020-12, formats checked). The published 3.0.0 visualization schema has a
/// trailing comma, which the loader tolerates.
fn validate(version: &str, messages: &[(String, Value, Instant)]) {
    let schemas = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/vda5050")
        .join(version);
    assert!(schemas.is_dir(), "{} is missing", schemas.display());
    let lines: String = messages
        .iter()
        .map(|(t, v, _)| format!("{}\t{v}\n", t.rsplit('/').next().unwrap()))
        .collect();
    let script = r#"
import json, re, sys
from jsonschema import Draft202012Validator, FormatChecker
def load(name):
    text = open(f"{sys.argv[1]}/{name}.schema").read()
    return Draft202012Validator(json.loads(re.sub(r",(\s*[}\]])", r"\1", text)), format_checker=FormatChecker())
validators = {n: load(n) for n in ("visualization", "connection")}
bad = 0
for line in sys.stdin:
    leaf, payload = line.rstrip("\n").split("\t", 1)
    for e in validators[leaf].iter_errors(json.loads(payload)):
        bad += 1
        print(leaf, e.message, payload)
sys.exit(1 if bad else 0)
"#;
    let out = python(&["-c", script, schemas.to_str().unwrap()], &lines, None);
    assert!(
        out.status.success(),
        "messages outside the {version} schemas:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

async fn app_for(port: u16, version: &str) -> TestApp {
    let version = version.to_owned();
    spawn_app_with_config(move |c| {
        c.mqtt.enabled = true;
        c.mqtt.port = port;
        c.mqtt.version = version;
        c.mqtt.visualization_hz = 5.0;
        c.mqtt.keep_alive_s = 2;
        c.edge_link.heartbeat_timeout_s = 1.0;
    })
    .await
}

fn visualizations(inbox: &Inbox) -> Vec<(Value, Instant)> {
    inbox
        .lock()
        .unwrap()
        .iter()
        .filter(|(t, _, _)| t.ends_with("/visualization"))
        .map(|(_, v, at)| (v.clone(), *at))
        .collect()
}

#[tokio::test]
async fn visualization_and_connection_reach_a_real_broker_and_survive_its_restart() {
    let first = broker(0).await;
    let inbox: Inbox = Arc::default();
    let sub = subscribe(first.port(), inbox.clone()).await;
    let app = app_for(first.port(), "2.1.0").await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("amr-1", "hall").await;
    let sending = Arc::new(AtomicBool::new(true));
    let robot = drive(&app, &map, &token, sending.clone());

    let topic = "uagv/v2/Asterism/amr-1/visualization";
    wait_for(&inbox, 10, |t, v| {
        t == topic && v["agvPosition"]["positionInitialized"] == true
    })
    .await;
    wait_for(&inbox, 5, |t, v| {
        t.ends_with("/connection") && v["connectionState"] == "ONLINE"
    })
    .await;
    // The rate: 5 Hz, over 3 s of messages.
    let start = Instant::now();
    tokio::time::sleep(Duration::from_secs(3)).await;
    let recent: Vec<(Value, Instant)> = visualizations(&inbox)
        .into_iter()
        .filter(|(_, at)| *at >= start)
        .collect();
    assert!(
        (12..=18).contains(&recent.len()),
        "{} visualization messages in 3 s at 5 Hz",
        recent.len()
    );
    let ids: Vec<u64> = recent
        .iter()
        .map(|(v, _)| v["headerId"].as_u64().unwrap())
        .collect();
    assert!(
        ids.windows(2).all(|w| w[1] == w[0] + 1),
        "headerIds grow by 1: {ids:?}"
    );
    assert!(recent.iter().any(|(v, _)| v.get("velocity").is_some()));

    // The edge stops sending but keeps its stream: the heartbeat timeout breaks the connection.
    sending.store(false, Ordering::Relaxed);
    wait_for(&inbox, 5, |t, v| {
        t.ends_with("/connection") && v["connectionState"] == "CONNECTIONBROKEN"
    })
    .await;
    validate("2.1.0", &inbox.lock().unwrap());

    // The broker restarts on the same port: the publisher reconnects by itself.
    let port = first.port();
    drop(first);
    sub.abort();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let second = broker(port).await;
    let after: Inbox = Arc::default();
    let _sub = subscribe(second.port(), after.clone()).await;
    sending.store(true, Ordering::Relaxed);
    wait_for(&after, 15, |t, _| t == topic).await;
    wait_for(&after, 10, |t, v| {
        t.ends_with("/connection") && v["connectionState"] == "ONLINE"
    })
    .await;
    validate("2.1.0", &after.lock().unwrap());
    robot.abort();
    app.stop().await;
}

#[tokio::test]
async fn version_3_messages_validate_against_the_3_0_0_schemas() {
    let broker = broker(0).await;
    let inbox: Inbox = Arc::default();
    let _sub = subscribe(broker.port(), inbox.clone()).await;
    let app = app_for(broker.port(), "3.0.0").await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("amr-1", "hall").await;
    let robot = drive(&app, &map, &token, Arc::new(AtomicBool::new(true)));
    let topic = "uagv/v3/Asterism/amr-1/visualization";
    wait_for(&inbox, 10, |t, v| {
        t == topic && v["mobileRobotPosition"]["localized"] == true
    })
    .await;
    wait_for(&inbox, 5, |t, v| {
        t.ends_with("/connection") && v["connectionState"] == "ONLINE"
    })
    .await;
    robot.abort();
    // The edge's stream breaks with the task; the server stops and reports the robot offline.
    app.stop().await;
    wait_for(&inbox, 5, |t, v| {
        t.ends_with("/connection") && v["connectionState"] == "OFFLINE"
    })
    .await;
    validate("3.0.0", &inbox.lock().unwrap());
}
