//! `asterism bench vision`: per-frame time of the edge's vision kernels beside OpenCV's, on the same
//! frames in the same run, single-threaded, on one core.
//!
//! Frames: the optical-flow paper's laboratory route rendered at 640×480 and 1280×960
//! ([`frames`]). Operations ([`Op`]): LED detection (frame to bearings; OpenCV's baseline is HSV
//! conversion, a range mask per colour and connected components with statistics), grey conversion,
//! Harris corners (`goodFeaturesToTrack` with the Harris detector), the tracking pyramid,
//! Lucas–Kanade of 300 points with a 21×21 window over 4 levels (with and without building the
//! pyramids), the whole visual-odometry step, and the binary place-recognition features
//! (`OrbExtractor`, against `cv2.ORB` with the same 500 features, 3 halving levels, Harris ranking
//! and 31 px patch). Beside them: the `image` crate's grey conversion (the library the edge's own
//! kernel replaces) and the whole edge frame (grey, LEDs, visual odometry, binary features).
//!
//! How it is timed, so that two runs give the same ratios: the OpenCV peer ([`peer`],
//! `opencv_peer.py`) is one long-lived child; this thread and the child are pinned to the same
//! core; for every operation and frame the repetitions are split into [`BLOCKS`] blocks that
//! alternate between the two sides (A B, B A, A B: the side that goes first alternates too), each
//! block after untimed warm-up runs. Each run is timed by its thread's CPU time
//! (`CLOCK_THREAD_CPUTIME_ID` on both sides), so time the core spends on other processes is not
//! counted (on a quiet core it is the wall time). Every timed run is a sample; a row gives each side's median
//! over all its samples (every frame, every block) with the 25th and 75th percentiles, and the
//! ratio of the medians, OpenCV's over Asterism's (above 1: Asterism is faster). Without python3
//! and opencv-python-headless the table shows Asterism's figures alone and says why.

pub mod frames;
pub mod ours;
pub mod peer;
mod report;

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;

pub use report::table;

/// Blocks per operation and frame that alternate between Asterism and OpenCV.
pub const BLOCKS: usize = 3;
/// Untimed runs before each block.
const WARM_UP: usize = 2;

/// What to run.
#[derive(Debug, Clone)]
pub struct VisionOptions {
    /// Frames per resolution.
    pub frames: usize,
    /// Timed runs per operation and frame, on each side (split into [`BLOCKS`] blocks).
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

/// A timed operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Op {
    /// Frame (RGB) to LED bearings.
    LedDetection,
    /// RGB to grey (Asterism's kernel).
    Grey,
    /// Harris corners (`goodFeaturesToTrack`'s settings).
    Corners,
    /// One frame's pyramid with its Scharr derivatives.
    Pyramid,
    /// Both pyramids plus tracking: one `calcOpticalFlowPyrLK` call on plain images.
    Tracking,
    /// Lucas–Kanade between two prebuilt pyramids.
    TrackingPrebuilt,
    /// The new frame's pyramid plus tracking from the previous frame's.
    TrackingPerFrame,
    /// The whole visual-odometry step (grey frame to pose).
    VoStep,
    /// The binary place-recognition features of a grey frame.
    BinaryFeatures,
    /// RGB to grey with the `image` crate (`imageops::grayscale`).
    GreyImageCrate,
    /// The whole edge frame: grey, LED pipeline, visual-odometry step, binary features.
    EdgeFrame,
}

/// The operations compared one to one with OpenCV, in table order.
pub const OPS: [Op; 9] = [
    Op::LedDetection,
    Op::Grey,
    Op::Corners,
    Op::Pyramid,
    Op::Tracking,
    Op::TrackingPrebuilt,
    Op::TrackingPerFrame,
    Op::VoStep,
    Op::BinaryFeatures,
];

/// The rows beside them.
pub const EXTRA_OPS: [Op; 2] = [Op::GreyImageCrate, Op::EdgeFrame];

impl Op {
    /// Name in the table and the JSON (the peer's op name where it has one).
    pub fn name(self) -> &'static str {
        match self {
            Op::LedDetection => "led_detection",
            Op::Grey => "grey",
            Op::Corners => "corners",
            Op::Pyramid => "pyramid",
            Op::Tracking => "tracking",
            Op::TrackingPrebuilt => "tracking_prebuilt",
            Op::TrackingPerFrame => "tracking_per_frame",
            Op::VoStep => "vo_step",
            Op::BinaryFeatures => "binary_features",
            Op::GreyImageCrate => "grey_image_crate",
            Op::EdgeFrame => "edge_frame",
        }
    }

    /// Whether the op runs on frame `i` of `n` (tracking needs a next frame, a step a previous one).
    fn runs_on(self, i: usize, n: usize) -> bool {
        match self {
            Op::Tracking | Op::TrackingPrebuilt | Op::TrackingPerFrame => i + 1 < n,
            Op::VoStep | Op::EdgeFrame => i >= 1,
            _ => true,
        }
    }

    /// What the peer times for this op: one op of its own, or, for a derived figure, the ops whose
    /// medians are added (marked estimated).
    fn peer_ops(self) -> &'static [&'static str] {
        match self {
            Op::TrackingPerFrame => &["pyramid", "tracking_prebuilt"],
            Op::GreyImageCrate => &["grey"],
            Op::EdgeFrame => &["led_detection", "vo_step", "binary_features"],
            op => std::slice::from_ref(match op {
                Op::LedDetection => &"led_detection",
                Op::Grey => &"grey",
                Op::Corners => &"corners",
                Op::Pyramid => &"pyramid",
                Op::Tracking => &"tracking",
                Op::TrackingPrebuilt => &"tracking_prebuilt",
                Op::VoStep => &"vo_step",
                _ => &"binary_features",
            }),
        }
    }
}

