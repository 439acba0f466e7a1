//! `asterism-edge survey --config edge.toml`: drive a robot through the site into a survey of its
//! map, so the server builds the landmark map from the robot's own detections. The command joins
//! the map's recording survey (or starts one, with `--reference` landmarks), streams the robot as
//! `run` does until its camera ends or Ctrl-C, and with `--solve` has the server estimate the map
//! and prints the proposal's summary (`--apply` then makes it the map's new version).

use std::path::PathBuf;

use anyhow::Context;
use reqwest::StatusCode;
use serde_json::{Value, json};

use super::api::Api;
use super::run::{RunSummary, run_robot_until};
use crate::config::EdgeConfig;

/// `asterism-edge survey`.
#[derive(Debug, clap::Args)]
pub struct SurveyArgs {
    /// The edge configuration (TOML), as for `run`.
    #[arg(long)]
    pub config: PathBuf,
    /// REST base URL of the server.
    #[arg(long, default_value = "http://127.0.0.1:8080/v1")]
    pub api: String,
    /// An admin API key (or ASTERISM_API_KEY): starting and solving a survey change the server.
    #[arg(long, env = "ASTERISM_API_KEY", hide_env_values = true)]
    pub api_key: String,
    /// The map to survey; default: the map the robot is registered on (a robot's observations
    /// are recorded only into surveys of its own map, so another one is refused).
    #[arg(long)]
    pub map: Option<String>,
    /// A landmark of the map whose position is known and anchors the survey (repeatable); only
    /// used when a new survey is started.
    #[arg(long = "reference")]
    pub references: Vec<String>,
    /// Roughly how high the LEDs hang, metres (only for a new survey).
    #[arg(long)]
    pub ceiling_height_m: Option<f64>,
    /// Solve the survey after the drive and print its summary. Solving ends the survey's
    /// recording for every robot: with several robots, only the last to finish solves.
    #[arg(long)]
    pub solve: bool,
    /// Apply the solved proposal as the map's new version (needs `--solve`).
    #[arg(long, requires = "solve")]
    pub apply: bool,
    /// Write the solved survey (JSON) here.
    #[arg(long, requires = "solve")]
    pub out: Option<PathBuf>,
}

/// What a survey drive did.
#[derive(Debug, Clone)]
pub struct SurveyOutcome {
    /// The survey's id.
    pub survey_id: String,
    /// The map surveyed.
    pub map_id: String,
    /// Whether this drive started the survey (else it joined one that was recording).
    pub started: bool,
    /// What the drive streamed.
    pub run: RunSummary,
    /// The survey as the server reports it after solving (`None` without `--solve`).
    pub solved: Option<Value>,
    /// The map version the proposal became (`--apply`).
    pub applied_version: Option<i64>,
}

/// Runs `asterism-edge survey` and prints what it did.
pub async fn run(args: SurveyArgs) -> anyhow::Result<()> {
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        if tokio::signal::ctrl_c().await.is_ok() {
            eprintln!("stopping the drive; Ctrl-C again to abort");
            stop_tx.send_replace(true);
            if tokio::signal::ctrl_c().await.is_ok() {
                std::process::exit(130);
            }
        }
    });
    let outcome = survey(&args, stop_rx).await?;
    print!("{}", summary(&outcome));
    Ok(())
}

