//! Keeping a map current (pure maths): while robots localize, the evidence about each landmark —
//! seen where expected, not seen where it should have been, LEDs seen where the map has none — is
//! accumulated per map, and landmarks that died, moved or appeared are reported.
//!
//! A landmark is *expected* in a frame when the robot is well localized and all its LEDs lie
//! within a cone about the camera's vertical (smaller than any lens's view); it is *seen* when
//! the frame identified it and found its LEDs (all but one) where the map has them. Detections
//! that meet the ceiling far from every mapped LED of their colour are placed at the map's height
//! and counted in 0.25 m cells. A landmark expected often and almost never seen
//! is *missing*: *moved* when unexplained LEDs of its colours gather within `max_move_m` of it,
//! else *died*. Unexplained LEDs of two or more colours gathering away from every landmark are a
//! landmark that *appeared*.

use std::collections::HashMap;

use asterism_model::Pose2;
use nalgebra::{Vector2, Vector3};

use super::group::{centroid, rotate, transform_point};
use crate::locate::MapLandmark;

/// Thresholds of the health report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthParams {
    /// Half-angle of the cone about the camera's vertical inside which a landmark must be seen,
    /// radians (default 25°: inside a VGA camera's view with a 4 mm lens).
    pub view_half_angle_rad: f64,
    /// Largest position σ (m) of the robot's pose for a frame to count.
    pub max_pose_sigma_m: f64,
    /// Frames a landmark must have been expected in before it is judged.
    pub min_expected: u32,
    /// Largest seen / expected share of a missing landmark.
    pub missing_share: f64,
    /// Unexplained sightings a cell needs before it counts.
    pub min_unexplained: u32,
    /// Farthest a landmark is looked for when it no longer is where the map says, metres.
    pub max_move_m: f64,
    /// Side of the cells unexplained LEDs are counted in, metres.
    pub cell_m: f64,
}

impl Default for HealthParams {
    fn default() -> Self {
        Self {
            view_half_angle_rad: 25f64.to_radians(),
            max_pose_sigma_m: 0.05,
            min_expected: 30,
            missing_share: 0.1,
            min_unexplained: 20,
            max_move_m: 1.0,
            cell_m: 0.25,
        }
    }
}

/// What one frame tells: the robot's pose, its camera, its detections and what it identified.
#[derive(Debug, Clone, Copy)]
pub struct HealthFrame<'a> {
    /// The pose after the frame (map frame).
    pub pose: Pose2,
    /// Its position σ (m): the square root of the larger eigenvalue of its x-y covariance.
    pub pose_sigma_m: f64,
    /// The camera's optical centre in the base frame, metres.
    pub camera: Vector3<f64>,
    /// (unit bearing in the base frame, palette index) of each detection.
    pub detections: &'a [(Vector3<f64>, u16)],
    /// Ids of the landmarks the frame identified.
    pub identified: &'a [String],
}

/// The evidence about one landmark.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Evidence {
    /// Frames it should have been seen in.
    pub expected: u32,
    /// Of those, frames it was identified in.
    pub seen: u32,
}

/// Unexplained LEDs of one colour in one cell.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Cell {
    count: u32,
    sum: Vector2<f64>,
}

/// The evidence of one map.
#[derive(Debug, Clone, Default)]
pub struct MapHealth {
    evidence: HashMap<String, Evidence>,
    /// By (cell x, cell y, colour).
    unexplained: HashMap<(i64, i64, u16), Cell>,
}

/// A landmark's state in the report.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Not expected often enough to judge.
    Unobserved,
    /// Seen where the map has it.
    Ok,
    /// Not seen where it should be, and not found nearby.
    Died,
    /// Not seen where it should be, but LEDs of its colours are seen this far away (m, map frame).
    Moved(Vector2<f64>),
}

/// One landmark of the report.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkHealth {
    /// The landmark's id.
    pub id: String,
    /// Its evidence.
    pub evidence: Evidence,
    /// The verdict.
    pub verdict: Verdict,
}

/// A place where LEDs are seen that no landmark of the map explains.
#[derive(Debug, Clone, PartialEq)]
pub struct Appeared {
    /// Centre of the LEDs seen (map frame), metres.
    pub position: Vector2<f64>,
    /// Colours (palette indices) seen there.
    pub colours: Vec<u16>,
    /// Unexplained sightings there.
    pub sightings: u32,
}

