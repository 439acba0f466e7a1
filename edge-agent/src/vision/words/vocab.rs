//! The vocabulary tree downloaded from the server, and quantization of descriptors to words.

use super::{DESCRIPTOR_DIM, Feature, WordsError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Deepest vocabulary tree accepted (levels below the root). 10 levels of branching 2 already give
/// 1024 words; real vocabularies use e.g. branching 10, depth 3.
pub const MAX_DEPTH: usize = 16;

/// A hierarchical k-means vocabulary (a "vocabulary tree"), as the server publishes it:
/// `{"id", "dim", "branching", "depth", "nodes": [{"centroid", "children", "parent", "level"}]}`.
/// Node 0 is the root; a word is the index of a leaf node (a node without children).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vocabulary {
    /// Vocabulary id chosen by the server (sent back with word counts).
    pub id: String,
    /// Descriptor dimension; must equal [`DESCRIPTOR_DIM`].
    pub dim: usize,
    /// Most children per node (the k of the k-means), at least 2.
    pub branching: usize,
    /// Most levels below the root, 1..=[`MAX_DEPTH`].
    pub depth: usize,
    /// The tree's nodes; node 0 is the root.
    pub nodes: Vec<VocabNode>,
}

/// One node of a [`Vocabulary`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VocabNode {
    /// Cluster centre in descriptor space (`dim` components, same units as the descriptor).
    pub centroid: Vec<f32>,
    /// Indices of the child nodes; empty for a leaf (a word).
    pub children: Vec<u32>,
    /// Index of the parent node; `null` for the root.
    pub parent: Option<u32>,
    /// Depth of the node: 0 for the root, parent's level + 1 otherwise.
    pub level: u8,
}

/// Builds a [`WordsError::Vocabulary`].
fn bad<T>(field: String, rule: &str) -> Result<T, WordsError> {
    Err(WordsError::Vocabulary {
        field,
        rule: rule.to_string(),
    })
}

impl Vocabulary {
    /// Parses and [validates](Self::validate) a vocabulary JSON document.
    pub fn from_json(text: &str) -> Result<Self, WordsError> {
        let vocabulary: Self =
            serde_json::from_str(text).map_err(|e| WordsError::Json(e.to_string()))?;
        vocabulary.validate()?;
        Ok(vocabulary)
    }

    /// Checks the dimensions, indices and tree shape; the first broken rule is returned with its
    /// field path (`dim`, `nodes[12].children[1]`, ...). Rules: `dim` = [`DESCRIPTOR_DIM`];
    /// `branching` ≥ 2; `depth` in 1..=[`MAX_DEPTH`]; node 0 is a root (no parent, level 0) with
    /// children; every centroid has `dim` finite components; a node has at most `branching`
    /// children, each a valid index other than the root, listed once, whose `parent` is that node
    /// and whose `level` is one more; every other node has a parent that lists it; no level exceeds
    /// `depth`. Together these make the nodes one tree reachable from the root.
    pub fn validate(&self) -> Result<(), WordsError> {
        if self.dim != DESCRIPTOR_DIM {
            return bad("dim".into(), &format!("must be {DESCRIPTOR_DIM}"));
        }
        if self.branching < 2 {
            return bad("branching".into(), "must be at least 2");
        }
        if !(1..=MAX_DEPTH).contains(&self.depth) {
            return bad("depth".into(), &format!("must be within 1..={MAX_DEPTH}"));
        }
        if self.nodes.is_empty() || self.nodes.len() > u32::MAX as usize {
            return bad("nodes".into(), "must hold 1..=2^32-1 nodes");
        }
        let root = &self.nodes[0];
        if root.parent.is_some() {
            return bad("nodes[0].parent".into(), "the root must have no parent");
        }
        if root.level != 0 {
            return bad("nodes[0].level".into(), "the root must be at level 0");
        }
        if root.children.is_empty() {
            return bad("nodes[0].children".into(), "the root needs children");
        }
        for (i, node) in self.nodes.iter().enumerate() {
            self.validate_node(i, node)?;
        }
        Ok(())
    }

