//! The demo: a server on a temporary embedded SQLite file, the landmark map
//! of the landmark paper's §4.4 run (three SCLs of two LEDs each, more than
//! 3 m apart) created over REST, and several simulated robots driving the
//! A-B-C-B-A path lap after lap until it is stopped — each rendering its camera frames, detecting the LEDs and
//! streaming over gRPC like a real robot. It prints the URLs and the admin
//! key, then one live table of every robot as the server serves it (what the
//! live map shows) beside the truth ([`table`]); the logs go to a file it names.
//! Each robot's own pose (`pose_out`) goes out over ROS 2 unless turned off.

pub mod table;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context, bail};
use asterism_edge::agent::OdometryMode;
use asterism_edge::agent::SimAgent;
use asterism_edge::link::{EdgeLink, LinkConfig};
use asterism_edge::pose_out::PoseOutConfig;
use asterism_edge::pose_out::ros2::{self, Ros2Config};
use asterism_edge::sim::scenario::Scenario;
use asterism_edge::sim::scenarios;
use asterism_edge::sim::world::{SharedIr, ir_world};
use asterism_server::config::Config;
use asterism_server::{Application, store};
use tokio::sync::watch;

/// Demo settings.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Number of simulated robots.
    pub robots: usize,
    /// REST address.
    pub http_addr: SocketAddr,
    /// gRPC address.
    pub grpc_addr: SocketAddr,
    /// Time between two reports of the table.
    pub report_every: Duration,
    /// Redraw the table in place (stdout is a terminal) instead of printing it again whole.
    pub table_in_place: bool,
    /// Where the logs go, for the banner (the caller set the logging up).
    pub log_file: Option<PathBuf>,
    /// The robots' scenario: the landmark paper's A-B-C-B-A run when absent.
    pub scenario: Option<Scenario>,
    /// Seconds between the robots' starts.
    pub stagger_s: f64,
    /// Publish each robot's own pose over ROS 2 (`ROS_DOMAIN_ID`, else 0; in the namespace of
    /// its id made a ROS name), when the build has it.
    pub ros2: bool,
}

impl Default for DemoOptions {
    /// What `cargo run --release` runs: three robots on the usual ports, 8 s apart, the table
    /// every second, ROS 2 on.
    fn default() -> Self {
        Self {
            robots: 3,
            http_addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            grpc_addr: SocketAddr::from(([127, 0, 0, 1], 50051)),
            report_every: Duration::from_secs(1),
            table_in_place: false,
            log_file: None,
            stagger_s: 8.0,
            ros2: true,
            scenario: None,
        }
    }
}

/// Latest truth and frame of one simulated robot.
#[derive(Debug, Clone, Default)]
pub struct Track {
    /// The simulator's true pose (m, m, rad).
    pub truth: (f64, f64, f64),
    /// LEDs in its latest frame.
    pub leds: usize,
}

/// Every demo robot's track, by its slot.
pub type Tracks = Arc<Mutex<Vec<Track>>>;

/// A running demo: the server, its map and robots.
pub struct Demo {
    http: SocketAddr,
    grpc: SocketAddr,
    key: String,
    db: PathBuf,
    /// Keeps the temporary database until the demo ends.
    _dir: tempfile::TempDir,
    server: tokio::task::JoinHandle<anyhow::Result<()>>,
    stop: watch::Sender<bool>,
    robots: Vec<tokio::task::JoinHandle<anyhow::Result<()>>>,
    tracks: Tracks,
    opts: DemoOptions,
}

/// Runs the demo until `shutdown` completes.
pub async fn run(
    opts: DemoOptions,
    shutdown: impl std::future::Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let demo = Demo::start(opts).await?;
    demo.print_banner()?;
    demo.run_until(shutdown).await
}

