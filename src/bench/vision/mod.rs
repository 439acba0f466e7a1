//! `asterism bench vision`: per-frame time of the edge's vision kernels beside OpenCV's, on the same
//! frames in the same run, single-threaded.
//!
//! Frames: the optical-flow paper's laboratory route rendered at 640×480 and 1280×960
//! ([`frames`]). Operations: LED detection (frame to bearings; OpenCV's baseline is HSV conversion, a
//! range mask per colour and connected components with statistics), grey conversion, Harris corners
//! (`goodFeaturesToTrack` with the Harris detector), the tracking pyramid, Lucas–Kanade of 300 points
//! with a 21×21 window over 4 levels (with and without building the pyramids), the whole
//! visual-odometry step, and the binary place-recognition features (`OrbExtractor`, against
//! `cv2.ORB` with the same 500 features, 3 halving levels, Harris ranking and 31 px patch). The peer is `tools/opencv/bench_vision.py`; without python3 and
//! opencv-python-headless the table shows Asterism's figures alone and says why.
//!
//! Each operation runs `repeat` times per frame; a frame's figure is its median and the table
//! quotes the median over frames. The ratio is OpenCV's time over Asterism's (above 1: Asterism is
//! faster).

pub mod frames;
pub mod ours;
pub mod peer;

use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;

/// What to run.
#[derive(Debug, Clone)]
pub struct VisionOptions {
    /// Frames per resolution.
    pub frames: usize,
    /// Timed runs per operation and frame.
    pub repeat: usize,
    /// Tracked points.
    pub points: usize,
    /// Lucas–Kanade window side, px.
    pub window: usize,
    /// Pyramid levels.
    pub levels: usize,
    /// Skip the OpenCV peer.
    pub no_peer: bool,
    /// Where to write the JSON report.
    pub json: Option<PathBuf>,
}

impl Default for VisionOptions {
    fn default() -> Self {
        Self {
            frames: 20,
            repeat: 15,
            points: 300,
            window: 21,
            levels: 4,
            no_peer: false,
            json: None,
        }
    }
}

