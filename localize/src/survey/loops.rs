//! Loop closure after the adjustment: a landmark the front end mapped a second time when the robot
//! came back to it with more drift than the association gate allows.
//!
//! Such a copy has three tells, all needed: its LEDs have the colours of the first copy's, each LED
//! and its copy were never seen from one keyframe (two LEDs of one landmark are seen together, an
//! LED and its copy never are), and the whole copy sits at one offset from the original (every LED
//! of a landmark shifted alike, within `tolerance_m`). Two or more LEDs must agree on the offset —
//! one lone LED and a same-coloured neighbour could be anything — and those that agree are merged
//! (a copy's LEDs that were never seen twice stay as they are). The merged problem is adjusted
//! again, and the loop is closed.

use std::collections::HashSet;

use nalgebra::Vector3;

use super::adjust::Problem;

/// How copies are told from neighbours.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LoopParams {
    /// Farthest an LED's copy may lie from it, metres.
    pub radius_m: f64,
    /// Largest disagreement between the offsets of one copy's LEDs, metres.
    pub tolerance_m: f64,
    /// LEDs of one landmark lie within this of each other, metres (the map's spread).
    pub spread_m: f64,
}

/// Pairs (kept LED, its copy) to merge: copies of whole landmarks, each LED in one pair at most.
pub fn copies(problem: &Problem, colours: &[u16], p: &LoopParams) -> Vec<(usize, usize)> {
    let n = problem.leds.len();
    let mut seen_from: Vec<HashSet<usize>> = vec![HashSet::new(); n];
    for (pose, led, _) in &problem.bearings {
        seen_from[*led].insert(*pose);
    }
    // Candidate pairs: same colour, near, never seen together; the older LED (lower index) kept.
    let mut candidates: Vec<(usize, usize, Vector3<f64>)> = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            let offset = problem.leds[b] - problem.leds[a];
            if colours[a] == colours[b]
                && offset.norm() <= p.radius_m
                && seen_from[a].is_disjoint(&seen_from[b])
            {
                candidates.push((a, b, offset));
            }
        }
    }
    let mut used = vec![false; n];
    let mut out = Vec::new();
    for (i, &(a, b, offset)) in candidates.iter().enumerate() {
        if used[a] || used[b] {
            continue;
        }
        // The other LEDs of the same landmark copied by the same offset.
        let mut group = vec![(a, b)];
        for &(c, d, o) in &candidates[i + 1..] {
            let fresh = !used[c]
                && !used[d]
                && group
                    .iter()
                    .all(|&(x, y)| x != c && x != d && y != c && y != d);
            let near = (problem.leds[c] - problem.leds[a]).norm() <= p.spread_m;
            if fresh && near && (o - offset).norm() <= p.tolerance_m {
                group.push((c, d));
            }
        }
        if group.len() >= 2 {
            for &(x, y) in &group {
                used[x] = true;
                used[y] = true;
            }
            out.extend(group);
        }
    }
    out
}

