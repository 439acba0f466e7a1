//! The edge's use of the server's vocabulary tree (`asterism_model::vocab`): loading it with the
//! edge's descriptors checked, choosing the features it was trained for, and counting the words
//! of a frame.
//!
//! A vocabulary names its feature path by its metric: `l2` trees of [`DESCRIPTOR_DIM`]
//! components are the attention windows ([`FeatureExtractor`]), `hamming` trees of 256 bits the
//! binary keypoints ([`OrbExtractor`]).

use super::orb::{BINARY_BYTES, BinaryFeature, OrbExtractor, OrbParams};
use super::{DESCRIPTOR_DIM, Feature, FeatureExtractor, WordParams, WordsError};
use asterism_model::vocab::{Metric, VocabError, Vocabulary};
use std::collections::BTreeMap;

impl From<VocabError> for WordsError {
    fn from(e: VocabError) -> Self {
        WordsError::Vocabulary {
            field: e.field().to_string(),
            rule: e.to_string(),
        }
    }
}

/// The two feature paths of place recognition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeatureKind {
    /// A few hundred oriented corners with 256-bit steered tests ([`OrbExtractor`]); the default,
    /// as it recognizes more held-out frames (`asterism bench accuracy --suite places`).
    #[default]
    Binary,
    /// About 20 salient attention windows with 24 statistics each ([`FeatureExtractor`]), the
    /// TF-IDF paper's precategorizer.
    Windows,
}

impl std::str::FromStr for FeatureKind {
    type Err = String;

    /// `binary` or `windows`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "binary" => Ok(FeatureKind::Binary),
            "windows" => Ok(FeatureKind::Windows),
            other => Err(format!(
                "`{other}` is not a feature path: binary or windows"
            )),
        }
    }
}

impl FeatureKind {
    /// The feature path of a vocabulary, from its metric.
    pub fn of(vocabulary: &Vocabulary) -> Self {
        match vocabulary.metric {
            Metric::L2 => FeatureKind::Windows,
            Metric::Hamming => FeatureKind::Binary,
        }
    }

    /// Descriptor length a vocabulary of this path must have (`dim`: components or bits).
    pub fn dim(self) -> usize {
        match self {
            FeatureKind::Windows => DESCRIPTOR_DIM,
            FeatureKind::Binary => BINARY_BYTES * 8,
        }
    }
}

/// Checks a vocabulary with the server's rules and that its descriptors are one of this edge's
/// feature paths (24 components for `l2`, 256 bits for `hamming`); errors name the field
/// (`vocabulary.dim`, …).
pub fn check_vocabulary(vocabulary: &Vocabulary) -> Result<(), WordsError> {
    vocabulary.validate()?;
    let kind = FeatureKind::of(vocabulary);
    if vocabulary.dim != kind.dim() {
        return Err(WordsError::Vocabulary {
            field: "vocabulary.dim".into(),
            rule: format!(
                "is {}, but this edge's {kind:?} descriptors have {}",
                vocabulary.dim,
                kind.dim()
            ),
        });
    }
    Ok(())
}

/// Parses a vocabulary JSON document (as `GET /v1/vocabularies/{id}` serves it) and
/// [checks](check_vocabulary) it.
pub fn load_vocabulary(text: &str) -> Result<Vocabulary, WordsError> {
    let vocabulary: Vocabulary =
        serde_json::from_str(text).map_err(|e| WordsError::Json(e.to_string()))?;
    check_vocabulary(&vocabulary)?;
    Ok(vocabulary)
}

/// How many of `features` fall in each leaf word of an `l2` `vocabulary` (word → count); words
/// with no feature are absent.
pub fn word_counts(vocabulary: &Vocabulary, features: &[Feature]) -> BTreeMap<u32, u32> {
    vocabulary.word_counts(features.iter().map(|f| &f.descriptor[..]))
}

/// [`word_counts`] of binary features in a `hamming` vocabulary.
pub fn binary_word_counts(
    vocabulary: &Vocabulary,
    features: &[BinaryFeature],
) -> BTreeMap<u32, u32> {
    let mut counts = BTreeMap::new();
    for f in features {
        *counts
            .entry(vocabulary.quantize_bits(&f.descriptor))
            .or_insert(0) += 1;
    }
    counts
}

