//! Per-map-version lookup structure for identification: built once (all allocation happens here), then
//! queried per observation without allocation.
//!
//! For every landmark it precomputes the colour signature (sorted colour multiset), the horizontal
//! pairwise LED distances, the mean LED height and the spread (largest horizontal LED distance). Landmark
//! heights are merged into a few [`HeightGroup`]s, the ceiling heights identification tries. Every subset
//! of two or more LEDs of every landmark is filed under (height group, subset signature), sorted by the
//! subset's diameter, so a cluster that shows only part of a landmark is matched with one hash lookup and
//! a binary search, never a scan of the map.

use std::collections::HashMap;

use thiserror::Error;

use super::MapLandmark;

use super::signature::{MAX_LEDS_PER_LANDMARK, Signature};

/// Limits and tolerances for building an index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IndexParams {
    /// Landmark mean heights within this of a group's lowest are merged into one group, metres.
    /// Default 0.05.
    pub height_merge_m: f64,
    /// Largest allowed height difference between the LEDs of one landmark, metres. Default 0.10.
    pub max_led_height_spread_m: f64,
    /// Smallest allowed horizontal distance between two LEDs of one landmark, metres. Default 0.01.
    pub min_led_separation_m: f64,
    /// Largest allowed horizontal spread of one landmark, metres. Default 2.0.
    pub max_led_spread_m: f64,
    /// Most landmarks in one map. Default 10 000.
    pub max_landmarks: usize,
}

impl Default for IndexParams {
    fn default() -> Self {
        Self {
            height_merge_m: 0.05,
            max_led_height_spread_m: 0.10,
            min_led_separation_m: 0.01,
            max_led_spread_m: 2.0,
            max_landmarks: 10_000,
        }
    }
}

/// Why a map could not be indexed; each names the landmark and the rule it broke.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum IndexError {
    /// The map has more landmarks than `IndexParams::max_landmarks`.
    #[error("map has {n} landmarks, more than the limit {max}")]
    TooManyLandmarks {
        /// Landmarks given.
        n: usize,
        /// The limit.
        max: usize,
    },
    /// A landmark id is empty.
    #[error("landmark #{index}: id is empty")]
    EmptyId {
        /// Position of the landmark in the map's list.
        index: usize,
    },
    /// Two landmarks share an id.
    #[error("landmark id {id:?} appears more than once")]
    DuplicateId {
        /// The repeated id.
        id: String,
    },
    /// A landmark has fewer than 2 or more than [`MAX_LEDS_PER_LANDMARK`] LEDs.
    #[error("landmark {id:?}: leds has {n} entries, must be 2..={max}")]
    LedCount {
        /// Landmark id.
        id: String,
        /// LEDs given.
        n: usize,
        /// The upper limit.
        max: usize,
    },
    /// An LED position is not finite or not above the floor.
    #[error("landmark {id:?}: leds[{led}].position is not finite or not above the floor")]
    BadPosition {
        /// Landmark id.
        id: String,
        /// LED index.
        led: usize,
    },
    /// Two LEDs of one landmark are horizontally too close to tell apart.
    #[error("landmark {id:?}: leds[{a}] and leds[{b}] are {distance_m} m apart, below {min_m} m")]
    CoincidentLeds {
        /// Landmark id.
        id: String,
        /// First LED index.
        a: usize,
        /// Second LED index.
        b: usize,
        /// Their horizontal distance, metres.
        distance_m: f64,
        /// The minimum, metres.
        min_m: f64,
    },
    /// A landmark's LEDs differ too much in height.
    #[error("landmark {id:?}: LED heights span {spread_m} m, above {max_m} m")]
    HeightSpread {
        /// Landmark id.
        id: String,
        /// The span found, metres.
        spread_m: f64,
        /// The limit, metres.
        max_m: f64,
    },
    /// A landmark is horizontally too large.
    #[error("landmark {id:?}: LEDs spread over {spread_m} m, above {max_m} m")]
    Spread {
        /// Landmark id.
        id: String,
        /// The spread found, metres.
        spread_m: f64,
        /// The limit, metres.
        max_m: f64,
    },
}

