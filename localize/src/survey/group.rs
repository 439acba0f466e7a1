//! From LEDs to landmarks: LEDs closer than a landmark's spread form one landmark, and a built
//! landmark is matched to a reference landmark by its colours and its shape, which anchors the
//! survey's frame to the map's.

use asterism_model::Pose2;
use nalgebra::{Matrix2, Vector2, Vector3};

use crate::locate::{MapLandmark, MapLed};

/// Groups LED indices into landmarks: connected components of "within `spread_m`".
pub fn landmarks(positions: &[Vector3<f64>], spread_m: f64) -> Vec<Vec<usize>> {
    let n = positions.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for a in 0..n {
        for b in a + 1..n {
            if (positions[a] - positions[b]).norm() <= spread_m {
                let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                parent[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut slot = vec![usize::MAX; n];
    for i in 0..n {
        let r = root(&mut parent, i);
        if slot[r] == usize::MAX {
            slot[r] = groups.len();
            groups.push(Vec::new());
        }
        groups[slot[r]].push(i);
    }
    groups
        .into_iter()
        .flat_map(|g| split_wide(g, positions, spread_m))
        .collect()
}

/// A chain of LEDs each within `spread_m` of the next may still be wider than a landmark can be:
/// such a group is split by complete linkage (clusters merge while every pair in them stays within
/// `spread_m`), so no landmark of a proposal breaks the map's spread.
fn split_wide(group: Vec<usize>, positions: &[Vector3<f64>], spread_m: f64) -> Vec<Vec<usize>> {
    let dist = |a: usize, b: usize| (positions[a] - positions[b]).norm();
    let wide = group
        .iter()
        .enumerate()
        .any(|(i, &a)| group[i + 1..].iter().any(|&b| dist(a, b) > spread_m));
    if !wide {
        return vec![group];
    }
    let mut clusters: Vec<Vec<usize>> = group.into_iter().map(|i| vec![i]).collect();
    loop {
        let mut best: Option<(f64, usize, usize)> = None;
        for i in 0..clusters.len() {
            for j in i + 1..clusters.len() {
                let d = clusters[i]
                    .iter()
                    .flat_map(|&a| clusters[j].iter().map(move |&b| (a, b)))
                    .map(|(a, b)| dist(a, b))
                    .fold(0.0, f64::max);
                if d <= spread_m && best.is_none_or(|(bd, ..)| d < bd) {
                    best = Some((d, i, j));
                }
            }
        }
        let Some((_, i, j)) = best else {
            return clusters;
        };
        let merged = clusters.swap_remove(j);
        clusters[i].extend(merged);
    }
}

/// The assignment of a built landmark's LEDs to a reference's (same colours, same shape):
/// `pairs[i]` = (built LED, reference LED index) and the worst pairwise-distance mismatch, m.
fn fit_shape(
    built: &[usize],
    colours: &[u16],
    positions: &[Vector3<f64>],
    reference: &MapLandmark,
) -> Option<(Vec<(usize, usize)>, f64)> {
    if built.len() != reference.leds.len() || built.len() > 8 {
        return None;
    }
    let mut best: Option<(Vec<(usize, usize)>, f64)> = None;
    let mut order: Vec<usize> = (0..built.len()).collect();
    permute(&mut order, 0, &mut |perm| {
        let ok = perm
            .iter()
            .enumerate()
            .all(|(i, &r)| colours[built[i]] == reference.leds[r].colour);
        if !ok {
            return;
        }
        let mut worst: f64 = 0.0;
        for i in 0..perm.len() {
            for j in i + 1..perm.len() {
                let d_built = (positions[built[i]] - positions[built[j]]).norm();
                let d_ref =
                    (reference.leds[perm[i]].position - reference.leds[perm[j]].position).norm();
                worst = worst.max((d_built - d_ref).abs());
            }
        }
        if best.as_ref().is_none_or(|(_, w)| worst < *w) {
            best = Some((
                perm.iter()
                    .enumerate()
                    .map(|(i, &r)| (built[i], r))
                    .collect(),
                worst,
            ));
        }
    });
    best
}

fn permute(items: &mut [usize], k: usize, visit: &mut dyn FnMut(&[usize])) {
    if k == items.len() {
        visit(items);
        return;
    }
    for i in k..items.len() {
        items.swap(k, i);
        permute(items, k + 1, visit);
        items.swap(k, i);
    }
}

/// A reference landmark matched to a built one.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceMatch {
    /// Index of the built landmark.
    pub group: usize,
    /// Index of the reference landmark.
    pub reference: usize,
    /// (built LED, reference LED index within the reference landmark).
    pub pairs: Vec<(usize, usize)>,
}

/// Matches each reference landmark to the one built landmark of its colours and shape (within
/// `tolerance_m` on every pairwise distance); a reference two built landmarks fit is left out.
pub fn match_references(
    groups: &[Vec<usize>],
    colours: &[u16],
    positions: &[Vector3<f64>],
    references: &[MapLandmark],
    tolerance_m: f64,
) -> Vec<ReferenceMatch> {
    let mut out = Vec::new();
    for (r, reference) in references.iter().enumerate() {
        let fits: Vec<(usize, Vec<(usize, usize)>)> = groups
            .iter()
            .enumerate()
            .filter_map(|(g, built)| {
                fit_shape(built, colours, positions, reference)
                    .filter(|(_, worst)| *worst <= tolerance_m)
                    .map(|(pairs, _)| (g, pairs))
            })
            .collect();
        if let [(group, pairs)] = fits.as_slice() {
            out.push(ReferenceMatch {
                group: *group,
                reference: r,
                pairs: pairs.clone(),
            });
        }
    }
    out
}

/// Whether landmarks `a` and `b` look the same to identification: their LEDs pair up colour for
/// colour with every pairwise distance within `tolerance_m` (the test [`match_references`] uses),
/// wherever each hangs.
pub(crate) fn same_colours_and_shape(a: &MapLandmark, b: &MapLandmark, tolerance_m: f64) -> bool {
    let colours: Vec<u16> = a.leds.iter().map(|l| l.colour).collect();
    let positions: Vec<Vector3<f64>> = a.leds.iter().map(|l| l.position).collect();
    let leds: Vec<usize> = (0..a.leds.len()).collect();
    fit_shape(&leds, &colours, &positions, b).is_some_and(|(_, worst)| worst <= tolerance_m)
}

/// The planar rigid transform T (x, y, θ) that best maps `from` onto `to` in x and y (least
/// squares, Kabsch); `None` with fewer than two distinct points.
pub fn rigid_2d(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> Option<Pose2> {
    if from.len() < 2 || from.len() != to.len() {
        return None;
    }
    let n = from.len() as f64;
    let ca: Vector2<f64> = from.iter().map(|p| p.xy()).sum::<Vector2<f64>>() / n;
    let cb: Vector2<f64> = to.iter().map(|p| p.xy()).sum::<Vector2<f64>>() / n;
    let mut h = Matrix2::zeros();
    for (a, b) in from.iter().zip(to) {
        h += (a.xy() - ca) * (b.xy() - cb).transpose();
    }
    let (sin, cos) = (h[(0, 1)] - h[(1, 0)], h[(0, 0)] + h[(1, 1)]);
    if sin.hypot(cos) < 1e-9 {
        return None;
    }
    let theta = sin.atan2(cos);
    let t = cb - rotate(theta, &Vector3::new(ca.x, ca.y, 0.0)).xy();
    Some(Pose2::new(t.x, t.y, theta))
}

/// `p` moved by the planar transform `t` (rotated about z by `t.theta`, then shifted; z kept):
/// a point of a robot's base frame in the map frame when `t` is the robot's pose.
pub fn transform_point(t: &Pose2, p: &Vector3<f64>) -> Vector3<f64> {
    let (s, c) = t.theta.sin_cos();
    Vector3::new(t.x + c * p.x - s * p.y, t.y + s * p.x + c * p.y, p.z)
}

/// `v` rotated about z by `theta` (rad).
pub fn rotate(theta: f64, v: &Vector3<f64>) -> Vector3<f64> {
    transform_point(&Pose2::new(0.0, 0.0, theta), v)
}

/// The mean position of `leds`, metres.
pub fn centroid(leds: &[MapLed]) -> Vector3<f64> {
    leds.iter().map(|d| d.position).sum::<Vector3<f64>>() / leds.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leds_within_the_spread_form_one_landmark_and_a_wider_chain_is_split() {
        let p = [
            Vector3::new(0.0, 0.0, 3.0),
            Vector3::new(0.1, 0.0, 3.0),
            Vector3::new(2.0, 0.0, 3.0),
            Vector3::new(0.2, 0.05, 3.0),
        ];
        assert_eq!(landmarks(&p, 0.25), vec![vec![0, 1, 3], vec![2]]);
        // A chain wider than the spread (0 and 3 are 0.206 m apart) is split where it is widest.
        assert_eq!(landmarks(&p, 0.15), vec![vec![0, 1], vec![3], vec![2]]);
    }

    #[test]
    fn the_planar_transform_of_a_turned_and_moved_triangle_is_recovered() {
        let t = Pose2::new(1.5, -2.0, 0.7);
        let from = [
            Vector3::new(0.0, 0.0, 3.0),
            Vector3::new(0.2, 0.0, 3.0),
            Vector3::new(0.0, 0.1, 3.0),
        ];
        let to: Vec<Vector3<f64>> = from.iter().map(|p| transform_point(&t, p)).collect();
        let got = rigid_2d(&from, &to).unwrap();
        assert!((got.x - 1.5).abs() < 1e-12 && (got.y + 2.0).abs() < 1e-12);
        assert!((got.theta - 0.7).abs() < 1e-12);
    }

    #[test]
    fn a_reference_is_matched_by_colours_and_shape_and_refused_when_two_fit() {
        let led = |colour, x, y| MapLed {
            colour,
            position: Vector3::new(x, y, 3.0),
        };
        let reference = MapLandmark {
            id: "ref".into(),
            leds: vec![led(0, 5.0, 5.0), led(1, 5.2, 5.0), led(2, 5.0, 5.1)],
        };
        // Built: the same triangle elsewhere, turned by 90°, LEDs listed in another order.
        let positions = [
            Vector3::new(0.0, 0.2, 3.0),
            Vector3::new(0.0, 0.0, 3.0),
            Vector3::new(-0.1, 0.0, 3.0),
        ];
        let colours = [1, 0, 2];
        let groups = vec![vec![0, 1, 2]];
        let m = match_references(
            &groups,
            &colours,
            &positions,
            std::slice::from_ref(&reference),
            0.01,
        );
        assert_eq!(m.len(), 1);
        let mut pairs = m[0].pairs.clone();
        pairs.sort();
        assert_eq!(pairs, vec![(0, 1), (1, 0), (2, 2)]);
        // A second built copy makes the match ambiguous: no anchor rather than a wrong one.
        let mut more = positions.to_vec();
        more.extend(positions.iter().map(|p| p + Vector3::new(3.0, 0.0, 0.0)));
        let colours2 = [1, 0, 2, 1, 0, 2];
        let groups2 = vec![vec![0, 1, 2], vec![3, 4, 5]];
        assert!(match_references(&groups2, &colours2, &more, &[reference], 0.01).is_empty());
    }
}