impl Demo {
    /// Starts the server on a temporary database, creates the map and starts the robots.
    pub async fn start(opts: DemoOptions) -> anyhow::Result<Self> {
        let dir = tempfile::tempdir().context("temporary directory for the demo database")?;
        let db = dir.path().join("asterism-demo.db");
        let config = Config {
            http_addr: opts.http_addr,
            grpc_addr: opts.grpc_addr,
            db: db.clone(),
            ..Config::default()
        };
        let app = Application::build(config).await?;
        let key = app
            .created_admin_key
            .clone()
            .context("a fresh database creates an admin key")?
            .expose()
            .to_owned();
        let (http, grpc) = (app.http_addr(), app.grpc_addr());
        let (stop, mut stop_rx) = watch::channel(false);
        let server = tokio::spawn(app.run_until(async move {
            let _ = stop_rx.wait_for(|s| *s).await;
        }));
        let scenario = match &opts.scenario {
            Some(s) => s.clone(),
            None => Scenario::parse(scenarios::ABCBA, Path::new("."))?,
        };
        let tracks: Tracks = Arc::new(Mutex::new(vec![Track::default(); opts.robots]));
        let robots = start_robots(&opts, &scenario, http, grpc, &key, &tracks).await?;
        Ok(Self {
            http,
            grpc,
            key,
            db,
            _dir: dir,
            server,
            stop,
            robots,
            tracks,
            opts,
        })
    }

    /// The REST address.
    pub fn http_addr(&self) -> SocketAddr {
        self.http
    }

    /// The admin API key.
    pub fn admin_key(&self) -> &str {
        &self.key
    }

    /// Prints the addresses, the key, the log file and the ROS 2 line.
    pub fn print_banner(&self) -> anyhow::Result<()> {
        let (http, grpc, key) = (self.http, self.grpc, &self.key);
        println!(
            "Asterism demo: {} simulated robots on the A-B-C-B-A path of the landmark paper.\n  REST: http://{http}   admin API key: {key}\n  gRPC: {grpc}\n  database: {} (temporary)\n  live map: http://{http}/#key={key}\n  API documentation: http://{http}/docs",
            self.opts.robots,
            self.db.display(),
        );
        if let Some(log) = &self.opts.log_file {
            println!("  logs: {}", log.display());
        }
        println!(
            "Try:\n  curl -s -H 'Authorization: Bearer {key}' http://{http}/v1/robots\nCtrl-C stops."
        );
        if self.opts.ros2 && ros2::BUILT {
            let domain = Ros2Config::default().domain().map_err(anyhow::Error::msg)?;
            println!(
                "  ROS 2 (domain {domain}): ros2 topic echo /robot_0/asterism/pose; map → odom on \
                 /robot_0/tf (--no-ros2 turns it off)"
            );
        }
        println!();
        Ok(())
    }

    /// Reports the table until `shutdown`, then stops the robots and the server.
    pub async fn run_until(
        self,
        shutdown: impl std::future::Future<Output = ()> + Send,
    ) -> anyhow::Result<()> {
        let report = table::report_loop(
            reqwest::Client::new(),
            format!("http://{}/v1/robots", self.http),
            self.key.clone(),
            self.tracks.clone(),
            self.opts.report_every,
            self.opts.table_in_place,
        );
        tokio::select! {
            _ = shutdown => {}
            _ = report => {}
        }
        self.stop().await
    }

    /// Stops the robots, then the server.
    pub async fn stop(self) -> anyhow::Result<()> {
        for r in self.robots {
            r.abort();
        }
        let _ = self.stop.send(true);
        self.server.await??;
        Ok(())
    }
}

