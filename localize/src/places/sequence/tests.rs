//! Tests of the sequence score: hand-computed paths on small graphs, the window, and properties
//! on seeded random frames.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::SequenceMatcher;
use crate::places::decide::Adjacency;
use crate::places::tfidf::PlaceScore;

fn frame(pairs: &[(&str, f64)]) -> Vec<PlaceScore> {
    pairs
        .iter()
        .map(|&(place, score)| PlaceScore {
            place: place.into(),
            score,
        })
        .collect()
}

fn pairs(scores: &[PlaceScore]) -> Vec<(&str, f64)> {
    scores.iter().map(|s| (s.place.as_str(), s.score)).collect()
}

fn close(got: &[PlaceScore], want: &[(&str, f64)]) {
    assert_eq!(got.len(), want.len(), "{:?}", pairs(got));
    for (g, w) in got.iter().zip(want) {
        assert!(
            g.place == w.0 && (g.score - w.1).abs() < 1e-12,
            "{:?} != {want:?}",
            pairs(got)
        );
    }
}

#[test]
fn paths_follow_the_adjacency_by_hand() {
    // a – b – c in a line. Relative scores per frame: (1, .5, 0), (0, 1, .5), (0, 0, 1).
    let mut m = SequenceMatcher::new(&Adjacency::new([("a", "b"), ("b", "c")]), 5).unwrap();
    close(
        &m.push(&frame(&[("a", 2.0), ("b", 1.0), ("c", 0.0)])),
        &[("a", 1.0), ("b", 0.5), ("c", 0.0)],
    );
    // D₂: a = 0 + max(1, .5) = 1; b = 1 + max(.5, 1, 0) = 2; c = .5 + max(0, .5) = 1; / 2.
    close(
        &m.push(&frame(&[("a", 0.0), ("b", 4.0), ("c", 2.0)])),
        &[("b", 1.0), ("a", 0.5), ("c", 0.5)],
    );
    // D₃: a = 0 + max(1, 2) = 2; b = 0 + max(2, 1, 1) = 2; c = 1 + max(1, 2) = 3; / 3.
    close(
        &m.push(&frame(&[("c", 0.25)])),
        &[("c", 1.0), ("a", 2.0 / 3.0), ("b", 2.0 / 3.0)],
    );
    assert_eq!(m.len(), 3);
}

#[test]
fn a_jump_off_the_graph_wins_after_half_the_window() {
    // x and y are not adjacent: three frames of x, then frames of y, window 4.
    let mut m = SequenceMatcher::new(&Adjacency::default(), 4).unwrap();
    for _ in 0..3 {
        m.push(&frame(&[("x", 1.0), ("y", 0.0)]));
    }
    let y = frame(&[("x", 0.0), ("y", 3.0)]);
    close(&m.push(&y), &[("x", 0.75), ("y", 0.25)]);
    // [x, x, y, y]: a tie, to the smaller id.
    close(&m.push(&y), &[("x", 0.5), ("y", 0.5)]);
    // [x, y, y, y]: the oldest x has left the window.
    close(&m.push(&y), &[("y", 0.75), ("x", 0.25)]);
    assert_eq!(m.len(), 4);
    m.reset();
    assert!(m.is_empty() && m.scores().is_empty());
}

#[test]
fn empty_frames_and_bad_windows() {
    let mut m = SequenceMatcher::new(&Adjacency::new([("a", "b")]), 2).unwrap();
    close(
        &m.push(&frame(&[("a", 0.0), ("b", f64::NAN)])),
        &[("a", 0.0), ("b", 0.0)],
    );
    close(&m.push(&frame(&[("b", 5.0)])), &[("b", 0.5), ("a", 0.0)]);
    for bad in [0, 1001] {
        assert!(SequenceMatcher::new(&Adjacency::default(), bad).is_err());
    }
}

#[test]
fn seeded_frames_keep_the_score_bounded_and_reduce_to_the_frame() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let ids: Vec<String> = (0..12).map(|i| format!("p{i:02}")).collect();
    let chain = Adjacency::new(ids.windows(2).map(|w| (w[0].as_str(), w[1].as_str())));
    let all = Adjacency::new(
        ids.iter()
            .flat_map(|a| ids.iter().map(move |b| (a.as_str(), b.as_str()))),
    );
    let mut single = SequenceMatcher::new(&chain, 1).unwrap();
    let mut path = SequenceMatcher::new(&chain, 6).unwrap();
    let mut complete = SequenceMatcher::new(&all, 6).unwrap();
    for _ in 0..200 {
        let f: Vec<PlaceScore> = ids
            .iter()
            .map(|p| PlaceScore {
                place: p.clone(),
                score: rng.random_range(0.0..3.0),
            })
            .collect();
        let top = f.iter().map(|s| s.score).fold(0.0, f64::max);
        // One frame: the frame's own ranking, relative to its best.
        let one = single.push(&f);
        for s in &one {
            let raw = f.iter().find(|r| r.place == s.place).unwrap().score;
            assert!((s.score - raw / top).abs() < 1e-12);
        }
        let seq = path.push(&f);
        assert!(seq.iter().all(|s| (0.0..=1.0 + 1e-12).contains(&s.score)));
        assert!(seq.windows(2).all(|w| w[0].score >= w[1].score));
        // Every place adjacent to every other: the earlier frames add the same to each place,
        // so the ranking is the latest frame's.
        let c = complete.push(&f);
        let order: Vec<&str> = c.iter().map(|s| s.place.as_str()).collect();
        let want: Vec<&str> = one.iter().map(|s| s.place.as_str()).collect();
        assert_eq!(order, want);
    }
}