impl MapHealth {
    /// Adds one frame's evidence against `landmarks` (the map's).
    pub fn observe(&mut self, f: &HealthFrame<'_>, landmarks: &[MapLandmark], p: &HealthParams) {
        if f.pose_sigma_m.is_nan() || f.pose_sigma_m > p.max_pose_sigma_m {
            return;
        }
        let cam = transform_point(&f.pose, &f.camera);
        // Each detection's ray in the map frame.
        let rays: Vec<(Vector3<f64>, u16)> = f
            .detections
            .iter()
            .map(|(b, colour)| (rotate(f.pose.theta, b), *colour))
            .filter(|(w, _)| w.z >= MIN_UP_Z)
            .collect();
        // Whether some detection of `colour` meets the ceiling within MATCH_M of `at`.
        let found = |at: &Vector3<f64>, colour: u16| {
            rays.iter().any(|(w, k)| {
                *k == colour && {
                    let hit = cam + w * ((at.z - cam.z) / w.z);
                    (hit.xy() - at.xy()).norm() <= MATCH_M
                }
            })
        };
        // Only landmarks a detection could reach count: a map of a whole site costs per frame
        // what the robot's surroundings cost.
        let reach = (1.0 - MIN_UP_Z * MIN_UP_Z).sqrt() / MIN_UP_Z;
        let near: Vec<&MapLandmark> = landmarks
            .iter()
            .filter(|l| {
                let c = centroid(&l.leds);
                (c.xy() - cam.xy()).norm() <= (c.z - cam.z).max(0.0) * reach + NEAR_MARGIN_M
            })
            .collect();
        let cos_limit = p.view_half_angle_rad.cos();
        for l in near.iter().copied() {
            let inside = l.leds.iter().all(|d| {
                let v = d.position - cam;
                v.z > 0.0 && v.z / v.norm() >= cos_limit
            });
            if inside {
                // Seen where the map has it: identified, and its LEDs (all but one) found there.
                let at_place = l
                    .leds
                    .iter()
                    .filter(|d| found(&d.position, d.colour))
                    .count();
                let seen =
                    f.identified.contains(&l.id) && at_place + 1 >= l.leds.len() && at_place >= 2;
                let e = self.evidence.entry(l.id.clone()).or_default();
                e.expected += 1;
                e.seen += u32::from(seen);
            }
        }
        self.unexplained_leds(&rays, &cam, &near, landmarks, p);
    }

    /// Counts the detections that meet the ceiling far from every mapped LED of their colour
    /// (`near`: the landmarks within the detections' reach, of `all`).
    fn unexplained_leds(
        &mut self,
        rays: &[(Vector3<f64>, u16)],
        cam: &Vector3<f64>,
        near: &[&MapLandmark],
        all: &[MapLandmark],
        p: &HealthParams,
    ) {
        if rays.is_empty() {
            return;
        }
        let leds: Vec<_> = near.iter().flat_map(|l| &l.leds).collect();
        let mean_z = |zs: &mut dyn Iterator<Item = f64>| {
            let (sum, n) = zs.fold((0.0, 0usize), |(s, n), z| (s + z, n + 1));
            sum / n.max(1) as f64
        };
        // Unexplained LEDs are placed at the height of the map's LEDs around, or anywhere.
        let height = if leds.is_empty() {
            mean_z(&mut all.iter().flat_map(|l| &l.leds).map(|d| d.position.z))
        } else {
            mean_z(&mut leds.iter().map(|d| d.position.z))
        };
        for (w, colour) in rays {
            let explained = leds.iter().any(|d| {
                d.colour == *colour && {
                    let hit = cam + w * ((d.position.z - cam.z) / w.z);
                    (hit.xy() - d.position.xy()).norm() <= EXPLAINED_M
                }
            });
            if explained {
                continue;
            }
            let at = cam + w * ((height - cam.z) / w.z);
            let key = (
                (at.x / p.cell_m).floor() as i64,
                (at.y / p.cell_m).floor() as i64,
                *colour,
            );
            let cell = self.unexplained.entry(key).or_default();
            cell.count += 1;
            cell.sum += at.xy();
        }
    }

    /// The evidence so far.
    pub fn evidence(&self, id: &str) -> Evidence {
        self.evidence.get(id).copied().unwrap_or_default()
    }

