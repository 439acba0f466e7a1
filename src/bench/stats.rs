//! The benchmarks' one median: every table quotes the upper median (the element at `len / 2` of
//! the sorted values) of its repetitions.

/// Upper median of `v` (0 when empty); floats in their total order.
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// Upper median of counts (0 when empty).
pub fn median_count(mut v: Vec<usize>) -> usize {
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_upper_median_of_odd_even_and_empty() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 3.0);
        assert_eq!(median(vec![]), 0.0);
        assert_eq!(median_count(vec![5, 1, 9, 7]), 7);
        assert_eq!(median_count(vec![]), 0);
    }
}
