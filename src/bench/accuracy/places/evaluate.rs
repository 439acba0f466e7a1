//! Training and scoring of the `places` suite: a vocabulary per feature path trained on the
//! training panoramas, word counts through the vocabulary as the edge downloads it, the TF-IDF
//! place model, and the held-out frames and controls scored against it.

use std::collections::BTreeMap;

use asterism_edge::vision::words::{FeatureKind, load_vocabulary};
use asterism_localize::places::{CalibrationParams, PlaceModel, Sample, Scoring, Threshold};
use asterism_model::vocab::{VocabParams, Vocabulary, train, train_binary};

use super::designs::Design;
use super::render::{Condition, FrameFeatures, Panorama};
use super::{ConditionAccuracy, ScoringReport};
use crate::bench::stats::median;

/// Word counts of every frame of one panorama.
pub type Counts = Vec<BTreeMap<u32, u32>>;

/// Vocabulary shape per feature path: the windows keep the paper's 8 × 3 tree; the binary
/// features, several hundred a frame, get DBoW2's branching 10 with 3 levels (1,000 words).
pub fn vocab_params(kind: FeatureKind) -> VocabParams {
    let (branching, depth) = match kind {
        FeatureKind::Windows => (8, 3),
        FeatureKind::Binary => (10, 3),
    };
    VocabParams {
        branching,
        depth,
        seed: 7,
        ..VocabParams::default()
    }
}

fn training(panoramas: &[Panorama]) -> impl Iterator<Item = &FrameFeatures> {
    panoramas
        .iter()
        .filter(|p| p.place.is_some() && p.spot == 0 && p.condition == Condition::Nominal)
        .flat_map(|p| &p.frames)
}

/// The vocabulary of `kind` trained on the training panoramas, as the edge loads it (JSON).
pub fn vocabulary(kind: FeatureKind, panoramas: &[Panorama]) -> anyhow::Result<Vocabulary> {
    vocabulary_of(kind, training(panoramas))
}

/// The vocabulary of `kind` trained on `frames`, as the edge loads it (JSON).
pub fn vocabulary_from(kind: FeatureKind, frames: &[FrameFeatures]) -> anyhow::Result<Vocabulary> {
    vocabulary_of(kind, frames.iter())
}

fn vocabulary_of<'a>(
    kind: FeatureKind,
    frames: impl Iterator<Item = &'a FrameFeatures>,
) -> anyhow::Result<Vocabulary> {
    let params = vocab_params(kind);
    let vocab = match kind {
        FeatureKind::Windows => {
            let rows: Vec<Vec<f32>> = frames.flat_map(|f| f.windows.clone()).collect();
            train(&rows, &params)?
        }
        FeatureKind::Binary => {
            let data: Vec<u8> = frames
                .flat_map(|f| f.binary.iter().flatten().copied())
                .collect();
            train_binary(&data, 32, &params)?
        }
    };
    Ok(load_vocabulary(&serde_json::to_string(&vocab)?)?)
}

/// Word counts of each frame on `kind`'s path.
pub fn quantize(kind: FeatureKind, vocab: &Vocabulary, frames: &[FrameFeatures]) -> Counts {
    frames
        .iter()
        .map(|f| match kind {
            FeatureKind::Windows => vocab.word_counts(f.windows.iter().map(Vec::as_slice)),
            FeatureKind::Binary => {
                let mut c = BTreeMap::new();
                for d in &f.binary {
                    *c.entry(vocab.quantize_bits(d)).or_insert(0) += 1;
                }
                c
            }
        })
        .collect()
}

/// The training samples: every non-empty frame of each place's training panorama.
pub fn samples(d: &Design, panoramas: &[Panorama], counts: &[Counts]) -> Vec<Sample> {
    panoramas
        .iter()
        .zip(counts)
        .filter(|(p, _)| p.place.is_some() && p.spot == 0 && p.condition == Condition::Nominal)
        .flat_map(|(p, c)| {
            let id = d.places[p.place.expect("filtered")].id.clone();
            c.iter()
                .filter(|c| !c.is_empty())
                .map(move |c| (id.clone(), c.clone()))
        })
        .collect()
}

