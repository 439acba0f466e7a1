//! The fuzz properties' test runner: proptest with a fixed ChaCha seed and no failure files, so
//! every CI run throws the same cases.

use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

/// A runner of `cases` cases seeded with `seed` repeated.
pub(crate) fn fuzz_runner(cases: u32, seed: u8) -> TestRunner {
    let config = Config {
        cases,
        rng_algorithm: RngAlgorithm::ChaCha,
        failure_persistence: None,
        ..Config::default()
    };
    TestRunner::new_with_rng(
        config,
        TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]),
    )
}
