//! A small seeded hierarchical k-means trainer, for tests only: the real vocabulary is trained on
//! the server. k-means++ seeding, a fixed number of Lloyd iterations, empty clusters dropped.

use super::{DESCRIPTOR_DIM, VocabNode, Vocabulary};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Lloyd iterations per node.
const ITERATIONS: usize = 15;

type Point = [f32; DESCRIPTOR_DIM];

/// Trains a vocabulary tree of `branching` children per node and at most `depth` levels on
/// `points`, reproducibly from `seed`. A node becomes a leaf when it holds no more than
/// `branching` points or reaches `depth`.
pub fn train_vocabulary(
    id: &str,
    points: &[Point],
    branching: usize,
    depth: usize,
    seed: u64,
) -> Vocabulary {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut vocabulary = Vocabulary {
        id: id.to_string(),
        dim: DESCRIPTOR_DIM,
        branching,
        depth,
        nodes: vec![VocabNode {
            centroid: mean(points).to_vec(),
            children: Vec::new(),
            parent: None,
            level: 0,
        }],
    };
    // Work list of (node index, its points).
    let mut pending = vec![(0u32, points.to_vec())];
    while let Some((node, members)) = pending.pop() {
        let level = vocabulary.nodes[node as usize].level;
        if members.len() <= branching || usize::from(level) >= depth {
            continue;
        }
        for cluster in kmeans(&members, branching, &mut rng) {
            let child = vocabulary.nodes.len() as u32;
            vocabulary.nodes.push(VocabNode {
                centroid: mean(&cluster).to_vec(),
                children: Vec::new(),
                parent: Some(node),
                level: level + 1,
            });
            vocabulary.nodes[node as usize].children.push(child);
            pending.push((child, cluster));
        }
    }
    vocabulary
}

/// Splits `points` into at most `k` non-empty clusters.
fn kmeans(points: &[Point], k: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<Point>> {
    let mut centres = seed_centres(points, k, rng);
    let mut labels = vec![0usize; points.len()];
    for _ in 0..ITERATIONS {
        for (label, p) in labels.iter_mut().zip(points) {
            *label = nearest(&centres, p);
        }
        for (c, centre) in centres.iter_mut().enumerate() {
            let members: Vec<Point> = points
                .iter()
                .zip(&labels)
                .filter(|&(_, &l)| l == c)
                .map(|(p, _)| *p)
                .collect();
            if !members.is_empty() {
                *centre = mean(&members);
            }
        }
    }
    let mut clusters = vec![Vec::new(); centres.len()];
    for (p, &l) in points.iter().zip(&labels) {
        clusters[l].push(*p);
    }
    clusters.retain(|c| !c.is_empty());
    clusters
}

/// k-means++ seeding: the first centre uniformly, each next one with probability ∝ squared
/// distance to the nearest chosen centre.
fn seed_centres(points: &[Point], k: usize, rng: &mut ChaCha8Rng) -> Vec<Point> {
    let mut centres = vec![points[rng.random_range(0..points.len())]];
    while centres.len() < k {
        let d2: Vec<f32> = points
            .iter()
            .map(|p| dist2(&centres[nearest(&centres, p)], p))
            .collect();
        let total: f32 = d2.iter().sum();
        if total <= 0.0 {
            break;
        }
        let mut target = rng.random::<f32>() * total;
        let mut pick = points.len() - 1;
        for (i, &d) in d2.iter().enumerate() {
            if target < d {
                pick = i;
                break;
            }
            target -= d;
        }
        centres.push(points[pick]);
    }
    centres
}

/// Index of the centre nearest to `p` (ties: the first).
fn nearest(centres: &[Point], p: &Point) -> usize {
    let mut best = (0, f32::INFINITY);
    for (i, c) in centres.iter().enumerate() {
        let d = dist2(c, p);
        if d < best.1 {
            best = (i, d);
        }
    }
    best.0
}

fn dist2(a: &Point, b: &Point) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Component-wise mean (zero for no points).
fn mean(points: &[Point]) -> Point {
    let mut m = [0.0f32; DESCRIPTOR_DIM];
    for p in points {
        for (a, v) in m.iter_mut().zip(p) {
            *a += v;
        }
    }
    let n = points.len().max(1) as f32;
    m.map(|v| v / n)
}
