//! Tests of the TF*IDF place models: hand-computed weights and scores, the scikit-learn
//! reference fixture, input limits, an inverted-index-versus-brute-force property test, and an
//! ignored timing test.

use std::collections::{BTreeMap, BTreeSet};

use proptest::prelude::*;
use proptest::test_runner::RngSeed;

use crate::places::PlacesError;
use crate::places::tfidf::{PlaceModel, PlaceScore, Sample, Scoring, WordCounts};
use crate::places::tree::WordTree;

fn counts(pairs: &[(u32, u32)]) -> WordCounts {
    pairs.iter().copied().collect()
}

fn sample(place: &str, pairs: &[(u32, u32)]) -> Sample {
    (place.to_owned(), counts(pairs))
}

/// Root 0 with `leaves` leaves 1..=leaves.
fn flat_tree(leaves: usize) -> WordTree {
    let parents: Vec<Option<u32>> = (0..=leaves).map(|i| (i > 0).then_some(0)).collect();
    WordTree::from_parents(&parents).unwrap()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + b.abs())
}

fn score_of(scores: &[PlaceScore], place: &str) -> f64 {
    scores
        .iter()
        .find(|s| s.place == place)
        .map(|s| s.score)
        .unwrap()
}

fn ids(scores: &[PlaceScore]) -> Vec<&str> {
    scores.iter().map(|s| s.place.as_str()).collect()
}

/// 3 places, 4 leaf words (1..=4):
/// A = {1:2, 2:1} + {1:1, 3:1} = {1:3, 2:1, 3:1}, total 5;  B = {1:1, 2:3}, total 4;
/// C = {1:2, 4:2}, total 4.
/// idf: w1 in 3 places → ln(3/3) = 0; w2 in A, B → ln(3/2) = 0.405465; w3, w4 → ln 3 = 1.098612.
/// w(2,A) = 1/5·ln1.5 = 0.081093; w(3,A) = 1/5·ln3 = 0.219722; w(2,B) = 3/4·ln1.5 = 0.304099;
/// w(4,C) = 2/4·ln3 = 0.549306; w(1,·) = 0.
fn hand_model() -> PlaceModel {
    let samples = [
        sample("A", &[(1, 2), (2, 1)]),
        sample("A", &[(1, 1), (3, 1)]),
        sample("B", &[(1, 1), (2, 3)]),
        sample("C", &[(1, 2), (4, 2)]),
    ];
    PlaceModel::build(&flat_tree(4), &samples).unwrap()
}

#[test]
fn hand_computed_weights() {
    let m = hand_model();
    let (ln15, ln3) = (1.5f64.ln(), 3f64.ln());
    assert_eq!(
        m.document("A").unwrap(),
        &BTreeMap::from([(1, 3), (2, 1), (3, 1)])
    );
    assert!(close(m.idf(1), 0.0) && close(m.idf(2), ln15) && close(m.idf(3), ln3));
    assert!(close(m.weight("A", 2), ln15 / 5.0) && close(m.weight("A", 3), ln3 / 5.0));
    assert!(close(m.weight("B", 2), 0.75 * ln15) && close(m.weight("C", 4), 0.5 * ln3));
    assert_eq!(m.weight("A", 1), 0.0);
    assert_eq!(m.weight("B", 3), 0.0);
}

#[test]
fn hand_computed_leaf_scores() {
    let m = hand_model();
    // Presence only: {2:1, 3:5} → A = 0.081093 + 0.219722 = 0.300815, B = 0.304099, C = 0.
    let s = m.score(&counts(&[(2, 1), (3, 5)]), Scoring::Leaf);
    assert_eq!(ids(&s), ["B", "A", "C"]);
    assert!(close(s[0].score, 0.75 * 1.5f64.ln()));
    assert!(close(s[1].score, (1.5f64.ln() + 3f64.ln()) / 5.0));
    assert_eq!(s[2].score, 0.0);
    // Only the word in every place: all zero, ties by id.
    let z = m.score(&counts(&[(1, 9)]), Scoring::Leaf);
    assert_eq!(ids(&z), ["A", "B", "C"]);
    assert!(z.iter().all(|p| p.score == 0.0));
    // Unknown and non-leaf words are ignored.
    assert_eq!(m.score(&counts(&[(0, 1), (77, 1)]), Scoring::Leaf), z);
}

