//! `asterism-edge`: the robot-side agent. Parses the command line and runs
//! one command.

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use nalgebra::Vector3;

use asterism_edge::cli::{self, detect::DetectOptions, flow::FlowOptions, sim::SimOptions};
use asterism_edge::vision::odometry::corners::HarrisParams;
use asterism_edge::vision::odometry::flow::LkParams;
use asterism_model::CameraMount;

/// Asterism edge agent: trigger, camera, LED detection, streaming to the server.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    /// Log filter (`RUST_LOG` syntax).
    #[arg(long, default_value = "info", global = true)]
    log_level: String,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a robot from its configuration file (camera, calibration,
    /// mounting, palette, odometry, server).
    Run {
        /// The edge configuration (TOML; see the crate docs of `config`).
        #[arg(long)]
        config: PathBuf,
    },
    /// Drive one simulated robot against a server.
    Sim {
        /// Scenario file, or a built-in name: abcba, static-lab, similar-lamp, vo-lab, vo-corridor.
        #[arg(long)]
        scenario: String,
        /// Server gRPC address.
        #[arg(long, default_value = "http://127.0.0.1:50051")]
        server: String,
        /// Robot id as registered.
        #[arg(long)]
        robot_id: String,
        /// Robot token (or ASTERISM_ROBOT_TOKEN).
        #[arg(long, env = "ASTERISM_ROBOT_TOKEN", hide_env_values = true)]
        token: String,
        /// Run as fast as the server answers instead of in real time.
        #[arg(long)]
        fast: bool,
        /// Stop after this many frames.
        #[arg(long)]
        frames: Option<u64>,
    },
    /// Print the LED detections of still images.
    Detect {
        /// PNG or JPEG files.
        #[arg(required = true)]
        images: Vec<PathBuf>,
        /// Camera calibration (ROS camera_calibration or OpenCV YAML).
        #[arg(long)]
        calibration: PathBuf,
        /// Palette JSON from calibrate-colors (monochrome mode without it).
        #[arg(long)]
        palette: Option<PathBuf>,
        /// Camera roll about the robot's x axis, degrees.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        roll_deg: f64,
        /// Camera pitch about the robot's y axis, degrees.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        pitch_deg: f64,
        /// Smallest blob, pixels.
        #[arg(long, default_value_t = 3)]
        min_area_px: u32,
        /// Largest blob, pixels.
        #[arg(long, default_value_t = 2000)]
        max_area_px: u32,
        /// Brightness floor, 0–255.
        #[arg(long, default_value_t = 64)]
        floor: u8,
        /// Print JSON (the only format).
        #[arg(long)]
        json: bool,
    },
    /// Track the ceiling between two images: corners, Lucas–Kanade tracks and the motion.
    Flow {
        /// The earlier image (PNG or JPEG).
        first: PathBuf,
        /// The later image, same size.
        second: PathBuf,
        /// Camera calibration; with it, the robot's motion on the ceiling plane in metres.
        #[arg(long)]
        calibration: Option<PathBuf>,
        /// Camera roll about the robot's x axis, degrees.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        roll_deg: f64,
        /// Camera pitch about the robot's y axis, degrees.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        pitch_deg: f64,
        /// Ceiling height above the camera, metres.
        #[arg(long, default_value_t = 2.5)]
        ceiling_height_m: f64,
        /// Most corners to track.
        #[arg(long, default_value_t = 300)]
        max_corners: usize,
        /// Lucas–Kanade window side, pixels (odd).
        #[arg(long, default_value_t = 21)]
        window: usize,
        /// Pyramid levels (OpenCV's maxLevel + 1).
        #[arg(long, default_value_t = 4)]
        levels: usize,
        /// Mask pixels at or above this value from corner detection (0: no mask).
        #[arg(long, default_value_t = 250)]
        saturation: u8,
        /// Print JSON (the only format).
        #[arg(long)]
        json: bool,
    },
    /// Visual words for place recognition (descriptors, training samples, recognition).
    Places {
        #[command(subcommand)]
        command: PlacesCmd,
    },
    /// Learn the colour palette from frames of known landmarks and write it
    /// as JSON; with --config, point the robot's edge.toml at it.
    CalibrateColors {
        /// Frames from a simulated robot parked under each landmark of this
        /// scenario (file or built-in name).
        #[arg(long, conflicts_with = "labels", required_unless_present = "labels")]
        scenario: Option<String>,
        /// Frames from the robot's camera: a labels JSON listing images and
        /// their LEDs' pixel positions and colours.
        #[arg(long)]
        labels: Option<PathBuf>,
        /// Output palette file (default: palette.json next to --config).
        #[arg(long, required_unless_present = "config")]
        out: Option<PathBuf>,
        /// The edge configuration to point at the palette.
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum PlacesCmd {
    /// Print the descriptors of images as the body of `POST /v1/vocabularies`.
    Descriptors {
        /// Folder of PNG/JPEG frames.
        #[arg(long)]
        images: PathBuf,
        /// Id of the vocabulary to train.
        #[arg(long)]
        id: String,
    },
    /// Download a vocabulary from the server into a file (for `[places] vocabulary`).
    Vocabulary {
        /// The vocabulary's id.
        #[arg(long)]
        id: String,
        /// Where to write it.
        #[arg(long)]
        out: PathBuf,
        /// REST base URL.
        #[arg(long, default_value = "http://127.0.0.1:8080/v1")]
        api: String,
        /// API key (or ASTERISM_API_KEY).
        #[arg(long, env = "ASTERISM_API_KEY", hide_env_values = true)]
        api_key: String,
    },
    /// Record frames as training samples of a place: a folder of images, or the robot's own
    /// camera (from its edge.toml) while it drives around the place.
    Record {
        /// The place id.
        #[arg(long)]
        place: String,
        /// Folder of PNG/JPEG frames taken at the place.
        #[arg(long, required_unless_present = "config", conflicts_with = "config")]
        images: Option<PathBuf>,
        /// The robot's edge configuration: frames come from its camera.
        #[arg(long)]
        config: Option<PathBuf>,
        /// With --config: samples to record.
        #[arg(long, default_value_t = 60)]
        frames: usize,
        /// With --config: one sample every this many frames.
        #[arg(long, default_value_t = 10)]
        every: usize,
        #[command(flatten)]
        api: ApiArgs,
    },
    /// Print each image's place scores.
    Recognize {
        /// PNG or JPEG files.
        #[arg(required = true)]
        images: Vec<PathBuf>,
        /// `leaf`, `hierarchical` or `l1`.
        #[arg(long, default_value = "leaf")]
        scoring: String,
        #[command(flatten)]
        api: ApiArgs,
        /// Print JSON (the only format).
        #[arg(long)]
        json: bool,
    },
}

/// The server's REST API, the map and the vocabulary.
#[derive(clap::Args)]
struct ApiArgs {
    /// REST base URL.
    #[arg(long, default_value = "http://127.0.0.1:8080/v1")]
    api: String,
    /// API key (or ASTERISM_API_KEY): admin to record, viewer to recognize.
    #[arg(long, env = "ASTERISM_API_KEY", hide_env_values = true)]
    api_key: String,
    /// The map the places belong to.
    #[arg(long)]
    map: String,
    /// Vocabulary file, as downloaded from `GET /v1/vocabularies/{id}`.
    #[arg(long)]
    vocabulary: PathBuf,
}

impl ApiArgs {
    fn api(&self) -> cli::places::Api {
        cli::places::Api {
            url: self.api.clone(),
            key: self.api_key.clone(),
        }
    }
}

async fn places(command: PlacesCmd) -> anyhow::Result<()> {
    let out = match command {
        PlacesCmd::Descriptors { images, id } => {
            cli::places::descriptors(&cli::places::images_in(&images)?, &id)?
        }
        PlacesCmd::Vocabulary {
            id,
            out,
            api,
            api_key,
        } => {
            let api = cli::places::Api {
                url: api,
                key: api_key,
            };
            let v = cli::places::fetch_vocabulary(&api, &id, &out).await?;
            serde_json::json!({ "id": v.id, "words": v.leaves().count(), "file": out.display().to_string() })
        }
        PlacesCmd::Record {
            place,
            images,
            config,
            frames,
            every,
            api,
        } => {
            anyhow::ensure!(
                (1..=10_000).contains(&frames),
                "--frames must be in 1..=10000"
            );
            let vocab = cli::places::load_vocabulary(&api.vocabulary)?;
            match (images, config) {
                (Some(dir), _) => {
                    let images = cli::places::images_in(&dir)?;
                    cli::places::record(&api.api(), &api.map, &place, &vocab, &images).await?
                }
                (None, Some(c)) => {
                    let config = asterism_edge::config::EdgeConfig::load(&c)?;
                    let samples = cli::places::camera_word_counts(&config, &vocab, frames, every)?;
                    cli::places::record_counts(&api.api(), &api.map, &place, &vocab, &samples)
                        .await?
                }
                (None, None) => anyhow::bail!("places record needs --images or --config"),
            }
        }
        PlacesCmd::Recognize {
            images,
            scoring,
            api,
            json: _,
        } => {
            let vocab = cli::places::load_vocabulary(&api.vocabulary)?;
            let r = cli::places::recognize(&api.api(), &api.map, &vocab, &images, &scoring).await?;
            serde_json::to_value(r)?
        }
    };
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_new(&cli.log_level)?;
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match cli.command {
        Cmd::Run { config } => {
            let summary = cli::run::run(&config).await?;
            eprintln!(
                "{} observations sent, {} acknowledged",
                summary.sent, summary.acked
            );
            Ok(())
        }
        Cmd::Sim {
            scenario,
            server,
            robot_id,
            token,
            fast,
            frames,
        } => {
            let scenario = cli::load_scenario(&scenario)?;
            let opts = SimOptions {
                server,
                robot_id,
                token,
                realtime: !fast,
                frames,
                report_every: 30,
            };
            let start = i64::try_from(
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)?
                    .as_nanos(),
            )?;
            cli::sim::run(&scenario, &opts, start).await
        }
        Cmd::Detect {
            images,
            calibration,
            palette,
            roll_deg,
            pitch_deg,
            min_area_px,
            max_area_px,
            floor,
            json: _,
        } => {
            let mounting = CameraMount {
                offset_m: Vector3::zeros(),
                roll_rad: roll_deg.to_radians(),
                pitch_rad: pitch_deg.to_radians(),
                yaw_rad: 0.0,
            };
            let opts = DetectOptions {
                calibration,
                palette,
                mounting,
                area_px: (min_area_px, max_area_px),
                floor,
            };
            let reports = cli::detect::detect(&images, &opts)?;
            println!("{}", serde_json::to_string_pretty(&reports)?);
            for r in reports.iter().filter(|r| r.error.is_some()) {
                eprintln!("{}: {}", r.image, r.error.as_deref().unwrap_or_default());
            }
            let failed = reports.iter().filter(|r| r.error.is_some()).count();
            if failed > 0 {
                eprintln!(
                    "{failed} of {} images could not be processed",
                    reports.len()
                );
                std::process::exit(1);
            }
            Ok(())
        }
        Cmd::Flow {
            first,
            second,
            calibration,
            roll_deg,
            pitch_deg,
            ceiling_height_m,
            max_corners,
            window,
            levels,
            saturation,
            json: _,
        } => {
            anyhow::ensure!(
                ceiling_height_m.is_finite() && ceiling_height_m > 0.0,
                "--ceiling-height-m must be positive"
            );
            let opts = FlowOptions {
                calibration,
                mounting: CameraMount {
                    offset_m: Vector3::zeros(),
                    roll_rad: roll_deg.to_radians(),
                    pitch_rad: pitch_deg.to_radians(),
                    yaw_rad: 0.0,
                },
                ceiling_height_m,
                harris: HarrisParams {
                    max_corners,
                    ..HarrisParams::default()
                },
                lk: LkParams {
                    window_px: window,
                    levels,
                    ..LkParams::default()
                },
                saturation_dn: saturation,
            };
            let report = cli::flow::flow(&first, &second, &opts)?;
            println!("{}", serde_json::to_string_pretty(&report)?);
            Ok(())
        }
        Cmd::Places { command } => places(command).await,
        Cmd::CalibrateColors {
            scenario,
            labels,
            out,
            config,
        } => {
            let palette = match (scenario, labels) {
                (Some(s), _) => asterism_edge::agent::calibrate_colours(&cli::load_scenario(&s)?)?,
                (None, Some(l)) => cli::calibrate::palette_from_labels(&l)?,
                (None, None) => anyhow::bail!("calibrate-colors needs --scenario or --labels"),
            };
            let out = match (out, &config) {
                (Some(o), _) => o,
                (None, Some(c)) => c.with_file_name("palette.json"),
                (None, None) => anyhow::bail!("calibrate-colors needs --out or --config"),
            };
            cli::calibrate::write_palette(&palette, &out)?;
            eprintln!(
                "palette with {} colours written to {}",
                palette.classes.len(),
                out.display()
            );
            if let Some(c) = config {
                cli::calibrate::point_config_at(&c, &out)?;
                eprintln!("{}: [detector] palette = {}", c.display(), out.display());
            }
            Ok(())
        }
    }
}
