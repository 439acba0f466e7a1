//! Decisions from place scores: a rejection threshold ("unknown place") calibrated on the
//! training data, and a per-robot short-term memory with an adjacency map of the known places
//! that flags jumps to non-adjacent places as probable new places (the paper's §4–§5).

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use serde::{Deserialize, Serialize};

use super::PlacesError;
use super::sequence::SequenceMatcher;
use super::tfidf::{PlaceModel, PlaceScore, Sample, Scoring};

/// Largest accepted `memory` and `confirmations` of a [`Recognizer`].
pub(crate) const MAX_MEMORY: usize = 1000;

fn invalid(field: &str, reason: impl Into<String>) -> PlacesError {
    PlacesError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// Parameters of [`Threshold::calibrate`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CalibrationParams {
    /// The threshold is this fraction (0 < fraction ≤ 1, default 0.5) of the lowest best score
    /// of a correctly recognised training sample.
    pub fraction: f64,
    /// The scoring the threshold is meant for (scores of different scorings are not comparable).
    pub scoring: Scoring,
    /// Score each sample against a model rebuilt without it (honest but costs one model build
    /// per sample) instead of against the full model (default false).
    pub leave_one_out: bool,
}

impl Default for CalibrationParams {
    fn default() -> Self {
        Self {
            fraction: 0.5,
            scoring: Scoring::Leaf,
            leave_one_out: false,
        }
    }
}

/// Rejection threshold: a best score below `value` means "unknown place".
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Threshold {
    /// Smallest best score (in the units of the scoring it was calibrated for) that is believed.
    pub value: f64,
}

impl Threshold {
    /// A threshold set by hand (overrides calibration); 0 accepts every score.
    pub fn fixed(value: f64) -> Self {
        Self { value }
    }

    /// Whether a best score is high enough to be believed (false for NaN).
    pub fn accepts(&self, score: f64) -> bool {
        score >= self.value
    }

    /// Calibrates on the training samples: every sample is scored (against `model`, or with
    /// `leave_one_out` against a model built from the other samples, skipping samples whose place
    /// has no other sample); among samples recognised correctly — own place best, strictly above
    /// the runner-up and above 0 — the lowest best score `s_min` is taken and the threshold is
    /// `fraction · s_min`.
    ///
    /// Errors: `params.fraction` outside (0, 1], no samples, or no correctly recognised sample.
    pub fn calibrate(
        model: &PlaceModel,
        samples: &[Sample],
        params: &CalibrationParams,
    ) -> Result<Self, PlacesError> {
        if !(params.fraction > 0.0 && params.fraction <= 1.0) {
            return Err(invalid("params.fraction", "must lie in (0, 1]"));
        }
        if samples.is_empty() {
            return Err(invalid("samples", "at least one sample is needed"));
        }
        let mut lowest = f64::INFINITY;
        for (i, (place, counts)) in samples.iter().enumerate() {
            let scores = if params.leave_one_out {
                let others: Vec<Sample> = samples
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| *k != i)
                    .map(|(_, s)| s.clone())
                    .collect();
                if !others.iter().any(|(p, _)| p == place) {
                    continue;
                }
                PlaceModel::build(model.tree(), &others)?.score(counts, params.scoring)
            } else {
                model.score(counts, params.scoring)
            };
            let runner_up = scores.get(1).map_or(0.0, |r| r.score);
            if let Some(best) = scores
                .first()
                .filter(|b| b.place == *place && b.score > runner_up)
            {
                lowest = lowest.min(best.score);
            }
        }
        if !lowest.is_finite() {
            return Err(invalid(
                "samples",
                "no sample scored its own place best; cannot calibrate",
            ));
        }
        Ok(Self {
            value: params.fraction * lowest,
        })
    }
}

/// Undirected adjacency of known places (which rooms open onto which).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Adjacency {
    /// Edges; each pair is undirected, whichever order it is stored in.
    pub edges: BTreeSet<(String, String)>,
}

