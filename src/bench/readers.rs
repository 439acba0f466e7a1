//! REST pose readers for `asterism bench fleet --readers N`: N clients reading the streaming
//! robots' poses (`GET /v1/robots/{id}/pose`) back to back while the fleet streams, the way
//! fleet managers poll.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

use serde::Serialize;
use tokio::task::JoinHandle;

/// What the readers did.
#[derive(Debug, Default, Serialize)]
pub struct ReadReport {
    /// Concurrent readers.
    pub readers: usize,
    /// Pose reads answered 200.
    pub reads: u64,
    /// Reads answered otherwise or failed.
    pub failed: u64,
    /// Answered reads per second over the readers' run.
    pub reads_per_s: f64,
}

/// Readers running until [`Readers::finish`].
pub struct Readers {
    tasks: Vec<JoinHandle<(u64, u64)>>,
    stop: Arc<AtomicBool>,
    started: Instant,
}

impl Readers {
    /// Starts `n` readers cycling over `robots` (ids) on `api` (`http://…/v1`) with `key`.
    pub fn start(api: &str, key: &str, robots: Vec<String>, n: usize) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let robots = Arc::new(robots);
        let next = Arc::new(AtomicU64::new(0));
        let client = reqwest::Client::new();
        let tasks = (0..n)
            .map(|_| {
                let (client, robots, next, stop) =
                    (client.clone(), robots.clone(), next.clone(), stop.clone());
                let (api, key) = (api.to_owned(), key.to_owned());
                tokio::spawn(async move {
                    let (mut ok, mut failed) = (0u64, 0u64);
                    while !stop.load(Ordering::Relaxed) && !robots.is_empty() {
                        let i = next.fetch_add(1, Ordering::Relaxed) as usize % robots.len();
                        let url = format!("{api}/robots/{}/pose", robots[i]);
                        let answered = match client.get(url).bearer_auth(&key).send().await {
                            Ok(r) if r.status().is_success() => r.bytes().await.is_ok(),
                            _ => false,
                        };
                        if answered {
                            ok += 1;
                        } else {
                            failed += 1;
                        }
                    }
                    (ok, failed)
                })
            })
            .collect();
        Self {
            tasks,
            stop,
            started: Instant::now(),
        }
    }

    /// Stops the readers and sums what they did.
    pub async fn finish(self) -> anyhow::Result<ReadReport> {
        self.stop.store(true, Ordering::Relaxed);
        let elapsed = self.started.elapsed().as_secs_f64();
        let mut report = ReadReport {
            readers: self.tasks.len(),
            ..ReadReport::default()
        };
        for t in self.tasks {
            let (ok, failed) = t.await?;
            report.reads += ok;
            report.failed += failed;
        }
        report.reads_per_s = report.reads as f64 / elapsed.max(1e-9);
        Ok(report)
    }
}