/// Precomputed facts about one landmark.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkInfo {
    /// The landmark's full colour signature.
    pub signature: Signature,
    /// Mean height of its LEDs above the floor, metres.
    pub mean_height_m: f64,
    /// The mean of its LEDs' positions (map frame, m): where its IR link sits
    /// ([`super::reach`]).
    pub centre_m: nalgebra::Vector3<f64>,
    /// Index of its [`HeightGroup`] in [`LandmarkIndex::height_groups`].
    pub height_group: usize,
    /// Largest horizontal distance between two of its LEDs, metres.
    pub spread_m: f64,
    leds: usize,
    distances: Vec<f64>,
}

impl LandmarkInfo {
    /// Horizontal distance between LEDs `a` and `b` of this landmark, metres.
    pub fn distance_m(&self, a: usize, b: usize) -> f64 {
        self.distances[a * self.leds + b]
    }
}

/// A ceiling height that identification tries: landmarks whose mean heights are close share one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct HeightGroup {
    /// The height bearings are intersected with, metres above the floor (mean of the members' means).
    pub height_m: f64,
    /// Largest |z − height_m| over the LEDs of the group's landmarks, metres.
    pub max_deviation_m: f64,
    /// Largest spread of a landmark in the group, metres.
    pub max_spread_m: f64,
}

/// A subset of two or more LEDs of one landmark, as filed under its signature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SubsetEntry {
    /// Largest horizontal distance between two LEDs of the subset, metres (the sort key).
    pub diameter_m: f64,
    /// Landmark index.
    pub landmark: u32,
    /// Bit mask of the subset's LED indices (bit i = LED i).
    pub leds: u16,
}

/// One LED of the map, by landmark index and LED index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct LedRef {
    /// Landmark index.
    pub landmark: u32,
    /// LED index within the landmark.
    pub led: u8,
}

/// The identification index of one map version. Landmark indices are positions in the list given to
/// [`LandmarkIndex::new`].
#[derive(Debug, Clone)]
pub struct LandmarkIndex {
    landmarks: Vec<MapLandmark>,
    info: Vec<LandmarkInfo>,
    groups: Vec<HeightGroup>,
    subsets: HashMap<(usize, Signature), Vec<SubsetEntry>>,
    by_colour: HashMap<u16, Vec<LedRef>>,
    by_id: HashMap<String, usize>,
}

impl LandmarkIndex {
    /// Validates the landmarks and builds every lookup table.
    pub fn new(landmarks: Vec<MapLandmark>, params: &IndexParams) -> Result<Self, IndexError> {
        if landmarks.len() > params.max_landmarks {
            return Err(IndexError::TooManyLandmarks {
                n: landmarks.len(),
                max: params.max_landmarks,
            });
        }
        let mut by_id = HashMap::with_capacity(landmarks.len());
        let mut info = Vec::with_capacity(landmarks.len());
        for (index, lm) in landmarks.iter().enumerate() {
            if lm.id.is_empty() {
                return Err(IndexError::EmptyId { index });
            }
            if by_id.insert(lm.id.clone(), index).is_some() {
                return Err(IndexError::DuplicateId { id: lm.id.clone() });
            }
            info.push(landmark_info(lm, params)?);
        }
        let groups = group_heights(&mut info, &landmarks, params);
        let mut by_colour: HashMap<u16, Vec<LedRef>> = HashMap::new();
        let mut subsets: HashMap<(usize, Signature), Vec<SubsetEntry>> = HashMap::new();
        for (i, (lm, inf)) in landmarks.iter().zip(&info).enumerate() {
            for (led, l) in lm.leds.iter().enumerate() {
                let r = LedRef {
                    landmark: i as u32,
                    led: led as u8,
                };
                by_colour.entry(l.colour).or_default().push(r);
            }
            file_subsets(i, lm, inf, &mut subsets);
        }
        for list in subsets.values_mut() {
            list.sort_by(|a, b| a.diameter_m.total_cmp(&b.diameter_m));
        }
        Ok(Self {
            landmarks,
            info,
            groups,
            subsets,
            by_colour,
            by_id,
        })
    }

