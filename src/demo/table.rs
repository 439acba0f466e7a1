//! The demo's live table: every robot as the server serves it (`GET /v1/robots`, what the live
//! map page shows: pose, status, connection, place) beside the simulator's truth. On a terminal
//! the table is redrawn in place; piped, it is printed again whole at each report.

use std::fmt::Write as _;
use std::io::Write as _;
use std::time::Duration;

use super::Tracks;

/// One robot's line of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The robot's id.
    pub id: String,
    /// The served pose (m, m, rad), absent before the first.
    pub pose: Option<(f64, f64, f64)>,
    /// Distance of the served pose from the simulator's truth, m.
    pub error_m: Option<f64>,
    /// LEDs in the robot's latest frame.
    pub leds: usize,
    /// The server's status (`tracking`, `dead_reckoning`, `lost`, `uninitialized`).
    pub status: String,
    /// The edge link's state (`online`, `offline`, `connection_broken`).
    pub connection: String,
    /// The recognized place's name, or `—`.
    pub place: String,
}

/// The rows of the server's robot list (`GET /v1/robots`), in its order, each beside the truth
/// of the demo robot of the same id (`robot-{slot}`).
pub fn rows(list: &serde_json::Value, tracks: &[super::Track]) -> Vec<Row> {
    let robots = list["robots"].as_array().map(Vec::as_slice).unwrap_or(&[]);
    robots
        .iter()
        .map(|r| {
            let id = r["id"].as_str().unwrap_or("?").to_owned();
            let p = &r["pose"];
            let pose = match (p["x"].as_f64(), p["y"].as_f64(), p["theta"].as_f64()) {
                (Some(x), Some(y), Some(t)) => Some((x, y, t)),
                _ => None,
            };
            let track = id
                .strip_prefix("robot-")
                .and_then(|i| i.parse::<usize>().ok())
                .and_then(|i| tracks.get(i));
            let error_m = pose
                .zip(track)
                .map(|((x, y, _), t)| (x - t.truth.0).hypot(y - t.truth.1));
            let text = |v: &serde_json::Value| v.as_str().unwrap_or("—").to_owned();
            let place = p["place"]["name"]
                .as_str()
                .or_else(|| p["place"]["id"].as_str())
                .unwrap_or("—")
                .to_owned();
            Row {
                id,
                pose,
                error_m,
                leds: track.map_or(0, |t| t.leds),
                status: text(&p["status"]),
                connection: text(&r["connection"]["state"]),
                place,
            }
        })
        .collect()
}

/// The table as text: a header line and one line per robot, each ending in a newline.
pub fn render(rows: &[Row]) -> String {
    let mut out = format!(
        "{:<10} {:>7} {:>7} {:>7} {:>8} {:>4}  {:<14} {:<17} place\n",
        "robot", "x m", "y m", "θ deg", "error cm", "LEDs", "status", "connection"
    );
    for r in rows {
        let (x, y, t) = match r.pose {
            Some((x, y, t)) => (
                format!("{x:.3}"),
                format!("{y:.3}"),
                format!("{:.1}", t.to_degrees()),
            ),
            None => ("—".into(), "—".into(), "—".into()),
        };
        let e = r
            .error_m
            .map_or_else(|| "—".to_owned(), |e| format!("{:.2}", e * 100.0));
        let _ = writeln!(
            out,
            "{:<10} {x:>7} {y:>7} {t:>7} {e:>8} {:>4}  {:<14} {:<17} {}",
            r.id, r.leds, r.status, r.connection, r.place
        );
    }
    out
}

/// Reports until cancelled: every `every`, the server's robots (`robots_url`, read with `key`)
/// beside the tracks; redrawn in place when `in_place` (a terminal), else printed whole.
pub async fn report_loop(
    client: reqwest::Client,
    robots_url: String,
    key: String,
    tracks: Tracks,
    every: Duration,
    in_place: bool,
) {
    let mut tick = tokio::time::interval(every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tick.tick().await;
    let mut drawn_lines = 0;
    loop {
        tick.tick().await;
        let text = match read_robots(&client, &robots_url, &key).await {
            Ok(list) => {
                let tracks = tracks.lock().map(|t| t.clone()).unwrap_or_default();
                render(&rows(&list, &tracks))
            }
            Err(e) => format!("the server's robots could not be read: {e:#}\n"),
        };
        let mut stdout = std::io::stdout().lock();
        if in_place && drawn_lines > 0 {
            // Up to the first line of the last table, then clear to the end of the screen.
            let _ = write!(stdout, "\x1b[{drawn_lines}F\x1b[J");
        }
        let _ = stdout.write_all(text.as_bytes());
        if !in_place {
            let _ = writeln!(stdout);
        }
        let _ = stdout.flush();
        drawn_lines = text.lines().count();
    }
}

/// `GET` the robot list.
async fn read_robots(
    client: &reqwest::Client,
    url: &str,
    key: &str,
) -> anyhow::Result<serde_json::Value> {
    let res = client
        .get(url)
        .bearer_auth(key)
        .timeout(Duration::from_secs(2))
        .send()
        .await?;
    let status = res.status();
    anyhow::ensure!(status.is_success(), "GET {url} answered {status}");
    Ok(res.json().await?)
}

#[cfg(test)]
mod tests {
    use super::super::Track;
    use super::*;

    #[test]
    fn a_row_is_the_servers_view_beside_the_truth() {
        let list = serde_json::json!({"robots": [
            {"id": "robot-1", "pose": {"x": 4.0, "y": 1.03, "theta": std::f64::consts::FRAC_PI_2,
              "status": "tracking", "place": {"id": "p1", "name": "Lab"}},
             "connection": {"state": "online"}},
            {"id": "robot-0", "pose": {"x": null, "y": null, "theta": null,
              "status": "uninitialized", "place": null},
             "connection": {"state": "offline"}},
        ]});
        let tracks = vec![
            Track::default(),
            Track {
                truth: (4.0, 1.0, 1.57),
                leds: 4,
            },
        ];
        let rows = rows(&list, &tracks);
        assert_eq!(rows[0].id, "robot-1");
        assert!((rows[0].error_m.unwrap() - 0.03).abs() < 1e-12);
        assert_eq!(rows[0].leds, 4);
        assert_eq!(rows[0].place, "Lab");
        assert_eq!(rows[1].pose, None);
        assert_eq!(rows[1].error_m, None);
        assert_eq!(rows[1].connection, "offline");
        let text = render(&rows);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(
            lines[1],
            "robot-1      4.000   1.030    90.0     3.00    4  tracking       online            Lab"
        );
        assert_eq!(
            lines[2],
            "robot-0          —       —       —        —    0  uninitialized  offline           —"
        );
    }
}