/// The best place and score of a query; `None` when nothing scores.
pub fn best(model: &PlaceModel, q: &BTreeMap<u32, u32>, scoring: Scoring) -> Option<(String, f64)> {
    model
        .score(q, scoring)
        .into_iter()
        .next()
        .filter(|s| s.score > 0.0)
        .map(|s| (s.place, s.score))
}

/// Running tallies of the nominal held-out panoramas.
#[derive(Default)]
struct Tally {
    frames: usize,
    right: usize,
    panoramas: usize,
    panoramas_right: usize,
    rearranged: Option<bool>,
    lowest: Option<f64>,
    controls: Vec<(f64, bool)>,
}

/// Held-out frames and panoramas against the model; controls against the calibrated threshold;
/// the held-out frames of every other condition.
pub fn evaluate(
    d: &Design,
    model: &PlaceModel,
    samples: &[Sample],
    (panoramas, counts): (&[Panorama], &[Counts]),
    (scoring, name): (Scoring, &str),
) -> anyhow::Result<ScoringReport> {
    let params = CalibrationParams {
        scoring,
        ..CalibrationParams::default()
    };
    let threshold = Threshold::calibrate(model, samples, &params)?;
    let mut t = Tally::default();
    for (p, frames) in panoramas.iter().zip(counts) {
        if p.condition != Condition::Nominal || (p.place.is_some() && p.spot == 0) {
            continue;
        }
        let scores: Vec<Option<(String, f64)>> =
            frames.iter().map(|c| best(model, c, scoring)).collect();
        let typical = median(
            scores
                .iter()
                .map(|s| s.as_ref().map_or(0.0, |s| s.1))
                .collect(),
        );
        let Some(place) = p.place else {
            let rejected = scores
                .iter()
                .filter(|s| s.as_ref().is_none_or(|s| !threshold.accepts(s.1)))
                .count();
            t.controls.push((typical, 2 * rejected > scores.len()));
            continue;
        };
        let id = &d.places[place].id;
        t.frames += scores.len();
        t.right += scores
            .iter()
            .filter(|s| s.as_ref().is_some_and(|s| &s.0 == id))
            .count();
        let ok = best(model, &sum(frames), scoring).is_some_and(|b| &b.0 == id);
        t.panoramas += 1;
        t.panoramas_right += usize::from(ok);
        t.lowest = Some(t.lowest.map_or(typical, |l: f64| l.min(typical)));
        if d.places[place].rearranged.contains(&p.spot) {
            t.rearranged = Some(ok);
        }
    }
    Ok(ScoringReport {
        scoring: name.into(),
        frame_accuracy_pct: 100.0 * t.right as f64 / t.frames.max(1) as f64,
        panoramas_correct: t.panoramas_right,
        panoramas: t.panoramas,
        rearranged_recognized: t.rearranged,
        threshold: threshold.value,
        controls: t.controls,
        lowest_place_score: t.lowest.unwrap_or(0.0),
        conditions: conditions(d, model, (panoramas, counts), scoring),
    })
}

/// The words of a panorama's frames summed.
fn sum(frames: &Counts) -> BTreeMap<u32, u32> {
    let mut out = BTreeMap::new();
    for c in frames {
        for (w, n) in c {
            *out.entry(*w).or_insert(0) += n;
        }
    }
    out
}

/// Held-out frames recognized under each condition (the nominal ones included), rearranged
/// panoramas left out so that every condition scores the same spots.
fn conditions(
    d: &Design,
    model: &PlaceModel,
    (panoramas, counts): (&[Panorama], &[Counts]),
    scoring: Scoring,
) -> Vec<ConditionAccuracy> {
    Condition::ALL
        .iter()
        .map(|&c| {
            let (mut frames, mut right) = (0usize, 0usize);
            for (p, f) in panoramas.iter().zip(counts) {
                let Some(place) = p.place else { continue };
                let held_out = p.condition == Condition::OffPath || p.spot > 0;
                if p.condition != c || !held_out || d.places[place].rearranged.contains(&p.spot) {
                    continue;
                }
                let id = &d.places[place].id;
                frames += f.len();
                right += f
                    .iter()
                    .filter(|q| best(model, q, scoring).is_some_and(|b| &b.0 == id))
                    .count();
            }
            ConditionAccuracy {
                condition: c.name().into(),
                frames,
                frame_accuracy_pct: 100.0 * right as f64 / frames.max(1) as f64,
            }
        })
        .collect()
}
