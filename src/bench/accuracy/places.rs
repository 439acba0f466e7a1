//! The `places` suite: the place-recognition paper's design on rendered ceilings, through the edge's
//! visual words and the server's TF-IDF place models.
//!
//! A *panorama* is the paper's 360° image set: the robot turns in place at one spot, one frame every
//! 360°/`frames` (default 24). Each frame's salient windows become descriptors
//! (`vision::words::FeatureExtractor`), the server trains a vocabulary (a k-means tree, branching 8,
//! depth 3) on the training panoramas' descriptors, the edge quantizes every frame with the downloaded
//! vocabulary, and each training frame is one sample of its place. A held-out frame is an
//! observation to recognize; a panorama's frames summed are one panorama query, as in the paper's
//! Table 1.
//!
//! Designs: `paper` — the three rooms of `scenarios/places.toml` (Robot Lab with 4 panoramas,
//! North Lab 5, Lobby 4; the first of each for training; the Robot Lab's 4th with its fixtures
//! rearranged) and 2 control panoramas in the corridor; `ten-rooms` — ten generated rooms in a row
//! (seeded lamp layouts, colours and vents; the same tiles everywhere), 3 panoramas each, the first
//! for training, and 2 controls in an unfurnished room.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use asterism_edge::sim::pose::Twist;
use asterism_edge::sim::render::{Frame, Interval, Renderer};
use asterism_edge::sim::scenario::{Lamp, Scenario, Vent};
use asterism_edge::sim::scenarios;
use asterism_edge::vision::words::{FeatureExtractor, WordParams, load_vocabulary};
use asterism_model::Pose2;
use asterism_model::vocab::{VocabParams, Vocabulary, train};
use asterism_server::places::{CalibrationParams, PlaceModel, Sample, Scoring, Threshold};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Frames per panorama: one every 15°.
pub const PANORAMA_FRAMES: usize = 24;

/// One place of a design: its id and the panorama spots (x m, y m); the first trains.
struct PlaceDef {
    id: String,
    spots: Vec<[f64; 2]>,
    /// Spots whose panorama is rendered in the rearranged scenario.
    rearranged: Vec<usize>,
}

/// A design: scenarios (the normal one and, for rearranged panoramas, a changed one), places,
/// controls.
struct Design {
    name: &'static str,
    scenario: Scenario,
    rearranged: Scenario,
    places: Vec<PlaceDef>,
    controls: Vec<[f64; 2]>,
}

/// Recognition figures of one scoring.
#[derive(Debug, Clone, Serialize)]
pub struct ScoringReport {
    /// `leaf` or `hierarchical`.
    pub scoring: String,
    /// Held-out frames recognized as their place, %.
    pub frame_accuracy_pct: f64,
    /// Held-out panoramas recognized as their place.
    pub panoramas_correct: usize,
    /// Held-out panoramas.
    pub panoramas: usize,
    /// Whether the rearranged panorama was recognized (paper design).
    pub rearranged_recognized: Option<bool>,
    /// Calibrated rejection threshold (per frame).
    pub threshold: f64,
    /// Best score of each control frame set (panorama), and whether it was rejected.
    pub controls: Vec<(f64, bool)>,
    /// Lowest best score of a held-out place panorama (per frame, mean), for comparison.
    pub lowest_place_score: f64,
}

/// One design's result.
#[derive(Debug, Clone, Serialize)]
pub struct PlacesRunReport {
    /// `paper` or `ten-rooms`.
    pub design: String,
    /// Places.
    pub places: usize,
    /// Frames rendered.
    pub frames: usize,
    /// Leaves of the trained vocabulary.
    pub words: usize,
    /// Per scoring.
    pub scorings: Vec<ScoringReport>,
}

/// Query time against the number of places.
#[derive(Debug, Clone, Serialize)]
pub struct QueryTiming {
    /// Places in the model.
    pub places: usize,
    /// Median time of one leaf query, µs.
    pub leaf_us: f64,
    /// Median time of one hierarchical query, µs.
    pub hierarchical_us: f64,
}

