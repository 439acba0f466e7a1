//! Tests of the decisions: threshold calibration (hand-computed) and every rule of the
//! recognizer's short-term memory on hand-made sequences.

use crate::places::PlacesError;
use crate::places::decide::{
    Adjacency, CalibrationParams, DecisionStatus, Recognizer, RecognizerParams, Threshold,
};
use crate::places::tfidf::{PlaceModel, PlaceScore, Sample};
use crate::places::tree::WordTree;
use DecisionStatus::{Known, ProbableNewPlace, Unknown};

fn sample(place: &str, pairs: &[(u32, u32)]) -> Sample {
    (place.to_owned(), pairs.iter().copied().collect())
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

/// Leaves 1..=3 of a flat tree. A = {1:2,3:1} + {1:1,3:2} = {1:3,3:3}, B = {2:2} + {1:1,2:1} =
/// {1:1,2:3}. idf: w1 = 0, w2 = w3 = ln 2. Full model: w(3,A) = 3/6·ln2, w(2,B) = 3/4·ln2.
fn two_rooms() -> (PlaceModel, Vec<Sample>) {
    let samples = vec![
        sample("A", &[(1, 2), (3, 1)]),
        sample("A", &[(1, 1), (3, 2)]),
        sample("B", &[(2, 2)]),
        sample("B", &[(1, 1), (2, 1)]),
    ];
    let tree = WordTree::from_parents(&[None, Some(0), Some(0), Some(0)]).unwrap();
    (PlaceModel::build(&tree, &samples).unwrap(), samples)
}

#[test]
fn calibration_takes_a_fraction_of_the_lowest_correct_best_score() {
    let (model, samples) = two_rooms();
    let ln2 = 2f64.ln();
    // Scored against the full model: A's samples score ln2/2, B's 3/4·ln2; lowest ln2/2.
    let t = Threshold::calibrate(&model, &samples, &CalibrationParams::default()).unwrap();
    assert!(close(t.value, 0.5 * ln2 / 2.0), "{t:?}");
    let quarter = CalibrationParams {
        fraction: 0.25,
        ..CalibrationParams::default()
    };
    assert!(close(
        Threshold::calibrate(&model, &samples, &quarter)
            .unwrap()
            .value,
        0.25 * ln2 / 2.0
    ));
    // Leave one out: without A's 2nd sample A = {1:2,3:1}, w(3,A) = ln2/3, which the 2nd sample
    // scores; the others score 2/3·ln2 (A), ln2/2 and ln2 (B). Lowest ln2/3 → threshold ln2/6.
    let loo = CalibrationParams {
        leave_one_out: true,
        ..CalibrationParams::default()
    };
    assert!(close(
        Threshold::calibrate(&model, &samples, &loo).unwrap().value,
        ln2 / 6.0
    ));
}

#[test]
fn calibration_errors_name_the_field() {
    let (model, samples) = two_rooms();
    let field = |r: Result<Threshold, PlacesError>| match r.unwrap_err() {
        PlacesError::Invalid { field, .. } | PlacesError::TooLarge { field, .. } => field,
    };
    for fraction in [0.0, 1.5, f64::NAN] {
        let p = CalibrationParams {
            fraction,
            ..CalibrationParams::default()
        };
        assert_eq!(
            field(Threshold::calibrate(&model, &samples, &p)),
            "params.fraction"
        );
    }
    let p = CalibrationParams::default();
    assert_eq!(field(Threshold::calibrate(&model, &[], &p)), "samples");
    // Only w1 (weight 0 everywhere): a zero-score tie is not a correct recognition.
    assert_eq!(
        field(Threshold::calibrate(&model, &[sample("A", &[(1, 5)])], &p)),
        "samples"
    );
    // B's word scored as A: wrong place.
    assert_eq!(
        field(Threshold::calibrate(&model, &[sample("A", &[(2, 5)])], &p)),
        "samples"
    );
}

/// Scores with `best` at `score`, every other listed place at 0.1 (given in reverse order).
fn scores(best: &str, score: f64) -> Vec<PlaceScore> {
    let mut v: Vec<PlaceScore> = ["A", "B", "C", "D"]
        .iter()
        .map(|&p| PlaceScore {
            place: p.into(),
            score: if p == best { score } else { 0.1 },
        })
        .collect();
    v.reverse();
    v
}

/// A–B–C in a corridor, D on its own.
fn recognizer(memory: usize, confirmations: usize) -> Recognizer {
    let adjacency = Adjacency::new([("A", "B"), ("C", "B")]);
    Recognizer::new(
        adjacency,
        RecognizerParams {
            memory,
            confirmations,
            sequence_frames: 1,
        },
    )
    .unwrap()
}

/// Runs a sequence of best places (score 1, or 0.2 for "low") and returns (status, current).
fn run(r: &mut Recognizer, seq: &[&str]) -> Vec<(DecisionStatus, Option<String>)> {
    let t = Threshold::fixed(0.5);
    seq.iter()
        .map(|&p| {
            let d = if p == "low" {
                r.decide(&scores("A", 0.2), &t)
            } else {
                r.decide(&scores(p, 1.0), &t)
            };
            (d.status, d.current)
        })
        .collect()
}

fn cur(p: &str) -> Option<String> {
    Some(p.to_owned())
}

#[test]
fn best_and_runner_up_are_reported() {
    let mut r = recognizer(5, 3);
    let d = r.decide(&scores("C", 0.9), &Threshold::fixed(0.5));
    assert_eq!(d.best, Some(("C".into(), 0.9)));
    assert_eq!(
        d.runner_up,
        Some(("A".into(), 0.1)),
        "ties by id, input order ignored"
    );
    assert_eq!(
        (d.status, d.current),
        (Known, cur("C")),
        "first decision is believed"
    );
    let nan = vec![
        PlaceScore {
            place: "A".into(),
            score: f64::NAN,
        },
        PlaceScore {
            place: "B".into(),
            score: 0.7,
        },
    ];
    assert_eq!(
        r.decide(&nan, &Threshold::fixed(0.5)).best,
        Some(("B".into(), 0.7)),
        "NaN ranks lowest"
    );
}

#[test]
fn below_threshold_or_no_scores_is_unknown() {
    let mut r = recognizer(5, 3);
    assert_eq!(run(&mut r, &["low"]), [(Unknown, None)]);
    let d = r.decide(&[], &Threshold::fixed(0.0));
    assert_eq!((d.best, d.runner_up, d.status), (None, None, Unknown));
    assert_eq!(
        run(&mut r, &["B", "low"]),
        [(Known, cur("B")), (Unknown, cur("B"))],
        "memory unchanged"
    );
}

#[test]
fn adjacent_moves_are_known_and_the_majority_is_current() {
    let mut r = recognizer(5, 3);
    let got = run(&mut r, &["A", "A", "B", "B", "B", "C"]);
    let want = [
        (Known, cur("A")),
        (Known, cur("A")),
        (Known, cur("A")), // B is adjacent; [A, A, B]: A has the majority
        (Known, cur("B")), // [A, A, B, B]: a 2–2 tie goes to the most recently accepted place
        (Known, cur("B")), // [A, A, B, B, B]
        (Known, cur("B")), // C is adjacent to the current place B; [A, B, B, B, C]
    ];
    assert_eq!(got, want);
}

#[test]
fn memory_keeps_only_the_last_n_decisions() {
    let mut r = recognizer(2, 3);
    // [A, B] tie → B; then [B, A] tie → A: with memory 2 the older A's are gone.
    assert_eq!(
        run(&mut r, &["A", "A", "A", "B", "A"]).last(),
        Some(&(Known, cur("A")))
    );
    let mut r = recognizer(2, 3);
    assert_eq!(
        run(&mut r, &["A", "A", "A", "B", "B"]).last(),
        Some(&(Known, cur("B")))
    );
}

#[test]
fn a_non_adjacent_jump_is_a_probable_new_place_until_confirmed() {
    let mut r = recognizer(5, 3);
    let got = run(&mut r, &["A", "A", "D", "D", "D", "A"]);
    assert_eq!(
        got,
        [
            (Known, cur("A")),
            (Known, cur("A")),
            (ProbableNewPlace, cur("A")), // not believed: A stays
            (ProbableNewPlace, cur("A")),
            (Known, cur("D")), // third repeat: accepted, memory restarts at D
            (ProbableNewPlace, cur("D")), // A is not adjacent to D
        ]
    );
    // Jumps over the corridor (A → C) count as well.
    let mut r = recognizer(5, 3);
    assert_eq!(run(&mut r, &["A", "C"])[1], (ProbableNewPlace, cur("A")));
}

#[test]
fn an_interrupted_jump_starts_counting_again() {
    let mut r = recognizer(5, 3);
    let got: Vec<DecisionStatus> = run(
        &mut r,
        &["A", "D", "D", "A", "D", "D", "low", "D", "D", "D"],
    )
    .into_iter()
    .map(|d| d.0)
    .collect();
    use DecisionStatus::*;
    let want = [
        Known,
        ProbableNewPlace,
        ProbableNewPlace,
        Known,
        ProbableNewPlace,
        ProbableNewPlace,
        Unknown,
    ];
    assert_eq!(got[..7], want);
    assert_eq!(got[7..], [ProbableNewPlace, ProbableNewPlace, Known]);
    // With confirmations = 1 a jump is accepted at once.
    let mut r = recognizer(5, 1);
    assert_eq!(run(&mut r, &["A", "D"])[1], (Known, cur("D")));
    r.reset();
    assert_eq!(r.current(), None);
}

#[test]
fn adjacency_is_undirected_and_parameters_are_checked() {
    let mut a = Adjacency::default();
    a.edges.insert(("Z".into(), "Y".into()));
    a.add("B", "A");
    assert!(a.is_adjacent("Y", "Z") && a.is_adjacent("Z", "Y") && a.is_adjacent("A", "B"));
    assert!(!a.is_adjacent("A", "Z"));
    assert_eq!(
        a.edges.iter().next(),
        Some(&("A".to_owned(), "B".to_owned()))
    );
    let json = serde_json::to_string(&a).unwrap();
    assert_eq!(serde_json::from_str::<Adjacency>(&json).unwrap(), a);
    let err = |memory, confirmations| match Recognizer::new(
        a.clone(),
        RecognizerParams {
            memory,
            confirmations,
            sequence_frames: 1,
        },
    ) {
        Err(PlacesError::Invalid { field, .. }) => field,
        other => panic!("{other:?}"),
    };
    assert_eq!(err(0, 3), "params.memory");
    assert_eq!(err(5, 0), "params.confirmations");
    assert_eq!(err(5, 1001), "params.confirmations");
    let frames = |n| match Recognizer::new(
        a.clone(),
        RecognizerParams {
            sequence_frames: n,
            ..RecognizerParams::default()
        },
    ) {
        Err(PlacesError::Invalid { field, .. }) => field,
        other => panic!("{other:?}"),
    };
    assert_eq!(frames(0), "params.sequence_frames");
}

#[test]
fn the_sequence_overrules_a_single_frame_off_the_path() {
    // A strong three times, then a frame where D (not adjacent) edges out A: 1.0 against 0.9.
    let frames: Vec<Vec<PlaceScore>> = vec![
        vec![ps("A", 1.0), ps("D", 0.0)],
        vec![ps("A", 1.0), ps("D", 0.0)],
        vec![ps("A", 1.0), ps("D", 0.0)],
        vec![ps("A", 0.9), ps("D", 1.0)],
    ];
    let t = Threshold::fixed(0.5);
    let adjacency = Adjacency::new([("A", "B"), ("C", "B")]);
    let mut single = recognizer(5, 3);
    let mut seq = Recognizer::new(adjacency, RecognizerParams::default()).unwrap();
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for f in &frames {
        a.push(single.decide(f, &t));
        b.push(seq.decide(f, &t));
    }
    assert_eq!(a[3].status, ProbableNewPlace);
    assert_eq!(a[3].sequence, None);
    // Relative scores: A 1, 1, 1, 0.9; D 0, 0, 0, 1 → A (1 + 1 + 1 + 0.9) / 4, D 1 / 4.
    let (place, score) = b[3].sequence.clone().unwrap();
    assert_eq!(place, "A");
    assert!(close(score, 3.9 / 4.0));
    assert_eq!((b[3].status, b[3].current.as_deref()), (Known, Some("A")));
    assert_eq!(b[3].best, Some(("D".to_owned(), 1.0)));
    // Below the threshold the frame is unknown whatever the sequence says.
    let low = seq.decide(&[ps("A", 0.2)], &t);
    assert_eq!(low.status, Unknown);
}

#[test]
fn statuses_spell_as_serde_does() {
    for s in [
        DecisionStatus::Known,
        DecisionStatus::Unknown,
        DecisionStatus::ProbableNewPlace,
    ] {
        assert_eq!(serde_json::to_value(s).unwrap(), s.as_str());
    }
}

fn ps(place: &str, score: f64) -> PlaceScore {
    PlaceScore {
        place: place.into(),
        score,
    }
}
