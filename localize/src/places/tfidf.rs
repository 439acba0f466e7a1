//! TF*IDF place models, as defined by the paper (§2–§4): documents are places, terms are
//! vocabulary words (categories).
//!
//! * A place's training samples (observations, each a map word → count) are **summed into one
//!   document** of word counts; the per-sample counts are kept for [`PlaceModel::stats`].
//! * `tf(i, j) = n(i, j) / Σ_k n(k, j)`: count of word i in place j over all counts of place j.
//! * `idf(i) = ln(|D| / |{d : i ∈ d}|)`, natural logarithm, `|D|` = number of places; a word
//!   present in every place weighs 0.
//! * `w(i, j) = tf(i, j) · idf(i)`.
//!
//! Scoring ([`Scoring`]) is presence based for the paper's two sums and count based for L1;
//! see each variant. An inverted index word → [(place, weight)] means a query only touches the
//! places sharing a word with it.

use super::error::PlacesError;
use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use super::tree::WordTree;
use asterism_model::vocab::Vocabulary;

/// Largest number of distinct places in a model.
pub const MAX_PLACES: usize = 10_000;
/// Largest number of distinct words in one sample's counts.
pub const MAX_WORDS_PER_SAMPLE: usize = 100_000;
/// Largest count of one word in one sample.
pub const MAX_COUNT: u32 = 1_000_000;
/// Largest length of a place id, bytes.
pub(crate) const MAX_PLACE_ID_LEN: usize = 128;
/// Number of top-weighted words listed per place by [`PlaceModel::stats`].
pub(crate) const TOP_WORDS: usize = 10;

/// Word counts of one observation (or several): leaf word → number of descriptors.
pub(crate) type WordCounts = BTreeMap<u32, u32>;
/// One training sample: (place id, word counts).
pub type Sample = (String, WordCounts);

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> PlacesError {
    PlacesError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// How a query is scored against the places.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Scoring {
    /// The paper's leaf TF*IDF: `score(j) = Σ w(i, j)` over the leaf words i present in the
    /// query (count > 0; the query's counts only matter as presence).
    #[default]
    Leaf,
    /// The paper's "sum over hierarchy levels": every leaf count also counts for its ancestors
    /// (levels 1..=depth, root excluded); tf and idf are computed per level (tf's denominator
    /// is the place's total count at that level); the score is the sum over levels of the
    /// per-level presence sums.
    Hierarchical,
    /// DBoW2-style L1 score over leaf words: query and place tf-idf vectors, each divided by
    /// its L1 norm, `s = 1 − ½‖v_q − v_p‖₁ ∈ [0, 1]` (computed as `Σ_i min(v_q,i, v_p,i)`).
    L1,
}

/// The score of one place for a query.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PlaceScore {
    /// Place id.
    pub place: String,
    /// Score (dimensionless; Leaf and Hierarchical ≥ 0, L1 in [0, 1]).
    pub score: f64,
}

/// Sorts scores best first, ties by place id: the order every ranking of places is given in.
pub(super) fn rank(scores: &mut [PlaceScore]) {
    scores.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then_with(|| a.place.cmp(&b.place))
    });
}

/// One inverted-index entry: a place containing the word and the word's weight there.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Posting {
    place: u32,
    weight: f64,
}

/// Per-place statistics of a model.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PlaceStats {
    /// Place id.
    pub place: String,
    /// Training samples of this place.
    pub samples: usize,
    /// Sum of all leaf counts of the place's document.
    pub total_count: u64,
    /// Distinct leaf words in the place's document.
    pub distinct_words: usize,
    /// Mean number of distinct words per training sample.
    pub mean_words_per_sample: f64,
    /// Up to [`TOP_WORDS`] leaf words of highest weight `w(i, j)` (descending, ties by word),
    /// weight > 0 only. Each is `[word, weight]`.
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<Vec<f64>>))]
    pub top_words: Vec<(u32, f64)>,
}

/// Statistics of a model, from [`PlaceModel::stats`].
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ModelStats {
    /// Distinct places (= documents, |D|).
    pub places: usize,
    /// Training samples summed into the documents.
    pub samples: usize,
    /// Distinct leaf words over all places.
    pub distinct_words: usize,
    /// Per place, in place-id order.
    pub per_place: Vec<PlaceStats>,
}

