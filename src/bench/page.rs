//! `asterism bench page`: the live map page at fleet scale, measured in a real browser. A child
//! server, `bench fleet`'s hall and N of its synthetic robots streaming at a fixed rate over gRPC;
//! headless Chromium (over WebDriver) shows the map page with every robot live. The page's own
//! animation frames are timed (`requestAnimationFrame` intervals), and its JavaScript heap is read
//! through the DevTools protocol after a garbage collection, every sample period for the run; the
//! heap's growth is the median of the last minute's samples against the first minute's (a single
//! sample moves with what the stream has in flight at that instant), its trend a least-squares
//! slope.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use fantoccini::Client;
use serde::Serialize;
use serde_json::{Value, json};

use crate::bench::browser::{Driver, wait_for};
use crate::bench::child::{ChildArgs, ChildServer};
use crate::bench::fleet::{machine, percentiles};
use crate::bench::fleet_load::{FleetLoad, create_hall, register};

/// What to run.
#[derive(Debug, Clone)]
pub struct PageOptions {
    /// The `asterism` executable (the child server is this executable run again).
    pub exe: PathBuf,
    /// Simulated robots streaming.
    pub robots: usize,
    /// Observations per second per robot, Hz.
    pub rate_hz: f64,
    /// Seconds measured (after the warm-up).
    pub seconds: f64,
    /// Seconds after every robot is drawn before measuring.
    pub warmup_s: f64,
    /// Seconds between two samples of the heap and the frames.
    pub sample_s: f64,
    /// Browser window, CSS pixels.
    pub window: (u32, u32),
    /// Where to write the JSON report.
    pub json: Option<PathBuf>,
    /// Where to write a PNG screenshot of the page at the end (a robot selected).
    pub screenshot: Option<PathBuf>,
}

/// One sample period.
#[derive(Debug, Serialize)]
pub struct Sample {
    /// Seconds since the measurement started.
    pub t_s: f64,
    /// Animation frames in the period.
    pub frames: usize,
    /// Frames per second over the period.
    pub fps: f64,
    /// Median interval between frames, milliseconds.
    pub median_frame_ms: f64,
    /// JavaScript heap in use after a garbage collection, bytes (`Runtime.getHeapUsage`).
    pub heap_bytes: f64,
    /// Stream events the page received per second over the period.
    pub events_per_s: f64,
}

/// Shares of wall time the page's main thread spent, over the measured run (0–1).
#[derive(Debug, Default, Serialize)]
pub struct MainThread {
    /// Any task (`TaskDuration`).
    pub tasks: f64,
    /// Running scripts (`ScriptDuration`).
    pub scripts: f64,
    /// Recalculating styles (`RecalcStyleDuration`).
    pub style: f64,
    /// Layout (`LayoutDuration`).
    pub layout: f64,
}

/// The measured figures.
#[derive(Debug, Serialize)]
pub struct PageReport {
    /// Robots streaming.
    pub robots: usize,
    /// Rate per robot, Hz.
    pub rate_hz: f64,
    /// Pose events per robot per second the page asked the stream for (`max_hz`).
    pub page_max_hz: f64,
    /// Seconds measured.
    pub seconds: f64,
    /// Frames per second from the median frame interval of the whole run.
    pub fps_median: f64,
    /// Frame interval percentiles over the whole run, milliseconds.
    pub frame_ms: crate::bench::fleet::Percentiles,
    /// Share of frames longer than 50 ms.
    pub long_frames_share: f64,
    /// Heap at the first and last sample, the largest, bytes.
    pub heap_first_bytes: f64,
    /// Heap at the last sample, bytes.
    pub heap_last_bytes: f64,
    /// Largest heap sample, bytes.
    pub heap_max_bytes: f64,
    /// Last over first sample, minus one.
    pub heap_growth: f64,
    /// Seconds of each of the two windows the heap's medians are taken over (the first and the
    /// last of the run).
    pub heap_window_s: f64,
    /// Median heap of the samples in the first window, bytes.
    pub heap_first_window_median_bytes: f64,
    /// Median heap of the samples in the last window, bytes.
    pub heap_last_window_median_bytes: f64,
    /// The last window's median over the first's, minus one: the growth the target is held to
    /// (one sample swings with what the stream has in flight at that instant; a window's median
    /// does not, and still moves with a leak).
    pub heap_window_growth: f64,
    /// Least-squares slope of the heap samples over time, bytes per minute.
    pub heap_slope_bytes_per_min: f64,
    /// Robots drawn on the map at the end.
    pub robots_drawn: u64,
    /// Robot and landmark labels shown at the end (the rest collide and wait for hover).
    pub labels_shown: u64,
    /// Observations the robots had answered per second over the run.
    pub observations_per_s: f64,
    /// Share of the run the page's main thread spent on tasks, scripts, style and layout
    /// (`Performance.getMetrics`).
    pub main_thread: MainThread,
    /// Every sample.
    pub samples: Vec<Sample>,
    /// The browser.
    pub browser: String,
    /// The machine the figures come from.
    pub machine: String,
}

