//! The parent map of a vocabulary tree: what place models need to know about words (which
//! are leaves, their levels, their ancestors), without the centroids.

#[cfg(test)]
use super::error::PlacesError;
use asterism_model::vocab::Vocabulary;

#[cfg(test)]
fn invalid(field: impl Into<String>, reason: impl Into<String>) -> PlacesError {
    PlacesError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// The parent map of a vocabulary tree: what a place model needs to know about words.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WordTree {
    parents: Vec<Option<u32>>,
    levels: Vec<u8>,
    leaf: Vec<bool>,
}

impl WordTree {
    /// The parent map of a (validated) vocabulary.
    pub(crate) fn from_vocabulary(vocab: &Vocabulary) -> Self {
        let parents = vocab.nodes.iter().map(|n| n.parent).collect();
        let levels = vocab.nodes.iter().map(|n| n.level).collect();
        let leaf = vocab.nodes.iter().map(|n| n.children.is_empty()).collect();
        Self {
            parents,
            levels,
            leaf,
        }
    }

    /// A tree from `parents[word]`: `parents[0]` must be `None` (the root), every other entry
    /// `Some(p)` with `p < word` (breadth-first order, as `asterism_model::vocab::train` produces).
    #[cfg(test)]
    pub(crate) fn from_parents(parents: &[Option<u32>]) -> Result<Self, PlacesError> {
        if parents.first() != Some(&None) {
            return Err(invalid(
                "parents[0]",
                "the root must exist and have no parent",
            ));
        }
        let mut levels = vec![0u8; parents.len()];
        let mut leaf = vec![true; parents.len()];
        for (i, p) in parents.iter().enumerate().skip(1) {
            let p = p.filter(|&p| (p as usize) < i);
            let Some(p) = p else {
                return Err(invalid(
                    format!("parents[{i}]"),
                    "must be an index below the node's own",
                ));
            };
            levels[i] = levels[p as usize].saturating_add(1);
            leaf[p as usize] = false;
        }
        Ok(Self {
            parents: parents.to_vec(),
            levels,
            leaf,
        })
    }

    /// Number of nodes (words) including the root.
    pub fn len(&self) -> usize {
        self.parents.len()
    }

    /// Whether the tree has no nodes (never true for a constructed tree).
    pub fn is_empty(&self) -> bool {
        self.parents.is_empty()
    }

    /// Whether `word` is a leaf (false if out of range).
    pub fn is_leaf(&self, word: u32) -> bool {
        self.leaf.get(word as usize).copied().unwrap_or(false)
    }

    /// Level of `word` (0 = root); `None` if out of range.
    pub fn level(&self, word: u32) -> Option<u8> {
        self.levels.get(word as usize).copied()
    }

    /// `word`, its parent, … excluding the root; empty for the root or out of range.
    pub fn ancestors(&self, word: u32) -> impl Iterator<Item = u32> + '_ {
        let start = (word != 0 && (word as usize) < self.len()).then_some(word);
        std::iter::successors(start, |&w| self.parents[w as usize].filter(|&p| p != 0))
    }
}

impl From<&Vocabulary> for WordTree {
    fn from(vocab: &Vocabulary) -> Self {
        Self::from_vocabulary(vocab)
    }
}
