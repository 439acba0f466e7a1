//! Live-stream subscribers for `asterism bench fleet --subscribers N`: each opens the server's
//! SSE stream of every robot and reads it as fast as it can, counting the pose events it got and
//! whether the server dropped it.

use anyhow::Context;
use serde::Serialize;
use tokio::sync::watch;
use tokio::task::JoinHandle;

/// What the subscribers received.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FanoutReport {
    /// Subscribers connected.
    pub subscribers: usize,
    /// Pose events received, summed over the subscribers.
    pub pose_events: u64,
    /// The fewest pose events one subscriber received.
    pub min_pose_events: u64,
    /// Subscribers the server dropped for falling behind.
    pub dropped: usize,
}

/// The subscribers, reading until told to stop.
pub struct Subscribers {
    tasks: Vec<JoinHandle<anyhow::Result<(u64, bool)>>>,
    stop: watch::Sender<bool>,
}

impl Subscribers {
    /// Opens `n` streams at `api` (`http://host:port/v1`) with `key`; returns once all answered.
    pub async fn open(api: &str, key: &str, n: usize) -> anyhow::Result<Self> {
        let (stop, stopped) = watch::channel(false);
        let client = reqwest::Client::new();
        let mut tasks = Vec::with_capacity(n);
        for _ in 0..n {
            let response = client
                .get(format!("{api}/poses/stream"))
                .bearer_auth(key)
                .send()
                .await
                .context("opening a live stream")?;
            anyhow::ensure!(
                response.status().is_success(),
                "live stream: {}",
                response.status()
            );
            tasks.push(tokio::spawn(read(response, stopped.clone())));
        }
        Ok(Self { tasks, stop })
    }

    /// Stops reading and sums up.
    pub async fn finish(self) -> anyhow::Result<FanoutReport> {
        let _ = self.stop.send(true);
        let mut report = FanoutReport {
            subscribers: self.tasks.len(),
            min_pose_events: u64::MAX,
            ..FanoutReport::default()
        };
        for t in self.tasks {
            let (poses, dropped) = t.await??;
            report.pose_events += poses;
            report.min_pose_events = report.min_pose_events.min(poses);
            report.dropped += usize::from(dropped);
        }
        if report.subscribers == 0 {
            report.min_pose_events = 0;
        }
        Ok(report)
    }
}

/// Reads one stream until `stop`; returns the pose events seen and whether it was dropped.
async fn read(
    mut response: reqwest::Response,
    mut stop: watch::Receiver<bool>,
) -> anyhow::Result<(u64, bool)> {
    let (mut poses, mut dropped) = (0u64, false);
    // An event name may straddle two chunks: keep the tail of the previous one.
    let mut tail = String::new();
    loop {
        let chunk = tokio::select! {
            c = response.chunk() => c?,
            _ = stop.wait_for(|s| *s) => break,
        };
        let Some(chunk) = chunk else { break };
        let text = format!("{tail}{}", String::from_utf8_lossy(&chunk));
        let complete = text.rfind('\n').map_or(0, |i| i + 1);
        for line in text[..complete].lines() {
            match line {
                "event: pose" | "event:pose" => poses += 1,
                "event: dropped" | "event:dropped" => dropped = true,
                _ => {}
            }
        }
        tail = text[complete..].to_owned();
    }
    Ok((poses, dropped))
}