#[test]
fn hand_computed_l1_scores() {
    let m = hand_model();
    // Query {2:1, 3:1}: v_q ∝ (ln1.5, ln3)/2; A's vector ∝ (ln1.5, ln3)/5: same proportions → 1.
    // B has only word 2: Σ min = ln1.5 / (ln1.5 + ln3) = 0.269577.  C shares nothing: 0.
    let s = m.score(&counts(&[(2, 1), (3, 1)]), Scoring::L1);
    assert_eq!(ids(&s), ["A", "B", "C"]);
    assert!(close(s[0].score, 1.0));
    assert!(close(s[1].score, 1.5f64.ln() / (1.5f64.ln() + 3f64.ln())));
    assert_eq!(s[2].score, 0.0);
}

/// Root 0; level 1: nodes 1, 2; leaves 3, 4 under 1 and 5, 6 under 2.
/// A = {3:2, 4:2}, B = {3:1, 5:3}, C = {6:4}.
/// Level 2: w(3,A) = 2/4·ln1.5, w(4,A) = 2/4·ln3, w(3,B) = 1/4·ln1.5, w(5,B) = 3/4·ln3, w(6,C) = ln3.
/// Level 1: A = {1:4}, B = {1:1, 2:3}, C = {2:4}; node 1 in A, B and node 2 in B, C → idf ln1.5;
/// w(1,A) = ln1.5, w(1,B) = 1/4·ln1.5, w(2,B) = 3/4·ln1.5, w(2,C) = ln1.5.
#[test]
fn hand_computed_hierarchical_scores() {
    let tree =
        WordTree::from_parents(&[None, Some(0), Some(0), Some(1), Some(1), Some(2), Some(2)])
            .unwrap();
    let samples = [
        sample("A", &[(3, 2), (4, 2)]),
        sample("B", &[(3, 1), (5, 3)]),
        sample("C", &[(6, 4)]),
    ];
    let m = PlaceModel::build(&tree, &samples).unwrap();
    let (ln15, ln3) = (1.5f64.ln(), 3f64.ln());
    assert!(
        close(m.level_weight("B", 2), 0.75 * ln15) && close(m.level_weight("B", 5), 0.75 * ln3)
    );
    // {4:1} touches nodes 4 and 1: A = 0.549306 + 0.405465 = 0.954771, B = 0.101366, C = 0.
    let s = m.score(&counts(&[(4, 1)]), Scoring::Hierarchical);
    assert_eq!(ids(&s), ["A", "B", "C"]);
    assert!(close(score_of(&s, "A"), 0.5 * ln3 + ln15) && close(score_of(&s, "B"), 0.25 * ln15));
    // {6:1}: C = ln3 + ln1.5 = 1.504077, B = 0.304099, A = 0.
    let s = m.score(&counts(&[(6, 1)]), Scoring::Hierarchical);
    assert_eq!(ids(&s), ["C", "B", "A"]);
    assert!(close(score_of(&s, "C"), ln3 + ln15) && close(score_of(&s, "B"), 0.75 * ln15));
    let leaf = m.score(&counts(&[(4, 1)]), Scoring::Leaf);
    assert!(close(score_of(&leaf, "A"), 0.5 * ln3) && score_of(&leaf, "B") == 0.0);
}