/// TF*IDF weights of all places over one vocabulary, with inverted indices for scoring.
#[derive(Debug, Clone)]
pub struct PlaceModel {
    tree: WordTree,
    /// Place ids, sorted; a place's index is its position.
    places: Vec<String>,
    /// Per sample: (place index, counts).
    samples: Vec<(u32, WordCounts)>,
    /// Leaf document per place: word → summed count.
    docs: Vec<BTreeMap<u32, u64>>,
    /// Leaf-level idf, indexed by word (0 for words in no place).
    leaf_idf: Vec<f64>,
    /// Leaf word → postings with weight > 0.
    leaf_index: Vec<Vec<Posting>>,
    /// Node (levels 1..=depth) → postings of the per-level weights > 0.
    level_index: Vec<Vec<Posting>>,
    /// L1 norm of each place's leaf weight vector.
    leaf_norms: Vec<f64>,
}

/// Checks one training sample: place id, word count, words are leaves, counts in range.
fn validate_sample(tree: &WordTree, i: usize, (place, counts): &Sample) -> Result<(), PlacesError> {
    if place.is_empty() || place.len() > MAX_PLACE_ID_LEN || place.chars().any(char::is_control) {
        let reason = format!("must be 1..={MAX_PLACE_ID_LEN} bytes without control characters");
        return Err(invalid(format!("samples[{i}].place"), reason));
    }
    if counts.len() > MAX_WORDS_PER_SAMPLE {
        let (found, limit) = (counts.len() as u64, MAX_WORDS_PER_SAMPLE as u64);
        return Err(PlacesError::TooLarge {
            field: format!("samples[{i}].counts"),
            found,
            limit,
        });
    }
    for (&word, &n) in counts {
        let field = format!("samples[{i}].counts[{word}]");
        if (word as usize) >= tree.len() {
            return Err(invalid(
                field,
                format!("word is outside the vocabulary of {} nodes", tree.len()),
            ));
        }
        if !tree.is_leaf(word) {
            return Err(invalid(field, "word is not a leaf of the vocabulary"));
        }
        if n > MAX_COUNT {
            let limit = u64::from(MAX_COUNT);
            return Err(PlacesError::TooLarge {
                field,
                found: u64::from(n),
                limit,
            });
        }
    }
    Ok(())
}

/// idf of every word over `docs` and the postings `w = n / total(place, word) · idf` (> 0 only).
fn weigh(
    words: usize,
    docs: &[BTreeMap<u32, u64>],
    total: impl Fn(usize, u32) -> u64,
) -> (Vec<f64>, Vec<Vec<Posting>>) {
    let mut df = vec![0u32; words];
    for doc in docs {
        doc.keys().for_each(|&w| df[w as usize] += 1);
    }
    let n_docs = docs.len() as f64;
    let idf: Vec<f64> = df
        .iter()
        .map(|&f| {
            if f == 0 {
                0.0
            } else {
                (n_docs / f64::from(f)).ln()
            }
        })
        .collect();
    let mut index = vec![Vec::new(); words];
    for (p, doc) in docs.iter().enumerate() {
        for (&w, &n) in doc {
            let weight = n as f64 / total(p, w) as f64 * idf[w as usize];
            if weight > 0.0 {
                index[w as usize].push(Posting {
                    place: p as u32,
                    weight,
                });
            }
        }
    }
    (idf, index)
}

impl PlaceModel {
    /// [`build`](Self::build) with the parent map of `vocab`.
    pub fn build_from_vocabulary(
        vocab: &Vocabulary,
        samples: &[Sample],
    ) -> Result<Self, PlacesError> {
        Self::build(&WordTree::from_vocabulary(vocab), samples)
    }

