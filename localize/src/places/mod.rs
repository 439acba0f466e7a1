//! Place recognition's maths: which room a robot is in, from the visual words its edge reports.
//! After the TF*IDF self-localisation paper (SeeAsYou):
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
//!
//! The server builds the models from the stored samples, caches them and keeps each robot's place
//! memory (`asterism_server::places`).

mod decide;
mod error;
mod sequence;
mod tfidf;
mod tree;

pub use decide::{
    Adjacency, CalibrationParams, DecisionStatus, PlaceDecision, Recognizer, RecognizerParams,
    Threshold,
};
pub use error::PlacesError;
pub use tfidf::{ModelStats, PlaceModel, PlaceScore, PlaceStats, Sample, Scoring};
pub use tree::WordTree;
