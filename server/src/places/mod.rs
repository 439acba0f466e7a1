//! Place recognition: which room a robot is in, from the visual words its edge reports.
//!
//! Pure maths, no I/O. After the TF*IDF self-localisation paper (SeeAsYou):
//!
//! 1. `asterism_model::vocab`: a hierarchical k-means vocabulary (k-means tree) trained on descriptors; its
//!    levels are the paper's category levels, its leaves the words the edge sends.
//! 2. [`tfidf`]: place models — each place's samples summed into one document, TF*IDF weights,
//!    leaf, hierarchical and L1 scoring through inverted indices.
//! 3. [`decide`]: a rejection threshold calibrated on the training data, and a per-robot
//!    short-term memory with an adjacency map that flags probable new places.

pub mod decide;
pub mod tfidf;
pub mod tree;

#[cfg(test)]
mod decide_tests;
#[cfg(test)]
mod tfidf_tests;

pub use asterism_model::vocab::{Node, VocabError, VocabParams, Vocabulary, train, train_flat};
pub use decide::{
    Adjacency, CalibrationParams, DecisionStatus, PlaceDecision, Recognizer, RecognizerParams,
    Threshold,
};
pub use tfidf::{
    ModelStats, PlaceModel, PlaceScore, PlaceStats, PlacesError, Sample, Scoring, WordCounts,
};
pub use tree::WordTree;
