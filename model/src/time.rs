//! Time stamps: UNIX-epoch nanoseconds (`i64`, the product's one representation), seconds (`f64`)
//! and the (seconds, nanos) split that protobuf's `Timestamp` carries. The protobuf type itself
//! lives in `asterism-proto`, which builds on these functions.

/// Nanoseconds per second.
pub const NANOS_PER_SECOND: i64 = 1_000_000_000;

/// Splits UNIX-epoch nanoseconds into whole seconds and nanoseconds in `[0, 1e9)` (the
/// normalized form of protobuf's `Timestamp`; times before 1970 have negative seconds).
pub fn split_ns(ns: i64) -> (i64, i32) {
    let nanos = ns.rem_euclid(NANOS_PER_SECOND);
    // rem_euclid of a positive modulus is in [0, 1e9): it always fits an i32.
    (ns.div_euclid(NANOS_PER_SECOND), nanos as i32)
}

/// Joins seconds and nanoseconds into UNIX-epoch nanoseconds; `None` when `nanos` lies outside
/// `[0, 1e9)` or the result does not fit an `i64` (beyond the year 2262).
pub fn join_ns(seconds: i64, nanos: i32) -> Option<i64> {
    if !(0..NANOS_PER_SECOND).contains(&i64::from(nanos)) {
        return None;
    }
    seconds
        .checked_mul(NANOS_PER_SECOND)?
        .checked_add(i64::from(nanos))
}

/// Nanoseconds as seconds.
pub fn ns_to_s(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

/// Seconds as nanoseconds, rounded to the nearest; saturates beyond the `i64` range and gives 0
/// for NaN.
pub fn s_to_ns(s: f64) -> i64 {
    // `as` saturates and maps NaN to 0.
    (s * 1e9).round() as i64
}

/// Seconds as nanoseconds, saturating; for durations given in whole seconds (limits, retention).
pub fn whole_s_to_ns(s: u64) -> i64 {
    i64::try_from(s.saturating_mul(NANOS_PER_SECOND as u64)).unwrap_or(i64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_and_join_hand_cases() {
        assert_eq!(
            split_ns(1_800_000_000_123_456_789),
            (1_800_000_000, 123_456_789)
        );
        assert_eq!(split_ns(0), (0, 0));
        assert_eq!(split_ns(-1), (-1, 999_999_999));
        assert_eq!(
            join_ns(1_800_000_000, 123_456_789),
            Some(1_800_000_000_123_456_789)
        );
        assert_eq!(join_ns(-1, 999_999_999), Some(-1));
        assert_eq!(join_ns(1, 1_000_000_000), None);
        assert_eq!(join_ns(1, -1), None);
        assert_eq!(join_ns(i64::MAX / 1_000_000_000 + 1, 0), None);
    }

    #[test]
    fn seconds_round_trip() {
        assert_eq!(s_to_ns(1.5), 1_500_000_000);
        assert_eq!(ns_to_s(2_500_000_000), 2.5);
        assert_eq!(s_to_ns(f64::NAN), 0);
        assert_eq!(s_to_ns(1e300), i64::MAX);
        assert_eq!(whole_s_to_ns(3600), 3_600_000_000_000);
        assert_eq!(whole_s_to_ns(u64::MAX), i64::MAX);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(11),
            ..Default::default()
        })]
        #[test]
        fn split_then_join_is_identity(ns in proptest::num::i64::ANY) {
            let (s, n) = split_ns(ns);
            proptest::prop_assert_eq!(join_ns(s, n), Some(ns));
        }
    }
}
