//! Single-linkage clustering of a few horizontal points (at most 64, one bit each).

use nalgebra::Vector2;

/// Clusters the points whose bits are set in `members`: two points share a cluster when a chain of
/// pairs, each no farther apart than `threshold(i, j)` metres, joins them. Appends one bit mask per
/// cluster to `out`, lowest member first. Indices must be below 64 and below `points.len()`.
pub(super) fn single_linkage(
    points: &[Vector2<f64>],
    members: u64,
    threshold: impl Fn(usize, usize) -> f64,
    out: &mut Vec<u64>,
) {
    let mut remaining = members;
    while remaining != 0 {
        let seed = remaining.trailing_zeros() as usize;
        remaining &= !(1u64 << seed);
        let mut cluster = 1u64 << seed;
        let mut frontier = cluster;
        while frontier != 0 {
            let i = frontier.trailing_zeros() as usize;
            frontier &= !(1u64 << i);
            let mut candidates = remaining;
            while candidates != 0 {
                let j = candidates.trailing_zeros() as usize;
                candidates &= !(1u64 << j);
                if (points[i] - points[j]).norm() <= threshold(i, j) {
                    remaining &= !(1u64 << j);
                    cluster |= 1u64 << j;
                    frontier |= 1u64 << j;
                }
            }
        }
        out.push(cluster);
    }
}

/// Iterates the indices of the set bits of `mask`, ascending.
pub(super) fn bits(mask: u64) -> impl Iterator<Item = usize> + Clone {
    let mut m = mask;
    std::iter::from_fn(move || {
        if m == 0 {
            return None;
        }
        let i = m.trailing_zeros() as usize;
        m &= m - 1;
        Some(i)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chains_link_and_gaps_split() {
        // 0–1–2 form a chain of 0.3 m links; 3 is 2 m away; 4 is excluded from the members.
        let pts = [
            Vector2::new(0.0, 0.0),
            Vector2::new(0.3, 0.0),
            Vector2::new(0.6, 0.0),
            Vector2::new(2.6, 0.0),
            Vector2::new(0.1, 0.0),
        ];
        let mut out = Vec::new();
        single_linkage(&pts, 0b01111, |_, _| 0.35, &mut out);
        assert_eq!(out, vec![0b00111, 0b01000]);
        out.clear();
        single_linkage(&pts, 0b01111, |_, _| 0.25, &mut out);
        assert_eq!(out, vec![0b0001, 0b0010, 0b0100, 0b1000]);
        assert_eq!(bits(0b1010_0110).collect::<Vec<_>>(), vec![1, 2, 5, 7]);
    }
}
