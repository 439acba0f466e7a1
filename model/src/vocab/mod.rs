//! Hierarchical k-means vocabulary (a k-means tree, "vocabulary tree"): the visual words of place
//! recognition. The tree's levels are the paper's category levels; its leaves are the most
//! specific categories.
//!
//! Training clusters the descriptors at the root into `branching` groups with k-means (k-means++
//! seeding from a seeded ChaCha8 generator, then Lloyd iterations), and recurses into every group
//! until `depth` levels exist below the root or a group is too small to split.
//!
//! Two kinds of descriptors have trees ([`Metric`]): real-valued vectors compared by Euclidean
//! distance (k-means, [`train`]) and bit strings compared by Hamming distance (k-majority,
//! [`train_binary`], in `binary`). Both share the tree, its words and its JSON document.

mod binary;
mod kmeans;
#[cfg(test)]
mod tests;
mod tree;
mod validate;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use binary::{hamming, parse_hex, to_hex, train_binary};
use binary::{hex_bits, nearest_bits};
use kmeans::{Builder, nearest};

/// Smallest accepted `branching` (children per inner node).
pub const MIN_BRANCHING: usize = 2;
/// Largest accepted `branching`.
pub const MAX_BRANCHING: usize = 64;
/// Largest accepted `depth` (levels below the root).
pub const MAX_DEPTH: usize = 6;
/// Largest accepted descriptor dimension (number of `f32` components).
pub const MAX_DIM: usize = 4096;
/// Largest accepted number of nodes of an uploaded vocabulary.
pub const MAX_NODES: usize = 1 << 22;

/// A problem with training parameters, training descriptors or an imported vocabulary. Every
/// variant names the offending field (`params.branching`, `descriptors[7][3]`,
/// `vocabulary.nodes[12].children[1]`).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum VocabError {
    /// A size parameter lies outside its accepted range.
    #[error("{field} = {value} is outside {min}..={max}")]
    OutOfRange {
        /// The offending field.
        field: String,
        /// The value given.
        value: usize,
        /// Smallest accepted value.
        min: usize,
        /// Largest accepted value.
        max: usize,
    },
    /// A vector has the wrong number of components.
    #[error("{field} has {found} components, expected {expected}")]
    DimMismatch {
        /// The offending field.
        field: String,
        /// The vocabulary's or the first descriptor's dimension.
        expected: usize,
        /// The length found.
        found: usize,
    },
    /// A component is NaN or infinite.
    #[error("{field} is not finite")]
    NonFinite {
        /// The offending field.
        field: String,
    },
    /// Fewer descriptors than `max(params.min_descriptors, params.branching)`.
    #[error("{field}: {found} descriptors given, at least {needed} needed")]
    TooFewDescriptors {
        /// The offending field.
        field: String,
        /// Descriptors needed.
        needed: usize,
        /// Descriptors given.
        found: usize,
    },
    /// The tree structure or the JSON is inconsistent.
    #[error("{field}: {reason}")]
    Invalid {
        /// The offending field.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

impl VocabError {
    /// The offending field (`params.branching`, `descriptors[7][3]`, `vocabulary.nodes[0]…`).
    pub fn field(&self) -> &str {
        match self {
            Self::OutOfRange { field, .. }
            | Self::DimMismatch { field, .. }
            | Self::NonFinite { field, .. }
            | Self::TooFewDescriptors { field, .. }
            | Self::Invalid { field, .. } => field,
        }
    }
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> VocabError {
    VocabError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

fn check_range(field: &str, value: usize, min: usize, max: usize) -> Result<(), VocabError> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(VocabError::OutOfRange {
            field: field.into(),
            value,
            min,
            max,
        })
    }
}

/// Training parameters of [`train`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default)]
pub struct VocabParams {
    /// Children per inner node, the k of each k-means (2..=64, default 8).
    pub branching: usize,
    /// Levels below the root (1..=6, default 3); `branching^depth` leaves at most.
    pub depth: usize,
    /// Maximum Lloyd iterations per k-means (default 20; stops early once assignments settle).
    pub iterations: usize,
    /// Seed of the ChaCha8 generator used by k-means++ seeding; equal seeds give equal trees.
    pub seed: u64,
    /// Minimum number of training descriptors (default 0); at least `branching` are always needed.
    pub min_descriptors: usize,
}

impl Default for VocabParams {
    fn default() -> Self {
        Self {
            branching: 8,
            depth: 3,
            iterations: 20,
            seed: 0,
            min_descriptors: 0,
        }
    }
}

impl VocabParams {
    /// Checks the ranges of `branching` and `depth`; errors name `params.<field>`.
    pub fn validate(&self) -> Result<(), VocabError> {
        check_range(
            "params.branching",
            self.branching,
            MIN_BRANCHING,
            MAX_BRANCHING,
        )?;
        check_range("params.depth", self.depth, 1, MAX_DEPTH)?;
        check_range("params.iterations", self.iterations, 0, 10_000)
    }
}

/// How a vocabulary's descriptors are compared, which decides the kind of centre its nodes have.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Metric {
    /// Real-valued descriptors (`dim` `f32` components), squared Euclidean distance, k-means
    /// centres in [`Node::centroid`]. The default, so documents without `metric` keep their meaning.
    #[default]
    L2,
    /// Bit strings of `dim` bits (`dim` a multiple of 8), Hamming distance, k-majority centres in
    /// [`Node::bits`].
    Hamming,
}