impl Adjacency {
    /// An adjacency map from undirected pairs.
    pub fn new<'a>(pairs: impl IntoIterator<Item = (&'a str, &'a str)>) -> Self {
        let mut map = Self::default();
        pairs.into_iter().for_each(|(a, b)| map.add(a, b));
        map
    }

    /// Adds the undirected edge a–b (stored with the smaller id first).
    pub fn add(&mut self, a: &str, b: &str) {
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        self.edges.insert((lo.to_owned(), hi.to_owned()));
    }

    /// Whether a and b are joined by an edge (in either stored order).
    pub fn is_adjacent(&self, a: &str, b: &str) -> bool {
        let key = |x: &str, y: &str| (x.to_owned(), y.to_owned());
        self.edges.contains(&key(a, b)) || self.edges.contains(&key(b, a))
    }
}

/// Parameters of a [`Recognizer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct RecognizerParams {
    /// Number of recent accepted decisions remembered (1..=1000, default 5).
    pub memory: usize,
    /// Consecutive repeats needed before a jump to a non-adjacent place is accepted
    /// (1..=1000, default 3).
    pub confirmations: usize,
    /// Frames of the sequence match ([`SequenceMatcher`], 1..=1000; 1 = the single frame).
    /// Default 5, the decisions the memory remembers: a place is believed along the best
    /// adjacency-consistent path over the last 5 observations.
    pub sequence_frames: usize,
}

impl Default for RecognizerParams {
    fn default() -> Self {
        Self {
            memory: 5,
            confirmations: 3,
            sequence_frames: 5,
        }
    }
}

/// What a decision concluded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum DecisionStatus {
    /// The best place is believed.
    Known,
    /// No score, or the best score is below the threshold.
    Unknown,
    /// The best place is neither the current place nor adjacent to it; not (yet) believed.
    ProbableNewPlace,
}

impl DecisionStatus {
    /// The status as the REST API and the edge link spell it (as serde does).
    pub fn as_str(self) -> &'static str {
        match self {
            DecisionStatus::Known => "known",
            DecisionStatus::Unknown => "unknown",
            DecisionStatus::ProbableNewPlace => "probable_new_place",
        }
    }
}

/// One decision of a [`Recognizer`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlaceDecision {
    /// Highest-scoring place of the latest frame and its score.
    pub best: Option<(String, f64)>,
    /// Second-highest place and its score.
    pub runner_up: Option<(String, f64)>,
    /// The best place of the sequence match and its sequence score (in `[0, 1]`), the place the
    /// verdict is about; `None` with a sequence of one frame or no score.
    #[serde(default)]
    pub sequence: Option<(String, f64)>,
    /// The verdict on `best`.
    pub status: DecisionStatus,
    /// The place the robot is believed to be in after this decision.
    pub current: Option<String>,
}

/// Short-term memory of one robot's place decisions.
///
/// Rule, per call of [`decide`](Self::decide) (with `sequence_frames` > 1, "best" in steps 3–4
/// is the sequence match's best place, the latest frame's scores added to the recent frames'
/// along the adjacency; see [`SequenceMatcher`]):
/// 1. No score, or best score of the latest frame below the threshold → `Unknown`; memory
///    unchanged, any pending jump is forgotten (the frame still enters the sequence).
/// 2. The current place is the majority of the last `memory` accepted places (a tie goes to the
///    most recently accepted of the tied places); none while nothing has been accepted.
/// 3. If there is no current place, or best equals it or is adjacent to it → `Known`; best is
///    appended to the memory and any pending jump is forgotten.
/// 4. Otherwise → `ProbableNewPlace` and best is not believed: the current place stays. A jump to
///    the same place on consecutive decisions is counted; at the `confirmations`-th it is
///    accepted (`Known`) and the memory restarts from that place alone.
#[derive(Debug, Clone)]
pub struct Recognizer {
    params: RecognizerParams,
    adjacency: Adjacency,
    history: VecDeque<String>,
    pending: Option<(String, usize)>,
    sequence: Option<SequenceMatcher>,
}