/// Seconds of the first and the last window whose heap medians are compared.
const HEAP_WINDOW_S: f64 = 60.0;

/// Times every animation frame of the page into `window.__frameGaps` (ms), emptied by each read.
const METER: &str = "if (!window.__frameGaps) { window.__frameGaps = []; let last = 0; \
     const tick = (t) => { if (last) window.__frameGaps.push(t - last); last = t; \
       requestAnimationFrame(tick); }; requestAnimationFrame(tick); } return true;";
/// The frame intervals since the last read, and the page's stream figures.
const READ: &str = "const gaps = window.__frameGaps; window.__frameGaps = []; \
     const c = document.getElementById('conn').dataset; \
     return { gaps, events: Number(c.events || 0), maxHz: Number(c.maxHz || 0) };";
/// Clicks, in the list, the robot nearest the mean position of those drawn.
const SELECT_MIDDLE: &str = "const at = window.asterismMap.drawn().map((r) => [r.id, r.x, r.y]); \
     if (!at.length) return false; \
     const mx = at.reduce((a, p) => a + p[1], 0) / at.length, my = at.reduce((a, p) => a + p[2], 0) / at.length; \
     const d = (p) => Math.hypot(p[1] - mx, p[2] - my); \
     const id = at.reduce((a, p) => (d(p) < d(a) ? p : a))[0]; \
     const b = document.querySelector(`#robot-list li[data-id=\"${CSS.escape(id)}\"] button`); \
     if (b) { b.scrollIntoView({ block: 'center' }); b.click(); } return !!b;";
/// The robots drawn and the labels shown.
const COUNTS: &str = "return { robots: Number(document.getElementById('robot-canvas').dataset.drawn || 0), \
     labels: document.querySelectorAll('#map text.label[data-shown=\"true\"]').length };";

fn check(o: &PageOptions) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=5000).contains(&o.robots),
        "--robots must be in 1..=5000"
    );
    anyhow::ensure!(
        o.rate_hz > 0.0 && o.rate_hz <= 200.0,
        "--rate must be in (0, 200] Hz"
    );
    anyhow::ensure!(
        o.seconds >= o.sample_s && o.seconds <= 3600.0,
        "--seconds must be in [--sample-s, 3600]"
    );
    anyhow::ensure!(
        o.sample_s >= 1.0 && o.sample_s <= 600.0,
        "--sample-s must be in [1, 600]"
    );
    anyhow::ensure!(
        (0.0..=600.0).contains(&o.warmup_s),
        "--warmup-s must be in [0, 600]"
    );
    Ok(())
}

