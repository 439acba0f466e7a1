//! Place recognition, in one home: which room a robot is in, from the visual words its edge
//! reports. After the TF*IDF self-localisation paper (SeeAsYou):
//!
//! 1. `asterism_model::vocab`: the hierarchical k-means vocabulary (k-means tree) trained on
//!    descriptors; its levels are the paper's category levels, its leaves the words the edge sends.
//! 2. [`tfidf`]: place models — each place's samples summed into one document, TF*IDF weights,
//!    leaf, hierarchical and L1 scoring through inverted indices ([`tree`]: the parent map they
//!    need). Pure maths.
//! 3. [`decide`]: a rejection threshold calibrated on the training data, and the short-term
//!    memory with an adjacency map that flags probable new places. Pure maths.
//!    [`sequence`]: the best adjacency-consistent path of places over a robot's recent frames
//!    (SeqSLAM-style sequence matching), which confirms or corrects a single frame. Pure maths.
//! 4. [`models`]: the models built from the stored samples, cached per map and vocabulary, and
//!    the [evidence](BuiltModel::evidence) they give about one observation's words.
//! 5. [`memory`]: one robot's place memory, deciding on that evidence observation after
//!    observation ([`PlaceView`], published with the pose).

pub mod decide;
mod error;
pub mod memory;
pub mod models;
pub mod sequence;
pub mod tfidf;
pub mod tree;

pub use asterism_model::vocab::{
    Metric, Node, VocabError, VocabParams, Vocabulary, parse_hex, train, train_binary, train_flat,
};
pub use decide::{
    Adjacency, CalibrationParams, DecisionStatus, PlaceDecision, Recognizer, RecognizerParams,
    Threshold,
};
pub use error::PlacesError;
pub use memory::{PlaceEvidence, PlaceLandmarks, PlaceMemory, PlaceView};
pub use models::{BuiltModel, ModelError, PlaceModels, SCORINGS};
pub use sequence::SequenceMatcher;
pub use tfidf::{ModelStats, PlaceModel, PlaceScore, PlaceStats, Sample, Scoring, WordCounts};
pub use tree::WordTree;