    /// Builds the model: validates the samples (place ids 1..=128 bytes; at most
    /// [`MAX_WORDS_PER_SAMPLE`] words, each a leaf of `tree`, counts ≤ [`MAX_COUNT`]; at most
    /// [`MAX_PLACES`] places), sums each place's samples into its document, and computes the
    /// leaf and per-level weights and inverted indices. Zero counts are ignored.
    pub fn build(tree: &WordTree, samples: &[Sample]) -> Result<Self, PlacesError> {
        for (i, sample) in samples.iter().enumerate() {
            validate_sample(tree, i, sample)?;
        }
        let ids: BTreeSet<&str> = samples.iter().map(|(p, _)| p.as_str()).collect();
        if ids.is_empty() {
            return Err(invalid("samples", "at least one sample is needed"));
        }
        if ids.len() > MAX_PLACES {
            let (found, limit) = (ids.len() as u64, MAX_PLACES as u64);
            return Err(PlacesError::TooLarge {
                field: "samples (distinct places)".into(),
                found,
                limit,
            });
        }
        let lookup: BTreeMap<&str, u32> = ids
            .iter()
            .enumerate()
            .map(|(i, &p)| (p, i as u32))
            .collect();
        let kept: Vec<(u32, WordCounts)> = samples
            .iter()
            .map(|(p, c)| {
                (
                    lookup[p.as_str()],
                    c.iter()
                        .filter(|e| *e.1 > 0)
                        .map(|(&w, &n)| (w, n))
                        .collect(),
                )
            })
            .collect();
        let docs = Self::documents(ids.len(), &kept);
        let totals: Vec<u64> = docs.iter().map(|d| d.values().sum()).collect();
        let (leaf_idf, leaf_index) = weigh(tree.len(), &docs, |p, _| totals[p]);
        let level_index = Self::level_weights(tree, &docs);
        let mut leaf_norms = vec![0.0; docs.len()];
        leaf_index
            .iter()
            .flatten()
            .for_each(|p| leaf_norms[p.place as usize] += p.weight);
        let places = ids.into_iter().map(str::to_owned).collect();
        Ok(Self {
            tree: tree.clone(),
            places,
            samples: kept,
            docs,
            leaf_idf,
            leaf_index,
            level_index,
            leaf_norms,
        })
    }

    /// Sums the samples of each place into its leaf document.
    fn documents(places: usize, samples: &[(u32, WordCounts)]) -> Vec<BTreeMap<u32, u64>> {
        let mut docs = vec![BTreeMap::new(); places];
        for (p, counts) in samples {
            for (&w, &n) in counts {
                *docs[*p as usize].entry(w).or_insert(0u64) += u64::from(n);
            }
        }
        docs
    }

    /// Per-level documents (each leaf count also counts for its ancestors) and their postings.
    fn level_weights(tree: &WordTree, docs: &[BTreeMap<u32, u64>]) -> Vec<Vec<Posting>> {
        let levels = (0..tree.len() as u32)
            .filter_map(|w| tree.level(w))
            .max()
            .unwrap_or(0);
        let mut level_docs = vec![BTreeMap::new(); docs.len()];
        let mut level_totals = vec![vec![0u64; usize::from(levels) + 1]; docs.len()];
        for (p, doc) in docs.iter().enumerate() {
            for (&w, &n) in doc {
                for a in tree.ancestors(w) {
                    *level_docs[p].entry(a).or_insert(0u64) += n;
                    level_totals[p][usize::from(tree.level(a).unwrap_or(0))] += n;
                }
            }
        }
        let level_of = |w: u32| usize::from(tree.level(w).unwrap_or(0));
        weigh(tree.len(), &level_docs, |p, w| level_totals[p][level_of(w)]).1
    }

    /// Scores `query` against every place; all places are returned, sorted by descending
    /// score, ties by place id. Query words that are not leaves of the tree are ignored.
    pub fn score(&self, query: &WordCounts, scoring: Scoring) -> Vec<PlaceScore> {
        let mut acc = vec![0.0; self.places.len()];
        match scoring {
            Scoring::Leaf => {
                let words = self.query_leaves(query).map(|(w, _)| w);
                Self::add_presence(&self.leaf_index, words, &mut acc);
            }
            Scoring::Hierarchical => {
                let mut nodes: Vec<u32> = self
                    .query_leaves(query)
                    .flat_map(|(w, _)| self.tree.ancestors(w))
                    .collect();
                nodes.sort_unstable();
                nodes.dedup();
                Self::add_presence(&self.level_index, nodes.into_iter(), &mut acc);
            }
            Scoring::L1 => self.add_l1(query, &mut acc),
        }
        let mut ranked: Vec<PlaceScore> = self
            .places
            .iter()
            .zip(acc)
            .map(|(place, score)| PlaceScore {
                place: place.clone(),
                score,
            })
            .collect();
        rank(&mut ranked);
        ranked
    }

    /// The (word, count) pairs of `query` with count > 0 whose word is a leaf.
    fn query_leaves<'q>(&'q self, query: &'q WordCounts) -> impl Iterator<Item = (u32, u32)> + 'q {
        query
            .iter()
            .filter(|(w, n)| **n > 0 && self.tree.is_leaf(**w))
            .map(|(&w, &n)| (w, n))
    }

    fn add_presence(index: &[Vec<Posting>], words: impl Iterator<Item = u32>, acc: &mut [f64]) {
        for w in words {
            for p in &index[w as usize] {
                acc[p.place as usize] += p.weight;
            }
        }
    }

