//! k-means internals of vocabulary training: k-means++ seeding, Lloyd iterations, and the
//! breadth-first construction of the tree (see [`super::vocab::train_flat`]).

use std::collections::VecDeque;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::{Node, VocabParams};

/// Squared Euclidean distance over the common prefix of `a` and `b`.
pub(super) fn dist2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Index of the centroid nearest to `point` (ties to the lowest index).
pub(super) fn nearest<'c>(point: &[f32], centroids: impl Iterator<Item = &'c [f32]>) -> usize {
    let mut best = (0, f32::INFINITY);
    for (i, c) in centroids.enumerate() {
        let d = dist2(point, c);
        if d < best.1 {
            best = (i, d);
        }
    }
    best.0
}

/// State of one training run.
pub(super) struct Builder<'a> {
    pub(super) data: &'a [f32],
    pub(super) dim: usize,
    pub(super) params: &'a VocabParams,
    pub(super) rng: ChaCha8Rng,
}

impl Builder<'_> {
    fn point(&self, i: u32) -> &[f32] {
        let start = i as usize * self.dim;
        &self.data[start..start + self.dim]
    }

    fn mean(&self, members: &[u32]) -> Vec<f32> {
        let mut sum = vec![0f64; self.dim];
        for &m in members {
            sum.iter_mut()
                .zip(self.point(m))
                .for_each(|(s, &x)| *s += f64::from(x));
        }
        let n = members.len().max(1) as f64;
        sum.into_iter().map(|s| (s / n) as f32).collect()
    }

    /// Builds all nodes breadth first.
    pub(super) fn build(mut self) -> Vec<Node> {
        let count = (self.data.len() / self.dim) as u32;
        let all: Vec<u32> = (0..count).collect();
        let root = Node {
            centroid: self.mean(&all),
            children: Vec::new(),
            parent: None,
            level: 0,
        };
        let mut nodes = vec![root];
        let mut queue = VecDeque::from([(0u32, all)]);
        while let Some((index, members)) = queue.pop_front() {
            let level = nodes[index as usize].level;
            if usize::from(level) >= self.params.depth || members.len() < self.params.branching {
                continue;
            }
            let clusters = self.kmeans(&members);
            if clusters.len() < 2 {
                continue;
            }
            for (centroid, group) in clusters {
                let child = nodes.len() as u32;
                nodes.push(Node {
                    centroid,
                    children: Vec::new(),
                    parent: Some(index),
                    level: level + 1,
                });
                nodes[index as usize].children.push(child);
                queue.push_back((child, group));
            }
        }
        nodes
    }

    /// k-means++ seeding: the first centre uniformly, each next one with probability
    /// proportional to the squared distance to the nearest centre chosen so far.
    fn seed_centres(&mut self, members: &[u32], k: usize) -> Vec<Vec<f32>> {
        let first = members[self.rng.random_range(0..members.len())];
        let mut centres = vec![self.point(first).to_vec()];
        let mut d2: Vec<f64> = members
            .iter()
            .map(|&m| f64::from(dist2(self.point(m), &centres[0])))
            .collect();
        while centres.len() < k {
            let total: f64 = d2.iter().sum();
            let pick = if total > 0.0 {
                let mut r = self.rng.random_range(0.0..total);
                d2.iter()
                    .position(|&d| {
                        r -= d;
                        r < 0.0
                    })
                    .unwrap_or(members.len() - 1)
            } else {
                self.rng.random_range(0..members.len())
            };
            let centre = self.point(members[pick]).to_vec();
            for (d, &m) in d2.iter_mut().zip(members) {
                *d = d.min(f64::from(dist2(self.point(m), &centre)));
            }
            centres.push(centre);
        }
        centres
    }

    /// Assigns every member to its nearest centre; returns whether any assignment changed.
    fn assign(&self, members: &[u32], centres: &[Vec<f32>], assignment: &mut [usize]) -> bool {
        let mut changed = false;
        for (a, &m) in assignment.iter_mut().zip(members) {
            let nearest = nearest(self.point(m), centres.iter().map(Vec::as_slice));
            changed |= *a != nearest;
            *a = nearest;
        }
        changed
    }

    /// Lloyd's k-means on `members`; returns the non-empty clusters as (centre, members). Every
    /// member is nearest (ties to the lower index) to its own cluster's returned centre.
    fn kmeans(&mut self, members: &[u32]) -> Vec<(Vec<f32>, Vec<u32>)> {
        let k = self.params.branching;
        let mut centres = self.seed_centres(members, k);
        let mut assignment = vec![usize::MAX; members.len()];
        self.assign(members, &centres, &mut assignment);
        for _ in 0..self.params.iterations {
            let mut groups = vec![Vec::new(); k];
            for (&a, &m) in assignment.iter().zip(members) {
                groups[a].push(m);
            }
            for (centre, group) in centres.iter_mut().zip(&groups) {
                if !group.is_empty() {
                    *centre = self.mean(group);
                }
            }
            if !self.assign(members, &centres, &mut assignment) {
                break;
            }
        }
        let mut groups = vec![Vec::new(); k];
        for (&a, &m) in assignment.iter().zip(members) {
            groups[a].push(m);
        }
        centres
            .into_iter()
            .zip(groups)
            .filter(|(_, g)| !g.is_empty())
            .collect()
    }
}