/// Early leaf: root 0; node 1 (level 1) with leaves 3, 4; node 2 a leaf at level 1.
/// A = {2:2, 3:2}, B = {4:1}. Level-1 totals: A 4 (nodes 1, 2), B 1; level-2 totals: A 2, B 1.
/// Hierarchical w(3,A) = 2/2·ln2 (level-2 denominator), w(1,·) = 0 (in both places);
/// leaf w(3,A) = 2/4·ln2 (leaf document denominator).
#[test]
fn early_leaves_count_only_for_their_own_levels() {
    let tree = WordTree::from_parents(&[None, Some(0), Some(0), Some(1), Some(1)]).unwrap();
    let m = PlaceModel::build(
        &tree,
        &[sample("A", &[(2, 2), (3, 2)]), sample("B", &[(4, 1)])],
    )
    .unwrap();
    let ln2 = 2f64.ln();
    assert!(close(
        score_of(&m.score(&counts(&[(3, 1)]), Scoring::Hierarchical), "A"),
        ln2
    ));
    assert!(close(
        score_of(&m.score(&counts(&[(3, 1)]), Scoring::Leaf), "A"),
        0.5 * ln2
    ));
    assert!(close(m.level_weight("A", 2), 0.5 * ln2));
}

#[test]
fn stats_report_counts_and_top_words() {
    let st = hand_model().stats();
    assert_eq!((st.places, st.samples, st.distinct_words), (3, 4, 4));
    let a = &st.per_place[0];
    assert_eq!(
        (a.place.as_str(), a.samples, a.total_count, a.distinct_words),
        ("A", 2, 5, 3)
    );
    assert!(close(a.mean_words_per_sample, 2.0));
    assert_eq!(
        a.top_words.iter().map(|t| t.0).collect::<Vec<_>>(),
        [3, 2],
        "w1 weighs 0"
    );
}

fn field_of(err: PlacesError) -> String {
    match err {
        PlacesError::Invalid { field, .. } | PlacesError::TooLarge { field, .. } => field,
    }
}

#[test]
fn input_errors_name_the_field() {
    let tree = WordTree::from_parents(&[None, Some(0), Some(1), Some(1), Some(0)]).unwrap();
    let build = |s: &[Sample]| field_of(PlaceModel::build(&tree, s).unwrap_err());
    assert_eq!(build(&[]), "samples");
    assert_eq!(
        build(&[sample("A", &[(2, 1)]), sample("B", &[(9, 1)])]),
        "samples[1].counts[9]"
    );
    assert_eq!(
        build(&[sample("A", &[(1, 1)])]),
        "samples[0].counts[1]",
        "node 1 is not a leaf"
    );
    assert_eq!(
        build(&[sample("A", &[(0, 1)])]),
        "samples[0].counts[0]",
        "the root"
    );
    assert_eq!(
        build(&[
            sample("A", &[]),
            sample("B", &[]),
            sample("C", &[(3, 1_000_001)])
        ]),
        "samples[2].counts[3]"
    );
    assert!(PlaceModel::build(&tree, &[sample("A", &[(3, 1_000_000)])]).is_ok());
    assert_eq!(build(&[sample("", &[(2, 1)])]), "samples[0].place");
    assert_eq!(
        build(&[sample(&"x".repeat(129), &[(2, 1)])]),
        "samples[0].place"
    );
    let many: Vec<Sample> = (0..10_001)
        .map(|i| sample(&format!("p{i}"), &[(2, 1)]))
        .collect();
    assert_eq!(build(&many), "samples (distinct places)");
    assert!(PlaceModel::build(&tree, &many[..10_000]).is_ok());
    let wide = flat_tree(100_001);
    let big: WordCounts = (1..=100_001).map(|w| (w, 1)).collect();
    let err = PlaceModel::build(&wide, &[("A".into(), big)]).unwrap_err();
    assert_eq!(
        err,
        PlacesError::TooLarge {
            field: "samples[0].counts".into(),
            found: 100_001,
            limit: 100_000
        }
    );
    assert_eq!(
        field_of(WordTree::from_parents(&[None, Some(2), Some(0)]).unwrap_err()),
        "parents[1]"
    );
    assert_eq!(
        field_of(WordTree::from_parents(&[Some(0)]).unwrap_err()),
        "parents[0]"
    );
}

#[derive(serde::Deserialize)]
struct FixtureSample {
    place: String,
    counts: WordCounts,
}

#[derive(serde::Deserialize)]
struct FixtureQuery {
    counts: WordCounts,
    leaf_scores: BTreeMap<String, f64>,
    l1_scores: BTreeMap<String, f64>,
}