/// Word counts of every frame of one panorama.
type Panorama = Vec<BTreeMap<u32, u32>>;

/// Renders the panorama at `spot` of `scenario`: `frames` headings evenly around the circle.
fn descriptors_at(
    renderer: &mut Renderer,
    extractor: &mut FeatureExtractor,
    frame: &mut Frame,
    spot: [f64; 2],
    frames: usize,
    exposure: f64,
) -> anyhow::Result<Vec<Vec<[f32; 24]>>> {
    let mut out = Vec::with_capacity(frames);
    let mut features = Vec::new();
    for k in 0..frames {
        let pose = Pose2 {
            x: spot[0],
            y: spot[1],
            theta: std::f64::consts::TAU * k as f64 / frames as f64,
        };
        let window = Interval {
            start: 0.0,
            end: exposure,
        };
        renderer.render(&pose, &Twist::default(), (0.0, 0.0), window, &[], frame)?;
        extractor.extract(&frame.data, &mut features)?;
        out.push(features.iter().map(|f| f.descriptor).collect());
    }
    Ok(out)
}

/// Descriptors of every panorama of a design: (place index or None for controls, spot index,
/// per-frame descriptors).
type Rendered = Vec<(Option<usize>, usize, Vec<Vec<[f32; 24]>>)>;

fn render_design(d: &Design, frames: usize) -> anyhow::Result<Rendered> {
    let s = &d.scenario;
    let camera = asterism_edge::sim::camera::camera_model(&s.camera)?;
    let mut normal = Renderer::new(s, Box::new(camera.clone()));
    let mut changed = Renderer::new(&d.rearranged, Box::new(camera));
    let (w, h) = (s.camera.width, s.camera.height);
    let mut frame = Frame::new(w, h);
    let mut extractor = FeatureExtractor::new(w as usize, h as usize, WordParams::default())?;
    let mut out = Vec::new();
    for (p, place) in d.places.iter().enumerate() {
        for (i, spot) in place.spots.iter().enumerate() {
            let r = if place.rearranged.contains(&i) {
                &mut changed
            } else {
                &mut normal
            };
            let desc = descriptors_at(
                r,
                &mut extractor,
                &mut frame,
                *spot,
                frames,
                s.camera.exposure_s,
            )?;
            out.push((Some(p), i, desc));
        }
    }
    for (i, spot) in d.controls.iter().enumerate() {
        let desc = descriptors_at(
            &mut normal,
            &mut extractor,
            &mut frame,
            *spot,
            frames,
            s.camera.exposure_s,
        )?;
        out.push((None, i, desc));
    }
    Ok(out)
}

fn place(id: &str, spots: &[[f64; 2]], rearranged: &[usize]) -> PlaceDef {
    PlaceDef {
        id: id.into(),
        spots: spots.to_vec(),
        rearranged: rearranged.to_vec(),
    }
}

