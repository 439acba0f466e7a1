//! Breadth-first construction of a vocabulary tree, shared by k-means (real-valued descriptors)
//! and k-majority (binary descriptors): every group of training descriptors is split into at most
//! `branching` clusters until `depth` levels exist below the root or a group is too small.

use std::collections::VecDeque;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::{Node, VocabParams};

/// A node's centre: a real-valued centroid (k-means) or a bit string (k-majority); the other is
/// empty.
pub(super) struct Centre {
    /// Real-valued centroid, `dim` components (empty for binary trees).
    pub centroid: Vec<f32>,
    /// Bit string, `dim / 8` bytes, bit `i` is bit `i % 8` of byte `i / 8` (empty for real trees).
    pub bits: Vec<u8>,
}

/// One clustering method over training descriptors addressed by index.
pub(super) trait Split {
    /// The centre of `members` (the mean, or the per-bit majority).
    fn centre(&self, members: &[u32]) -> Centre;
    /// Splits `members` into at most `branching` non-empty clusters (centre, members).
    fn split(&mut self, members: &[u32]) -> Vec<(Centre, Vec<u32>)>;
}

/// Builds all nodes of the tree over `count` descriptors breadth first, so node indices grow
/// level by level; node 0 is the root.
pub(super) fn build(method: &mut impl Split, count: u32, params: &VocabParams) -> Vec<Node> {
    let all: Vec<u32> = (0..count).collect();
    let mut nodes = vec![node(method.centre(&all), None, 0)];
    let mut queue = VecDeque::from([(0u32, all)]);
    while let Some((index, members)) = queue.pop_front() {
        let level = nodes[index as usize].level;
        if usize::from(level) >= params.depth || members.len() < params.branching {
            continue;
        }
        let clusters = method.split(&members);
        if clusters.len() < 2 {
            continue;
        }
        for (centre, group) in clusters {
            let child = nodes.len() as u32;
            nodes.push(node(centre, Some(index), level + 1));
            nodes[index as usize].children.push(child);
            queue.push_back((child, group));
        }
    }
    nodes
}

fn node(centre: Centre, parent: Option<u32>, level: u8) -> Node {
    Node {
        centroid: centre.centroid,
        bits: centre.bits,
        children: Vec::new(),
        parent,
        level,
    }
}

/// k-means++ seeding over `members`: the first centre uniformly, each next one with probability
/// proportional to `d2` (a squared distance between two descriptors) to the nearest centre chosen
/// so far; returns the chosen members (`k` of them, repeats possible when all distances vanish).
pub(super) fn plus_plus(
    rng: &mut ChaCha8Rng,
    members: &[u32],
    k: usize,
    d2: impl Fn(u32, u32) -> f64,
) -> Vec<u32> {
    let first = members[rng.random_range(0..members.len())];
    let mut centres = vec![first];
    let mut near: Vec<f64> = members.iter().map(|&m| d2(m, first)).collect();
    while centres.len() < k {
        let total: f64 = near.iter().sum();
        let pick = if total > 0.0 {
            let mut r = rng.random_range(0.0..total);
            near.iter()
                .position(|&d| {
                    r -= d;
                    r < 0.0
                })
                .unwrap_or(members.len() - 1)
        } else {
            rng.random_range(0..members.len())
        };
        let centre = members[pick];
        for (d, &m) in near.iter_mut().zip(members) {
            *d = d.min(d2(m, centre));
        }
        centres.push(centre);
    }
    centres
}
