//! The edge's use of the server's vocabulary tree (`asterism_model::vocab`): loading it with the
//! edge's descriptor dimension checked, and counting the words of a frame's features.

use super::{DESCRIPTOR_DIM, Feature, WordsError};
use asterism_model::vocab::{VocabError, Vocabulary};
use std::collections::BTreeMap;

impl From<VocabError> for WordsError {
    fn from(e: VocabError) -> Self {
        WordsError::Vocabulary {
            field: e.field().to_string(),
            rule: e.to_string(),
        }
    }
}

/// Checks a vocabulary with the server's rules and that its descriptors are this edge's
/// ([`DESCRIPTOR_DIM`] components); errors name the field (`vocabulary.dim`, …).
pub fn check_vocabulary(vocabulary: &Vocabulary) -> Result<(), WordsError> {
    vocabulary.validate()?;
    if vocabulary.dim != DESCRIPTOR_DIM {
        return Err(WordsError::Vocabulary {
            field: "vocabulary.dim".into(),
            rule: format!(
                "is {}, but this edge's descriptors have {DESCRIPTOR_DIM} components",
                vocabulary.dim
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

/// How many of `features` fall in each leaf word of `vocabulary` (word → count); words with no
/// feature are absent.
pub fn word_counts(vocabulary: &Vocabulary, features: &[Feature]) -> BTreeMap<u32, u32> {
    vocabulary.word_counts(features.iter().map(|f| &f.descriptor[..]))
}
