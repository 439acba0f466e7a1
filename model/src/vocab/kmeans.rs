//! k-means internals of vocabulary training over real-valued descriptors: k-means++ seeding and
//! Lloyd iterations (see [`super::train_flat`]); the tree itself is built by [`super::tree`].

use rand_chacha::ChaCha8Rng;

use super::VocabParams;
use super::tree::{Centre, Split, plus_plus};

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

    /// k-means++ seeding ([`plus_plus`]) with the squared Euclidean distance.
    fn seed_centres(&mut self, members: &[u32], k: usize) -> Vec<Vec<f32>> {
        let data = (self.data, self.dim);
        let point = |i: u32| &data.0[i as usize * data.1..(i as usize + 1) * data.1];
        let d2 = |a: u32, b: u32| f64::from(dist2(point(a), point(b)));
        plus_plus(&mut self.rng, members, k, d2)
            .into_iter()
            .map(|m| point(m).to_vec())
            .collect()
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

impl Split for Builder<'_> {
    fn centre(&self, members: &[u32]) -> Centre {
        Centre {
            centroid: self.mean(members),
            bits: Vec::new(),
        }
    }

    fn split(&mut self, members: &[u32]) -> Vec<(Centre, Vec<u32>)> {
        self.kmeans(members)
            .into_iter()
            .map(|(centroid, group)| {
                let bits = Vec::new();
                (Centre { centroid, bits }, group)
            })
            .collect()
    }
}
