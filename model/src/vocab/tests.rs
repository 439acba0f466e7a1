//! Tests of the k-means vocabulary: cluster recovery, quantisation, determinism, serde and
//! validation of broken trees.

use super::{VocabError, VocabParams, Vocabulary, train, train_flat};

/// `per` points around each centre, on a small deterministic cross pattern (±0.3).
fn clusters(centres: &[[f32; 2]], per: usize) -> Vec<Vec<f32>> {
    let offsets = [
        [0.0, 0.0],
        [0.3, 0.0],
        [-0.3, 0.0],
        [0.0, 0.3],
        [0.0, -0.3],
        [0.2, 0.2],
    ];
    centres
        .iter()
        .flat_map(|c| {
            offsets
                .iter()
                .cycle()
                .take(per)
                .map(move |o| vec![c[0] + o[0], c[1] + o[1]])
        })
        .collect()
}

fn params(branching: usize, depth: usize) -> VocabParams {
    VocabParams {
        branching,
        depth,
        seed: 7,
        ..VocabParams::default()
    }
}

const SQUARE: [[f32; 2]; 4] = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]];

#[test]
fn four_clusters_are_recovered_exactly() {
    let data = clusters(&SQUARE, 6);
    let vocab = train(&data, &params(4, 1)).unwrap();
    assert_eq!(vocab.nodes.len(), 5, "root and four leaves");
    let leaves: Vec<u32> = vocab.leaves().collect();
    assert_eq!(leaves, vec![1, 2, 3, 4]);
    // Every centre is recovered as some leaf centroid (the offsets' mean is (1/30, 1/30)).
    for c in SQUARE {
        let hit = vocab.nodes[1..].iter().any(|n| {
            (n.centroid[0] - c[0] - 1.0 / 30.0).abs() < 1e-4
                && (n.centroid[1] - c[1] - 1.0 / 30.0).abs() < 1e-4
        });
        assert!(hit, "centre {c:?} not recovered: {:?}", vocab.nodes);
    }
    // Training points of one cluster share a leaf; different clusters have different leaves.
    let words: Vec<u32> = data.iter().map(|d| vocab.quantize(d)).collect();
    for (k, chunk) in words.chunks(6).enumerate() {
        assert!(
            chunk.iter().all(|&w| w == chunk[0]),
            "cluster {k} split: {chunk:?}"
        );
    }
    let mut distinct: Vec<u32> = words.chunks(6).map(|c| c[0]).collect();
    distinct.sort_unstable();
    distinct.dedup();
    assert_eq!(distinct.len(), 4);
}

#[test]
fn two_levels_nest_sub_clusters() {
    // Two far-apart groups, each made of two nearby clusters.
    let centres = [[0.0, 0.0], [3.0, 0.0], [100.0, 0.0], [103.0, 0.0]];
    let data = clusters(&centres, 5);
    let vocab = train(&data, &params(2, 2)).unwrap();
    vocab.validate().unwrap();
    assert_eq!(vocab.leaves().count(), 4);
    let words: Vec<u32> = data.iter().map(|d| vocab.quantize(d)).collect();
    let leaf = |k: usize| words[k * 5];
    for k in 0..4 {
        assert!(words[k * 5..k * 5 + 5].iter().all(|&w| w == leaf(k)));
        assert!(vocab.is_leaf(leaf(k)));
        assert_eq!(vocab.nodes[leaf(k) as usize].level, 2);
        assert_eq!(
            vocab.ancestors(leaf(k)).count(),
            2,
            "leaf and its level-1 parent"
        );
    }
    let parent = |k: usize| vocab.nodes[leaf(k) as usize].parent;
    assert_eq!(parent(0), parent(1));
    assert_eq!(parent(2), parent(3));
    assert_ne!(parent(0), parent(2));
    assert_ne!(leaf(0), leaf(1));
}

#[test]
fn small_clusters_become_leaves_early() {
    let data = clusters(&SQUARE, 3);
    let vocab = train(&data, &params(4, 3)).unwrap();
    vocab.validate().unwrap();
    assert_eq!(
        vocab.nodes.len(),
        5,
        "3 descriptors < branching 4: level-1 nodes stay leaves"
    );
    assert!(vocab.leaves().all(|w| vocab.nodes[w as usize].level == 1));
}

#[test]
fn ancestors_exclude_the_root() {
    let vocab = train(&clusters(&SQUARE, 6), &params(2, 2)).unwrap();
    let leaf = vocab.leaves().next().unwrap();
    let chain: Vec<u32> = vocab.ancestors(leaf).collect();
    assert_eq!(chain[0], leaf);
    assert_eq!(vocab.nodes[*chain.last().unwrap() as usize].parent, Some(0));
    assert_eq!(vocab.ancestors(0).count(), 0);
    assert_eq!(vocab.ancestors(10_000).count(), 0);
}

#[test]
fn training_is_deterministic_with_a_seed() {
    let data: Vec<Vec<f32>> = (0..200)
        .map(|i| vec![(i * 37 % 101) as f32, (i * 53 % 89) as f32])
        .collect();
    let a = train(&data, &params(3, 3)).unwrap();
    let b = train(&data, &params(3, 3)).unwrap();
    assert_eq!(a, b);
    assert!(a.id.starts_with("kmt-3x3-2d-"), "{}", a.id);
    let flat: Vec<f32> = data.concat();
    assert_eq!(train_flat(&flat, 2, &params(3, 3)).unwrap(), a);
    let other = train(&data[1..], &params(3, 3)).unwrap();
    assert_ne!(other.id, a.id);
}