/// A side's samples of one op: median and quartiles, ms.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Spread {
    /// Median, ms.
    pub median_ms: f64,
    /// 25th percentile, ms.
    pub p25_ms: f64,
    /// 75th percentile, ms.
    pub p75_ms: f64,
    /// Timed runs.
    pub samples: usize,
}

/// The `q`-quantile of sorted `v` (nearest rank, lower), NaN when empty.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

impl Spread {
    /// Median and quartiles of `v`.
    pub fn of(v: &[f64]) -> Self {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        Self {
            median_ms: quantile(&s, 0.5),
            p25_ms: quantile(&s, 0.25),
            p75_ms: quantile(&s, 0.75),
            samples: s.len(),
        }
    }

    /// The sum of independent figures (medians and quartiles added: a derived estimate).
    fn sum(parts: &[Spread]) -> Self {
        Self {
            median_ms: parts.iter().map(|p| p.median_ms).sum(),
            p25_ms: parts.iter().map(|p| p.p25_ms).sum(),
            p75_ms: parts.iter().map(|p| p.p75_ms).sum(),
            samples: parts.iter().map(|p| p.samples).min().unwrap_or(0),
        }
    }
}

/// One operation at one resolution.
#[derive(Debug, Clone, Serialize)]
pub struct OpRow {
    /// Operation name ([`Op::name`]).
    pub op: String,
    /// `640x480` or `1280x960`.
    pub size: String,
    /// Asterism's median over all samples, ms.
    pub asterism_ms: f64,
    /// Asterism's median and quartiles.
    pub asterism: Spread,
    /// OpenCV's median, ms, when the peer ran.
    pub opencv_ms: Option<f64>,
    /// OpenCV's median and quartiles.
    pub opencv: Option<Spread>,
    /// OpenCV ÷ Asterism, of the medians (above 1: Asterism is faster).
    pub ratio: Option<f64>,
    /// Whether OpenCV's figure is derived (a difference or a sum of its ops).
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
    /// The core both sides were pinned to, if pinning worked.
    pub core: Option<usize>,
    /// `/proc/loadavg` before and after the run (other work on the machine).
    pub load: (String, String),
    /// The operations compared with OpenCV ([`OPS`] at each size).
    pub rows: Vec<OpRow>,
    /// The `image` crate's grey conversion and the whole edge frame ([`EXTRA_OPS`]).
    pub extra_rows: Vec<OpRow>,
    /// The performance targets.
    pub targets: Vec<crate::bench::accuracy::target::Target>,
    /// LED blobs per frame (Asterism, OpenCV) at 640×480, for a sanity comparison.
    pub led_blobs: (Vec<usize>, Vec<usize>),
}