/// Joins or starts the survey, drives the robot until its camera ends or `stop` turns true,
/// then solves and applies as asked.
pub async fn survey(
    args: &SurveyArgs,
    stop: tokio::sync::watch::Receiver<bool>,
) -> anyhow::Result<SurveyOutcome> {
    let config = EdgeConfig::load(&args.config)?;
    let api = Api {
        url: args.api.clone(),
        key: args.api_key.clone(),
    };
    let robot = &config.server.robot_id;
    let own = robot_map(&api, robot).await?;
    let map_id = match &args.map {
        Some(m) if *m != own => anyhow::bail!(
            "--map {m}: robot `{robot}` is registered on map `{own}`, and only its own map's surveys record its observations"
        ),
        _ => own,
    };
    let (survey_id, started) = join_or_start(&api, &map_id, args).await?;
    tracing::info!(map = %map_id, survey = %survey_id, started, "surveying");
    let run = run_robot_until(&args.config, stop).await?;
    let mut outcome = SurveyOutcome {
        survey_id,
        map_id,
        started,
        run,
        solved: None,
        applied_version: None,
    };
    if args.solve {
        let path = survey_path(&outcome, "/solve");
        let solved = expect(&api, &path, StatusCode::OK).await?;
        if let Some(out) = &args.out {
            let text = serde_json::to_string_pretty(&solved)?;
            std::fs::write(out, text).with_context(|| format!("--out {}", out.display()))?;
        }
        if solved["status"] != "solved" {
            anyhow::bail!(
                "survey `{}` could not be solved: {}",
                outcome.survey_id,
                solved["error"].as_str().unwrap_or("no reason given")
            );
        }
        outcome.solved = Some(solved);
        if args.apply {
            let applied = expect(&api, &survey_path(&outcome, "/apply"), StatusCode::OK).await?;
            outcome.applied_version = applied["version"].as_i64();
        }
    }
    Ok(outcome)
}

/// `/maps/{map}/surveys/{id}{tail}`.
fn survey_path(o: &SurveyOutcome, tail: &str) -> String {
    format!("/maps/{}/surveys/{}{tail}", o.map_id, o.survey_id)
}

/// The map `robot` is registered on.
async fn robot_map(api: &Api, robot: &str) -> anyhow::Result<String> {
    let (status, body) = api.get(&format!("/robots/{robot}")).await?;
    if status != StatusCode::OK {
        anyhow::bail!(
            "robot `{robot}` (server.robot_id) on {}: {status} {body}",
            api.url
        );
    }
    let v: Value = serde_json::from_str(&body).context("the robot's JSON")?;
    v["map_id"]
        .as_str()
        .map(str::to_owned)
        .ok_or_else(|| anyhow::anyhow!("robot `{robot}` has no map_id: {body}"))
}

/// The map's recording survey, or a new one; and whether it is new.
async fn join_or_start(api: &Api, map: &str, args: &SurveyArgs) -> anyhow::Result<(String, bool)> {
    let path = format!("/maps/{map}/surveys");
    let (status, body) = api.get(&path).await?;
    if status != StatusCode::OK {
        anyhow::bail!("map `{map}`: {status} {body}");
    }
    let list: Value = serde_json::from_str(&body).context("the surveys' JSON")?;
    let recording = list["surveys"]
        .as_array()
        .into_iter()
        .flatten()
        .find(|s| s["status"] == "recording");
    if let Some(s) = recording {
        let id = s["id"].as_str().unwrap_or_default().to_owned();
        if !args.references.is_empty() || args.ceiling_height_m.is_some() {
            tracing::warn!(survey = %id, "joining a recording survey: --reference and --ceiling-height-m are its own");
        }
        return Ok((id, false));
    }
    let mut start = json!({ "references": args.references });
    if let Some(h) = args.ceiling_height_m {
        start["ceiling_height_m"] = json!(h);
    }
    let (status, v) = api.post(&path, &start).await?;
    if status != StatusCode::CREATED {
        anyhow::bail!("starting a survey of map `{map}`: {status} {v}");
    }
    let id = v["id"]
        .as_str()
        .ok_or_else(|| anyhow::anyhow!("the new survey has no id: {v}"))?;
    Ok((id.to_owned(), true))
}

/// `POST path` with an empty body, which must answer `want`; the answer's JSON.
async fn expect(api: &Api, path: &str, want: StatusCode) -> anyhow::Result<Value> {
    let (status, v) = api.post(path, &json!({})).await?;
    if status != want {
        anyhow::bail!("POST {}: {status} {v}", api.endpoint(path));
    }
    Ok(v)
}