impl Recognizer {
    /// A recognizer with empty memory. Errors name `params.memory` / `params.confirmations` /
    /// `params.sequence_frames`.
    pub fn new(adjacency: Adjacency, params: RecognizerParams) -> Result<Self, PlacesError> {
        if !(1..=MAX_MEMORY).contains(&params.memory) {
            return Err(invalid(
                "params.memory",
                format!("must lie in 1..={MAX_MEMORY}"),
            ));
        }
        if !(1..=MAX_MEMORY).contains(&params.confirmations) {
            return Err(invalid(
                "params.confirmations",
                format!("must lie in 1..={MAX_MEMORY}"),
            ));
        }
        let sequence = SequenceMatcher::new(&adjacency, params.sequence_frames)?;
        Ok(Self {
            params,
            adjacency,
            history: VecDeque::new(),
            pending: None,
            sequence: (params.sequence_frames > 1).then_some(sequence),
        })
    }

    /// The current place: majority of the remembered accepted places (ties to the most recent).
    pub fn current(&self) -> Option<&str> {
        let mut votes: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
        for (age, place) in self.history.iter().enumerate() {
            let entry = votes.entry(place.as_str()).or_insert((0, 0));
            *entry = (entry.0 + 1, age);
        }
        votes
            .into_iter()
            .max_by_key(|(_, vote)| *vote)
            .map(|(place, _)| place)
    }

    /// Forgets all decisions (the sequence's frames too).
    pub fn reset(&mut self) {
        self.history.clear();
        self.pending = None;
        if let Some(s) = &mut self.sequence {
            s.reset();
        }
    }

    /// Decides on one set of place scores (any order) with the rule of [`Recognizer`].
    pub fn decide(&mut self, scores: &[PlaceScore], threshold: &Threshold) -> PlaceDecision {
        let (best, runner_up) = top_two(scores);
        let sequence = self.sequence.as_mut().and_then(|m| {
            m.push(scores)
                .into_iter()
                .next()
                .filter(|s| s.score > 0.0)
                .map(|s| (s.place, s.score))
        });
        let status = match &best {
            Some((place, score)) if threshold.accepts(*score) => {
                let chosen = sequence.as_ref().map_or(place, |s| &s.0).clone();
                self.judge(&chosen)
            }
            _ => {
                self.pending = None;
                DecisionStatus::Unknown
            }
        };
        let current = self.current().map(str::to_owned);
        PlaceDecision {
            best,
            runner_up,
            sequence,
            status,
            current,
        }
    }

    /// Steps 2–4 of the rule for a best place above the threshold.
    fn judge(&mut self, best: &str) -> DecisionStatus {
        let plausible = self
            .current()
            .is_none_or(|c| c == best || self.adjacency.is_adjacent(c, best));
        if plausible {
            self.pending = None;
            self.remember(best);
            return DecisionStatus::Known;
        }
        let repeats = match &self.pending {
            Some((place, n)) if place == best => n + 1,
            _ => 1,
        };
        if repeats >= self.params.confirmations {
            self.history.clear();
            self.pending = None;
            self.remember(best);
            DecisionStatus::Known
        } else {
            self.pending = Some((best.to_owned(), repeats));
            DecisionStatus::ProbableNewPlace
        }
    }

    fn remember(&mut self, place: &str) {
        self.history.push_back(place.to_owned());
        while self.history.len() > self.params.memory {
            self.history.pop_front();
        }
    }
}

/// A place id with its score.
type Scored = (String, f64);

/// Best and runner-up by score (descending; NaN lowest), ties by place id.
fn top_two(scores: &[PlaceScore]) -> (Option<Scored>, Option<Scored>) {
    let key = |s: &PlaceScore| {
        if s.score.is_nan() {
            f64::NEG_INFINITY
        } else {
            s.score
        }
    };
    let better =
        |a: &PlaceScore, b: &PlaceScore| key(a) > key(b) || (key(a) == key(b) && a.place < b.place);
    let mut best: Option<&PlaceScore> = None;
    let mut second: Option<&PlaceScore> = None;
    for s in scores {
        if best.is_none_or(|b| better(s, b)) {
            second = best;
            best = Some(s);
        } else if second.is_none_or(|r| better(s, r)) {
            second = Some(s);
        }
    }
    let pair = |s: Option<&PlaceScore>| s.map(|s| (s.place.clone(), s.score));
    (pair(best), pair(second))
}

#[cfg(test)]
mod tests;