    /// Checks one node's centroid, level, children and parent link.
    fn validate_node(&self, i: usize, node: &VocabNode) -> Result<(), WordsError> {
        let f = format!("nodes[{i}]");
        if node.centroid.len() != self.dim || !node.centroid.iter().all(|v| v.is_finite()) {
            return bad(format!("{f}.centroid"), "needs `dim` finite components");
        }
        if usize::from(node.level) > self.depth {
            return bad(format!("{f}.level"), "exceeds the vocabulary's depth");
        }
        if node.children.len() > self.branching {
            return bad(format!("{f}.children"), "more children than `branching`");
        }
        for (j, &c) in node.children.iter().enumerate() {
            let cf = format!("{f}.children[{j}]");
            let Some(child) = self.nodes.get(c as usize).filter(|_| c != 0) else {
                return bad(cf, "not a node index other than the root");
            };
            if node.children[..j].contains(&c) {
                return bad(cf, "listed twice");
            }
            if child.parent != Some(i as u32) {
                return bad(cf, "the child's `parent` is not this node");
            }
            if usize::from(child.level) != usize::from(node.level) + 1 {
                return bad(cf, "the child's `level` is not this node's level + 1");
            }
        }
        if i != 0 {
            let lists_me = node
                .parent
                .and_then(|p| self.nodes.get(p as usize))
                .is_some_and(|p| p.children.contains(&(i as u32)));
            if !lists_me {
                return bad(
                    format!("{f}.parent"),
                    "must be a node that lists this one as a child",
                );
            }
        }
        Ok(())
    }

    /// Whether `node` is a leaf (a word): a valid index without children.
    pub fn is_leaf(&self, node: u32) -> bool {
        self.nodes
            .get(node as usize)
            .is_some_and(|n| n.children.is_empty())
    }

    /// Indices of all leaves (the words), ascending.
    pub fn words(&self) -> Vec<u32> {
        (0..self.nodes.len() as u32)
            .filter(|&i| self.is_leaf(i))
            .collect()
    }

    /// The word of `descriptor`: greedy descent from the root, at each node to the child whose
    /// centroid is nearest in L2 (ties: the first listed), until a leaf. On a vocabulary that
    /// passes [`validate`](Self::validate) the result is always a leaf; on an invalid one it never
    /// panics but may stop at an inner node.
    pub fn quantize(&self, descriptor: &[f32; DESCRIPTOR_DIM]) -> u32 {
        let mut current = 0u32;
        // A valid tree is at most `MAX_DEPTH` deep; the bound also stops cycles of a broken one.
        for _ in 0..=MAX_DEPTH {
            let Some(node) = self.nodes.get(current as usize) else {
                break;
            };
            let mut best: Option<(u32, f32)> = None;
            for &c in &node.children {
                let Some(child) = self.nodes.get(c as usize) else {
                    continue;
                };
                let d = squared_distance(&child.centroid, descriptor);
                if best.is_none_or(|(_, bd)| d < bd) {
                    best = Some((c, d));
                }
            }
            match best {
                Some((c, _)) => current = c,
                None => break,
            }
        }
        current
    }

    /// How many of `features` fall in each word (word → count); words with no feature are absent.
    pub fn word_counts(&self, features: &[Feature]) -> BTreeMap<u32, u32> {
        let mut counts = BTreeMap::new();
        for f in features {
            *counts.entry(self.quantize(&f.descriptor)).or_insert(0) += 1;
        }
        counts
    }
}

/// Squared L2 distance between a centroid and a descriptor (missing components count as 0).
fn squared_distance(centroid: &[f32], descriptor: &[f32; DESCRIPTOR_DIM]) -> f32 {
    descriptor
        .iter()
        .enumerate()
        .map(|(k, &v)| {
            let d = v - centroid.get(k).copied().unwrap_or(0.0);
            d * d
        })
        .sum()
}
