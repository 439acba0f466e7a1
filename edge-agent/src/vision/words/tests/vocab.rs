//! Tests of the edge's use of the vocabulary: its dimension check, JSON, quantization and word
//! counts. The tree's own rules are tested with it in `asterism-model`.

use super::textured_patch;
use crate::vision::words::*;
use asterism_model::vocab::{VocabParams, train};
use proptest::prelude::*;
use proptest::test_runner::{Config as ProptestConfig, RngSeed};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Trains a vocabulary on descriptors, as the server does.
fn train_on(
    points: &[[f32; DESCRIPTOR_DIM]],
    branching: usize,
    depth: usize,
    seed: u64,
) -> Vocabulary {
    let descriptors: Vec<Vec<f32>> = points.iter().map(|p| p.to_vec()).collect();
    let params = VocabParams {
        branching,
        depth,
        seed,
        ..VocabParams::default()
    };
    train(&descriptors, &params).unwrap()
}

/// Three well-separated groups of three tight clusters each, in descriptor space.
fn clustered_points(seed: u64) -> Vec<[f32; DESCRIPTOR_DIM]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut points = Vec::new();
    for group in 0..3 {
        for sub in 0..3 {
            for _ in 0..20 {
                let mut p = [0.0f32; DESCRIPTOR_DIM];
                for v in p.iter_mut() {
                    *v = 0.1 + rng.random_range(-0.01..0.01f32);
                }
                p[group] += 0.8;
                p[10 + sub] += 0.15;
                points.push(p);
            }
        }
    }
    points
}

fn trained() -> Vocabulary {
    let v = train_on(&clustered_points(11), 3, 2, 5);
    check_vocabulary(&v).unwrap();
    v
}

#[test]
fn a_vocabulary_of_another_dimension_is_refused_by_name() {
    let points: Vec<Vec<f32>> = (0..20).map(|i| vec![i as f32, 0.0]).collect();
    let other = train(&points, &VocabParams::default()).unwrap();
    match check_vocabulary(&other) {
        Err(WordsError::Vocabulary { field, .. }) => assert_eq!(field, "vocabulary.dim"),
        r => panic!("expected a vocabulary error, got {r:?}"),
    }
    let mut broken = trained();
    broken.nodes[0].children.clear();
    match check_vocabulary(&broken) {
        Err(WordsError::Vocabulary { field, .. }) => assert!(field.starts_with("vocabulary.nodes")),
        r => panic!("expected a vocabulary error, got {r:?}"),
    }
}

#[test]
fn vocabulary_json_round_trip_and_errors() {
    let v = trained();
    let text = serde_json::to_string(&v).unwrap();
    assert!(text.contains("\"parent\":null"));
    assert_eq!(load_vocabulary(&text).unwrap(), v);
    let extra = text.replacen("\"dim\"", "\"colour\":1,\"dim\"", 1);
    assert!(matches!(load_vocabulary(&extra), Err(WordsError::Json(_))));
    let hand = r#"{"id":"v","dim":24,"branching":2,"depth":1,"nodes":[
        {"centroid":[ZEROS],"children":[1,2],"parent":null,"level":0},
        {"centroid":[ZEROS],"children":[],"parent":0,"level":1},
        {"centroid":[ZEROS],"children":[],"parent":1,"level":1}]}"#
        .replace("ZEROS", &["0"; 24].join(","));
    match load_vocabulary(&hand) {
        Err(WordsError::Vocabulary { field, .. }) => {
            assert_eq!(field, "vocabulary.nodes[0].children[1]")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn quantize_of_a_leaf_centroid_returns_that_leaf() {
    let v = trained();
    let words: Vec<u32> = v.leaves().collect();
    assert!(words.len() >= 6, "{} words", words.len());
    for &w in &words {
        assert_eq!(v.quantize(&v.nodes[w as usize].centroid), w, "leaf {w}");
    }
}

#[test]
fn word_counts_cover_every_feature() {
    let mut img = Vec::new();
    for seed in 0..12 {
        img.extend(textured_patch(seed));
    }
    // 12 patches stacked vertically: a 32 × 384 frame.
    let params = WordParams {
        min_saliency: 0.0,
        ..WordParams::default()
    };
    let mut ex = FeatureExtractor::new(32, 384, params).unwrap();
    let mut features = vec![];
    ex.extract(&img, &mut features).unwrap();
    let descriptors: Vec<_> = features.iter().map(|f| f.descriptor).collect();
    let v = train_on(&descriptors, 2, 3, 1);
    check_vocabulary(&v).unwrap();
    let counts = word_counts(&v, &features);
    assert_eq!(counts.values().sum::<u32>() as usize, features.len());
    assert!(counts.keys().all(|&w| v.is_leaf(w)));
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 256,
        rng_seed: RngSeed::Fixed(0x0057_0dd5),
        ..ProptestConfig::default()
    })]

    #[test]
    fn quantize_always_returns_a_leaf(d in prop::array::uniform24(-0.5f32..1.5)) {
        thread_local! {
            static VOCAB: Vocabulary = {
                let mut rng = ChaCha8Rng::seed_from_u64(3);
                let points: Vec<[f32; DESCRIPTOR_DIM]> =
                    (0..300).map(|_| std::array::from_fn(|_| rng.random::<f32>())).collect();
                train_on(&points, 3, 4, 9)
            };
        }
        VOCAB.with(|v| {
            check_vocabulary(v).unwrap();
            prop_assert!(v.is_leaf(v.quantize(&d)));
            Ok(())
        })?;
    }
}
