//! The `places` suite: the place-recognition paper's design on rendered ceilings, through the edge's
//! visual words and the server's TF-IDF place models, on both of the edge's feature paths.
//!
//! A *panorama* is the paper's 360° image set: the robot turns in place at one spot, one frame every
//! 360°/`frames` (default 24). Each frame's features become descriptors — the paper's salient
//! attention windows (`vision::words::FeatureExtractor`) and the binary keypoints
//! (`vision::words::OrbExtractor`) — the server trains a vocabulary per path on the training
//! panoramas' descriptors (k-means, branching 8, depth 3, for windows; k-majority, branching 10,
//! depth 3, for binary descriptors), the edge quantizes every frame with the vocabulary as
//! downloaded, and each training frame is one sample of its place. A held-out frame is an
//! observation to recognize; a panorama's frames summed are one panorama query, as in the paper's
//! Table 1. Held-out panoramas are also rendered under what real cameras do ([`render`]).
//!
//! Designs ([`designs`]): `paper` — the three rooms of `scenarios/places.toml` (Robot Lab with 4
//! panoramas, North Lab 5, Lobby 4; the first of each for training; the Robot Lab's 4th with its
//! fixtures rearranged) and 2 control panoramas in the corridor; `ten-rooms` — ten generated rooms
//! in a row (seeded lamp layouts, colours and vents; the same tiles everywhere), 3 panoramas each,
//! the first for training, and 2 controls in an unfurnished room.

mod designs;
mod evaluate;
pub mod real;
pub mod render;

use std::collections::BTreeMap;
use std::time::Instant;

use asterism_edge::vision::words::FeatureKind;
use asterism_localize::places::{PlaceModel, Sample, Scoring};
use asterism_model::vocab::{VocabParams, train};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::bench::stats::median;
use designs::Design;

/// Frames per panorama: one every 15°.
pub const PANORAMA_FRAMES: usize = 24;

/// Held-out frames recognized under one condition.
#[derive(Debug, Clone, Serialize)]
pub struct ConditionAccuracy {
    /// `nominal`, `+1 EV`, `−1 EV`, `motion blur`, `JPEG 70`, `noise` or `1 m off path`.
    pub condition: String,
    /// Held-out frames scored (rearranged panoramas left out).
    pub frames: usize,
    /// Of them recognized as their place, %.
    pub frame_accuracy_pct: f64,
}

/// Recognition figures of one scoring.
#[derive(Debug, Clone, Serialize)]
pub struct ScoringReport {
    /// `leaf`, `hierarchical` (the paper's two sums) or `l1` (DBoW2's normalized score).
    pub scoring: String,
    /// Nominal held-out frames recognized as their place, %.
    pub frame_accuracy_pct: f64,
    /// Held-out panoramas recognized as their place.
    pub panoramas_correct: usize,
    /// Held-out panoramas.
    pub panoramas: usize,
    /// Whether the rearranged panorama was recognized (paper design).
    pub rearranged_recognized: Option<bool>,
    /// Calibrated rejection threshold (per frame).
    pub threshold: f64,
    /// Best score of each control frame set (panorama), and whether it was rejected.
    pub controls: Vec<(f64, bool)>,
    /// Lowest best score of a held-out place panorama (per frame, mean), for comparison.
    pub lowest_place_score: f64,
    /// Held-out frames recognized under each camera condition.
    pub conditions: Vec<ConditionAccuracy>,
}

/// One design's result on one feature path.
#[derive(Debug, Clone, Serialize)]
pub struct PlacesRunReport {
    /// `paper` or `ten-rooms`.
    pub design: String,
    /// `binary` or `windows`.
    pub features: FeatureKind,
    /// Places.
    pub places: usize,
    /// Frames rendered (every condition).
    pub frames: usize,
    /// Median features per nominal frame.
    pub features_per_frame: f64,
    /// Leaves of the trained vocabulary.
    pub words: usize,
    /// Per scoring.
    pub scorings: Vec<ScoringReport>,
}

/// Query time against the number of places.
#[derive(Debug, Clone, Serialize)]
pub struct QueryTiming {
    /// The vocabulary: `8x3, 300 words` (windows' shape) or `10x3, 500 words` (binary's).
    pub shape: String,
    /// Places in the model.
    pub places: usize,
    /// Median time of one leaf query, µs.
    pub leaf_us: f64,
    /// Median time of one hierarchical query, µs.
    pub hierarchical_us: f64,
}