/// The paper's design on `scenarios/places.toml`.
fn paper() -> anyhow::Result<Design> {
    let scenario = Scenario::parse(scenarios::PLACES, Path::new("."))?;
    // Robot Lab #4 "with some of the chairs rearranged": two of its tubes moved and turned, its
    // vent moved.
    let mut rearranged = scenario.clone();
    let robot_lab = |l: &Lamp| l.centre_m[0] < 6.0 && l.centre_m[1] < 6.0;
    for l in rearranged.lamps.iter_mut().filter(|l| robot_lab(l)).take(2) {
        l.centre_m[1] += 0.6;
        l.yaw_rad = std::f64::consts::FRAC_PI_2;
    }
    for v in rearranged
        .ceiling
        .vents
        .iter_mut()
        .filter(|v| v.rect[2] < 6.0 && v.rect[1] > 2.0)
    {
        v.rect = [
            v.rect[0] + 1.2,
            v.rect[1] - 0.6,
            v.rect[2] + 1.2,
            v.rect[3] - 0.6,
        ];
    }
    Ok(Design {
        name: "paper",
        scenario,
        rearranged,
        places: vec![
            place(
                "robot-lab",
                &[[3.0, 3.0], [2.2, 2.4], [3.8, 3.6], [2.5, 3.8]],
                &[3],
            ),
            place(
                "north-lab",
                &[[9.0, 3.0], [8.3, 2.3], [9.8, 3.7], [8.5, 3.9], [9.6, 2.2]],
                &[],
            ),
            place(
                "lobby",
                &[[15.0, 3.0], [14.2, 2.3], [15.8, 3.7], [14.4, 3.8]],
                &[],
            ),
        ],
        controls: vec![[4.5, 7.2], [13.5, 7.2]],
    })
}

/// Ten generated rooms in a row (6 × 6 m each, seeded fixtures) and an unfurnished control room.
///
/// Every room takes a main and a second kind of luminaire from [`LUMINAIRES`] with a colour and a
/// brightness of its own, and vents of one size: rooms share the tiles (the paper's shared floor and
/// wall colours) and differ in what hangs from the ceiling.
fn ten_rooms() -> anyhow::Result<Design> {
    let mut s = Scenario::parse(scenarios::PLACES, Path::new("."))?;
    s.lamps.clear();
    s.ceiling.vents.clear();
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut places = Vec::new();
    for r in 0..10 {
        let x0 = 6.0 * r as f64;
        for (kind, count) in [
            (
                rng.random_range(0..LUMINAIRES.len()),
                rng.random_range(2..=4),
            ),
            (
                rng.random_range(0..LUMINAIRES.len()),
                rng.random_range(0..=2),
            ),
        ] {
            let (size_m, yaw_rad) = LUMINAIRES[kind];
            let colour = COLOURS[rng.random_range(0..COLOURS.len())];
            let brightness_dn_per_s = if rng.random_range(0..2) == 0 {
                60000.0
            } else {
                30000.0
            };
            for _ in 0..count {
                s.lamps.push(Lamp {
                    centre_m: [x0 + rng.random_range(0.8..5.2), rng.random_range(0.8..5.2)],
                    size_m,
                    yaw_rad,
                    colour,
                    brightness_dn_per_s,
                    ..Lamp::default()
                });
            }
        }
        let [hx, hy] = VENTS[rng.random_range(0..VENTS.len())];
        for _ in 0..rng.random_range(1..=3) {
            let (cx, cy) = (x0 + rng.random_range(1.0..5.0), rng.random_range(1.0..5.0));
            s.ceiling.vents.push(Vent {
                rect: [cx - hx, cy - hy, cx + hx, cy + hy],
                reflectance: 0.08,
            });
        }
        places.push(place(
            &format!("room-{r:02}"),
            &[[x0 + 3.0, 3.0], [x0 + 2.3, 2.4], [x0 + 3.7, 3.6]],
            &[],
        ));
    }
    s.validate()?;
    Ok(Design {
        name: "ten-rooms",
        rearranged: s.clone(),
        scenario: s,
        places,
        controls: vec![[63.0, 3.0], [62.4, 2.2]],
    })
}

/// Luminaire shapes of the generated rooms: size (m) and yaw (rad).
const LUMINAIRES: [([f64; 2], f64); 6] = [
    ([1.2, 0.3], 0.0),                         // twin tube
    ([1.2, 0.6], 0.0),                         // wide fitting
    ([0.6, 0.6], std::f64::consts::FRAC_PI_4), // square panel, diagonal
    ([0.3, 0.3], 0.0),                         // downlight
    ([2.4, 0.15], 0.0),                        // long strip
    ([0.6, 0.6], 0.0),                         // square panel, square-on
];

