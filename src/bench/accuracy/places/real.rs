//! Place recognition on real frames: the shared `vpr-corridor` set (111 reference and 111 query
//! 160 × 120 fisheye frames of office corridors, two passes over one route; `gt.txt` lists the
//! reference frames that show each query's place). Every reference frame is a place of its own;
//! the vocabulary of each feature path is trained on the reference frames (the site's own frames,
//! as a site trains it), each query is recognized with every scoring and counted correct when its
//! answer is one of `gt.txt`'s frames, wrong when it is another, unknown when the best score is
//! below the threshold calibrated on the reference samples. OpenCV's ORB (500) with brute-force
//! ratio matching runs on the same frames in the same run (`real_peer.py`).
//!
//! The data is read at run time from `../shared/data/vpr-corridor` next to the workspace; the suite
//! skips it with a message when it is absent.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::Context;
use asterism_edge::vision::words::{FeatureKind, WordExtractor};
use asterism_localize::places::{
    Adjacency, CalibrationParams, DecisionStatus, PlaceModel, PlaceScore, Recognizer,
    RecognizerParams, Sample, Scoring, Threshold,
};
use serde::{Deserialize, Serialize};

use super::evaluate;
use super::render::FrameFeatures;
use crate::bench::stats::median;

/// The peer script, run with the bench's Python (`ASTERISM_PYTHON` or `target/py`).
const PEER: &str = include_str!("real_peer.py");

/// The data set's name in the tables.
pub const DATASET: &str = "vpr-corridor";

/// Where the shared frames are.
pub fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/vpr-corridor")
}

/// What one method answered on the queries.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RealRow {
    /// `binary`, `windows` or `opencv orb`.
    pub features: String,
    /// `leaf`, `hierarchical`, `l1` or `ratio matching` (the peer).
    pub scoring: String,
    /// `single frame` or `sequence of N`.
    pub decision: String,
    /// Median features per frame.
    pub features_per_frame: f64,
    /// Queries answered with one of their ground-truth references (recall@1 numerator).
    pub correct: usize,
    /// Queries answered with another reference.
    pub wrong: usize,
    /// Queries answered "unknown".
    pub unknown: usize,
    /// Queries.
    pub queries: usize,
    /// Correct over answered, %.
    pub precision_pct: f64,
    /// Median feature extraction time per frame, ms.
    pub feature_ms: f64,
    /// Median time to answer one query once its features are known, ms.
    pub query_ms: f64,
    /// Why the method could not run, when it could not.
    pub error: Option<String>,
}

/// The real-frame benchmark: one row per feature path × scoring × decision, and the peer's.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RealReport {
    /// The data set.
    pub dataset: String,
    /// Reference frames (places).
    pub references: usize,
    /// Query frames.
    pub queries: usize,
    /// Every method's answers.
    pub rows: Vec<RealRow>,
    /// Set instead of rows when the data is absent.
    pub skipped: Option<String>,
}

/// One method's answer to one query: a reference index, or `None` for "unknown".
pub type Answer = Option<usize>;

/// The frames and ground truth.
struct Data {
    refs: Vec<(usize, usize, Vec<u8>)>,
    queries: Vec<(usize, usize, Vec<u8>)>,
    truth: Vec<Vec<usize>>,
}

fn frames(dir: &Path) -> anyhow::Result<Vec<(usize, usize, Vec<u8>)>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| dir.display().to_string())?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "jpg" || e == "png"))
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| {
            let img = image::open(p).with_context(|| p.display().to_string())?;
            let rgb = img.to_rgb8();
            Ok((rgb.width() as usize, rgb.height() as usize, rgb.into_raw()))
        })
        .collect()
}

/// `gt.txt`: `query ref ref …` per line, `#` comments.
fn truth(text: &str, queries: usize) -> anyhow::Result<Vec<Vec<usize>>> {
    let mut out = vec![Vec::new(); queries];
    for line in text.lines().filter(|l| !l.trim_start().starts_with('#')) {
        let v: Vec<usize> = line
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()?;
        if let Some((&q, refs)) = v.split_first() {
            anyhow::ensure!(q < queries, "gt.txt names query {q} of {queries}");
            out[q] = refs.to_vec();
        }
    }
    Ok(out)
}

fn load(dir: &Path) -> anyhow::Result<Data> {
    let refs = frames(&dir.join("ref"))?;
    let queries = frames(&dir.join("query"))?;
    let truth = truth(&std::fs::read_to_string(dir.join("gt.txt"))?, queries.len())?;
    Ok(Data {
        refs,
        queries,
        truth,
    })
}

/// Place id of reference frame `i`.
pub fn place_id(i: usize) -> String {
    format!("r{i:04}")
}

/// Reference index of a place id made by [`place_id`].
fn place_index(id: &str) -> Option<usize> {
    id.strip_prefix('r')?.parse().ok()
}