/// Merges each copy into the LED it copies: bearings of the copy now see the kept LED, the copy
/// is removed and the LEDs renumbered. Returns the new colours; LED priors are dropped (the caller
/// sets them again).
pub fn merge(problem: &mut Problem, colours: &[u16], pairs: &[(usize, usize)]) -> Vec<u16> {
    let n = problem.leds.len();
    let mut target: Vec<usize> = (0..n).collect();
    for &(keep, copy) in pairs {
        target[copy] = keep;
    }
    // A kept LED may itself be a copy of an earlier one: follow the chain to its end.
    for l in 0..n {
        let mut t = target[l];
        for _ in 0..n {
            if target[t] == t {
                break;
            }
            t = target[t];
        }
        target[l] = t;
    }
    let mut renumber = vec![usize::MAX; n];
    let (mut leds, mut kept_colours) = (Vec::new(), Vec::new());
    for l in 0..n {
        if target[l] == l {
            renumber[l] = leds.len();
            leds.push(problem.leds[l]);
            kept_colours.push(colours[l]);
        }
    }
    problem.leds = leds;
    for (_, led, _) in &mut problem.bearings {
        *led = renumber[target[*led]];
    }
    problem.led_priors.clear();
    kept_colours
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::survey::factors::BearingFactor;

    fn bearing() -> BearingFactor {
        BearingFactor::new(Vector3::z(), Vector3::zeros(), 1e-3)
    }

    /// LEDs at `at` (x, y at 2.8 m), each seen from the keyframes listed.
    fn problem(at: &[(f64, f64, &[usize])]) -> Problem {
        let mut p = Problem::default();
        for (l, (x, y, poses)) in at.iter().enumerate() {
            p.leds.push(Vector3::new(*x, *y, 2.8));
            for &k in *poses {
                p.bearings.push((k, l, bearing()));
            }
        }
        p
    }

    const PARAMS: LoopParams = LoopParams {
        radius_m: 1.0,
        tolerance_m: 0.03,
        spread_m: 0.5,
    };

    #[test]
    fn a_landmark_mapped_twice_is_merged_into_its_first_copy() {
        // Green and yellow 25 cm apart, seen from keyframes 0–2; the same two mapped again 30 cm
        // off from keyframes 7–9.
        let mut p = problem(&[
            (1.2, 1.15, &[0, 1, 2]),
            (1.45, 1.15, &[0, 1, 2]),
            (1.5, 1.16, &[7, 8, 9]),
            (1.75, 1.17, &[7, 8, 9]),
        ]);
        let colours = [1, 3, 1, 3];
        let pairs = copies(&p, &colours, &PARAMS);
        assert_eq!(pairs, [(0, 2), (1, 3)]);
        let merged = merge(&mut p, &colours, &pairs);
        assert_eq!(merged, [1, 3]);
        assert_eq!(p.leds.len(), 2);
        let seen: Vec<(usize, usize)> = p.bearings.iter().map(|(k, l, _)| (*k, *l)).collect();
        assert_eq!(
            seen,
            [
                (0, 0),
                (1, 0),
                (2, 0),
                (0, 1),
                (1, 1),
                (2, 1),
                (7, 0),
                (8, 0),
                (9, 0),
                (7, 1),
                (8, 1),
                (9, 1)
            ]
        );
    }

    #[test]
    fn a_landmark_mapped_three_times_ends_as_one() {
        // The same two LEDs mapped at 0, +0.3 m and +0.6 m from keyframes that never overlap.
        let mut p = problem(&[
            (1.2, 1.15, &[0, 1]),
            (1.45, 1.15, &[0, 1]),
            (1.5, 1.15, &[4, 5]),
            (1.75, 1.15, &[4, 5]),
            (1.8, 1.15, &[8, 9]),
            (2.05, 1.15, &[8, 9]),
        ]);
        let colours = [1, 3, 1, 3, 1, 3];
        let mut rounds = 0;
        let mut colours = colours.to_vec();
        loop {
            let pairs = copies(&p, &colours, &PARAMS);
            if pairs.is_empty() {
                break;
            }
            for &(keep, copy) in &pairs {
                assert!(
                    pairs
                        .iter()
                        .all(|&(k, c)| k != copy && c != keep || (k, c) == (keep, copy))
                );
            }
            colours = merge(&mut p, &colours, &pairs);
            rounds += 1;
        }
        assert_eq!((p.leds.len(), colours.as_slice()), (2, &[1u16, 3][..]));
        assert!(rounds <= 2);
        assert!(
            p.bearings.iter().all(|(_, l, _)| *l < 2),
            "every bearing on a kept LED"
        );
    }

    #[test]
    fn neighbours_seen_together_or_alone_or_far_are_kept() {
        // Two red LEDs of one landmark (seen together), a lone red LED near another red one
        // (no second LED agrees), and a copy 1.5 m away.
        let p = problem(&[
            (0.6, 0.6, &[0, 1]),
            (0.8, 0.6, &[0, 1]),
            (3.0, 3.0, &[2]),
            (3.2, 3.0, &[5]),
            (5.0, 1.0, &[3]),
            (5.2, 1.0, &[3]),
            (6.5, 1.0, &[6]),
            (6.7, 1.0, &[6]),
        ]);
        let colours = [0, 0, 0, 0, 2, 3, 2, 3];
        assert!(copies(&p, &colours, &PARAMS).is_empty());
    }
}