/// Lamp colours (relative RGB): warm, cool, amber, neutral, green-tinted.
const COLOURS: [[f64; 3]; 5] = [
    [1.0, 0.9, 0.75],
    [0.8, 0.9, 1.0],
    [1.0, 0.75, 0.4],
    [1.0, 1.0, 1.0],
    [0.8, 1.0, 0.8],
];

/// Vent half-sizes (m): small grille, square, large, slot.
const VENTS: [[f64; 2]; 4] = [[0.15, 0.15], [0.3, 0.3], [0.6, 0.6], [0.6, 0.1]];

/// Word counts of each frame.
fn quantize(vocab: &Vocabulary, frames: &[Vec<[f32; 24]>]) -> Panorama {
    frames
        .iter()
        .map(|f| vocab.word_counts(f.iter().map(|d| &d[..])))
        .collect()
}

/// Runs one design with `frames` frames per panorama.
fn run_design(d: &Design, frames: usize) -> anyhow::Result<PlacesRunReport> {
    let rendered = render_design(d, frames)?;
    let training: Vec<Vec<f32>> = rendered
        .iter()
        .filter(|(p, i, _)| p.is_some() && *i == 0)
        .flat_map(|(_, _, f)| f.iter().flatten().map(|x| x.to_vec()))
        .collect();
    let params = VocabParams {
        branching: 8,
        depth: 3,
        seed: 7,
        ..VocabParams::default()
    };
    let vocab = train(&training, &params)?;
    // The edge quantizes with the vocabulary as downloaded.
    let edge = load_vocabulary(&serde_json::to_string(&vocab)?)?;
    let panoramas: Vec<(Option<usize>, usize, Panorama)> = rendered
        .iter()
        .map(|(p, i, f)| (*p, *i, quantize(&edge, f)))
        .collect();
    let samples: Vec<Sample> = panoramas
        .iter()
        .filter(|(p, i, _)| p.is_some() && *i == 0)
        .flat_map(|(p, _, frames)| {
            let id = d.places[p.expect("filtered")].id.clone();
            frames
                .iter()
                .filter(|c| !c.is_empty())
                .map(move |c| (id.clone(), c.clone()))
        })
        .collect();
    let model = PlaceModel::build_from_vocabulary(&vocab, &samples)?;
    let mut scorings = Vec::new();
    for (scoring, name) in [
        (Scoring::Leaf, "leaf"),
        (Scoring::Hierarchical, "hierarchical"),
    ] {
        scorings.push(evaluate(d, &model, &samples, &panoramas, scoring, name)?);
    }
    Ok(PlacesRunReport {
        design: d.name.into(),
        places: d.places.len(),
        frames: rendered.iter().map(|(_, _, f)| f.len()).sum(),
        words: vocab.leaves().count(),
        scorings,
    })
}