    /// `Σ_i min(a_i, b_i)` of the L1-normalised query and place vectors, which equals
    /// `1 − ½‖a − b‖₁` for non-negative vectors of unit L1 norm.
    fn add_l1(&self, query: &WordCounts, acc: &mut [f64]) {
        let total: f64 = self.query_leaves(query).map(|(_, n)| f64::from(n)).sum();
        let q: Vec<(u32, f64)> = self
            .query_leaves(query)
            .map(|(w, n)| (w, f64::from(n) / total * self.leaf_idf[w as usize]))
            .filter(|&(_, v)| v > 0.0)
            .collect();
        let norm: f64 = q.iter().map(|&(_, v)| v).sum();
        if norm <= 0.0 {
            return;
        }
        for (w, v) in q {
            let a = v / norm;
            for p in &self.leaf_index[w as usize] {
                acc[p.place as usize] += a.min(p.weight / self.leaf_norms[p.place as usize]);
            }
        }
    }
}

impl PlaceModel {
    /// Place ids in index order (sorted).
    pub fn places(&self) -> &[String] {
        &self.places
    }

    /// The parent map the model was built on.
    pub fn tree(&self) -> &WordTree {
        &self.tree
    }

    /// The training samples as kept (zero counts dropped), in input order.
    pub fn samples(&self) -> impl Iterator<Item = (&str, &WordCounts)> {
        self.samples
            .iter()
            .map(|(p, c)| (self.places[*p as usize].as_str(), c))
    }

    /// The summed leaf document of `place`: word → count.
    pub fn document(&self, place: &str) -> Option<&BTreeMap<u32, u64>> {
        self.place_index(place).map(|p| &self.docs[p])
    }

    /// Leaf-level `idf(word)`, 0 for a word in no place (or out of range).
    #[cfg(test)]
    pub(crate) fn idf(&self, word: u32) -> f64 {
        self.leaf_idf.get(word as usize).copied().unwrap_or(0.0)
    }

    /// Leaf-level weight `w(word, place)`, 0 if absent.
    pub fn weight(&self, place: &str, word: u32) -> f64 {
        Self::lookup(&self.leaf_index, self.place_index(place), word)
    }

    /// Per-level weight of node `word` (level ≥ 1) in `place` as used by
    /// [`Scoring::Hierarchical`], 0 if absent.
    #[cfg(test)]
    pub(crate) fn level_weight(&self, place: &str, word: u32) -> f64 {
        Self::lookup(&self.level_index, self.place_index(place), word)
    }

    fn place_index(&self, place: &str) -> Option<usize> {
        self.places.binary_search_by(|p| p.as_str().cmp(place)).ok()
    }

    fn lookup(index: &[Vec<Posting>], place: Option<usize>, word: u32) -> f64 {
        let (Some(place), Some(postings)) = (place, index.get(word as usize)) else {
            return 0.0;
        };
        postings
            .iter()
            .find(|p| p.place as usize == place)
            .map_or(0.0, |p| p.weight)
    }

    /// Counts and the top-weighted leaf words of every place.
    pub fn stats(&self) -> ModelStats {
        let distinct: BTreeSet<u32> = self.docs.iter().flat_map(|d| d.keys().copied()).collect();
        let per_place = (0..self.places.len())
            .map(|p| self.place_stats(p))
            .collect();
        ModelStats {
            places: self.places.len(),
            samples: self.samples.len(),
            distinct_words: distinct.len(),
            per_place,
        }
    }

    fn place_stats(&self, p: usize) -> PlaceStats {
        let own: Vec<&WordCounts> = self
            .samples
            .iter()
            .filter(|(q, _)| *q as usize == p)
            .map(|(_, c)| c)
            .collect();
        let words: usize = own.iter().map(|c| c.len()).sum();
        let doc = &self.docs[p];
        let mut top: Vec<(u32, f64)> = self.leaf_index_of(p).collect();
        top.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        top.truncate(TOP_WORDS);
        PlaceStats {
            place: self.places[p].clone(),
            samples: own.len(),
            total_count: doc.values().sum(),
            distinct_words: doc.len(),
            mean_words_per_sample: words as f64 / own.len().max(1) as f64,
            top_words: top,
        }
    }

    /// (word, weight) of the leaf postings of place `p`.
    fn leaf_index_of(&self, p: usize) -> impl Iterator<Item = (u32, f64)> + '_ {
        self.docs[p].keys().filter_map(move |&w| {
            let found = self.leaf_index[w as usize]
                .iter()
                .find(|q| q.place as usize == p);
            found.map(|q| (w, q.weight))
        })
    }
}

#[cfg(test)]
mod tests;
