//! A robot's room: the place scores of each observation's visual words (from the map's place
//! model, [`super::BuiltModel::evidence`]) decided with the robot's short-term memory and the
//! map's adjacency ([`Recognizer`]), published with the pose.

use std::collections::BTreeMap;
use std::sync::Arc;

use asterism_localize::places::{
    Adjacency, DecisionStatus, PlaceScore, Recognizer, RecognizerParams, Threshold,
};

/// Each place's landmark ids.
pub type PlaceLandmarks = Arc<BTreeMap<String, Vec<String>>>;

/// What the map's place model said about one observation's words.
#[derive(Debug, Clone)]
pub struct PlaceEvidence {
    /// Every place's score, best first.
    pub scores: Vec<PlaceScore>,
    /// The rejection threshold calibrated on the training samples.
    pub threshold: Threshold,
    /// The map's adjacency edges.
    pub adjacency: Arc<Adjacency>,
    /// Place names by id.
    pub names: Arc<BTreeMap<String, String>>,
    /// Identifies the model (vocabulary and build); a new model restarts the memory.
    pub model: u64,
    /// Each place's landmark ids.
    pub landmarks: PlaceLandmarks,
}

/// The decision published with the pose.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaceView {
    /// The place the robot is believed to be in.
    pub id: Option<String>,
    /// Its name.
    pub name: Option<String>,
    /// The latest words' best place and score.
    pub best: Option<(String, f64)>,
    /// The runner-up and its score.
    pub runner_up: Option<(String, f64)>,
    /// True when the latest best score is below the threshold.
    pub unknown: bool,
    /// What the memory concluded (`known`, `unknown` or `probable_new_place` on the wire).
    pub status: DecisionStatus,
}

/// One robot's place memory.
#[derive(Debug, Default)]
pub struct PlaceMemory {
    recognizer: Option<(u64, Recognizer)>,
    /// Each place's landmark ids and the adjacency, from the latest evidence.
    landmarks: Option<(PlaceLandmarks, Arc<Adjacency>)>,
}

impl PlaceMemory {
    /// Decides on `evidence`; `None` when the memory could not be set up (logged).
    pub fn decide(&mut self, robot: &str, evidence: &PlaceEvidence) -> Option<PlaceView> {
        if self
            .recognizer
            .as_ref()
            .is_none_or(|(m, _)| *m != evidence.model)
        {
            match Recognizer::new((*evidence.adjacency).clone(), RecognizerParams::default()) {
                Ok(r) => self.recognizer = Some((evidence.model, r)),
                Err(e) => {
                    tracing::warn!(robot, error = %e, "place memory not set up");
                    return None;
                }
            }
        }
        self.landmarks = Some((evidence.landmarks.clone(), evidence.adjacency.clone()));
        let (_, rec) = self.recognizer.as_mut()?;
        let d = rec.decide(&evidence.scores, &evidence.threshold);
        if d.status == DecisionStatus::ProbableNewPlace {
            tracing::info!(robot, best = ?d.best, current = ?d.current, "words point to a place not adjacent to the current one: probable new place");
        }
        let id = d.current.clone();
        Some(PlaceView {
            name: id.as_ref().and_then(|i| evidence.names.get(i).cloned()),
            id,
            best: d.best,
            runner_up: d.runner_up,
            unknown: d.status == DecisionStatus::Unknown,
            status: d.status,
        })
    }

    /// The landmark ids of `place` and of the places adjacent to it (a frame near a doorway sees
    /// the next room's ceiling), from the latest evidence; `None` before any evidence.
    pub fn landmarks_near(&self, place: &str) -> Option<Vec<String>> {
        let (landmarks, adjacency) = self.landmarks.as_ref()?;
        Some(
            landmarks
                .iter()
                .filter(|(p, _)| p.as_str() == place || adjacency.is_adjacent(p, place))
                .flat_map(|(_, l)| l.iter().cloned())
                .collect(),
        )
    }
}
