//! Tests of binary vocabularies: Hamming distance by hand, k-majority cluster recovery, the
//! majority rule, determinism, the hex JSON form and validation by metric.

use super::super::{Metric, VocabParams, Vocabulary, hamming, parse_hex, train_binary};

fn params(branching: usize, depth: usize) -> VocabParams {
    VocabParams {
        branching,
        depth,
        seed: 11,
        ..VocabParams::default()
    }
}

/// `per` 32-byte descriptors around each of `centres` (a byte pattern), each with one or two bits
/// flipped at positions that depend on its index.
fn noisy(centres: &[u8], per: usize) -> Vec<u8> {
    let mut out = Vec::new();
    for &c in centres {
        for k in 0..per {
            let mut d = [c; 32];
            d[k % 32] ^= 1 << (k % 8);
            if k % 3 == 0 {
                d[(k * 7 + 3) % 32] ^= 0x10;
            }
            out.extend_from_slice(&d);
        }
    }
    out
}

#[test]
fn hamming_by_hand() {
    assert_eq!(hamming(&[0b1011_0000], &[0b0011_0001]), 2);
    assert_eq!(hamming(&[0xff; 32], &[0x00; 32]), 256);
    // 9 bytes: one u64 word and a tail byte.
    let mut a = [0u8; 9];
    a[0] = 1;
    a[8] = 0x81;
    assert_eq!(hamming(&a, &[0u8; 9]), 3);
}

#[test]
fn four_bit_patterns_are_separated_and_their_members_share_a_leaf() {
    let centres = [0x00, 0xff, 0x0f, 0xaa];
    let data = noisy(&centres, 8);
    let vocab = train_binary(&data, 32, &params(4, 1)).unwrap();
    assert_eq!(vocab.metric, Metric::Hamming);
    assert_eq!(vocab.dim, 256);
    assert_eq!(vocab.nodes.len(), 5, "root and four leaves");
    assert!(vocab.id.starts_with("kmaj-4x1-256b-"), "{}", vocab.id);
    // The majority of each cluster is its clean pattern: flips are never in most members.
    for c in centres {
        assert!(
            vocab.nodes[1..].iter().any(|n| n.bits == vec![c; 32]),
            "centre {c:#04x} not recovered"
        );
    }
    let words: Vec<u32> = data.chunks(32).map(|d| vocab.quantize_bits(d)).collect();
    for chunk in words.chunks(8) {
        assert!(
            chunk.iter().all(|&w| w == chunk[0]),
            "cluster split: {chunk:?}"
        );
    }
    let mut distinct: Vec<u32> = words.chunks(8).map(|c| c[0]).collect();
    distinct.dedup();
    assert_eq!(distinct.len(), 4);
    vocab.validate().unwrap();
}

#[test]
fn the_majority_clears_ties_and_sets_bits_most_members_have() {
    // Three members: bit 0 in all, bit 1 in two, bit 2 in one; with two members a 1–1 tie.
    let data = [0b111u8, 0b011, 0b001, 0b000];
    let vocab = train_binary(&data, 1, &params(2, 1)).unwrap();
    // Root: bit 0 in 3 of 4 (set), bit 1 in 2 of 4 (tie: clear), bit 2 in 1 of 4 (clear).
    assert_eq!(vocab.nodes[0].bits, vec![0b001]);
}

#[test]
fn training_is_deterministic_and_survives_json() {
    let data = noisy(&[0x00, 0xff, 0x33, 0xcc, 0x5a, 0xa5], 12);
    let a = train_binary(&data, 32, &params(3, 2)).unwrap();
    let b = train_binary(&data, 32, &params(3, 2)).unwrap();
    assert_eq!(a, b);
    let json = serde_json::to_string(&a).unwrap();
    assert!(json.contains("\"metric\":\"hamming\"") && !json.contains("centroid"));
    let back = Vocabulary::from_json(&json).unwrap();
    assert_eq!(back, a);
    for d in data.chunks(32) {
        assert_eq!(back.quantize_bits(d), a.quantize_bits(d));
    }
}

#[test]
fn validation_follows_the_metric() {
    let data = noisy(&[0x00, 0xff], 6);
    let vocab = train_binary(&data, 32, &params(2, 1)).unwrap();
    let field = |f: fn(&mut Vocabulary)| {
        let mut v = vocab.clone();
        f(&mut v);
        v.validate().unwrap_err().field().to_string()
    };
    assert_eq!(
        field(|v| v.nodes[1].bits.pop().map(drop).unwrap_or(())),
        "vocabulary.nodes[1].bits"
    );
    assert_eq!(
        field(|v| v.nodes[2].centroid = vec![0.0; 256]),
        "vocabulary.nodes[2].centroid"
    );
    assert_eq!(field(|v| v.dim = 250), "vocabulary.dim");
    assert_eq!(
        field(|v| v.metric = Metric::L2),
        "vocabulary.nodes[0].centroid"
    );
    let bad = serde_json::to_string(&vocab)
        .unwrap()
        .replacen("\"bits\":\"", "\"bits\":\"zz", 1);
    assert!(
        Vocabulary::from_json(&bad)
            .unwrap_err()
            .to_string()
            .contains("hex")
    );
}

#[test]
fn hex_parsing_names_the_problem() {
    assert_eq!(parse_hex("00ffA5").unwrap(), vec![0x00, 0xff, 0xa5]);
    assert!(parse_hex("abc").unwrap_err().contains("3 hex digits"));
    assert!(parse_hex("0g").unwrap_err().contains("`0g` at 0"));
    assert!(parse_hex("é0").unwrap_err().contains("non-ASCII"));
}

#[test]
fn training_refuses_bad_input_by_field() {
    let err = train_binary(&[0u8; 33], 32, &params(2, 1)).unwrap_err();
    assert_eq!(err.field(), "descriptors");
    let err = train_binary(&[0u8; 32], 32, &params(2, 1)).unwrap_err();
    assert_eq!(
        err.field(),
        "descriptors",
        "one descriptor for two branches"
    );
    let err = train_binary(&[], 0, &params(2, 1)).unwrap_err();
    assert_eq!(err.field(), "dim");
}
