//! `asterism bench writes`: map edits under concurrent writers. W writers, each on a map of its
//! own, replace one of its landmarks back to back while every tenth edit of each writer is a map
//! created and deleted, against a server in a child process; the latency of each kind of edit is
//! reported. The server serializes edits per map, and SQLite takes one write at a time.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;

use crate::bench::child::ChildServer;
use crate::bench::fleet::{Percentiles, machine, percentiles};
use crate::synth::demo_map;

/// What to run.
#[derive(Debug, Clone)]
pub struct WritesOptions {
    /// The `asterism` executable that serves as the child server.
    pub exe: PathBuf,
    /// Concurrent writers.
    pub writers: usize,
    /// Seconds of writing.
    pub seconds: f64,
    /// Edits per second per writer on a fixed schedule (a map creation and deletion count as
    /// one round's extra); 0 writes back to back.
    pub rate: f64,
    /// Where to write the JSON report.
    pub json: Option<PathBuf>,
}

/// The latencies of one kind of edit.
#[derive(Debug, Serialize)]
pub struct EditReport {
    /// Edits answered 2xx.
    pub ok: u64,
    /// Edits answered otherwise or failed.
    pub failed: u64,
    /// Latency percentiles of the answered ones, milliseconds.
    pub latency_ms: Percentiles,
}

/// The measured figures.
#[derive(Debug, Serialize)]
pub struct WritesReport {
    /// Concurrent writers.
    pub writers: usize,
    /// Offered edit rounds per second per writer; 0 for back to back.
    pub rate: f64,
    /// `PUT /v1/maps/{id}/landmarks/{lid}`.
    pub landmark_edits: EditReport,
    /// `POST /v1/maps` then `DELETE /v1/maps/{id}`, each timed.
    pub map_create_delete: EditReport,
    /// All edits per second.
    pub edits_per_s: f64,
    /// The machine the figures come from.
    pub machine: String,
}

/// One writer's timings: landmark edits, map creations and deletions (ms), failures of each.
#[derive(Default)]
struct Timings {
    edits: Vec<f64>,
    churn: Vec<f64>,
    failed_edits: u64,
    failed_churn: u64,
}