/// One node of the k-means tree; its index in [`Vocabulary::nodes`] is its word.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Node {
    /// Cluster centre of an `l2` tree, `dim` finite components in the descriptor's own units;
    /// empty (and omitted from JSON) in a `hamming` tree.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub centroid: Vec<f32>,
    /// Cluster centre of a `hamming` tree: `dim / 8` bytes as a lowercase hex string (bit `i` is
    /// bit `i % 8` of byte `i / 8`); empty (and omitted) in an `l2` tree.
    #[serde(default, skip_serializing_if = "Vec::is_empty", with = "hex_bits")]
    #[cfg_attr(feature = "openapi", schema(value_type = String))]
    pub bits: Vec<u8>,
    /// Indices of the child nodes (at most `branching`); empty for a leaf.
    pub children: Vec<u32>,
    /// Index of the parent node; `None` only for the root (node 0).
    pub parent: Option<u32>,
    /// Depth of the node: 0 for the root, `parent.level + 1` otherwise, at most `depth`.
    pub level: u8,
}

/// A trained vocabulary tree, serialised to JSON for the edge to download.
///
/// JSON schema (serde field names):
/// `{"id": string, "dim": uint, "branching": uint, "depth": uint, "metric": "l2" | "hamming",
/// "nodes": [Node, …]}` where each `Node` is `{"centroid": [f32; dim]` (l2) or `"bits": hex`
/// (hamming)`, "children": [uint], "parent": uint | null, "level": uint}`; `metric` defaults to `l2`.
///
/// * Node 0 is the root: `parent: null`, `level: 0`; its centroid is the mean of all training
///   descriptors and takes no part in quantisation.
/// * A word is a node index (`u32`). Every non-root node appears in exactly one `children` list,
///   that of its `parent`, and has `level = parent.level + 1 <= depth`.
/// * Leaves are the nodes with empty `children`. Leaves normally sit at level `depth`, but a
///   cluster with fewer descriptors than `branching` (or one that cannot be split) becomes a
///   leaf early, at a smaller level.
/// * The edge quantises a descriptor by greedy descent from the root (nearest child centre by
///   Euclidean or Hamming distance, ties to the first child) and sends the **leaf** words with
///   their counts.
/// * `id` identifies the tree (for trained trees a hash of its content, see [`train`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Vocabulary {
    /// Identifier of this tree; place models are only valid with the tree they were built on.
    pub id: String,
    /// Descriptor dimension (components per centroid).
    pub dim: usize,
    /// Maximum number of children per node.
    pub branching: usize,
    /// Maximum level of a node (levels below the root).
    pub depth: usize,
    /// How descriptors are compared (`l2` when absent).
    #[serde(default)]
    pub metric: Metric,
    /// All nodes; index = word, node 0 = root.
    pub nodes: Vec<Node>,
}

