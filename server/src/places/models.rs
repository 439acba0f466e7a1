//! Place models built from the stored samples, cached per (map, vocabulary) and rebuilt after any
//! change of the map's places, adjacency or samples (retraining needs no restart), and the
//! scoring of a robot's visual words against them.

use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use asterism_localize::places::{
    Adjacency, CalibrationParams, PlaceModel, PlacesError, Sample, Scoring, Threshold,
};
use asterism_model::vocab::Vocabulary;

use super::PlaceEvidence;
use crate::store::Store;

/// Why there is no place model to score with.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The vocabulary does not exist.
    #[error("vocabulary `{0}` does not exist")]
    NoVocabulary(String),
    /// The map has no training samples in the vocabulary.
    #[error("map `{map}` has no training samples in vocabulary `{vocabulary}`: record some first")]
    NoSamples {
        /// The map.
        map: String,
        /// The vocabulary.
        vocabulary: String,
    },
    /// The database failed.
    #[error("database: {0}")]
    Store(#[from] sqlx::Error),
    /// A stored vocabulary or sample set does not make a model (a bug or a damaged database).
    #[error("stored place data: {0}")]
    Corrupt(String),
}

/// One built model with what recognition needs beside it.
pub struct BuiltModel {
    /// The vocabulary the samples are in.
    pub vocabulary: Vocabulary,
    /// TF-IDF model of the map's places.
    pub model: PlaceModel,
    /// Calibrated rejection threshold per scoring (`None` when no training sample is recognised).
    pub thresholds: BTreeMap<&'static str, Option<f64>>,
    /// The map's adjacency edges.
    pub adjacency: Arc<Adjacency>,
    /// Place names by id.
    pub names: Arc<BTreeMap<String, String>>,
    /// Each place's landmark ids.
    pub landmarks: Arc<BTreeMap<String, Vec<String>>>,
    /// Training samples the model was built from.
    pub samples: usize,
    /// Distinguishes this build from every other one (robots restart their place memory).
    pub generation: u64,
}

impl BuiltModel {
    /// What this model says about one observation's word counts: every place's leaf TF-IDF score
    /// and the calibrated leaf threshold (0 when none could be calibrated).
    pub fn evidence(&self, counts: &BTreeMap<u32, u32>) -> PlaceEvidence {
        let threshold = self
            .thresholds
            .get("leaf")
            .copied()
            .flatten()
            .unwrap_or(0.0);
        PlaceEvidence {
            scores: self.model.score(counts, Scoring::Leaf),
            threshold: Threshold::fixed(threshold),
            adjacency: self.adjacency.clone(),
            names: self.names.clone(),
            model: self.generation,
            landmarks: self.landmarks.clone(),
        }
    }
}

/// Builds so far, for [`BuiltModel::generation`].
static BUILDS: AtomicU64 = AtomicU64::new(0);

/// A cache entry: a model, or why there is none (remembered too, so a robot sending words to a map
/// without trained places costs no database read per observation).
#[derive(Clone)]
enum Cached {
    Built(Arc<BuiltModel>),
    /// The vocabulary does not exist.
    NoVocabulary,
    /// The map has no samples in the vocabulary.
    NoSamples,
}

/// The scorings whose thresholds are calibrated, with their names in the API.
pub const SCORINGS: [(Scoring, &str); 3] = [
    (Scoring::Leaf, "leaf"),
    (Scoring::Hierarchical, "hierarchical"),
    (Scoring::L1, "l1"),
];

/// The cache; cheap to share.
#[derive(Default)]
pub struct PlaceModels {
    built: Mutex<HashMap<(String, String), Cached>>,
}

impl PlaceModels {
    /// Drops the models of `map_id` (its places, edges or samples changed).
    pub fn invalidate(&self, map_id: &str) {
        self.lock().retain(|(m, _), _| m != map_id);
    }

    /// Drops every model (a vocabulary was added or deleted).
    pub fn invalidate_all(&self) {
        self.lock().clear();
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<(String, String), Cached>> {
        self.built.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn cached(&self, key: &(String, String)) -> Option<Result<Arc<BuiltModel>, ModelError>> {
        let (map, vocabulary) = key.clone();
        Some(match self.lock().get(key)? {
            Cached::Built(b) => Ok(b.clone()),
            Cached::NoVocabulary => Err(ModelError::NoVocabulary(vocabulary)),
            Cached::NoSamples => Err(ModelError::NoSamples { map, vocabulary }),
        })
    }

    /// The model of `map_id` in `vocabulary_id`, built from the store when not cached.
    pub async fn get(
        &self,
        store: &Store,
        map_id: &str,
        vocabulary_id: &str,
    ) -> Result<Arc<BuiltModel>, ModelError> {
        let key = (map_id.to_string(), vocabulary_id.to_string());
        if let Some(c) = self.cached(&key) {
            return c;
        }
        let Some(doc) = store.vocabulary(vocabulary_id).await? else {
            self.lock().insert(key.clone(), Cached::NoVocabulary);
            return Err(ModelError::NoVocabulary(key.1));
        };
        let vocabulary: Vocabulary = serde_json::from_str(&doc)
            .map_err(|e| ModelError::Corrupt(format!("vocabulary `{vocabulary_id}`: {e}")))?;
        let samples: Vec<Sample> = store
            .samples(map_id, vocabulary_id)
            .await?
            .into_iter()
            .map(|s| (s.place_id, s.counts))
            .collect();
        if samples.is_empty() {
            self.lock().insert(key.clone(), Cached::NoSamples);
            let (map, vocabulary) = key;
            return Err(ModelError::NoSamples { map, vocabulary });
        }
        let edges = store.adjacency(map_id).await?;
        let places = store.list_places(map_id).await?;
        let landmarks = places
            .iter()
            .map(|p| (p.id.clone(), p.landmarks.clone()))
            .collect();
        let names = places.into_iter().map(|p| (p.id, p.name)).collect();
        let built = tokio::task::spawn_blocking(move || {
            build(vocabulary, &samples, &edges, (names, landmarks))
        })
        .await
        .map_err(|e| ModelError::Corrupt(format!("model build stopped: {e}")))?
        .map_err(|e| ModelError::Corrupt(format!("samples of map `{map_id}`: {e}")))?;
        tracing::info!(map = %map_id, vocabulary = %vocabulary_id, places = built.model.places().len(), samples = built.samples, "place model built");
        let built = Arc::new(built);
        self.lock().insert(key, Cached::Built(built.clone()));
        Ok(built)
    }
}

fn build(
    vocabulary: Vocabulary,
    samples: &[Sample],
    edges: &[(String, String)],
    (names, landmarks): (BTreeMap<String, String>, BTreeMap<String, Vec<String>>),
) -> Result<BuiltModel, PlacesError> {
    let model = PlaceModel::build_from_vocabulary(&vocabulary, samples)?;
    let thresholds = SCORINGS
        .iter()
        .map(|(scoring, name)| {
            let params = CalibrationParams {
                scoring: *scoring,
                ..CalibrationParams::default()
            };
            (
                *name,
                Threshold::calibrate(&model, samples, &params)
                    .ok()
                    .map(|t| t.value),
            )
        })
        .collect();
    Ok(BuiltModel {
        vocabulary,
        thresholds,
        adjacency: Arc::new(Adjacency::new(
            edges.iter().map(|(a, b)| (a.as_str(), b.as_str())),
        )),
        names: Arc::new(names),
        landmarks: Arc::new(landmarks),
        samples: samples.len(),
        generation: BUILDS.fetch_add(1, Ordering::Relaxed),
        model,
    })
}