/// Creates the map over REST, registers the robots and starts each, staggered.
async fn start_robots(
    opts: &DemoOptions,
    scenario: &Scenario,
    http: SocketAddr,
    grpc: SocketAddr,
    key: &str,
    tracks: &Tracks,
) -> anyhow::Result<Vec<tokio::task::JoinHandle<anyhow::Result<()>>>> {
    let client = reqwest::Client::new();
    let base = format!("http://{http}/v1");
    post(
        &client,
        &format!("{base}/maps"),
        key,
        &serde_json::to_value(&scenario.map_document)?,
    )
    .await?;
    // One IR world for the fleet: robots near one landmark queue for its flashes.
    let world = ir_world(scenario, scenario.seed)?;
    let mut robots = Vec::new();
    for i in 0..opts.robots {
        let id = format!("robot-{i}");
        let body = serde_json::json!({ "id": id, "name": format!("Demo robot {i}"), "map_id": scenario.map_document.id });
        let answer = post(&client, &format!("{base}/robots"), key, &body).await?;
        let token = answer["token"]
            .as_str()
            .context("registration returns a token")?
            .to_owned();
        let mut own = scenario.clone();
        own.seed = scenario.seed + i as u64;
        // A demo keeps going: the path ends where it starts, so the robots drive it lap after
        // lap until the demo is stopped.
        own.robot.laps = 0;
        let delay = Duration::from_secs_f64(opts.stagger_s * i as f64);
        let robot = DemoRobot {
            id,
            token,
            scenario: own,
            ir: SharedIr {
                world: world.clone(),
                robot_code: u16::try_from(i + 1)?,
                clock_offset_s: delay.as_secs_f64(),
            },
            slot: i,
            delay,
            pose_out: PoseOutConfig {
                ros2: (opts.ros2 && ros2::BUILT).then(Ros2Config::default),
                ..PoseOutConfig::default()
            },
        };
        robots.push(tokio::spawn(drive(grpc, robot, tracks.clone())));
    }
    Ok(robots)
}

async fn post(
    client: &reqwest::Client,
    url: &str,
    key: &str,
    body: &serde_json::Value,
) -> anyhow::Result<serde_json::Value> {
    let res = client.post(url).bearer_auth(key).json(body).send().await?;
    let status = res.status();
    let value: serde_json::Value = res.json().await?;
    if !status.is_success() {
        bail!("POST {url} answered {status}: {value}");
    }
    Ok(value)
}

/// One simulated robot of the demo.
struct DemoRobot {
    id: String,
    token: String,
    scenario: Scenario,
    /// Its trigger in the fleet's IR world.
    ir: SharedIr,
    /// Its row in the report.
    slot: usize,
    /// When it starts after the demo.
    delay: Duration,
    /// Where its own pose goes.
    pose_out: PoseOutConfig,
}

/// Drives one simulated robot in real time through its path; at the end the robot is parked at
/// A and its edge closes its stream (the server shows it `offline`).
async fn drive(grpc: SocketAddr, robot: DemoRobot, tracks: Tracks) -> anyhow::Result<()> {
    tokio::time::sleep(robot.delay).await;
    run_path(grpc, &robot, &tracks).await?;
    std::future::pending::<()>().await;
    Ok(())
}

/// Streams the robot's frames at its frame rate until its path ends (never, on the demo's endless
/// laps), then closes the link.
async fn run_path(grpc: SocketAddr, robot: &DemoRobot, tracks: &Tracks) -> anyhow::Result<()> {
    let scenario = &robot.scenario;
    let mut agent = SimAgent::with_ir(scenario, store::now_ns(), Some(robot.ir.clone()))?;
    let link = EdgeLink::spawn(LinkConfig::new(
        format!("http://{grpc}"),
        robot.token.clone(),
        agent.hello(&robot.id, scenario),
    ));
    // The robot's own pose on its wheel odometry, from each observation; a sink that cannot
    // start (no DDS here) leaves the robot driving without it.
    use asterism_edge::pose_out::start;
    let (pose_out, mut feed) = match start(
        &robot.pose_out,
        &robot.id,
        OdometryMode::Wheels,
        None,
        &link,
    )
    .await
    {
        Ok(started) => started,
        Err(e) => {
            tracing::warn!(robot = %robot.id, error = %e, "the robot's own pose is not published");
            let none = PoseOutConfig::default();
            start(&none, &robot.id, OdometryMode::Wheels, None, &link).await?
        }
    };
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / scenario.frame_rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tick.tick().await;
        let Some(frame) = agent.next_frame()? else {
            drop(link);
            return Ok(());
        };
        let leds = frame.observation.leds.len();
        feed.frame(&frame.observation, &pose_out).await;
        link.send(frame.observation).await?;
        let t = frame.step.truth;
        if let Ok(mut all) = tracks.lock() {
            all[robot.slot] = Track {
                truth: (t.x, t.y, t.theta),
                leds,
            };
        }
    }
}
