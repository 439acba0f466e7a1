//! `asterism`: runs the demo — a server on a temporary embedded SQLite file
//! with simulated robots streaming to it.

use std::io::IsTerminal as _;
use std::net::SocketAddr;
use std::time::Duration;

use anyhow::Context as _;
use asterism::demo::DemoOptions;
use clap::{Parser, Subcommand};

/// Asterism: ceiling-landmark localization for robot fleets.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Measurements that print tables and write JSON.
    #[command(subcommand)]
    Bench(Bench),
    /// A server on a temporary SQLite file with simulated robots (the default).
    Demo {
        /// Number of simulated robots.
        #[arg(long, default_value_t = 3)]
        robots: usize,
        /// REST address.
        #[arg(long, default_value = "127.0.0.1:8080")]
        http_addr: SocketAddr,
        /// gRPC address.
        #[arg(long, default_value = "127.0.0.1:50051")]
        grpc_addr: SocketAddr,
        /// Seconds between the robots' starts.
        #[arg(long, default_value_t = 8.0)]
        stagger_s: f64,
        /// Do not publish the robots' own poses over ROS 2 (published by default on
        /// ROS_DOMAIN_ID, else domain 0: /robot_0/asterism/pose, /robot_0/tf, …).
        #[arg(long)]
        no_ros2: bool,
    },
}

#[derive(Subcommand)]
enum Bench {
    /// Robots streaming to one server: observation-to-pose latency, the server's CPU time.
    Fleet(FleetArgs),
    /// The live map page in headless Chromium with N robots streaming: frame rate and JS heap.
    Page(PageArgs),
    /// Map edits under concurrent writers: latency percentiles per kind of edit.
    Writes {
        /// Concurrent writers, each on a map of its own.
        #[arg(long, default_value_t = 50)]
        writers: usize,
        /// Seconds of writing.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Edits per second each writer offers, on a fixed schedule; 0 (the default) writes
        /// back to back, which measures the queue at saturation.
        #[arg(long, default_value_t = 0.0)]
        rate: f64,
        /// Write the report as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
    },
    /// A long run: edges reconnecting at random, one server crash and restart; memory, file
    /// descriptors, lost and duplicated observations.
    Soak(SoakArgs),
    /// The server of `bench fleet` and `bench writes`, in a process of its own (started by the
    /// bench).
    #[command(hide = true)]
    ChildServer(asterism::bench::child::ChildFlags),
    /// The papers' accuracy experiments, end to end, against ground truth.
    Accuracy {
        /// static-grid, ceiling-heights, same-colour-lamp, abcba, high-bay, rough-floor, vo-corridor,
        /// places (rendered rooms, then the real vpr-corridor frames), all (these), places-real
        /// (the real frames alone), survey (maps built by driving), self-calibration (the camera
        /// tilt learned while driving, then the static grid) or calibration (a drive swept over
        /// calibration error, lens, mount and ceiling height); the last four are not part of all.
        #[arg(long, default_value = "all")]
        suite: String,
        /// Run this scenario file instead of a suite.
        #[arg(long, conflicts_with = "suite")]
        scenario: Option<std::path::PathBuf>,
        /// Static poses per side of the grid (5 gives the paper's 25).
        #[arg(long, default_value_t = 5)]
        grid: usize,
        /// At most this many observations per pose.
        #[arg(long)]
        frames: Option<usize>,
        /// Write the report as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
        /// Write SVG plots into this folder.
        #[arg(long)]
        plots: Option<std::path::PathBuf>,
        /// The servers' `filter.self_calibration` (`true` or `false`) for every run that does not
        /// set its own (default: the server's default).
        #[arg(long)]
        self_calibration: Option<bool>,
        /// The servers' `filter.fix_bias_considered` (`true` or `false`) for every run (default:
        /// the server's default).
        #[arg(long)]
        bias_considered: Option<bool>,
    },
    /// The survey adjustment's linear solve beside a general sparse and a dense Cholesky.
    SurveySolver {
        /// Synthetic sites of n × n landmarks (2 to 12), comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "5,8,11")]
        sizes: Vec<usize>,
        /// Timed runs per solver (the median is reported).
        #[arg(long, default_value_t = 5)]
        repeat: usize,
        /// Skip the dense and the LEDs-first solvers above this many unknowns.
        #[arg(long, default_value_t = 4000)]
        max_dense_unknowns: usize,
        /// Write the report as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
        /// Write the SVG plot here.
        #[arg(long)]
        plot: Option<std::path::PathBuf>,
    },
    /// The robot's own pose (the edge's pose output): extrapolated against the raw server answers,
    /// through a link loss, and capture to robot over UDP and DDS for N robots.
    RobotPose(RobotPoseArgs),
    /// Per-frame time of the vision kernels beside OpenCV's, single-threaded.
    Vision {
        /// Frames per resolution.
        #[arg(long, default_value_t = 20)]
        frames: usize,
        /// Timed runs per operation and frame.
        #[arg(long, default_value_t = 15)]
        repeat: usize,
        /// Skip the OpenCV peer (src/bench/vision/opencv_peer.py).
        #[arg(long)]
        no_peer: bool,
        /// Write the report as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
    },
}