/// Written by `tools/sklearn/tfidf_fixtures.py` (scikit-learn's TfidfVectorizer, converted).
#[derive(serde::Deserialize)]
struct Fixture {
    words: usize,
    samples: Vec<FixtureSample>,
    documents: BTreeMap<String, BTreeMap<u32, u64>>,
    idf: BTreeMap<u32, f64>,
    weights: BTreeMap<String, BTreeMap<u32, f64>>,
    queries: Vec<FixtureQuery>,
}

#[test]
fn matches_the_scikit_learn_fixture() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/src/places/tfidf/testdata/tfidf_fixtures.json"
    );
    let fx: Fixture = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let samples: Vec<Sample> = fx
        .samples
        .into_iter()
        .map(|s| (s.place, s.counts))
        .collect();
    let m = PlaceModel::build(&flat_tree(fx.words), &samples).unwrap();
    assert_eq!(
        m.places().iter().collect::<Vec<_>>(),
        fx.documents.keys().collect::<Vec<_>>()
    );
    for (place, doc) in &fx.documents {
        assert_eq!(m.document(place).unwrap(), doc, "{place}");
    }
    assert!(
        fx.idf.values().any(|&v| v == 0.0),
        "the fixture has a word in every place"
    );
    for (&w, &idf) in &fx.idf {
        assert!(close(m.idf(w), idf), "idf({w}) = {} vs {idf}", m.idf(w));
    }
    for (place, weights) in &fx.weights {
        for w in 0..=fx.words as u32 {
            let want = weights.get(&w).copied().unwrap_or(0.0);
            assert!(
                close(m.weight(place, w), want),
                "w({w}, {place}) = {} vs {want}",
                m.weight(place, w)
            );
        }
    }
    for (k, q) in fx.queries.iter().enumerate() {
        for (scoring, want) in [(Scoring::Leaf, &q.leaf_scores), (Scoring::L1, &q.l1_scores)] {
            let got = m.score(&q.counts, scoring);
            for (place, &s) in want {
                assert!(
                    close(score_of(&got, place), s),
                    "query {k} {scoring:?} {place}: {got:?} vs {s}"
                );
            }
        }
    }
}

type Vector = BTreeMap<u32, f64>;

/// The nodes a leaf counts for: itself, or with `Hierarchical` itself and its ancestors.
fn counted(tree: &WordTree, w: u32, scoring: Scoring) -> Vec<u32> {
    if scoring == Scoring::Hierarchical {
        tree.ancestors(w).collect()
    } else {
        vec![w]
    }
}

/// Paper weights from scratch: per place, summed counts, tf over the place's counts at the
/// same level, idf over places.
fn brute_weights<'s>(
    tree: &WordTree,
    samples: &'s [Sample],
    scoring: Scoring,
) -> BTreeMap<&'s str, Vector> {
    let mut docs: BTreeMap<&str, Vector> = BTreeMap::new();
    for (p, c) in samples {
        let doc = docs.entry(p.as_str()).or_default();
        for (&w, &n) in c.iter().filter(|e| *e.1 > 0) {
            counted(tree, w, scoring)
                .into_iter()
                .for_each(|a| *doc.entry(a).or_default() += f64::from(n));
        }
    }
    let level = |w: u32| {
        if scoring == Scoring::Hierarchical {
            tree.level(w).unwrap()
        } else {
            0
        }
    };
    let idf = |w: &u32| {
        (docs.len() as f64 / docs.values().filter(|d| d.contains_key(w)).count() as f64).ln()
    };
    let weigh = |doc: &Vector| -> Vector {
        let total = |l: u8| -> f64 { doc.iter().filter(|e| level(*e.0) == l).map(|e| e.1).sum() };
        doc.iter()
            .map(|(&w, &n)| (w, n / total(level(w)) * idf(&w)))
            .collect()
    };
    docs.iter().map(|(&p, doc)| (p, weigh(doc))).collect()
}

