//! Checks that keep a survey from corrupting the map it would replace (pure: no I/O): a survey
//! given references must have found one of them, or its proposal is in the wrong frame; and a
//! proposal must not add a landmark that repeats another one's colours and shape, which is what
//! a landmark mapped twice (or an old entry left beside its new place) looks like.

use std::collections::{HashMap, HashSet};
use std::fmt;

use asterism_model::map::{self, MapDocument};

use super::group;
use crate::locate::{self, MapLandmark};

/// The ids of `references` that are not landmarks of `doc` (deleted since the survey started),
/// in the order given.
pub fn missing_references(references: &[String], doc: &MapDocument) -> Vec<String> {
    references
        .iter()
        .filter(|r| !doc.landmarks.iter().any(|l| &l.id == *r))
        .cloned()
        .collect()
}

/// The `references` a survey did not find (not in `anchored_to`), in the order given.
pub fn references_not_seen(references: &[String], anchored_to: &[String]) -> Vec<String> {
    references
        .iter()
        .filter(|r| !anchored_to.contains(r))
        .cloned()
        .collect()
}

/// Why a survey started with `references` cannot be used: it found none of them, so its
/// estimate is in its first robot's start frame instead of the map's. `None` when it found one,
/// or when it was started without references (then the start frame is what was asked for).
pub fn unanchored(references: &[String], anchored_to: &[String]) -> Option<String> {
    if references.is_empty() || !anchored_to.is_empty() {
        return None;
    }
    Some(format!(
        "none of the survey's references was found in what its robots saw: {} (a reference is \
         found when exactly one surveyed landmark has its colours and shape); the estimate would \
         be in the first robot's start frame, not the map's, so there is no proposal. Start a \
         new survey and drive where at least one reference is in view",
        quoted(references)
    ))
}

/// A landmark a proposal would add that repeats another landmark of the proposal.
#[derive(Debug, Clone, PartialEq)]
pub struct Duplicate {
    /// The added landmark (its id is not in the current map).
    pub added: String,
    /// The landmark it repeats.
    pub twin: String,
    /// True when the twin is already in the current map; false when the proposal adds it too.
    pub twin_in_map: bool,
    /// The colour signature both have: their colour names, sorted.
    pub signature: Vec<String>,
}

impl fmt::Display for Duplicate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let whose = if self.twin_in_map {
            "already in the map"
        } else {
            "also added by the proposal"
        };
        write!(
            f,
            "`{}` repeats `{}` ({whose}), colour signature [{}]",
            self.added,
            self.twin,
            self.signature.join(", ")
        )
    }
}

/// The landmarks `proposal` would add to `current` (ids not in it) that repeat another landmark
/// of the proposal — the same colour signature with every pairwise LED distance within
/// `tolerance_m`, metres, so that identification could not tell them apart but by the robot's
/// pose. One entry per added landmark (its first twin in proposal order), in proposal order.
/// Landmarks both already in `current` are not compared: a map may hold look-alikes on purpose
/// (storing it warned about them).
pub fn duplicates(
    proposal: &MapDocument,
    current: &MapDocument,
    tolerance_m: f64,
) -> Vec<Duplicate> {
    let in_map: HashSet<&str> = current.landmarks.iter().map(|l| l.id.as_str()).collect();
    let added: Vec<bool> = proposal
        .landmarks
        .iter()
        .map(|l| !in_map.contains(l.id.as_str()))
        .collect();
    let shapes = landmarks_of(proposal);
    let mut by_signature: HashMap<Vec<&str>, Vec<usize>> = HashMap::new();
    for (i, l) in proposal.landmarks.iter().enumerate() {
        by_signature.entry(map::signature(l)).or_default().push(i);
    }
    let diameters: Vec<f64> = shapes.iter().map(diameter).collect();
    let look = LookAlikes {
        shapes: &shapes,
        diameters: &diameters,
        added: &added,
        tolerance_m,
    };
    // (added, twin) pairs, each as proposal indices.
    let mut pairs: Vec<(usize, usize)> = by_signature
        .into_values()
        .filter(|m| m.len() > 1)
        .flat_map(|m| look.pairs(m))
        .collect();
    pairs.sort_unstable();
    pairs.dedup_by_key(|(dup, _)| *dup);
    pairs
        .into_iter()
        .map(|(dup, twin)| Duplicate {
            added: proposal.landmarks[dup].id.clone(),
            twin: proposal.landmarks[twin].id.clone(),
            twin_in_map: !added[twin],
            signature: map::signature(&proposal.landmarks[dup])
                .into_iter()
                .map(str::to_owned)
                .collect(),
        })
        .collect()
}