/// Runs the benchmark on the shared frames; a report with `skipped` set when they are absent.
pub fn run() -> anyhow::Result<RealReport> {
    let dir = data_dir();
    if !dir.join("gt.txt").exists() {
        let why = format!("{} not found: real-frame places skipped", dir.display());
        eprintln!("{why}");
        return Ok(RealReport {
            dataset: DATASET.into(),
            skipped: Some(why),
            ..RealReport::default()
        });
    }
    let data = load(&dir)?;
    let mut rows = Vec::new();
    for kind in [FeatureKind::Binary, FeatureKind::Windows] {
        match ours(kind, &data) {
            Ok(r) => rows.extend(r),
            Err(e) => rows.push(RealRow {
                features: name(kind).into(),
                error: Some(format!("{e:#}")),
                queries: data.queries.len(),
                ..RealRow::default()
            }),
        }
    }
    rows.push(peer(&dir, &data.truth).unwrap_or_else(|e| RealRow {
        features: "opencv orb".into(),
        scoring: "ratio matching".into(),
        decision: "single frame".into(),
        queries: data.queries.len(),
        error: Some(format!("{e:#}")),
        ..RealRow::default()
    }));
    Ok(RealReport {
        dataset: DATASET.into(),
        references: data.refs.len(),
        queries: data.queries.len(),
        rows,
        skipped: None,
    })
}

fn name(kind: FeatureKind) -> &'static str {
    match kind {
        FeatureKind::Binary => "binary",
        FeatureKind::Windows => "windows",
    }
}

/// Features of every frame and the median extraction time per frame (ms).
fn extract(
    kind: FeatureKind,
    frames: &[(usize, usize, Vec<u8>)],
) -> anyhow::Result<(Vec<FrameFeatures>, Vec<f64>)> {
    let mut extractors: BTreeMap<(usize, usize), WordExtractor> = BTreeMap::new();
    let mut out = Vec::with_capacity(frames.len());
    let mut times = Vec::with_capacity(frames.len());
    for (w, h, rgb) in frames {
        let e = match extractors.entry((*w, *h)) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(v) => {
                v.insert(WordExtractor::new(kind, *w, *h)?)
            }
        };
        let t0 = Instant::now();
        e.extract(rgb)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        out.push(match e {
            WordExtractor::Windows(_, f) => FrameFeatures {
                windows: f.iter().map(|f| f.descriptor.to_vec()).collect(),
                binary: Vec::new(),
            },
            WordExtractor::Binary(_, f) => FrameFeatures {
                windows: Vec::new(),
                binary: f.iter().map(|f| f.descriptor).collect(),
            },
        });
    }
    Ok((out, times))
}

/// One feature path: vocabulary on the references, each reference a place, every scoring.
fn ours(kind: FeatureKind, data: &Data) -> anyhow::Result<Vec<RealRow>> {
    let (ref_features, mut times) = extract(kind, &data.refs)?;
    let (query_features, query_times) = extract(kind, &data.queries)?;
    times.extend(query_times);
    let per_frame = median(
        ref_features
            .iter()
            .chain(&query_features)
            .map(|f| (f.windows.len() + f.binary.len()) as f64)
            .collect(),
    );
    let vocab = evaluate::vocabulary_from(kind, &ref_features)?;
    let ref_counts = evaluate::quantize(kind, &vocab, &ref_features);
    let query_counts = evaluate::quantize(kind, &vocab, &query_features);
    let samples: Vec<Sample> = ref_counts
        .iter()
        .enumerate()
        .filter(|(_, c)| !c.is_empty())
        .map(|(i, c)| (place_id(i), c.clone()))
        .collect();
    let model = PlaceModel::build_from_vocabulary(&vocab, &samples)?;
    let mut rows = Vec::new();
    for (scoring, sname) in [
        (Scoring::Leaf, "leaf"),
        (Scoring::Hierarchical, "hierarchical"),
        (Scoring::L1, "l1"),
    ] {
        let params = CalibrationParams {
            scoring,
            ..CalibrationParams::default()
        };
        let threshold = Threshold::calibrate(&model, &samples, &params)?;
        let mut query_ms = Vec::with_capacity(query_counts.len());
        let scores: Vec<Vec<PlaceScore>> = query_counts
            .iter()
            .map(|q| {
                let t0 = Instant::now();
                let s = model.score(q, scoring);
                query_ms.push(t0.elapsed().as_secs_f64() * 1e3);
                s
            })
            .collect();
        let query_ms = median(query_ms);
        // As a site decides (the calibrated threshold), and the ranking alone (recall@1 as
        // place-recognition papers count it, every query answered).
        for (th, suffix) in [(threshold, ""), (Threshold::fixed(0.0), ", no threshold")] {
            let single: Vec<Answer> = scores
                .iter()
                .map(|s| {
                    s.first()
                        .filter(|b| b.score > 0.0 && th.accepts(b.score))
                        .and_then(|b| place_index(&b.place))
                })
                .collect();
            let mut row = tally(&single, &data.truth);
            row.features = name(kind).into();
            row.scoring = sname.into();
            row.decision = format!("single frame{suffix}");
            row.features_per_frame = per_frame;
            row.feature_ms = median(times.clone());
            row.query_ms = query_ms;
            let mut seqs = Vec::new();
            for frames in SEQUENCES {
                let (answers, ms) = sequence(&scores, &th, data.refs.len(), frames)?;
                let mut seq = tally(&answers, &data.truth);
                seq.decision = format!("sequence of {frames}{suffix}");
                seq.query_ms = row.query_ms + ms;
                seq.features = row.features.clone();
                seq.scoring = row.scoring.clone();
                seq.features_per_frame = row.features_per_frame;
                seq.feature_ms = row.feature_ms;
                seqs.push(seq);
            }
            rows.push(row);
            rows.extend(seqs);
        }
    }
    Ok(rows)
}