/// Runs the benchmark, prints the table, writes the JSON and the screenshot.
pub async fn run(opts: &PageOptions) -> anyhow::Result<PageReport> {
    check(opts)?;
    // Every robot connects from this machine's one address: room for all of them.
    let args = ChildArgs {
        max_connections_per_address: Some(opts.robots + 64),
        ..ChildArgs::default()
    };
    let server = ChildServer::spawn_with(&opts.exe, &args).await?;
    let api = format!("http://{}/v1", server.http);
    let map = create_hall(&api, &server.admin_key, "hall").await?;
    let robots = register(
        &api,
        &server.admin_key,
        &map.id,
        ("amr", "Bench robot"),
        0..opts.robots,
    )
    .await?;
    let load = FleetLoad::start(server.grpc, &map, &robots, opts.rate_hz).await?;
    let driver = Driver::start().await?;
    let (w, h) = opts.window;
    let client = driver.browser(w, h).await?;
    let url = format!(
        "http://{}/#key={}&map={}",
        server.http, server.admin_key, map.id
    );
    let measured = measure(opts, &driver, &client, &url, &load).await;
    let _ = client.close().await;
    drop(driver);
    load.stop().await;
    server.stop().await?;
    let report = measured?;
    print_table(&report);
    if let Some(path) = &opts.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

/// Loads the page, waits for every robot, warms up, samples, then takes the screenshot.
async fn measure(
    opts: &PageOptions,
    driver: &Driver,
    client: &Client,
    url: &str,
    load: &FleetLoad,
) -> anyhow::Result<PageReport> {
    client.goto(url).await?;
    let all_drawn = format!(
        "return document.getElementById('stream-state').textContent.trim() === 'live' \
         && Number(document.getElementById('robot-canvas').dataset.drawn || 0) >= {} ? true : null;",
        opts.robots
    );
    wait_for(client, &all_drawn, 120).await?;
    tokio::time::sleep(Duration::from_secs_f64(opts.warmup_s)).await;
    client.execute(METER, vec![]).await?;
    driver.cdp(client, "Performance.enable", json!({})).await?;
    let busy0 = busy(driver, client).await?;
    let (answered0, started) = (load.answered(), Instant::now());
    let mut run = Run::default();
    read(client, &mut run).await?; // the counts start from here
    run.gaps.clear();
    run.events_at_sample = run.events;
    while started.elapsed().as_secs_f64() + 1e-3 < opts.seconds {
        tokio::time::sleep(Duration::from_secs_f64(opts.sample_s)).await;
        let t_s = started.elapsed().as_secs_f64();
        let heap = heap_after_gc(driver, client).await?;
        read(client, &mut run).await?;
        run.close_sample(t_s, heap);
    }
    let elapsed = started.elapsed().as_secs_f64();
    let busy1 = busy(driver, client).await?;
    let share = |k: usize| (busy1[k] - busy0[k]) / elapsed;
    let ended = Ended {
        seconds: elapsed,
        observations_per_s: (load.answered() - answered0) as f64 / elapsed,
        counts: client.execute(COUNTS, vec![]).await?,
        browser: browser_version(client),
        main_thread: MainThread {
            tasks: share(0),
            scripts: share(1),
            style: share(2),
            layout: share(3),
        },
    };
    if let Some(path) = &opts.screenshot {
        screenshot(client, path).await?;
    }
    Ok(run.report(opts, ended))
}

/// "Chromium VERSION", as the WebDriver session reports it.
fn browser_version(client: &Client) -> String {
    client
        .capabilities()
        .and_then(|c| c.get("browserVersion").cloned())
        .map(|v| format!("Chromium {}", v.as_str().unwrap_or("?")))
        .unwrap_or_else(|| "Chromium".into())
}

/// What the end of the run measured.
struct Ended {
    seconds: f64,
    observations_per_s: f64,
    counts: Value,
    browser: String,
    main_thread: MainThread,
}

/// The page's main thread time so far, seconds: tasks, scripts, style, layout.
async fn busy(driver: &Driver, client: &Client) -> anyhow::Result<[f64; 4]> {
    let m = driver
        .cdp(client, "Performance.getMetrics", json!({}))
        .await?;
    let list = m["metrics"].as_array().context("Performance.getMetrics")?;
    let get = |name: &str| {
        list.iter()
            .find(|v| v["name"] == name)
            .and_then(|v| v["value"].as_f64())
            .unwrap_or(0.0)
    };
    Ok([
        get("TaskDuration"),
        get("ScriptDuration"),
        get("RecalcStyleDuration"),
        get("LayoutDuration"),
    ])
}

/// The samples so far and the frame intervals of the period open.
#[derive(Default)]
struct Run {
    gaps: Vec<f64>,
    all_gaps: Vec<f64>,
    samples: Vec<Sample>,
    events: f64,
    events_at_sample: f64,
    t_last: f64,
    max_hz: f64,
}

impl Run {
    fn close_sample(&mut self, t_s: f64, heap_bytes: f64) {
        let gaps = std::mem::take(&mut self.gaps);
        let period = (t_s - self.t_last).max(1e-3);
        let median_frame_ms = percentiles(gaps.clone()).p50;
        self.samples.push(Sample {
            t_s,
            frames: gaps.len(),
            fps: gaps.len() as f64 / period,
            median_frame_ms,
            heap_bytes,
            events_per_s: (self.events - self.events_at_sample) / period,
        });
        self.all_gaps.extend(gaps);
        self.events_at_sample = self.events;
        self.t_last = t_s;
    }

    /// Median heap of the samples in the first and in the last HEAP_WINDOW_S of a run of
    /// `seconds` (each window at least one sample), bytes.
    fn heap_windows(&self, seconds: f64) -> (f64, f64) {
        let window = |keep: &dyn Fn(&Sample) -> bool| {
            let v: Vec<f64> = self
                .samples
                .iter()
                .filter(|s| keep(s))
                .map(|s| s.heap_bytes)
                .collect();
            if v.is_empty() {
                f64::NAN
            } else {
                percentiles(v).p50
            }
        };
        let t_first = self.samples.first().map_or(0.0, |s| s.t_s);
        let t_last = self.samples.last().map_or(seconds, |s| s.t_s);
        (
            window(&|s| s.t_s <= t_first.max(HEAP_WINDOW_S)),
            window(&|s| s.t_s >= t_last.min(seconds - HEAP_WINDOW_S)),
        )
    }

    /// Least-squares slope of the heap samples against their times, bytes per second.
    fn heap_slope(&self) -> f64 {
        let n = self.samples.len() as f64;
        let mt = self.samples.iter().map(|s| s.t_s).sum::<f64>() / n;
        let mh = self.samples.iter().map(|s| s.heap_bytes).sum::<f64>() / n;
        let (mut sth, mut stt) = (0.0, 0.0);
        for s in &self.samples {
            sth += (s.t_s - mt) * (s.heap_bytes - mh);
            stt += (s.t_s - mt).powi(2);
        }
        if stt > 0.0 { sth / stt } else { f64::NAN }
    }

    fn report(self, opts: &PageOptions, end: Ended) -> PageReport {
        let heaps: Vec<f64> = self.samples.iter().map(|s| s.heap_bytes).collect();
        let first = heaps.first().copied().unwrap_or(f64::NAN);
        let last = heaps.last().copied().unwrap_or(f64::NAN);
        let long = self.all_gaps.iter().filter(|g| **g > 50.0).count();
        let (first_w, last_w) = self.heap_windows(end.seconds);
        let frame_ms = percentiles(self.all_gaps.clone());
        PageReport {
            robots: opts.robots,
            rate_hz: opts.rate_hz,
            page_max_hz: self.max_hz,
            seconds: end.seconds,
            fps_median: 1000.0 / frame_ms.p50,
            long_frames_share: long as f64 / self.all_gaps.len().max(1) as f64,
            frame_ms,
            heap_first_bytes: first,
            heap_last_bytes: last,
            heap_max_bytes: heaps.iter().copied().fold(f64::NAN, f64::max),
            heap_growth: last / first - 1.0,
            heap_window_s: HEAP_WINDOW_S,
            heap_first_window_median_bytes: first_w,
            heap_last_window_median_bytes: last_w,
            heap_window_growth: last_w / first_w - 1.0,
            heap_slope_bytes_per_min: self.heap_slope() * 60.0,
            robots_drawn: end.counts["robots"].as_u64().unwrap_or(0),
            labels_shown: end.counts["labels"].as_u64().unwrap_or(0),
            observations_per_s: end.observations_per_s,
            main_thread: end.main_thread,
            samples: self.samples,
            browser: end.browser,
            machine: machine(),
        }
    }
}

/// Adds the frame intervals since the last read and the page's event count to `run`.
async fn read(client: &Client, run: &mut Run) -> anyhow::Result<()> {
    let v = client.execute(READ, vec![]).await?;
    let gaps = v["gaps"].as_array().context("frame intervals")?;
    run.gaps.extend(gaps.iter().filter_map(Value::as_f64));
    run.events = v["events"].as_f64().unwrap_or(0.0);
    run.max_hz = v["maxHz"].as_f64().unwrap_or(0.0);
    Ok(())
}

/// The page's JavaScript heap in use after a full garbage collection, bytes.
async fn heap_after_gc(driver: &Driver, client: &Client) -> anyhow::Result<f64> {
    driver
        .cdp(client, "HeapProfiler.collectGarbage", json!({}))
        .await?;
    let usage = driver
        .cdp(client, "Runtime.getHeapUsage", json!({}))
        .await?;
    usage["usedSize"]
        .as_f64()
        .context("Runtime.getHeapUsage has no usedSize")
}

/// Selects the robot nearest the middle of the fleet (its details show, the map follows it and
/// stays on the fleet) and saves a PNG.
async fn screenshot(client: &Client, path: &std::path::Path) -> anyhow::Result<()> {
    client.execute(SELECT_MIDDLE, vec![]).await?;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let png = client.screenshot().await?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(path, png).with_context(|| format!("writing {}", path.display()))
}

fn print_table(r: &PageReport) {
    println!(
        "asterism bench page — {} robots at {} Hz, {:.0} s ({}; {})",
        r.robots, r.rate_hz, r.seconds, r.browser, r.machine
    );
    let mib = |b: f64| b / (1024.0 * 1024.0);
    println!("{:<32} {:>10.2}", "page max_hz per robot", r.page_max_hz);
    println!(
        "{:<32} {:>10.0}",
        "observations answered (/s)", r.observations_per_s
    );
    println!(
        "{:<32} {:>10.1}",
        "frames per second (median)", r.fps_median
    );
    println!("{:<32} {:>10.1}", "frame interval p50 (ms)", r.frame_ms.p50);
    println!("{:<32} {:>10.1}", "frame interval p90 (ms)", r.frame_ms.p90);
    println!("{:<32} {:>10.1}", "frame interval p99 (ms)", r.frame_ms.p99);
    println!(
        "{:<32} {:>9.2}%",
        "frames over 50 ms",
        r.long_frames_share * 100.0
    );
    println!(
        "{:<32} {:>10.2}",
        "JS heap first (MiB)",
        mib(r.heap_first_bytes)
    );
    println!(
        "{:<32} {:>10.2}",
        "JS heap last (MiB)",
        mib(r.heap_last_bytes)
    );
    println!(
        "{:<32} {:>10.2}",
        "JS heap max (MiB)",
        mib(r.heap_max_bytes)
    );
    println!(
        "{:<32} {:>9.1}%",
        "JS heap last vs first",
        r.heap_growth * 100.0
    );
    println!(
        "{:<32} {:>5.2} → {:.2}",
        format!("JS heap medians, {:.0} s windows", r.heap_window_s),
        mib(r.heap_first_window_median_bytes),
        mib(r.heap_last_window_median_bytes)
    );
    println!(
        "{:<32} {:>9.1}%",
        "JS heap last vs first window",
        r.heap_window_growth * 100.0
    );
    println!(
        "{:<32} {:>10.3}",
        "JS heap slope (MiB/min)",
        mib(r.heap_slope_bytes_per_min)
    );
    let pct = |x: f64| x * 100.0;
    println!(
        "{:<32} {:>9.1}%",
        "main thread busy",
        pct(r.main_thread.tasks)
    );
    println!("{:<32} {:>9.1}%", "  scripts", pct(r.main_thread.scripts));
    println!("{:<32} {:>9.1}%", "  style", pct(r.main_thread.style));
    println!("{:<32} {:>9.1}%", "  layout", pct(r.main_thread.layout));
    println!("{:<32} {:>10}", "robots drawn", r.robots_drawn);
    println!("{:<32} {:>10}", "labels shown", r.labels_shown);
    println!(
        "{:>8} {:>7} {:>8} {:>10} {:>10}",
        "t (s)", "fps", "p50 ms", "heap MiB", "events/s"
    );
    for s in &r.samples {
        println!(
            "{:>8.0} {:>7.1} {:>8.1} {:>10.2} {:>10.0}",
            s.t_s,
            s.fps,
            s.median_frame_ms,
            mib(s.heap_bytes),
            s.events_per_s
        );
    }
}