/// The extractor of one feature path with its feature buffer, for frames of one size.
#[derive(Debug, Clone)]
pub enum WordExtractor {
    /// Attention windows.
    Windows(Box<FeatureExtractor>, Vec<Feature>),
    /// Binary keypoints.
    Binary(Box<OrbExtractor>, Vec<BinaryFeature>),
}

impl WordExtractor {
    /// An extractor of `kind` with default parameters for `width × height` frames.
    pub fn new(kind: FeatureKind, width: usize, height: usize) -> Result<Self, WordsError> {
        Ok(match kind {
            FeatureKind::Windows => WordExtractor::Windows(
                Box::new(FeatureExtractor::new(width, height, WordParams::default())?),
                Vec::new(),
            ),
            FeatureKind::Binary => WordExtractor::Binary(
                Box::new(OrbExtractor::new(width, height, OrbParams::default())?),
                Vec::new(),
            ),
        })
    }

    /// The extractor `vocabulary` was trained for.
    pub fn for_vocabulary(
        vocabulary: &Vocabulary,
        width: usize,
        height: usize,
    ) -> Result<Self, WordsError> {
        Self::new(FeatureKind::of(vocabulary), width, height)
    }

    /// The frame size (width, height) in pixels this extractor takes.
    pub fn size(&self) -> (usize, usize) {
        match self {
            WordExtractor::Windows(e, _) => e.size(),
            WordExtractor::Binary(e, _) => e.size(),
        }
    }

    /// Which path this is.
    pub fn kind(&self) -> FeatureKind {
        match self {
            WordExtractor::Windows(..) => FeatureKind::Windows,
            WordExtractor::Binary(..) => FeatureKind::Binary,
        }
    }

    /// Extracts the features of one RGB8 frame and keeps them for [`counts`](Self::counts) and
    /// [`descriptors`](Self::descriptors); returns how many there are.
    pub fn extract(&mut self, rgb: &[u8]) -> Result<usize, WordsError> {
        match self {
            WordExtractor::Windows(e, out) => e.extract(rgb, out).map(|_| out.len()),
            WordExtractor::Binary(e, out) => e.extract(rgb, out).map(|_| out.len()),
        }
    }

    /// The last frame's word counts in `vocabulary`, which must be of this path (check with
    /// [`FeatureKind::of`]; [`word_counts`](Self::word_counts) does).
    pub fn counts(&self, vocabulary: &Vocabulary) -> BTreeMap<u32, u32> {
        match self {
            WordExtractor::Windows(_, f) => word_counts(vocabulary, f),
            WordExtractor::Binary(_, f) => binary_word_counts(vocabulary, f),
        }
    }

    /// Extracts one frame and counts its words in `vocabulary`. Fails, naming `vocabulary.metric`,
    /// when the vocabulary is of the other feature path.
    pub fn word_counts(
        &mut self,
        rgb: &[u8],
        vocabulary: &Vocabulary,
    ) -> Result<BTreeMap<u32, u32>, WordsError> {
        if FeatureKind::of(vocabulary) != self.kind() {
            return Err(WordsError::Vocabulary {
                field: "vocabulary.metric".into(),
                rule: format!(
                    "is for {:?} features, this extractor makes {:?}",
                    FeatureKind::of(vocabulary),
                    self.kind()
                ),
            });
        }
        self.extract(rgb)?;
        Ok(self.counts(vocabulary))
    }

    /// The last frame's descriptors as the body rows of `POST /v1/vocabularies`: numbers for
    /// windows, lowercase hex strings for binary features.
    pub fn descriptors(&self) -> Vec<serde_json::Value> {
        match self {
            WordExtractor::Windows(_, f) => f
                .iter()
                .map(|f| serde_json::json!(f.descriptor.to_vec()))
                .collect(),
            WordExtractor::Binary(_, f) => f
                .iter()
                .map(|f| serde_json::Value::String(asterism_model::vocab::to_hex(&f.descriptor)))
                .collect(),
        }
    }
}