    /// Number of landmarks.
    pub fn len(&self) -> usize {
        self.landmarks.len()
    }

    /// True for an empty map.
    pub fn is_empty(&self) -> bool {
        self.landmarks.is_empty()
    }

    /// All landmarks, in index order.
    pub fn landmarks(&self) -> &[MapLandmark] {
        &self.landmarks
    }

    /// Landmark `i`. Panics if `i >= len()`.
    pub fn landmark(&self, i: usize) -> &MapLandmark {
        &self.landmarks[i]
    }

    /// Precomputed facts of landmark `i`. Panics if `i >= len()`.
    pub fn info(&self, i: usize) -> &LandmarkInfo {
        &self.info[i]
    }

    /// Index of the landmark with this id.
    pub fn find(&self, id: &str) -> Option<usize> {
        self.by_id.get(id).copied()
    }

    /// The ceiling heights to try, ascending.
    pub(crate) fn height_groups(&self) -> &[HeightGroup] {
        &self.groups
    }

    /// Largest spread of any landmark in the map, metres.
    #[cfg(test)]
    pub(crate) fn max_spread_m(&self) -> f64 {
        self.info.iter().map(|i| i.spread_m).fold(0.0, f64::max)
    }

    /// Landmarks sharing landmark `i`'s full signature, `i` included, ascending; more than one
    /// means identification needs the predicted pose to tell them apart. Panics if `i >= len()`.
    #[cfg(test)]
    pub(crate) fn signature_twins(&self, i: usize) -> Vec<usize> {
        let sig = &self.info[i].signature;
        (0..self.info.len())
            .filter(|&j| self.info[j].signature == *sig)
            .collect()
    }

    /// All LED subsets of landmarks in height group `group` whose signature is `sig`, by diameter.
    pub(crate) fn subsets(&self, group: usize, sig: &Signature) -> &[SubsetEntry] {
        self.subsets.get(&(group, *sig)).map_or(&[], Vec::as_slice)
    }

    /// Like [`Self::subsets`], restricted to diameters in [`min_m`, `max_m`] (metres).
    pub(crate) fn subsets_by_diameter(
        &self,
        group: usize,
        sig: &Signature,
        min_m: f64,
        max_m: f64,
    ) -> &[SubsetEntry] {
        let all = self.subsets(group, sig);
        let lo = all.partition_point(|e| e.diameter_m < min_m);
        let hi = all.partition_point(|e| e.diameter_m <= max_m);
        &all[lo..hi.max(lo)]
    }

    /// Every LED of the map with colour `colour`.
    pub(crate) fn leds_with_colour(&self, colour: u16) -> &[LedRef] {
        self.by_colour.get(&colour).map_or(&[], Vec::as_slice)
    }
}

fn landmark_info(lm: &MapLandmark, params: &IndexParams) -> Result<LandmarkInfo, IndexError> {
    let k = lm.leds.len();
    if !(2..=MAX_LEDS_PER_LANDMARK).contains(&k) {
        return Err(IndexError::LedCount {
            id: lm.id.clone(),
            n: k,
            max: MAX_LEDS_PER_LANDMARK,
        });
    }
    for (led, l) in lm.leds.iter().enumerate() {
        if !l.position.iter().all(|v| v.is_finite()) || l.position.z <= 0.0 {
            return Err(IndexError::BadPosition {
                id: lm.id.clone(),
                led,
            });
        }
    }
    let (distances, spread_m) = pairwise_distances(lm, params)?;
    if spread_m > params.max_led_spread_m {
        let max_m = params.max_led_spread_m;
        return Err(IndexError::Spread {
            id: lm.id.clone(),
            spread_m,
            max_m,
        });
    }
    let zs = lm.leds.iter().map(|l| l.position.z);
    let (lo, hi) = zs
        .clone()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), z| {
            (lo.min(z), hi.max(z))
        });
    if hi - lo > params.max_led_height_spread_m {
        let max_m = params.max_led_height_spread_m;
        return Err(IndexError::HeightSpread {
            id: lm.id.clone(),
            spread_m: hi - lo,
            max_m,
        });
    }
    let signature = Signature::from_colours(lm.leds.iter().map(|l| l.colour))
        .expect("LED count was checked against MAX_LEDS_PER_LANDMARK");
    Ok(LandmarkInfo {
        signature,
        mean_height_m: zs.sum::<f64>() / k as f64,
        centre_m: super::reach::centre(lm),
        height_group: 0,
        spread_m,
        leds: k,
        distances,
    })
}