/// Runs the benchmark, prints the table and writes the JSON.
pub async fn run(opts: &WritesOptions) -> anyhow::Result<WritesReport> {
    anyhow::ensure!(
        (1..=500).contains(&opts.writers),
        "--writers must be in 1..=500"
    );
    anyhow::ensure!(
        opts.seconds > 0.0 && opts.seconds <= 600.0,
        "--seconds must be in (0, 600]"
    );
    anyhow::ensure!(
        opts.rate.is_finite() && (0.0..=1000.0).contains(&opts.rate),
        "--rate must be in [0, 1000] edits per second"
    );
    let server = ChildServer::spawn(&opts.exe).await?;
    let api = format!("http://{}/v1", server.http);
    let client = reqwest::Client::new();
    for w in 0..opts.writers {
        send(
            client.post(format!("{api}/maps")),
            &server.admin_key,
            &map(w, "w"),
        )
        .await
        .with_context(|| format!("creating writer {w}'s map"))?;
    }
    let started = Instant::now();
    let until = started + Duration::from_secs_f64(opts.seconds);
    let tasks: Vec<_> = (0..opts.writers)
        .map(|w| {
            tokio::spawn(writer(
                client.clone(),
                api.clone(),
                server.admin_key.clone(),
                w,
                Schedule::new(opts, w, started, until),
            ))
        })
        .collect();
    let mut all = Timings::default();
    for t in tasks {
        let t = t.await?;
        all.edits.extend(t.edits);
        all.churn.extend(t.churn);
        all.failed_edits += t.failed_edits;
        all.failed_churn += t.failed_churn;
    }
    let elapsed = started.elapsed().as_secs_f64();
    server.stop().await?;
    let report = WritesReport {
        writers: opts.writers,
        rate: opts.rate,
        edits_per_s: (all.edits.len() + all.churn.len()) as f64 / elapsed,
        landmark_edits: EditReport {
            ok: all.edits.len() as u64,
            failed: all.failed_edits,
            latency_ms: percentiles(all.edits),
        },
        map_create_delete: EditReport {
            ok: all.churn.len() as u64,
            failed: all.failed_churn,
            latency_ms: percentiles(all.churn),
        },
        machine: machine(),
    };
    print_table(&report);
    if let Some(path) = &opts.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

/// Writer `w`'s map (`{kind}-{w}`): 16 landmarks.
fn map(w: usize, kind: &str) -> asterism_model::map::MapDocument {
    demo_map(&format!("{kind}-{w}"), 4, 4, 2.0)
}

/// Sends a JSON request; Ok when answered 2xx.
async fn send<T: Serialize>(
    req: reqwest::RequestBuilder,
    key: &str,
    body: &T,
) -> anyhow::Result<()> {
    let res = req.bearer_auth(key).json(body).send().await?;
    let status = res.status();
    anyhow::ensure!(status.is_success(), "{status}: {}", res.text().await?);
    Ok(())
}

/// Times `f`, in milliseconds, into `ok` or counts it in `failed`.
async fn timed<F: Future<Output = anyhow::Result<()>>>(f: F, ok: &mut Vec<f64>, failed: &mut u64) {
    let t = Instant::now();
    match f.await {
        Ok(()) => ok.push(t.elapsed().as_secs_f64() * 1e3),
        Err(_) => *failed += 1,
    }
}

/// When a writer writes.
#[derive(Clone, Copy)]
struct Schedule {
    /// The end of the run.
    until: Instant,
    /// Time between rounds' starts; `None` for back to back.
    period: Option<Duration>,
    /// The first round's start: writers are spread over one period, so that a fixed rate is not
    /// offered in bursts.
    first: Instant,
}

impl Schedule {
    /// Writer `w`'s schedule.
    fn new(opts: &WritesOptions, w: usize, started: Instant, until: Instant) -> Self {
        let period = (opts.rate > 0.0).then(|| Duration::from_secs_f64(1.0 / opts.rate));
        let first = started
            + period
                .unwrap_or_default()
                .mul_f64(w as f64 / opts.writers as f64);
        Self {
            until,
            period,
            first,
        }
    }
}

/// One writer: edits its map's first landmark until the schedule ends, every tenth round also
/// creating and deleting a map of its own.
async fn writer(
    client: reqwest::Client,
    api: String,
    key: String,
    w: usize,
    schedule: Schedule,
) -> Timings {
    let mut t = Timings::default();
    let mut landmark = map(w, "w").landmarks.remove(0);
    let churn = map(w, "churn");
    let mut round = 0u64;
    let mut next = schedule.first;
    while Instant::now() < schedule.until {
        if let Some(period) = schedule.period {
            if next >= schedule.until {
                break;
            }
            tokio::time::sleep_until(next.into()).await;
            next += period;
        }
        round += 1;
        // A few millimetres either way: a correction an operator would make.
        let dx = if round.is_multiple_of(2) {
            0.003
        } else {
            -0.003
        };
        landmark.leds.iter_mut().for_each(|l| l.x += dx);
        let url = format!("{api}/maps/w-{w}/landmarks/{}", landmark.id);
        timed(
            send(client.put(url), &key, &landmark),
            &mut t.edits,
            &mut t.failed_edits,
        )
        .await;
        if round.is_multiple_of(10) {
            let create = send(client.post(format!("{api}/maps")), &key, &churn);
            timed(create, &mut t.churn, &mut t.failed_churn).await;
            let delete = async {
                let res = client
                    .delete(format!("{api}/maps/{}", churn.id))
                    .bearer_auth(&key)
                    .send()
                    .await?;
                anyhow::ensure!(res.status().is_success(), "{}", res.status());
                Ok(())
            };
            timed(delete, &mut t.churn, &mut t.failed_churn).await;
        }
    }
    t
}

fn print_table(r: &WritesReport) {
    let offered = if r.rate > 0.0 {
        format!("{} rounds/s each", r.rate)
    } else {
        "back to back".to_owned()
    };
    println!(
        "asterism bench writes — {} concurrent writers, {offered} ({})",
        r.writers, r.machine
    );
    println!(
        "{:<22} {:>8} {:>7} {:>9} {:>9} {:>9} {:>9}",
        "edit", "ok", "failed", "p50 ms", "p90 ms", "p99 ms", "max ms"
    );
    for (name, e) in [
        ("landmark replace", &r.landmark_edits),
        ("map create / delete", &r.map_create_delete),
    ] {
        let l = &e.latency_ms;
        println!(
            "{:<22} {:>8} {:>7} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
            name, e.ok, e.failed, l.p50, l.p90, l.p99, l.max
        );
    }
    println!("{:<22} {:>8.0}", "edits per second", r.edits_per_s);
}