/// Sequence lengths reported: the server's default (the decisions its memory keeps) and twice it.
pub const SEQUENCES: [usize; 2] = [5, 10];

/// The adjacency a site states for a route recorded frame by frame: each reference frame opens
/// onto the next.
pub fn route_adjacency(references: usize) -> Adjacency {
    let ids: Vec<String> = (0..references).map(place_id).collect();
    Adjacency::new(ids.windows(2).map(|w| (w[0].as_str(), w[1].as_str())))
}

/// The queries in order through the server's recognizer with a sequence of `frames`: the answer
/// is the sequence's best place unless the latest frame is below the threshold. Also the median
/// time the recognizer adds per query (ms).
fn sequence(
    scores: &[Vec<PlaceScore>],
    threshold: &Threshold,
    references: usize,
    frames: usize,
) -> anyhow::Result<(Vec<Answer>, f64)> {
    let params = RecognizerParams {
        sequence_frames: frames,
        ..RecognizerParams::default()
    };
    let mut rec = Recognizer::new(route_adjacency(references), params)?;
    let mut ms = Vec::with_capacity(scores.len());
    let answers = scores
        .iter()
        .map(|s| {
            let t0 = Instant::now();
            let d = rec.decide(s, threshold);
            ms.push(t0.elapsed().as_secs_f64() * 1e3);
            match d.status {
                DecisionStatus::Unknown => None,
                _ => d.sequence.and_then(|(p, _)| place_index(&p)),
            }
        })
        .collect();
    Ok((answers, median(ms)))
}

/// Correct, wrong and unknown answers against the ground truth.
pub fn tally(answers: &[Answer], truth: &[Vec<usize>]) -> RealRow {
    let mut row = RealRow {
        queries: answers.len(),
        ..RealRow::default()
    };
    for (a, t) in answers.iter().zip(truth) {
        match a {
            None => row.unknown += 1,
            Some(r) if t.contains(r) => row.correct += 1,
            Some(_) => row.wrong += 1,
        }
    }
    let answered = row.correct + row.wrong;
    row.precision_pct = 100.0 * row.correct as f64 / answered.max(1) as f64;
    row
}

/// What the peer script prints.
#[derive(Debug, Deserialize)]
struct PeerOut {
    opencv_version: String,
    best: Vec<i64>,
    features_per_frame: f64,
    feature_ms: f64,
    query_ms: f64,
}

/// OpenCV ORB (500) + brute-force ratio matching, through the bench's Python.
fn peer(dir: &Path, truth: &[Vec<usize>]) -> anyhow::Result<RealRow> {
    let python = crate::bench::vision::peer::python();
    let out = Command::new(&python)
        .arg("-c")
        .arg(PEER)
        .arg(dir.join("ref"))
        .arg(dir.join("query"))
        .output()
        .map_err(|e| anyhow::anyhow!("{}: {e}", python.display()))?;
    anyhow::ensure!(
        out.status.success(),
        "OpenCV peer failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr).trim()
    );
    let p: PeerOut = serde_json::from_slice(&out.stdout)?;
    let answers: Vec<Answer> = p.best.iter().map(|&b| usize::try_from(b).ok()).collect();
    let mut row = tally(&answers, truth);
    row.features = format!("opencv {} orb", p.opencv_version);
    row.scoring = "ratio matching".into();
    row.decision = "single frame".into();
    row.features_per_frame = p.features_per_frame;
    row.feature_ms = p.feature_ms;
    row.query_ms = p.query_ms;
    Ok(row)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_truth_parses_and_tallies_by_hand() {
        let t = truth("# query refs\n0 0 1\n1 0 1 2\n2 3\n", 3).unwrap();
        assert_eq!(t, vec![vec![0, 1], vec![0, 1, 2], vec![3]]);
        let row = tally(&[Some(1), None, Some(2)], &t);
        assert_eq!((row.correct, row.wrong, row.unknown), (1, 1, 1));
        assert_eq!(row.precision_pct, 50.0);
        assert!(truth("5 1\n", 3).is_err());
    }

    #[test]
    fn place_ids_round_trip() {
        assert_eq!(place_id(7), "r0007");
        assert_eq!(place_index(&place_id(110)), Some(110));
        assert_eq!(place_index("x1"), None);
    }
}