/// Runs one design with `frames` frames per panorama, on both feature paths.
fn run_design(d: &Design, frames: usize) -> anyhow::Result<Vec<PlacesRunReport>> {
    let panoramas = render::render_design(d, frames)?;
    let mut out = Vec::new();
    for kind in [FeatureKind::Binary, FeatureKind::Windows] {
        let vocab = evaluate::vocabulary(kind, &panoramas)?;
        let counts: Vec<evaluate::Counts> = panoramas
            .iter()
            .map(|p| evaluate::quantize(kind, &vocab, &p.frames))
            .collect();
        let samples = evaluate::samples(d, &panoramas, &counts);
        let model = PlaceModel::build_from_vocabulary(&vocab, &samples)?;
        let mut scorings = Vec::new();
        for scoring in [
            (Scoring::Leaf, "leaf"),
            (Scoring::Hierarchical, "hierarchical"),
            (Scoring::L1, "l1"),
        ] {
            let data = (panoramas.as_slice(), counts.as_slice());
            scorings.push(evaluate::evaluate(d, &model, &samples, data, scoring)?);
        }
        let per_frame = panoramas
            .iter()
            .filter(|p| p.condition == render::Condition::Nominal)
            .flat_map(|p| &p.frames)
            .map(|f| match kind {
                FeatureKind::Binary => f.binary.len() as f64,
                FeatureKind::Windows => f.windows.len() as f64,
            })
            .collect();
        out.push(PlacesRunReport {
            design: d.name.into(),
            features: kind,
            places: d.places.len(),
            frames: panoramas.iter().map(|p| p.frames.len()).sum(),
            features_per_frame: median(per_frame),
            words: vocab.leaves().count(),
            scorings,
        });
    }
    Ok(out)
}

/// Median time of one query (µs) against synthetic models of 10, 100 and 1000 places (5 samples
/// of `words` words each over the leaves of a `branching` × `depth` vocabulary).
pub fn query_timing(
    branching: usize,
    depth: usize,
    words: usize,
) -> anyhow::Result<Vec<QueryTiming>> {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let descriptors: Vec<Vec<f32>> = (0..branching.pow(depth as u32) * 8)
        .map(|_| (0..24).map(|_| rng.random::<f32>()).collect())
        .collect();
    let vocab = train(
        &descriptors,
        &VocabParams {
            branching,
            depth,
            seed: 1,
            ..VocabParams::default()
        },
    )?;
    let shape = format!("{branching}x{depth}, {words} words");
    let leaves: Vec<u32> = vocab.leaves().collect();
    let counts = |rng: &mut ChaCha8Rng| -> BTreeMap<u32, u32> {
        (0..words)
            .map(|_| (leaves[rng.random_range(0..leaves.len())], 1))
            .collect()
    };
    let mut out = Vec::new();
    for n in [10usize, 100, 1000] {
        let samples: Vec<Sample> = (0..n)
            .flat_map(|p| (0..5).map(move |_| p))
            .map(|p| (format!("p{p:04}"), counts(&mut rng)))
            .collect();
        let model = PlaceModel::build_from_vocabulary(&vocab, &samples)?;
        let queries: Vec<BTreeMap<u32, u32>> = (0..200).map(|_| counts(&mut rng)).collect();
        let time = |scoring: Scoring| {
            let t: Vec<f64> = queries
                .iter()
                .map(|q| {
                    let t0 = Instant::now();
                    std::hint::black_box(model.score(q, scoring));
                    t0.elapsed().as_secs_f64() * 1e6
                })
                .collect();
            median(t)
        };
        out.push(QueryTiming {
            shape: shape.clone(),
            places: n,
            leaf_us: time(Scoring::Leaf),
            hierarchical_us: time(Scoring::Hierarchical),
        });
    }
    Ok(out)
}

/// The whole suite: both designs with `frames` frames per panorama on both feature paths, and the
/// query timing of both vocabulary shapes.
pub fn run(frames: usize) -> anyhow::Result<(Vec<PlacesRunReport>, Vec<QueryTiming>)> {
    let mut runs = run_design(&designs::paper()?, frames)?;
    runs.extend(run_design(&designs::ten_rooms()?, frames)?);
    let mut timing = query_timing(8, 3, 300)?;
    timing.extend(query_timing(10, 3, 500)?);
    Ok((runs, timing))
}