/// Horizontal LED distances (k×k, row-major) and their maximum; refuses coincident LEDs.
fn pairwise_distances(
    lm: &MapLandmark,
    params: &IndexParams,
) -> Result<(Vec<f64>, f64), IndexError> {
    let k = lm.leds.len();
    let mut distances = vec![0.0; k * k];
    let mut spread_m: f64 = 0.0;
    for a in 0..k {
        for b in a + 1..k {
            let d = (lm.leds[a].position.xy() - lm.leds[b].position.xy()).norm();
            if d < params.min_led_separation_m {
                let min_m = params.min_led_separation_m;
                let id = lm.id.clone();
                return Err(IndexError::CoincidentLeds {
                    id,
                    a,
                    b,
                    distance_m: d,
                    min_m,
                });
            }
            distances[a * k + b] = d;
            distances[b * k + a] = d;
            spread_m = spread_m.max(d);
        }
    }
    Ok((distances, spread_m))
}

/// Merges landmark mean heights greedily from the lowest: a group takes every landmark within
/// `height_merge_m` of its lowest member. Sets each info's `height_group`.
fn group_heights(
    info: &mut [LandmarkInfo],
    landmarks: &[MapLandmark],
    params: &IndexParams,
) -> Vec<HeightGroup> {
    let mut order: Vec<usize> = (0..info.len()).collect();
    order.sort_by(|&a, &b| info[a].mean_height_m.total_cmp(&info[b].mean_height_m));
    let mut groups = Vec::new();
    let mut start = 0;
    while start < order.len() {
        let lowest = info[order[start]].mean_height_m;
        let end = start
            + order[start..]
                .partition_point(|&i| info[i].mean_height_m - lowest <= params.height_merge_m);
        let members = &order[start..end];
        let height_m =
            members.iter().map(|&i| info[i].mean_height_m).sum::<f64>() / members.len() as f64;
        let mut group = HeightGroup {
            height_m,
            max_deviation_m: 0.0,
            max_spread_m: 0.0,
        };
        for &i in members {
            info[i].height_group = groups.len();
            group.max_spread_m = group.max_spread_m.max(info[i].spread_m);
            for led in &landmarks[i].leds {
                group.max_deviation_m =
                    group.max_deviation_m.max((led.position.z - height_m).abs());
            }
        }
        groups.push(group);
        start = end;
    }
    groups
}

/// Files every subset of ≥ 2 LEDs of landmark `i` under (its height group, the subset's signature).
fn file_subsets(
    i: usize,
    lm: &MapLandmark,
    inf: &LandmarkInfo,
    subsets: &mut HashMap<(usize, Signature), Vec<SubsetEntry>>,
) {
    let k = lm.leds.len();
    for mask in 1u16..(1u16 << k) {
        if mask.count_ones() < 2 {
            continue;
        }
        let members = (0..k).filter(|&b| mask & (1 << b) != 0);
        let sig = Signature::from_colours(members.clone().map(|b| lm.leds[b].colour))
            .expect("a subset is no larger than its landmark");
        let mut diameter_m: f64 = 0.0;
        for a in members.clone() {
            for b in members.clone().filter(|&b| b > a) {
                diameter_m = diameter_m.max(inf.distance_m(a, b));
            }
        }
        let entry = SubsetEntry {
            diameter_m,
            landmark: i as u32,
            leds: mask,
        };
        subsets
            .entry((inf.height_group, sig))
            .or_default()
            .push(entry);
    }
}