    /// Judges every landmark of `landmarks` and lists where LEDs appeared.
    pub fn report(
        &self,
        landmarks: &[MapLandmark],
        p: &HealthParams,
    ) -> (Vec<LandmarkHealth>, Vec<Appeared>) {
        let mut groups = self.unexplained_groups(p);
        let mut taken = vec![false; groups.len()];
        let mut out = Vec::with_capacity(landmarks.len());
        for l in landmarks {
            let evidence = self.evidence(&l.id);
            let verdict = if evidence.expected < p.min_expected {
                Verdict::Unobserved
            } else if f64::from(evidence.seen) > p.missing_share * f64::from(evidence.expected) {
                Verdict::Ok
            } else {
                match nearest_group(l, &groups, &taken, p) {
                    Some(g) => {
                        taken[g] = true;
                        Verdict::Moved(groups[g].position - centroid(&l.leds).xy())
                    }
                    None => Verdict::Died,
                }
            };
            out.push(LandmarkHealth {
                id: l.id.clone(),
                evidence,
                verdict,
            });
        }
        // What is left and lies away from every landmark still there (whose own stray
        // sightings gather near it) appeared.
        let present: Vec<Vector2<f64>> = landmarks
            .iter()
            .zip(&out)
            .filter(|(_, h)| !matches!(h.verdict, Verdict::Died | Verdict::Moved(_)))
            .map(|(l, _)| centroid(&l.leds).xy())
            .collect();
        let mut appeared = Vec::new();
        for (g, taken) in groups.drain(..).zip(taken) {
            let away = present
                .iter()
                .all(|c| (c - g.position).norm() > 2.0 * p.cell_m);
            if !taken && away && g.colours.len() >= 2 {
                appeared.push(g);
            }
        }
        (out, appeared)
    }

    /// Unexplained cells with enough sightings, grouped when closer than two cells.
    fn unexplained_groups(&self, p: &HealthParams) -> Vec<Appeared> {
        let mut cells: Vec<(Vector2<f64>, u16, u32)> = self
            .unexplained
            .iter()
            .filter(|(_, c)| c.count >= p.min_unexplained)
            .map(|(k, c)| (c.sum / f64::from(c.count), k.2, c.count))
            .collect();
        // Most sightings first; ties in key order, so the report does not depend on hashing.
        cells.sort_by(|a, b| {
            b.2.cmp(&a.2)
                .then(a.0.x.total_cmp(&b.0.x))
                .then(a.0.y.total_cmp(&b.0.y))
                .then(a.1.cmp(&b.1))
        });
        // (anchor: the first cell's position, the cells' positions, the group).
        let mut groups: Vec<(Vector2<f64>, Vec<Vector2<f64>>, Appeared)> = Vec::new();
        for (at, colour, count) in cells {
            match groups
                .iter_mut()
                .find(|(anchor, ..)| (anchor - at).norm() <= 2.0 * p.cell_m)
            {
                Some((_, points, g)) => {
                    points.push(at);
                    if !g.colours.contains(&colour) {
                        g.colours.push(colour);
                    }
                    g.sightings += count;
                }
                None => groups.push((
                    at,
                    vec![at],
                    Appeared {
                        position: at,
                        colours: vec![colour],
                        sightings: count,
                    },
                )),
            }
        }
        // Each cell is about one LED: the group sits at the mean of its cells, whatever each
        // LED's share of the sightings.
        let mut groups: Vec<Appeared> = groups
            .into_iter()
            .map(|(_, points, mut g)| {
                g.position = points.iter().sum::<Vector2<f64>>() / points.len() as f64;
                g
            })
            .collect();
        for g in &mut groups {
            g.colours.sort_unstable();
        }
        groups
    }
}

/// The untaken group within `max_move_m` of `l` that holds all of its colours, nearest first.
fn nearest_group(
    l: &MapLandmark,
    groups: &[Appeared],
    taken: &[bool],
    p: &HealthParams,
) -> Option<usize> {
    let c = centroid(&l.leds).xy();
    groups
        .iter()
        .enumerate()
        .filter(|(g, a)| {
            !taken[*g]
                && (a.position - c).norm() <= p.max_move_m
                && l.leds.iter().all(|d| a.colours.contains(&d.colour))
        })
        .min_by(|a, b| {
            (a.1.position - c)
                .norm()
                .total_cmp(&(b.1.position - c).norm())
        })
        .map(|(g, _)| g)
}

/// Detections flatter than this (z of the unit bearing) are not placed on the ceiling.
const MIN_UP_Z: f64 = 0.3;

/// Beyond the reach of the flattest detection, how far a landmark's centroid may lie for its LEDs
/// to count, metres (more than any landmark's spread).
const NEAR_MARGIN_M: f64 = 1.0;

/// Farthest a detection meets the ceiling from a mapped LED for the LED to count as seen in its
/// place, metres.
const MATCH_M: f64 = 0.08;

/// Farthest a detection meets the ceiling from a mapped LED of its colour for it to be explained
/// by the map (and not counted as unexplained), metres.
const EXPLAINED_M: f64 = 0.15;

#[cfg(test)]
mod tests;