/// Trains a vocabulary on descriptors given as one vector each (all of the same length).
///
/// Errors: `descriptors[i]` with another length than `descriptors[0]`, non-finite components,
/// too few descriptors, parameters out of range (see [`train_flat`]).
pub fn train(descriptors: &[Vec<f32>], params: &VocabParams) -> Result<Vocabulary, VocabError> {
    let dim = descriptors.first().map_or(0, Vec::len);
    let mut flat = Vec::with_capacity(dim * descriptors.len());
    for (i, d) in descriptors.iter().enumerate() {
        if d.len() != dim {
            let field = format!("descriptors[{i}]");
            return Err(VocabError::DimMismatch {
                field,
                expected: dim,
                found: d.len(),
            });
        }
        flat.extend_from_slice(d);
    }
    train_flat(&flat, dim.max(1), params)
}

/// Trains a vocabulary on `data.len() / dim` descriptors stored back to back in `data`.
///
/// The tree is built breadth first, so node indices grow level by level; one ChaCha8 stream
/// seeded with `params.seed` drives all k-means++ seedings, which makes training deterministic.
/// The `id` is `kmt-{branching}x{depth}-{dim}d-{hash}` with an FNV-1a hash of the tree.
pub fn train_flat(
    data: &[f32],
    dim: usize,
    params: &VocabParams,
) -> Result<Vocabulary, VocabError> {
    params.validate()?;
    check_range("dim", dim, 1, MAX_DIM)?;
    if !data.len().is_multiple_of(dim) {
        return Err(invalid(
            "descriptors",
            format!("length {} is not a multiple of dim {dim}", data.len()),
        ));
    }
    if let Some(i) = data.iter().position(|x| !x.is_finite()) {
        return Err(VocabError::NonFinite {
            field: format!("descriptors[{}][{}]", i / dim, i % dim),
        });
    }
    let count = data.len() / dim;
    check_count(count, params)?;
    let mut builder = Builder {
        data,
        dim,
        params,
        rng: ChaCha8Rng::seed_from_u64(params.seed),
    };
    let nodes = tree::build(&mut builder, count as u32, params);
    Ok(assemble(dim, Metric::L2, params, nodes))
}

/// Fails unless `count` descriptors are at least `max(params.min_descriptors, params.branching)`.
fn check_count(count: usize, params: &VocabParams) -> Result<(), VocabError> {
    let needed = params.min_descriptors.max(params.branching);
    if count < needed {
        return Err(VocabError::TooFewDescriptors {
            field: "descriptors".into(),
            needed,
            found: count,
        });
    }
    Ok(())
}

/// The trained tree with its id: `kmt-{branching}x{depth}-{dim}d-{hash}` for `l2` trees,
/// `kmaj-{branching}x{depth}-{dim}b-{hash}` for `hamming` ones (an FNV-1a hash of the tree).
fn assemble(dim: usize, metric: Metric, params: &VocabParams, nodes: Vec<Node>) -> Vocabulary {
    let mut vocab = Vocabulary {
        id: String::new(),
        dim,
        branching: params.branching,
        depth: params.depth,
        metric,
        nodes,
    };
    let (kind, unit) = match metric {
        Metric::L2 => ("kmt", "d"),
        Metric::Hamming => ("kmaj", "b"),
    };
    vocab.id = format!(
        "{kind}-{}x{}-{dim}{unit}-{:016x}",
        vocab.branching,
        vocab.depth,
        vocab.content_hash()
    );
    vocab
}

impl Vocabulary {
    /// Parses a vocabulary from JSON and [`validate`](Self::validate)s it.
    pub fn from_json(json: &str) -> Result<Vocabulary, VocabError> {
        let vocab: Vocabulary =
            serde_json::from_str(json).map_err(|e| invalid("vocabulary", e.to_string()))?;
        vocab.validate()?;
        Ok(vocab)
    }