/// The lines `run` prints: the survey, the drive, and the proposal's summary.
pub fn summary(o: &SurveyOutcome) -> String {
    let verb = if o.started { "started" } else { "joined" };
    let mut out = format!(
        "survey {} of map {} ({verb}): {} observations sent, {} acknowledged\n",
        o.survey_id, o.map_id, o.run.sent, o.run.acked
    );
    match &o.solved {
        None => out.push_str(&format!(
            "not solved: POST /v1{} when every robot has driven\n",
            survey_path(o, "/solve")
        )),
        Some(s) => {
            let r = &s["result"];
            let count = |k: &str| r[k].as_array().map_or(0, Vec::len);
            let changes = r["changes"].as_array().cloned().unwrap_or_default();
            let names = |v: &Value| -> Vec<String> {
                v.as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(|x| x.as_str().map(str::to_owned))
                    .collect()
            };
            let changed = |c: &str| changes.iter().filter(|x| x["change"] == c).count();
            let anchors: Vec<&str> = r["anchored_to"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(Value::as_str)
                .collect();
            let anchor = if anchors.is_empty() {
                "the first robot's start".to_owned()
            } else {
                anchors.join(", ")
            };
            out.push_str(&format!(
                "solved: {} landmarks ({} LEDs) surveyed from {} robot(s), anchored to {anchor}, RMS bearing {:.2} σ, {:.2} s\n",
                changes.len() - changed("not_seen"),
                count("leds"),
                r["robots"],
                r["rms_bearing"].as_f64().unwrap_or(f64::NAN),
                r["solve_s"].as_f64().unwrap_or(f64::NAN),
            ));
            out.push_str(&format!(
                "changes: {} added, {} moved, {} unchanged, {} not seen\n",
                changed("added"),
                changed("moved"),
                changed("unchanged"),
                changed("not_seen")
            ));
            let unplaced = names(&r["unplaced_robots"]);
            if !unplaced.is_empty() {
                out.push_str(&format!(
                    "left out (never relocalized on the map): {}\n",
                    unplaced.join(", ")
                ));
            }
            for t in r["camera_tilts"].as_array().into_iter().flatten() {
                out.push_str(&format!(
                    "camera tilt of {}: roll {:.3}°, pitch {:.3}°\n",
                    t["robot"].as_str().unwrap_or("?"),
                    t["roll_deg"].as_f64().unwrap_or(f64::NAN),
                    t["pitch_deg"].as_f64().unwrap_or(f64::NAN),
                ));
            }
        }
    }
    if let Some(v) = o.applied_version {
        out.push_str(&format!("applied: map {} is now version {v}\n", o.map_id));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(solved: Option<Value>, applied_version: Option<i64>) -> SurveyOutcome {
        SurveyOutcome {
            survey_id: "s-1".into(),
            map_id: "lab".into(),
            started: false,
            run: RunSummary {
                sent: 12,
                acked: 11,
                last_pose: None,
            },
            solved,
            applied_version,
        }
    }

    #[test]
    fn an_unsolved_survey_says_how_to_solve_it() {
        assert_eq!(
            summary(&outcome(None, None)),
            "survey s-1 of map lab (joined): 12 observations sent, 11 acknowledged\n\
             not solved: POST /v1/maps/lab/surveys/s-1/solve when every robot has driven\n"
        );
    }

    #[test]
    fn a_solved_survey_counts_its_landmarks_leds_and_changes() {
        let solved = json!({
            "robots": 3,
            "result": {
                "robots": 2,
                "unplaced_robots": ["rb-3"],
                "camera_tilts": [{"robot": "rb-1", "roll_deg": 0.0571, "pitch_deg": -0.05}],
                "map": {"landmarks": [{}, {}]},
                "leds": [{}, {}, {}, {}, {}, {}],
                "anchored_to": ["scl-13"],
                "rms_bearing": 0.875,
                "solve_s": 0.5,
                "changes": [{"change": "added"}, {"change": "moved"}, {"change": "not_seen"}],
            }
        });
        let text = summary(&outcome(Some(solved), Some(4)));
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines[1],
            "solved: 2 landmarks (6 LEDs) surveyed from 2 robot(s), anchored to scl-13, \
             RMS bearing 0.88 σ, 0.50 s"
        );
        assert_eq!(
            lines[2],
            "changes: 1 added, 1 moved, 0 unchanged, 1 not seen"
        );
        assert_eq!(lines[3], "left out (never relocalized on the map): rb-3");
        assert_eq!(lines[4], "camera tilt of rb-1: roll 0.057°, pitch -0.050°");
        assert_eq!(lines[5], "applied: map lab is now version 4");
    }
}