/// Pins this thread to the last core it may run on; returns the core's id.
fn pin() -> Option<usize> {
    let core = core_affinity::get_core_ids()?.into_iter().last()?;
    core_affinity::set_for_current(core).then_some(core.id)
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

/// Renders, times both sides interleaved, prints the table and writes the JSON.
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
    let core = pin();
    let load_before = loadavg();
    let (mut rows, mut extra_rows) = (Vec::new(), Vec::new());
    let mut peer_note = String::from("not run (--no-peer)");
    let mut blobs = (Vec::new(), Vec::new());
    for scale in [1u32, 2] {
        // 30 frames in: the robot is moving and a landmark is in view.
        let set = frames::render(scale, 30, opts.frames)?;
        let size = format!("{}x{}", set.size.0, set.size.1);
        let dir = tempfile::tempdir()?;
        let mut peer = None;
        if !opts.no_peer {
            set.save(dir.path())?;
            eprintln!("starting OpenCV at {size}…");
            match peer::Peer::start(
                dir.path(),
                &set.palette,
                opts.points,
                opts.window,
                opts.levels,
                core,
            ) {
                Ok(p) => {
                    peer_note = format!(
                        "OpenCV {} ({} thread)",
                        p.hello.opencv_version, p.hello.threads
                    );
                    peer = Some(p);
                }
                Err(e) => peer_note = format!("unavailable: {e:#}"),
            }
        }
        let mut ours = ours::Ours::new(&set, opts.points, opts.window, opts.levels)?;
        eprintln!("timing Asterism and OpenCV at {size}, interleaved…");
        let samples = interleave(&mut ours, peer.as_mut(), opts)?;
        if scale == 1 {
            let theirs = peer.as_ref().map(|p| p.hello.led_blobs_per_frame.clone());
            blobs = (ours.led_blobs.clone(), theirs.unwrap_or_default());
        }
        rows.extend(OPS.iter().map(|&op| row(&size, op, &samples)));
        extra_rows.extend(EXTRA_OPS.iter().map(|&op| row(&size, op, &samples)));
    }
    let report = VisionReport {
        machine: crate::bench::fleet::machine(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
        peer: peer_note,
        core,
        load: (load_before, loadavg()),
        targets: report::targets(&rows),
        rows,
        extra_rows,
        led_blobs: blobs,
    };
    println!("{}", table(&report));
    if let Some(path) = &opts.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

/// Every sample, ms: Asterism's by op, OpenCV's by its op name.
#[derive(Debug, Default)]
struct Samples {
    ours: BTreeMap<Op, Vec<f64>>,
    theirs: BTreeMap<&'static str, Vec<f64>>,
}

/// Timed runs of block `b` of `blocks` when `repeat` runs are split into blocks.
fn block_len(repeat: usize, blocks: usize, b: usize) -> usize {
    repeat / blocks + usize::from(b < repeat % blocks)
}

/// Times every op on every frame, alternating blocks of runs between the two sides.
fn interleave(
    ours: &mut ours::Ours<'_>,
    mut peer: Option<&mut peer::Peer>,
    opts: &VisionOptions,
) -> anyhow::Result<Samples> {
    let mut s = Samples::default();
    let blocks = BLOCKS.min(opts.repeat);
    let timed: Vec<Op> = OPS.iter().chain(&EXTRA_OPS).copied().collect();
    for i in 0..opts.frames {
        for &op in &timed {
            if !op.runs_on(i, opts.frames) {
                continue;
            }
            if matches!(op, Op::TrackingPrebuilt | Op::TrackingPerFrame) {
                ours.prepare_tracking(i)?;
            }
            // The peer's own op, for the ops it times directly.
            let theirs = match op.peer_ops() {
                [name] if !matches!(op, Op::GreyImageCrate) => Some(*name),
                _ => None,
            };
            for b in 0..blocks {
                let n = block_len(opts.repeat, blocks, b);
                let ours_first = (b + i) % 2 == 0;
                for side in [ours_first, !ours_first] {
                    if side {
                        let t = ours.time(op, i, n, WARM_UP)?;
                        s.ours.entry(op).or_default().extend(t);
                    } else if let (Some(p), Some(name)) = (peer.as_deref_mut(), theirs) {
                        let t = p.time(name, i, n, WARM_UP)?;
                        s.theirs.entry(name).or_default().extend(t);
                    }
                }
            }
        }
    }
    Ok(s)
}

/// One row: Asterism's samples of `op` against the peer's (derived ones summed).
fn row(size: &str, op: Op, s: &Samples) -> OpRow {
    let asterism = Spread::of(s.ours.get(&op).map_or(&[][..], |v| v));
    let parts: Option<Vec<Spread>> = op
        .peer_ops()
        .iter()
        .map(|name| s.theirs.get(name).map(|v| Spread::of(v)))
        .collect();
    let opencv = parts.map(|p| if p.len() == 1 { p[0] } else { Spread::sum(&p) });
    OpRow {
        op: op.name().into(),
        size: size.into(),
        asterism_ms: asterism.median_ms,
        asterism,
        opencv_ms: opencv.map(|o| o.median_ms),
        opencv,
        ratio: opencv.map(|o| o.median_ms / asterism.median_ms),
        opencv_estimated: matches!(
            op,
            Op::TrackingPrebuilt | Op::TrackingPerFrame | Op::EdgeFrame
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quartiles_by_hand() {
        let s = Spread::of(&[5.0, 1.0, 4.0, 2.0, 3.0]);
        assert_eq!(
            (s.p25_ms, s.median_ms, s.p75_ms, s.samples),
            (2.0, 3.0, 4.0, 5)
        );
        // 8 samples: ranks 7·q rounded = 2, 4 (3.5 rounds away from zero), 5
        let s = Spread::of(&[8.0, 7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0]);
        assert_eq!((s.p25_ms, s.median_ms, s.p75_ms), (3.0, 5.0, 6.0));
        assert!(Spread::of(&[]).median_ms.is_nan());
    }

    #[test]
    fn blocks_split_the_repeats() {
        let lens: Vec<usize> = (0..3).map(|b| block_len(16, 3, b)).collect();
        assert_eq!(lens, vec![6, 5, 5]);
        assert_eq!(block_len(1, 1, 0), 1);
    }

    #[test]
    fn ops_and_frames() {
        assert!(!Op::Tracking.runs_on(4, 5) && Op::Tracking.runs_on(3, 5));
        assert!(!Op::VoStep.runs_on(0, 5) && Op::VoStep.runs_on(4, 5));
        assert_eq!(Op::EdgeFrame.peer_ops().len(), 3);
        assert_eq!(Op::Corners.peer_ops(), ["corners"]);
    }
}