/// `1 − ½‖q/|q|₁ − p/|p|₁‖₁`, 0 if either vector is zero.
fn brute_l1(q: &Vector, p: &Vector) -> f64 {
    let (nq, np): (f64, f64) = (q.values().sum(), p.values().sum());
    if nq <= 0.0 || np <= 0.0 {
        return 0.0;
    }
    let keys: BTreeSet<u32> = q.keys().chain(p.keys()).copied().collect();
    let get = |m: &Vector, k| m.get(k).copied().unwrap_or(0.0);
    1.0 - 0.5
        * keys
            .iter()
            .map(|k| (get(q, k) / nq - get(p, k) / np).abs())
            .sum::<f64>()
}

/// Straightforward scoring over all places and words, independent of the inverted index.
fn brute_force(
    tree: &WordTree,
    samples: &[Sample],
    query: &WordCounts,
    scoring: Scoring,
) -> BTreeMap<String, f64> {
    let weights = brute_weights(tree, samples, scoring);
    let present: BTreeSet<u32> = query
        .iter()
        .filter(|(w, n)| **n > 0 && tree.is_leaf(**w))
        .flat_map(|(&w, _)| counted(tree, w, scoring))
        .collect();
    let df = |w: &u32| weights.values().filter(|d| d.contains_key(w)).count() as f64;
    let idf = |w: &u32| (weights.len() as f64 / df(w)).ln();
    let q: Vector = query
        .iter()
        .filter(|(w, n)| **n > 0 && tree.is_leaf(**w) && df(w) > 0.0)
        .map(|(&w, &n)| (w, f64::from(n) * idf(&w)))
        .collect();
    let score = |ws: &Vector| match scoring {
        Scoring::L1 => brute_l1(&q, ws),
        _ => present.iter().filter_map(|w| ws.get(w)).sum(),
    };
    weights
        .iter()
        .map(|(&place, ws)| (place.to_owned(), score(ws)))
        .collect()
}

/// Random tree (parents[i] = seed % i), samples of up to 6 places and a query over its leaves.
fn model_input() -> impl Strategy<Value = (WordTree, Vec<Sample>, WordCounts)> {
    let words = || prop::collection::vec((0u32..1000, 0u32..6), 0..12);
    (
        prop::collection::vec(0u32..1000, 1..30),
        prop::collection::vec((0u8..6, words()), 1..14),
        words(),
    )
        .prop_map(|(seeds, raw, query)| {
            let parents: Vec<Option<u32>> = std::iter::once(None)
                .chain(
                    seeds
                        .iter()
                        .enumerate()
                        .map(|(i, s)| Some(s % (i as u32 + 1))),
                )
                .collect();
            let tree = WordTree::from_parents(&parents).unwrap();
            let leaves: Vec<u32> = (0..tree.len() as u32)
                .filter(|&w| tree.is_leaf(w))
                .collect();
            let bag = |ws: &[(u32, u32)]| -> WordCounts {
                ws.iter()
                    .map(|&(w, n)| (leaves[w as usize % leaves.len()], n))
                    .collect()
            };
            let samples = raw
                .iter()
                .map(|(p, ws)| (format!("room-{p}"), bag(ws)))
                .collect();
            let query = bag(&query);
            (tree, samples, query)
        })
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 200,
        rng_seed: RngSeed::Fixed(0x9e37_79b9),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn inverted_index_equals_brute_force((tree, samples, query) in model_input()) {
        let model = PlaceModel::build(&tree, &samples).unwrap();
        for scoring in [Scoring::Leaf, Scoring::Hierarchical, Scoring::L1] {
            let got = model.score(&query, scoring);
            let want = brute_force(&tree, &samples, &query, scoring);
            prop_assert_eq!(got.len(), want.len());
            for s in &got {
                prop_assert!(close(s.score, want[&s.place]), "{:?} {}: {} vs {}", scoring, s.place, s.score, want[&s.place]);
            }
            prop_assert!(got.windows(2).all(|w| w[0].score > w[1].score || (w[0].score == w[1].score && w[0].place < w[1].place)));
        }
    }
}