#[test]
fn serde_round_trip() {
    let vocab = train(&clusters(&SQUARE, 6), &params(2, 2)).unwrap();
    let json = serde_json::to_string(&vocab).unwrap();
    assert!(json.contains("\"centroid\"") && json.contains("\"parent\":null"));
    assert_eq!(Vocabulary::from_json(&json).unwrap(), vocab);
}

fn field_of(err: VocabError) -> String {
    match err {
        VocabError::OutOfRange { field, .. }
        | VocabError::DimMismatch { field, .. }
        | VocabError::NonFinite { field }
        | VocabError::TooFewDescriptors { field, .. }
        | VocabError::Invalid { field, .. } => field,
    }
}

#[test]
fn training_input_errors_name_the_field() {
    let good = clusters(&SQUARE, 3);
    let mut ragged = good.clone();
    ragged[2].push(1.0);
    assert_eq!(
        field_of(train(&ragged, &params(2, 2)).unwrap_err()),
        "descriptors[2]"
    );
    let mut nan = good.clone();
    nan[1][0] = f32::NAN;
    assert_eq!(
        field_of(train(&nan, &params(2, 2)).unwrap_err()),
        "descriptors[1][0]"
    );
    let few = VocabParams {
        min_descriptors: 100,
        ..params(2, 2)
    };
    let err = train(&good, &few).unwrap_err();
    assert_eq!(
        err,
        VocabError::TooFewDescriptors {
            field: "descriptors".into(),
            needed: 100,
            found: 12
        }
    );
    for (b, d, field) in [
        (1, 2, "params.branching"),
        (65, 2, "params.branching"),
        (2, 0, "params.depth"),
        (2, 7, "params.depth"),
    ] {
        assert_eq!(field_of(train(&good, &params(b, d)).unwrap_err()), field);
    }
    assert!(
        train(&good, &params(64, 6)).is_err(),
        "12 descriptors < branching 64"
    );
    assert_eq!(
        field_of(train_flat(&[1.0, 2.0, 3.0], 2, &params(2, 1)).unwrap_err()),
        "descriptors"
    );
}

#[test]
fn try_quantize_checks_the_descriptor() {
    let vocab = train(&clusters(&SQUARE, 6), &params(4, 1)).unwrap();
    assert_eq!(
        field_of(vocab.try_quantize(&[1.0]).unwrap_err()),
        "descriptor"
    );
    assert_eq!(
        field_of(vocab.try_quantize(&[1.0, f32::INFINITY]).unwrap_err()),
        "descriptor[1]"
    );
    assert_eq!(
        vocab.try_quantize(&[9.0, 9.5]).unwrap(),
        vocab.quantize(&[10.0, 10.0])
    );
}

fn broken(edit: impl Fn(&mut Vocabulary)) -> String {
    let mut vocab = train(&clusters(&SQUARE, 6), &params(2, 2)).unwrap();
    vocab.validate().unwrap();
    edit(&mut vocab);
    field_of(vocab.validate().unwrap_err())
}

#[test]
fn validate_rejects_broken_trees_naming_the_field() {
    assert_eq!(
        broken(|v| v.nodes[0].children[1] = 99),
        "vocabulary.nodes[0].children[1]"
    );
    assert_eq!(
        broken(|v| v.nodes[0].children[1] = 0),
        "vocabulary.nodes[0].children[1]"
    );
    assert_eq!(
        broken(|v| v.nodes[0].children[1] = v.nodes[0].children[0]),
        "vocabulary.nodes[0].children[1]"
    );
    assert_eq!(
        broken(|v| v.nodes[3].parent = Some(2)),
        "vocabulary.nodes[1].children[0]"
    );
    assert_eq!(
        broken(|v| v.nodes[4].level = 1),
        "vocabulary.nodes[1].children[1]"
    );
    assert_eq!(
        broken(|v| v.nodes[5].centroid.pop().map_or((), drop)),
        "vocabulary.nodes[5].centroid"
    );
    assert_eq!(
        broken(|v| v.nodes[2].centroid[1] = f32::NAN),
        "vocabulary.nodes[2].centroid[1]"
    );
    assert_eq!(
        broken(|v| v.nodes[0].parent = Some(1)),
        "vocabulary.nodes[0]"
    );
}

mod binary;

#[test]
fn validate_rejects_bad_parents_and_headers() {
    let stray = |parent| {
        move |v: &mut Vocabulary| {
            let centroid = vec![0.0; v.dim];
            v.nodes.push(super::Node {
                centroid,
                bits: vec![],
                children: vec![],
                parent,
                level: 1,
            });
        }
    };
    assert_eq!(broken(stray(Some(77))), "vocabulary.nodes[7].parent");
    assert_eq!(broken(stray(None)), "vocabulary.nodes[7].parent");
    assert_eq!(
        broken(stray(Some(0))),
        "vocabulary.nodes[7].parent",
        "not listed by the root"
    );
    assert_eq!(
        broken(|v| v.nodes[1].children.clear()),
        "vocabulary.nodes[3].parent"
    );
    assert_eq!(
        broken(|v| v.nodes[2].children.extend([1, 1, 1])),
        "vocabulary.nodes[2].children.len()"
    );
    assert_eq!(broken(|v| v.branching = 65), "vocabulary.branching");
    assert_eq!(broken(|v| v.depth = 0), "vocabulary.depth");
    assert_eq!(broken(|v| v.dim = 0), "vocabulary.dim");
    assert_eq!(broken(|v| v.id.clear()), "vocabulary.id");
    assert_eq!(broken(|v| v.nodes.clear()), "vocabulary.nodes.len()");
    let err = Vocabulary::from_json("{\"id\": 3}").unwrap_err();
    assert_eq!(field_of(err), "vocabulary");
}