/// A proposal's landmarks, to be compared with each other.
struct LookAlikes<'a> {
    shapes: &'a [MapLandmark],
    /// Each one's [`diameter`], metres.
    diameters: &'a [f64],
    /// Whether the proposal adds it (its id is not in the current map).
    added: &'a [bool],
    tolerance_m: f64,
}

impl LookAlikes<'_> {
    /// The (added, twin) pairs among `members` (landmarks of one colour signature) that have one
    /// shape: the added one of the two, and of two added ones the later repeats the earlier.
    fn pairs(&self, mut members: Vec<usize>) -> Vec<(usize, usize)> {
        let d = self.diameters;
        members.sort_by(|&a, &b| d[a].total_cmp(&d[b]));
        let mut out = Vec::new();
        for (k, &a) in members.iter().enumerate() {
            // Look-alikes' diameters differ by at most the tolerance: the sorted list bounds the
            // search.
            let near = members[k + 1..]
                .iter()
                .take_while(|&&b| d[b] - d[a] <= self.tolerance_m);
            for &b in near {
                let (first, later) = (a.min(b), a.max(b));
                if !(self.added[first] || self.added[later])
                    || !group::same_colours_and_shape(
                        &self.shapes[a],
                        &self.shapes[b],
                        self.tolerance_m,
                    )
                {
                    continue;
                }
                out.push(if self.added[later] {
                    (later, first)
                } else {
                    (first, later)
                });
            }
        }
        out
    }
}

/// The landmarks of `doc` with colours as indices of its palette (`u16::MAX` for a colour not in
/// it, which then matches only itself).
fn landmarks_of(doc: &MapDocument) -> Vec<MapLandmark> {
    locate::map_landmarks(doc, &locate::palette_of(doc))
}

/// The largest distance between two LEDs of `l`, metres.
fn diameter(l: &MapLandmark) -> f64 {
    let mut widest: f64 = 0.0;
    for (i, a) in l.leds.iter().enumerate() {
        for b in &l.leds[i + 1..] {
            widest = widest.max((a.position - b.position).norm());
        }
    }
    widest
}

