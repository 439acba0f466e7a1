//! Tests of the vocabulary: validation errors, JSON, quantization and word counts.

use super::super::words::*;
use super::textured_patch;
use proptest::prelude::*;
use proptest::test_runner::{Config as ProptestConfig, RngSeed};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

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
    let v = train_vocabulary("test", &clustered_points(11), 3, 2, 5);
    v.validate().unwrap();
    v
}

fn vocab_error(v: &Vocabulary) -> String {
    match v.validate() {
        Err(WordsError::Vocabulary { field, .. }) => field,
        other => panic!("expected a vocabulary error, got {other:?}"),
    }
}

#[test]
fn vocabulary_validation_names_the_field() {
    let good = trained();
    let with = |f: &dyn Fn(&mut Vocabulary)| {
        let mut v = good.clone();
        f(&mut v);
        vocab_error(&v)
    };
    assert_eq!(with(&|v| v.dim = 23), "dim");
    assert_eq!(with(&|v| v.branching = 1), "branching");
    assert_eq!(with(&|v| v.depth = 0), "depth");
    assert_eq!(with(&|v| v.nodes.clear()), "nodes");
    assert_eq!(with(&|v| v.nodes[0].parent = Some(1)), "nodes[0].parent");
    assert_eq!(with(&|v| v.nodes[0].children.clear()), "nodes[0].children");
    assert_eq!(
        with(&|v| v.nodes[2].centroid.pop().map_or((), drop)),
        "nodes[2].centroid"
    );
    assert_eq!(
        with(&|v| v.nodes[2].centroid[0] = f32::NAN),
        "nodes[2].centroid"
    );
    assert_eq!(
        with(&|v| v.nodes[0].children[1] = 9999),
        "nodes[0].children[1]"
    );
    assert_eq!(
        with(&|v| v.nodes[0].children[1] = 0),
        "nodes[0].children[1]"
    );
    assert_eq!(
        with(&|v| v.nodes[0].children[1] = v.nodes[0].children[0]),
        "nodes[0].children[1]"
    );
    assert_eq!(with(&|v| v.nodes[0].children.push(5)), "nodes[0].children");
    let leaf = good.words()[0] as usize;
    let parent = good.nodes[leaf].parent.unwrap() as usize;
    let pos = good.nodes[parent]
        .children
        .iter()
        .position(|&c| c as usize == leaf)
        .unwrap();
    // A wrong level is caught at the parent's child list, which comes first.
    assert_eq!(
        with(&|v| v.nodes[leaf].level = 9),
        format!("nodes[{parent}].children[{pos}]")
    );
    let first_deep = good.nodes.iter().position(|n| n.level > 1).unwrap();
    assert_eq!(with(&|v| v.depth = 1), format!("nodes[{first_deep}].level"));
    // A stray node that no parent lists.
    let stray = |v: &mut Vocabulary| {
        let mut n = v.nodes[leaf].clone();
        n.parent = Some(0);
        v.nodes.push(n);
    };
    assert_eq!(with(&stray), format!("nodes[{}].parent", good.nodes.len()));
}

#[test]
fn vocabulary_json_round_trip_and_errors() {
    let v = trained();
    let text = serde_json::to_string(&v).unwrap();
    assert!(text.contains("\"parent\":null"));
    assert_eq!(Vocabulary::from_json(&text).unwrap(), v);
    let extra = text.replacen("\"dim\"", "\"colour\":1,\"dim\"", 1);
    assert!(matches!(
        Vocabulary::from_json(&extra),
        Err(WordsError::Json(_))
    ));
    let hand = r#"{"id":"v","dim":24,"branching":2,"depth":1,"nodes":[
        {"centroid":[ZEROS],"children":[1,2],"parent":null,"level":0},
        {"centroid":[ZEROS],"children":[],"parent":0,"level":1},
        {"centroid":[ZEROS],"children":[],"parent":1,"level":1}]}"#
        .replace("ZEROS", &["0"; 24].join(","));
    match Vocabulary::from_json(&hand) {
        Err(WordsError::Vocabulary { field, .. }) => assert_eq!(field, "nodes[0].children[1]"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn quantize_of_a_leaf_centroid_returns_that_leaf() {
    let v = trained();
    let words = v.words();
    assert!(words.len() >= 6, "{} words", words.len());
    for &w in &words {
        let c: [f32; DESCRIPTOR_DIM] = v.nodes[w as usize].centroid.clone().try_into().unwrap();
        assert_eq!(v.quantize(&c), w, "leaf {w}");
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
    let v = train_vocabulary("frame", &descriptors, 2, 3, 1);
    v.validate().unwrap();
    let counts = v.word_counts(&features);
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
                train_vocabulary("random", &points, 3, 4, 9)
            };
        }
        VOCAB.with(|v| {
            v.validate().unwrap();
            prop_assert!(v.is_leaf(v.quantize(&d)));
            Ok(())
        })?;
    }
}