/// `asterism bench robot-pose`'s flags.
#[derive(clap::Args)]
struct RobotPoseArgs {
    /// Speed of the rendered robot (the ABCBA wheelchair), m/s.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Link losses of 10 s, each from a later point of the path.
    #[arg(long, default_value_t = 3)]
    outages: usize,
    /// Robots streaming at once for capture to robot, comma-separated (one run each per transport).
    #[arg(long, value_delimiter = ',', default_value = "10")]
    robots: Vec<usize>,
    /// How the poses reach the robot's subscriber in those runs: `udp`, `dds` or both,
    /// comma-separated (DDS on a domain of the bench's own: `ROS_DOMAIN_ID` + 1, else 101..=200).
    #[arg(long, value_delimiter = ',', default_value = "udp,dds")]
    transports: Vec<asterism::bench::robot_pose::udp_fleet::Transport>,
    /// Each robot's odometry rate, which the pose output follows, Hz.
    #[arg(long, default_value_t = 100.0)]
    odom_rate: f64,
    /// Seconds of streaming per UDP run.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Write the report as JSON here.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

/// `asterism bench fleet`'s flags.
#[derive(clap::Args)]
struct FleetArgs {
    /// Simulated robots.
    #[arg(long, default_value_t = 100)]
    robots: usize,
    /// Observations per second per robot, Hz.
    #[arg(long, default_value_t = 30.0)]
    rate: f64,
    /// Seconds of streaming.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Live-stream (SSE) subscribers reading every robot's events meanwhile.
    #[arg(long, default_value_t = 0)]
    subscribers: usize,
    /// REST clients reading the robots' poses back to back meanwhile.
    #[arg(long, default_value_t = 0)]
    readers: usize,
    /// Stream to this running server's REST address instead of a child server.
    #[arg(long, requires_all = ["external_grpc", "api_key"])]
    external: Option<SocketAddr>,
    /// The external server's gRPC address.
    #[arg(long, requires = "external")]
    external_grpc: Option<SocketAddr>,
    /// An admin API key of the external server.
    #[arg(long, env = "ASTERISM_API_KEY", hide_env_values = true)]
    api_key: Option<String>,
    /// The external server's process id, to report its CPU time (same machine only).
    #[arg(long, requires = "external")]
    server_pid: Option<u32>,
    /// Child servers sharing one database (`--db postgres://…` when more than one); robots are
    /// spread over them in turn.
    #[arg(long, default_value_t = 1, conflicts_with = "external")]
    servers: usize,
    /// The child servers' database: a SQLite file or a postgres:// URL [default: a temporary
    /// SQLite file].
    #[arg(long, conflicts_with = "external")]
    db: Option<std::path::PathBuf>,
    /// Run the child servers on these cores only (a `taskset -c` list, e.g. `0`); run the bench
    /// itself under `taskset -c` on the others, so the load generator has cores of its own.
    #[arg(long, conflicts_with = "external")]
    server_cpus: Option<String>,
    /// Write the report as JSON here.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

impl FleetArgs {
    /// The bench's options: a child server unless `--external` names one.
    fn options(self) -> anyhow::Result<asterism::bench::fleet::FleetOptions> {
        use asterism::bench::fleet::{External, FleetOptions, FleetServer};
        let server = match (self.external, self.external_grpc, self.api_key) {
            (Some(http), Some(grpc), Some(api_key)) => FleetServer::External(External {
                http,
                grpc,
                api_key,
                pid: self.server_pid,
            }),
            _ => FleetServer::Children {
                exe: std::env::current_exe()?,
                servers: self.servers,
                db: self.db,
            },
        };
        Ok(FleetOptions {
            server,
            subscribers: self.subscribers,
            readers: self.readers,
            robots: self.robots,
            rate_hz: self.rate,
            seconds: self.seconds,
            json: self.json,
            server_cpus: self.server_cpus,
        })
    }
}

/// `asterism bench page`'s flags.
#[derive(clap::Args)]
struct PageArgs {
    /// Simulated robots streaming.
    #[arg(long, default_value_t = 300)]
    robots: usize,
    /// Observations per second per robot, Hz.
    #[arg(long, default_value_t = 30.0)]
    rate: f64,
    /// Seconds measured, after the warm-up.
    #[arg(long, default_value_t = 300.0)]
    seconds: f64,
    /// Seconds of streaming with every robot drawn before measuring.
    #[arg(long, default_value_t = 20.0)]
    warmup_s: f64,
    /// Seconds between samples of the JS heap and the frame rate.
    #[arg(long, default_value_t = 10.0)]
    sample_s: f64,
    /// Browser window width, CSS pixels.
    #[arg(long, default_value_t = 1440)]
    width: u32,
    /// Browser window height, CSS pixels.
    #[arg(long, default_value_t = 900)]
    height: u32,
    /// Write the report as JSON here.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
    /// Write a PNG screenshot of the page here at the end.
    #[arg(long)]
    screenshot: Option<std::path::PathBuf>,
}

impl PageArgs {
    fn options(self) -> anyhow::Result<asterism::bench::page::PageOptions> {
        Ok(asterism::bench::page::PageOptions {
            exe: std::env::current_exe()?,
            robots: self.robots,
            rate_hz: self.rate,
            seconds: self.seconds,
            warmup_s: self.warmup_s,
            sample_s: self.sample_s,
            window: (self.width, self.height),
            json: self.json,
            screenshot: self.screenshot,
        })
    }
}

/// `asterism bench soak`'s flags.
#[derive(clap::Args)]
struct SoakArgs {
    /// Simulated robots.
    #[arg(long, default_value_t = 100)]
    robots: usize,
    /// Minutes of streaming (the server is killed and restarted half-way).
    #[arg(long, default_value_t = 10.0)]
    minutes: f64,
    /// Observations per second per robot, Hz.
    #[arg(long, default_value_t = 10.0)]
    rate: f64,
    /// Seconds between samples of the server's memory and file descriptors.
    #[arg(long, default_value_t = 10.0)]
    sample_s: f64,
    /// Seed of the reconnection schedule.
    #[arg(long, default_value_t = 2026)]
    seed: u64,
    /// Write the report as JSON here.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

impl SoakArgs {
    fn options(self) -> anyhow::Result<asterism::bench::soak::SoakOptions> {
        Ok(asterism::bench::soak::SoakOptions {
            exe: std::env::current_exe()?,
            robots: self.robots,
            minutes: self.minutes,
            rate_hz: self.rate,
            sample_s: self.sample_s,
            seed: self.seed,
            json: self.json,
        })
    }
}

/// Runs the command; a failure prints one line with its causes (no backtrace) and exits 1.
#[tokio::main]
async fn main() -> std::process::ExitCode {
    match run(Cli::parse()).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("asterism: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    if let Some(Cmd::Bench(b)) = cli.command {
        asterism_server::telemetry::init("warn", false);
        return bench(b).await;
    }
    let mut opts = match cli.command {
        Some(Cmd::Demo {
            robots,
            http_addr,
            grpc_addr,
            stagger_s,
            no_ros2,
        }) => DemoOptions {
            robots,
            http_addr,
            grpc_addr,
            stagger_s,
            ros2: !no_ros2,
            ..DemoOptions::default()
        },
        _ => DemoOptions::default(),
    };
    // The terminal shows the demo's table; the logs go to a file it names.
    let log_file = std::env::temp_dir().join(format!("asterism-demo-{}.log", std::process::id()));
    let file = std::fs::File::create(&log_file)
        .with_context(|| format!("creating the demo's log file {}", log_file.display()))?;
    // ros2-client warns that ROS_DISTRO is unset: normal here, no ROS is installed.
    asterism_server::telemetry::init_to_file(
        "warn,asterism=info,asterism_server=info,asterism_edge=info,ros2_client::distributions=error",
        file,
    );
    opts.log_file = Some(log_file);
    opts.table_in_place = std::io::stdout().is_terminal();
    if !opts.table_in_place {
        opts.report_every = Duration::from_secs(5);
    }
    asterism::demo::run(opts, asterism_server::app::shutdown_signal()).await
}

/// Runs one `asterism bench …` command.
async fn bench(b: Bench) -> anyhow::Result<()> {
    match b {
        Bench::Fleet(args) => asterism::bench::fleet::run(&args.options()?)
            .await
            .map(drop),
        Bench::Page(args) => asterism::bench::page::run(&args.options()?).await.map(drop),
        Bench::Writes {
            writers,
            seconds,
            rate,
            json,
        } => {
            let opts = asterism::bench::writes::WritesOptions {
                exe: std::env::current_exe()?,
                writers,
                seconds,
                rate,
                json,
            };
            asterism::bench::writes::run(&opts).await.map(drop)
        }
        Bench::Soak(args) => asterism::bench::soak::run(&args.options()?).await.map(drop),
        Bench::ChildServer(flags) => asterism::bench::child::child_main(&flags).await,
        Bench::Accuracy {
            suite,
            scenario,
            grid,
            frames,
            json,
            plots,
            self_calibration,
            bias_considered,
        } => {
            let opts = asterism::bench::accuracy::AccuracyOptions {
                suite,
                scenario,
                grid,
                frames,
                json,
                plots,
                progress: true,
                self_calibration,
                bias_considered,
            };
            asterism::bench::accuracy::run(&opts).await.map(drop)
        }
        Bench::SurveySolver {
            sizes,
            repeat,
            max_dense_unknowns,
            json,
            plot,
        } => {
            let opts = asterism::bench::survey_solver::SolverOptions {
                sizes,
                repeat,
                max_dense_unknowns,
                json,
                plot,
            };
            tokio::task::spawn_blocking(move || asterism::bench::survey_solver::run(&opts))
                .await?
                .map(drop)
        }
        Bench::RobotPose(a) => {
            let opts = asterism::bench::robot_pose::RobotPoseOptions {
                exe: std::env::current_exe()?,
                speed_m_per_s: a.speed,
                outages: a.outages,
                robots: a.robots,
                transports: a.transports,
                odom_rate_hz: a.odom_rate,
                seconds: a.seconds,
                json: a.json,
            };
            asterism::bench::robot_pose::run(&opts).await.map(drop)
        }
        Bench::Vision {
            frames,
            repeat,
            no_peer,
            json,
        } => {
            let opts = asterism::bench::vision::VisionOptions {
                frames,
                repeat,
                no_peer,
                json,
                ..Default::default()
            };
            asterism::bench::vision::run(&opts).map(drop)
        }
    }
}
