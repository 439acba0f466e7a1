//! Sequence matching over the places' adjacency graph, after SeqSLAM (Milford & Wyeth, 2012): a
//! robot's frames arrive in order and it moves from a place only to the same place or an
//! adjacent one, so a place is scored by the best *path* of places over the last `frames`
//! frames that ends at it and takes only such steps, not by the latest frame alone.
//!
//! Each frame's scores are first made relative — divided by that frame's best score, so every
//! frame weighs at most 1 whatever its number of words (SeqSLAM's contrast normalization plays
//! this part) — and the sequence score of place p after frames 1..=n (the last `frames` kept) is
//!
//! `D₁(p) = s₁(p)`, `D_k(p) = s_k(p) + max{ D_{k−1}(q) : q = p or q adjacent to p }`,
//! `S(p) = D_n(p) / n ∈ [0, 1]`
//!
//! (dynamic programming over the graph, O(n · (places + edges)) per frame). The decision is about
//! the latest frame: the sequence adds no frames of delay to a move between adjacent places, it
//! only needs the `frames − 1` before it to be at full strength. A jump to a place that is not
//! adjacent is not a path, so the new place wins once its own frames outweigh the old path's
//! (about `frames / 2` frames later). Pure maths.

use std::collections::{BTreeMap, VecDeque};

use super::PlacesError;
use super::decide::{Adjacency, MAX_MEMORY};
use super::tfidf::{PlaceScore, rank};

/// Relative scores of one frame, indexed like [`SequenceMatcher`]'s places.
type Frame = Vec<f64>;

/// Scores places by their best adjacency-consistent path over a robot's recent frames.
#[derive(Debug, Clone)]
pub(crate) struct SequenceMatcher {
    frames: usize,
    /// Place ids seen so far, and their index.
    index: BTreeMap<String, usize>,
    names: Vec<String>,
    /// Each known place's neighbours (indices), extended when a new place appears.
    neighbours: Vec<Vec<usize>>,
    /// The adjacency as neighbour lists by place id.
    graph: BTreeMap<String, Vec<String>>,
    recent: VecDeque<Frame>,
}

impl SequenceMatcher {
    /// A matcher over the last `frames` frames (1..=1000; 1 is the single frame). Errors name
    /// `params.sequence_frames`.
    pub fn new(adjacency: &Adjacency, frames: usize) -> Result<Self, PlacesError> {
        if !(1..=MAX_MEMORY).contains(&frames) {
            return Err(PlacesError::Invalid {
                field: "params.sequence_frames".into(),
                reason: format!("must lie in 1..={MAX_MEMORY}"),
            });
        }
        Ok(Self {
            frames,
            index: BTreeMap::new(),
            names: Vec::new(),
            neighbours: Vec::new(),
            graph: graph(adjacency),
            recent: VecDeque::new(),
        })
    }

    /// Frames held now (at most the `frames` the score is taken over).
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.recent.len()
    }

    /// Whether no frame is held.
    #[cfg(test)]
    pub(crate) fn is_empty(&self) -> bool {
        self.recent.is_empty()
    }

    /// Forgets the frames (places and adjacency are kept).
    pub fn reset(&mut self) {
        self.recent.clear();
    }

    /// Adds one frame's place scores (any order; a place absent scores 0) and returns every
    /// known place's sequence score `S(p)`, best first, ties by place id. A frame whose best score
    /// is not above 0 (or NaN) adds a frame of zeros.
    pub fn push(&mut self, scores: &[PlaceScore]) -> Vec<PlaceScore> {
        for s in scores {
            self.place(&s.place);
        }
        let top = scores
            .iter()
            .map(|s| s.score)
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::max);
        let mut frame = vec![0.0; self.names.len()];
        if top > 0.0 {
            for s in scores.iter().filter(|s| s.score.is_finite()) {
                frame[self.index[&s.place]] = s.score.max(0.0) / top;
            }
        }
        self.recent.push_back(frame);
        while self.recent.len() > self.frames {
            self.recent.pop_front();
        }
        self.scores()
    }

    /// `S(p)` of every place from the frames held, best first; empty before any frame.
    pub fn scores(&self) -> Vec<PlaceScore> {
        let n = self.names.len();
        let mut d: Vec<f64> = Vec::new();
        for frame in &self.recent {
            let s = |p: usize| frame.get(p).copied().unwrap_or(0.0);
            d = if d.is_empty() {
                (0..n).map(s).collect()
            } else {
                (0..n)
                    .map(|p| {
                        let prev = |q: usize| d.get(q).copied().unwrap_or(0.0);
                        let best = self.neighbours[p]
                            .iter()
                            .map(|&q| prev(q))
                            .fold(prev(p), f64::max);
                        s(p) + best
                    })
                    .collect()
            };
        }
        let len = self.recent.len().max(1) as f64;
        let mut out: Vec<PlaceScore> = self
            .names
            .iter()
            .zip(d)
            .map(|(place, v)| PlaceScore {
                place: place.clone(),
                score: v / len,
            })
            .collect();
        rank(&mut out);
        out
    }

    /// The index of `place`, adding it (and its edges to known places) when new.
    fn place(&mut self, place: &str) -> usize {
        if let Some(&i) = self.index.get(place) {
            return i;
        }
        let i = self.names.len();
        let mut mine = Vec::new();
        for other in self.graph.get(place).into_iter().flatten() {
            if let Some(&j) = self.index.get(other) {
                mine.push(j);
                self.neighbours[j].push(i);
            }
        }
        self.index.insert(place.to_owned(), i);
        self.names.push(place.to_owned());
        self.neighbours.push(mine);
        i
    }
}

/// Neighbour lists of an adjacency (each edge both ways, self-loops left out).
fn graph(adjacency: &Adjacency) -> BTreeMap<String, Vec<String>> {
    let mut g: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (a, b) in adjacency.edges.iter().filter(|(a, b)| a != b) {
        g.entry(a.clone()).or_default().push(b.clone());
        g.entry(b.clone()).or_default().push(a.clone());
    }
    g
}

#[cfg(test)]
mod tests;