    /// Whether `word` is a node without children (false for words out of range).
    pub fn is_leaf(&self, word: u32) -> bool {
        self.nodes
            .get(word as usize)
            .is_some_and(|n| n.children.is_empty())
    }

    /// The leaf words, in increasing index order.
    pub fn leaves(&self) -> impl Iterator<Item = u32> + '_ {
        (0..self.nodes.len() as u32).filter(|&w| self.is_leaf(w))
    }

    /// `word`, its parent, its grandparent, … up to but excluding the root; empty for the root
    /// or a word out of range.
    pub fn ancestors(&self, word: u32) -> impl Iterator<Item = u32> + '_ {
        let start = (word != 0 && (word as usize) < self.nodes.len()).then_some(word);
        std::iter::successors(start, |&w| {
            self.nodes[w as usize].parent.filter(|&p| p != 0)
        })
    }

    /// Quantises a descriptor to its leaf word by greedy descent: from the root, repeatedly
    /// move to the child with the nearest centroid (squared L2; ties to the first child).
    ///
    /// The descriptor should have `dim` components; a different length is compared over the
    /// common prefix. Use [`try_quantize`](Self::try_quantize) for untrusted input.
    pub fn quantize(&self, descriptor: &[f32]) -> u32 {
        self.descend(|children| {
            let centroids = children
                .iter()
                .map(|&c| self.nodes[c as usize].centroid.as_slice());
            nearest(descriptor, centroids)
        })
    }

    /// The leaf reached from the root by moving, at every inner node, to the child `pick` chooses
    /// (an index into the node's children).
    fn descend(&self, pick: impl Fn(&[u32]) -> usize) -> u32 {
        let mut node = 0u32;
        while let Some(n) = self.nodes.get(node as usize) {
            if n.children.is_empty() {
                break;
            }
            node = n.children[pick(&n.children)];
        }
        node
    }

    /// Quantises a bit-string descriptor (`dim / 8` bytes, see [`Metric::Hamming`]) to its leaf
    /// word by greedy descent: nearest child by Hamming distance, ties to the first child. For an
    /// `l2` tree every child is equally near, so the result is meaningless; check
    /// [`Vocabulary::metric`] first.
    pub fn quantize_bits(&self, descriptor: &[u8]) -> u32 {
        self.descend(|children| {
            let centres = children
                .iter()
                .map(|&c| self.nodes[c as usize].bits.as_slice());
            nearest_bits(descriptor, centres)
        })
    }

    /// [`quantize`](Self::quantize) after checking the descriptor's length and finiteness.
    pub fn try_quantize(&self, descriptor: &[f32]) -> Result<u32, VocabError> {
        if descriptor.len() != self.dim {
            let found = descriptor.len();
            return Err(VocabError::DimMismatch {
                field: "descriptor".into(),
                expected: self.dim,
                found,
            });
        }
        if let Some(i) = descriptor.iter().position(|x| !x.is_finite()) {
            return Err(VocabError::NonFinite {
                field: format!("descriptor[{i}]"),
            });
        }
        Ok(self.quantize(descriptor))
    }

    /// How many of `descriptors` fall in each leaf word (word → count); words with no descriptor
    /// are absent.
    pub fn word_counts<'d>(
        &self,
        descriptors: impl IntoIterator<Item = &'d [f32]>,
    ) -> std::collections::BTreeMap<u32, u32> {
        let mut counts = std::collections::BTreeMap::new();
        for d in descriptors {
            *counts.entry(self.quantize(d)).or_insert(0) += 1;
        }
        counts
    }

    /// FNV-1a hash over the shape and the centroid bits.
    fn content_hash(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |x: u64| {
            for b in x.to_le_bytes() {
                h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
            }
        };
        eat(self.dim as u64);
        for n in &self.nodes {
            eat(u64::from(n.parent.map_or(u32::MAX, |p| p)));
            n.centroid.iter().for_each(|c| eat(u64::from(c.to_bits())));
            n.bits.iter().for_each(|&b| eat(u64::from(b)));
        }
        h
    }
}