/// `a`, `b` as "`a`, `b`".
pub fn quoted(ids: &[String]) -> String {
    ids.iter()
        .map(|id| format!("`{id}`"))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use asterism_model::map::{Landmark, Led};

    /// The static lab's landmark shape: `colours` at the corner, 0.2 m along x and 0.12 m along
    /// y from (`x`, `y`), 2.8 m up; `turned` swaps x and y (the shape turned by 90° and mirrored,
    /// which keeps every distance).
    fn landmark(id: &str, colours: [&str; 3], x: f64, y: f64, turned: bool) -> Landmark {
        let offsets = [(0.0, 0.0), (0.2, 0.0), (0.0, 0.12)];
        Landmark {
            id: id.into(),
            leds: colours
                .iter()
                .zip(offsets)
                .map(|(c, (dx, dy))| {
                    let (dx, dy) = if turned { (dy, dx) } else { (dx, dy) };
                    Led {
                        colour: (*c).into(),
                        x: x + dx,
                        y: y + dy,
                        z: 2.8,
                    }
                })
                .collect(),
        }
    }

    fn doc(landmarks: Vec<Landmark>) -> MapDocument {
        MapDocument {
            id: "lab".into(),
            name: "lab".into(),
            palette: ["red", "green", "blue", "yellow"]
                .map(String::from)
                .to_vec(),
            max_led_spread_m: 0.4,
            survey_sigma_m: None,
            landmarks,
        }
    }

    #[test]
    fn an_added_copy_of_a_map_landmark_is_named_with_its_twin_and_signature() {
        let current = doc(vec![
            landmark("scl-06", ["blue", "green", "green"], 2.4, 0.6, false),
            landmark("scl-01", ["red", "red", "green"], 0.6, 0.6, false),
        ]);
        let mut proposal = current.clone();
        // The same landmark found 0.6 m from where the map has it, seen turned.
        proposal.landmarks.insert(
            0,
            landmark("survey-1", ["blue", "green", "green"], 1.8, 0.6, true),
        );
        let found = duplicates(&proposal, &current, 0.03);
        assert_eq!(
            found,
            vec![Duplicate {
                added: "survey-1".into(),
                twin: "scl-06".into(),
                twin_in_map: true,
                signature: ["blue", "green", "green"].map(String::from).to_vec(),
            }]
        );
        assert_eq!(
            found[0].to_string(),
            "`survey-1` repeats `scl-06` (already in the map), colour signature [blue, green, green]"
        );
    }

    #[test]
    fn of_two_added_look_alikes_the_later_repeats_the_earlier() {
        let current = doc(Vec::new());
        let proposal = doc(vec![
            landmark("survey-1", ["red", "green", "blue"], 0.6, 0.6, false),
            landmark("survey-2", ["yellow", "green", "blue"], 1.8, 0.6, false),
            landmark("survey-3", ["red", "green", "blue"], 3.0, 0.6, false),
        ]);
        let found = duplicates(&proposal, &current, 0.03);
        assert_eq!(found.len(), 1, "{found:?}");
        assert_eq!(
            (found[0].added.as_str(), found[0].twin.as_str()),
            ("survey-3", "survey-1")
        );
        assert!(!found[0].twin_in_map);
    }

    #[test]
    fn one_signature_in_another_shape_is_not_a_duplicate() {
        // The static lab's scl-12 and scl-14: the same colours at other corners of the shape.
        let current = doc(vec![landmark(
            "scl-12",
            ["green", "red", "blue"],
            3.0,
            1.8,
            false,
        )]);
        let mut proposal = current.clone();
        proposal.landmarks.push(landmark(
            "survey-1",
            ["blue", "red", "green"],
            3.0,
            4.2,
            false,
        ));
        assert!(duplicates(&proposal, &current, 0.03).is_empty());
    }

    #[test]
    fn a_shape_is_the_same_within_the_tolerance_and_not_beyond_it() {
        let current = doc(vec![landmark(
            "a",
            ["red", "green", "blue"],
            0.6,
            0.6,
            false,
        )]);
        for (stretch, expected) in [(0.02, 1), (0.05, 0)] {
            let mut copy = landmark("survey-1", ["red", "green", "blue"], 3.0, 3.0, false);
            copy.leds[1].x += stretch;
            let mut proposal = current.clone();
            proposal.landmarks.push(copy);
            assert_eq!(
                duplicates(&proposal, &current, 0.03).len(),
                expected,
                "stretched by {stretch} m"
            );
        }
    }

    #[test]
    fn look_alikes_the_map_already_had_are_left_alone() {
        let current = doc(vec![
            landmark("a", ["red", "green", "blue"], 0.6, 0.6, false),
            landmark("b", ["red", "green", "blue"], 3.0, 0.6, false),
        ]);
        assert!(duplicates(&current, &current, 0.03).is_empty());
    }

    #[test]
    fn a_survey_with_references_that_found_none_is_unanchored_and_names_them() {
        let refs: Vec<String> = ["scl-13", "scl-25"].map(String::from).to_vec();
        let why = unanchored(&refs, &[]).expect("unanchored");
        assert!(why.contains("`scl-13`, `scl-25`"), "{why}");
        assert_eq!(unanchored(&refs, &["scl-25".into()]), None);
        assert_eq!(
            unanchored(&[], &[]),
            None,
            "no references: the start frame was asked for"
        );
        assert_eq!(
            references_not_seen(&refs, &["scl-25".into()]),
            vec!["scl-13"]
        );
    }

    #[test]
    fn references_deleted_from_the_map_are_named() {
        let d = doc(vec![landmark(
            "scl-13",
            ["red", "green", "blue"],
            3.0,
            3.0,
            false,
        )]);
        let refs: Vec<String> = ["scl-13", "gone"].map(String::from).to_vec();
        assert_eq!(missing_references(&refs, &d), vec!["gone"]);
    }
}