/// The best place and score of a query; `None` when nothing scores.
fn best(model: &PlaceModel, q: &BTreeMap<u32, u32>, scoring: Scoring) -> Option<(String, f64)> {
    model
        .score(q, scoring)
        .into_iter()
        .next()
        .filter(|s| s.score > 0.0)
        .map(|s| (s.place, s.score))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// Held-out frames and panoramas against the model; controls against the calibrated threshold.
fn evaluate(
    d: &Design,
    model: &PlaceModel,
    samples: &[Sample],
    panoramas: &[(Option<usize>, usize, Panorama)],
    scoring: Scoring,
    name: &str,
) -> anyhow::Result<ScoringReport> {
    let params = CalibrationParams {
        scoring,
        ..CalibrationParams::default()
    };
    let threshold = Threshold::calibrate(model, samples, &params)?;
    let (mut frames, mut right, mut pano, mut pano_right) = (0usize, 0usize, 0usize, 0usize);
    let (mut rearranged, mut lowest, mut controls) = (None, f64::INFINITY, Vec::new());
    for (p, i, frames_counts) in panoramas.iter().filter(|(p, i, _)| p.is_none() || *i > 0) {
        let scores: Vec<Option<(String, f64)>> = frames_counts
            .iter()
            .map(|c| best(model, c, scoring))
            .collect();
        let typical = median(
            scores
                .iter()
                .map(|s| s.as_ref().map_or(0.0, |s| s.1))
                .collect(),
        );
        let Some(p) = p else {
            let rejected = scores
                .iter()
                .filter(|s| s.as_ref().is_none_or(|s| !threshold.accepts(s.1)))
                .count();
            controls.push((typical, 2 * rejected > scores.len()));
            continue;
        };
        let id = &d.places[*p].id;
        frames += scores.len();
        right += scores
            .iter()
            .filter(|s| s.as_ref().is_some_and(|s| &s.0 == id))
            .count();
        let mut sum = BTreeMap::new();
        for c in frames_counts {
            for (w, n) in c {
                *sum.entry(*w).or_insert(0) += n;
            }
        }
        let ok = best(model, &sum, scoring).is_some_and(|b| &b.0 == id);
        pano += 1;
        pano_right += usize::from(ok);
        lowest = lowest.min(typical);
        if d.places[*p].rearranged.contains(i) {
            rearranged = Some(ok);
        }
    }
    Ok(ScoringReport {
        scoring: name.into(),
        frame_accuracy_pct: 100.0 * right as f64 / frames.max(1) as f64,
        panoramas_correct: pano_right,
        panoramas: pano,
        rearranged_recognized: rearranged,
        threshold: threshold.value,
        controls,
        lowest_place_score: lowest,
    })
}

/// Median time of one query (µs) against synthetic models of 10, 100 and 1000 places (5 samples of
/// 300 words each over the 512 leaves of a branching-8, depth-3 vocabulary).
pub fn query_timing() -> anyhow::Result<Vec<QueryTiming>> {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let descriptors: Vec<Vec<f32>> = (0..4096)
        .map(|_| (0..24).map(|_| rng.random::<f32>()).collect())
        .collect();
    let vocab = train(
        &descriptors,
        &VocabParams {
            branching: 8,
            depth: 3,
            seed: 1,
            ..VocabParams::default()
        },
    )?;
    let leaves: Vec<u32> = vocab.leaves().collect();
    let counts = |rng: &mut ChaCha8Rng| -> BTreeMap<u32, u32> {
        (0..300)
            .map(|_| (leaves[rng.random_range(0..leaves.len())], 1))
            .collect()
    };
    let mut out = Vec::new();
    for n in [10usize, 100, 1000] {
        let samples: Vec<Sample> = (0..n)
            .flat_map(|p| (0..5).map(move |_| p))
            .map(|p| (format!("p{p:04}"), counts(&mut rng)))
            .collect();
        let model = PlaceModel::build_from_vocabulary(&vocab, &samples)?;
        let queries: Vec<BTreeMap<u32, u32>> = (0..200).map(|_| counts(&mut rng)).collect();
        let time = |scoring: Scoring| {
            let t: Vec<f64> = queries
                .iter()
                .map(|q| {
                    let t0 = Instant::now();
                    std::hint::black_box(model.score(q, scoring));
                    t0.elapsed().as_secs_f64() * 1e6
                })
                .collect();
            median(t)
        };
        out.push(QueryTiming {
            places: n,
            leaf_us: time(Scoring::Leaf),
            hierarchical_us: time(Scoring::Hierarchical),
        });
    }
    Ok(out)
}

/// The whole suite: both designs with `frames` frames per panorama, and the query timing.
pub fn run(frames: usize) -> anyhow::Result<(Vec<PlacesRunReport>, Vec<QueryTiming>)> {
    let runs = vec![
        run_design(&paper()?, frames)?,
        run_design(&ten_rooms()?, frames)?,
    ];
    Ok((runs, query_timing()?))
}