/// One operation at one resolution.
#[derive(Debug, Clone, Serialize)]
pub struct OpRow {
    /// Operation name (as in the peer's JSON).
    pub op: String,
    /// `640x480` or `1280x960`.
    pub size: String,
    /// Asterism's median over frames of per-frame medians, ms.
    pub asterism_ms: f64,
    /// OpenCV's, ms, when the peer ran.
    pub opencv_ms: Option<f64>,
    /// OpenCV ÷ Asterism (above 1: Asterism is faster).
    pub ratio: Option<f64>,
    /// Whether OpenCV's figure is derived (see the peer's notes).
    pub opencv_estimated: bool,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct VisionReport {
    /// CPU and cores.
    pub machine: String,
    /// The command line.
    pub command: String,
    /// OpenCV version, or why the peer did not run.
    pub peer: String,
    /// Every row.
    pub rows: Vec<OpRow>,
    /// The performance targets.
    pub targets: Vec<crate::bench::accuracy::target::Target>,
    /// LED blobs per frame (Asterism, OpenCV) at 640×480, for a sanity comparison.
    pub led_blobs: (Vec<usize>, Vec<usize>),
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Renders, times, runs the peer, prints the table and writes the JSON.
pub fn run(opts: &VisionOptions) -> anyhow::Result<VisionReport> {
    anyhow::ensure!(
        (2..=500).contains(&opts.frames),
        "--frames must be in 2..=500"
    );
    anyhow::ensure!(
        (1..=1000).contains(&opts.repeat),
        "--repeat must be in 1..=1000"
    );
    anyhow::ensure!(
        (1..=5000).contains(&opts.points),
        "--points must be in 1..=5000"
    );
    let mut rows = Vec::new();
    let mut peer_note = String::from("not run (--no-peer)");
    let mut blobs = (Vec::new(), Vec::new());
    for scale in [1u32, 2] {
        // 30 frames in: the robot is moving and a landmark is in view.
        let set = frames::render(scale, 30, opts.frames)?;
        let size = format!("{}x{}", set.size.0, set.size.1);
        eprintln!("timing Asterism's kernels at {size}…");
        let ours = ours::run(&set, opts.repeat, opts.points, opts.window, opts.levels)?;
        let theirs = if opts.no_peer {
            None
        } else {
            let dir = tempfile::tempdir()?;
            set.save(dir.path())?;
            eprintln!("timing OpenCV at {size}…");
            match peer::run(
                dir.path(),
                &set.palette,
                opts.repeat,
                opts.points,
                opts.window,
                opts.levels,
            ) {
                Ok(p) => {
                    peer_note = format!("OpenCV {} ({} thread)", p.opencv_version, p.threads);
                    Some(p)
                }
                Err(e) => {
                    peer_note = format!("unavailable: {e:#}");
                    None
                }
            }
        };
        if scale == 1 {
            blobs = (
                ours.led_blobs.clone(),
                theirs
                    .as_ref()
                    .map(|p| p.led_blobs_per_frame.clone())
                    .unwrap_or_default(),
            );
        }
        rows.extend(compare(&size, &ours, theirs.as_ref()));
    }
    let report = VisionReport {
        machine: crate::bench::fleet::machine(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
        peer: peer_note,
        targets: targets(&rows),
        rows,
        led_blobs: blobs,
    };
    println!("{}", table(&report));
    if let Some(path) = &opts.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

/// One row per operation.
fn compare(size: &str, ours: &ours::OurTimes, theirs: Option<&peer::PeerReport>) -> Vec<OpRow> {
    let ops: [(&str, &Vec<f64>); 9] = [
        ("led_detection", &ours.led_detection),
        ("grey", &ours.grey),
        ("corners", &ours.corners),
        ("pyramid", &ours.pyramid),
        ("tracking", &ours.tracking),
        ("tracking_prebuilt", &ours.tracking_prebuilt),
        ("tracking_per_frame", &ours.tracking_per_frame),
        ("vo_step", &ours.vo_step),
        ("binary_features", &ours.binary_features),
    ];
    ops.iter()
        .map(|(op, times)| {
            let asterism_ms = median(times);
            let (opencv_ms, estimated) = match theirs {
                Some(p) => peer_ms(p, op),
                None => (None, false),
            };
            OpRow {
                op: (*op).into(),
                size: size.into(),
                asterism_ms,
                opencv_ms,
                ratio: opencv_ms.map(|o| o / asterism_ms),
                opencv_estimated: estimated,
            }
        })
        .collect()
}

/// OpenCV's figure for `op` (median over frames, ms) and whether it is estimated. Per frame,
/// OpenCV's tracking is one `buildOpticalFlowPyramid` plus tracking between prebuilt pyramids (what
/// a C++ caller passing pyramids gets; its tracking-only part is the peer's estimate).
fn peer_ms(p: &peer::PeerReport, op: &str) -> (Option<f64>, bool) {
    let get = |name: &str| {
        p.ops
            .get(name)
            .map(|o| (median(&o.per_frame_median_ms), o.estimated))
    };
    if op == "tracking_per_frame" {
        return match (get("pyramid"), get("tracking_prebuilt")) {
            (Some((a, _)), Some((b, _))) => (Some(a + b), true),
            _ => (None, false),
        };
    }
    get(op).map_or((None, false), |(v, e)| (Some(v), e))
}

/// LED detection ≤ 0.5 ms per 640×480 frame; corners and tracking each no slower than OpenCV's.
fn targets(rows: &[OpRow]) -> Vec<crate::bench::accuracy::target::Target> {
    use crate::bench::accuracy::target::Target;
    let mut out = Vec::new();
    let find = |op: &str, size: &str| rows.iter().find(|r| r.op == op && r.size == size);
    if let Some(r) = find("led_detection", "640x480") {
        out.push(Target {
            suite: "vision".into(),
            what: "LED detection per 640×480 frame".into(),
            target: "≤ 0.5 ms".into(),
            measured: format!("{:.3} ms", r.asterism_ms),
            passed: r.asterism_ms <= 0.5,
        });
    }
    for size in ["640x480", "1280x960"] {
        for op in [
            "corners",
            "tracking",
            "tracking_prebuilt",
            "tracking_per_frame",
        ] {
            let Some(r) = find(op, size) else { continue };
            let Some(ratio) = r.ratio else { continue };
            out.push(Target {
                suite: "vision".into(),
                what: format!("{op} at {size} against OpenCV"),
                target: "no slower (ratio ≥ 1)".into(),
                measured: format!(
                    "{:.3} vs {:.3} ms (×{ratio:.2}{})",
                    r.asterism_ms,
                    r.opencv_ms.unwrap_or(f64::NAN),
                    if r.opencv_estimated {
                        ", OpenCV estimated"
                    } else {
                        ""
                    }
                ),
                passed: ratio >= 1.0,
            });
        }
    }
    out
}

/// The Markdown table.
pub fn table(r: &VisionReport) -> String {
    let mut t = String::from(
        "| operation | frame | Asterism (ms) | OpenCV (ms) | OpenCV ÷ Asterism |\n|---|---|---:|---:|---:|\n",
    );
    for row in &r.rows {
        let est = if row.opencv_estimated { " (est.)" } else { "" };
        t.push_str(&format!(
            "| {} | {} | {:.3} | {} | {} |\n",
            row.op,
            row.size,
            row.asterism_ms,
            row.opencv_ms.map_or("—".into(), |v| format!("{v:.3}{est}")),
            row.ratio.map_or("—".into(), |v| format!("{v:.2}")),
        ));
    }
    t.push_str("\n| target | goal | measured | met |\n|---|---|---|---|\n");
    for g in &r.targets {
        let met = if g.passed { "yes" } else { "**missed**" };
        t.push_str(&format!(
            "| {} | {} | {} | {met} |\n",
            g.what, g.target, g.measured
        ));
    }
    t.push_str(&format!("\nmachine: {}; peer: {}\n", r.machine, r.peer));
    t
}
