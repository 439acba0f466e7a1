//! Which server the edge link tries next and how long it waits first: round robin over the
//! configured addresses (servers that share one database), with exponential back-off and
//! jitter once every address has failed in a row.
//!
//! The rule, for a list of `n` addresses:
//! - the link starts with address 0 and stays on an address while its stream is open;
//! - a connection that fails, a stream the server refuses for a reason of its own
//!   ([`Outcome::Unreachable`], e.g. UNAVAILABLE because another server holds the robot's lease)
//!   or an open stream that ends ([`Outcome::Broke`]) sends the next attempt to the next address;
//! - that attempt goes at once, unless the failure completes a round (`n` failures in a row, so
//!   with one address every failure): then the link waits back-off step 0, 1, 2, … (one step per
//!   round; `initial · 2^step`, at most `max`, times a jitter in [0.5, 1]);
//! - the first switch after an open stream therefore costs no wait when there is another address
//!   (a server that just died), except after a stream shorter than [`STABLE_STREAM`], which waits
//!   step 0 so two servers that accept and drop the robot are not tried in a busy loop;
//! - a refusal that is the robot's own fault ([`Outcome::Refused`]: its token, its hello, its
//!   messages) would be the same on every server: the link stays on the address and backs off,
//!   one step more each time, as it always has;
//! - a stream that opens (the session's first ack arrives) resets the count and the back-off.

use std::time::Duration;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tonic::Code;

/// A stream that lasted less than this before it ended does not earn an immediate switch.
pub const STABLE_STREAM: Duration = Duration::from_secs(1);

/// How an attempt on the current address ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// No stream opened: the connection failed, or the server refused the stream for a reason of
    /// its own (UNAVAILABLE, e.g. another server holds the robot's lease; an internal error).
    Unreachable,
    /// A stream had opened and then ended for a reason that is not the robot's, after `lasted`.
    Broke {
        /// How long the stream was open.
        lasted: Duration,
    },
    /// The server refused the robot itself (UNAUTHENTICATED, PERMISSION_DENIED,
    /// INVALID_ARGUMENT, …): another server with the same database would answer the same.
    Refused,
}

impl Outcome {
    /// The outcome of a stream that ended with `code`; `lasted` is how long it had been open
    /// (`None`: it never opened).
    pub fn of(code: Code, lasted: Option<Duration>) -> Self {
        if robots_fault(code) {
            return Self::Refused;
        }
        match lasted {
            Some(lasted) => Self::Broke { lasted },
            None => Self::Unreachable,
        }
    }
}

/// Whether a status is the robot's own fault: its token or identity (UNAUTHENTICATED,
/// PERMISSION_DENIED), its hello or messages (INVALID_ARGUMENT, OUT_OF_RANGE, a message over the
/// server's size limit as RESOURCE_EXHAUSTED, FAILED_PRECONDITION), or another stream of the same
/// robot that replaced this one (ABORTED).
pub fn robots_fault(code: Code) -> bool {
    matches!(
        code,
        Code::Unauthenticated
            | Code::PermissionDenied
            | Code::InvalidArgument
            | Code::OutOfRange
            | Code::ResourceExhausted
            | Code::FailedPrecondition
            | Code::Aborted
    )
}

/// The next attempt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Next {
    /// Index of the address to try, into the configured list.
    pub index: usize,
    /// The back-off step to wait first (see [`Backoff::delay`]); `None`: try at once.
    pub backoff_step: Option<u32>,
}

/// Where the link is in its list of addresses, and how many attempts failed in a row.
#[derive(Debug, Clone)]
pub struct Rotation {
    /// Number of addresses, at least 1.
    len: usize,
    /// The address of the current (or last) attempt.
    index: usize,
    /// Failed attempts since a stream last opened, robot faults not counted.
    failed_in_row: usize,
    /// Back-off waits since a stream last opened: the next wait's step.
    backoffs: u32,
}

impl Rotation {
    /// A rotation over `len` addresses (at least 1) that starts with address 0.
    pub fn new(len: usize) -> Self {
        Self {
            len: len.max(1),
            index: 0,
            failed_in_row: 0,
            backoffs: 0,
        }
    }

    /// The address to try now.
    pub fn index(&self) -> usize {
        self.index
    }

    /// A stream opened on the current address: the count and the back-off start over.
    pub fn opened(&mut self) {
        self.failed_in_row = 0;
        self.backoffs = 0;
    }

    /// The attempt on the current address ended with `outcome`: where and when to try next.
    pub fn after(&mut self, outcome: Outcome) -> Next {
        let wait = match outcome {
            Outcome::Refused => true,
            Outcome::Unreachable | Outcome::Broke { .. } => {
                self.index = (self.index + 1) % self.len;
                self.failed_in_row += 1;
                let round_failed = self.failed_in_row.is_multiple_of(self.len);
                let short = matches!(outcome, Outcome::Broke { lasted } if lasted < STABLE_STREAM);
                round_failed || short
            }
        };
        let backoff_step = wait.then(|| {
            let step = self.backoffs;
            self.backoffs = self.backoffs.saturating_add(1);
            step
        });
        Next {
            index: self.index,
            backoff_step,
        }
    }
}

/// Exponential back-off with jitter.
pub struct Backoff {
    /// The wait of step 0 (before the jitter).
    pub initial: Duration,
    /// The longest wait.
    pub max: Duration,
    rng: ChaCha8Rng,
}

impl Backoff {
    /// Back-off from `initial` doubling up to `max`, its jitter drawn from `seed`.
    pub fn new(initial: Duration, max: Duration, seed: u64) -> Self {
        Self {
            initial,
            max,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The wait of `step`: `min(initial · 2^step, max)` times a random factor in [0.5, 1].
    pub fn delay(&mut self, step: u32) -> Duration {
        let cap = self
            .initial
            .saturating_mul(1u32 << step.min(16))
            .min(self.max);
        cap.mul_f64(self.rng.random_range(0.5..=1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LONG: Outcome = Outcome::Broke {
        lasted: Duration::from_secs(60),
    };

    fn next(index: usize, backoff_step: Option<u32>) -> Next {
        Next {
            index,
            backoff_step,
        }
    }

    #[test]
    fn one_address_backs_off_after_every_failure_as_before() {
        let mut r = Rotation::new(1);
        assert_eq!(r.after(Outcome::Unreachable), next(0, Some(0)));
        assert_eq!(r.after(Outcome::Unreachable), next(0, Some(1)));
        assert_eq!(r.after(Outcome::Unreachable), next(0, Some(2)));
        r.opened();
        assert_eq!(r.after(LONG), next(0, Some(0)));
    }

    #[test]
    fn a_dead_server_costs_no_wait_and_a_failed_round_backs_off() {
        let mut r = Rotation::new(3);
        assert_eq!(r.index(), 0);
        r.opened();
        // The server of the open stream dies: the next one at once.
        assert_eq!(r.after(LONG), next(1, None));
        assert_eq!(r.after(Outcome::Unreachable), next(2, None));
        // Three failures in a row: all failed, back off, then the next round.
        assert_eq!(r.after(Outcome::Unreachable), next(0, Some(0)));
        assert_eq!(r.after(Outcome::Unreachable), next(1, None));
        assert_eq!(r.after(Outcome::Unreachable), next(2, None));
        assert_eq!(r.after(Outcome::Unreachable), next(0, Some(1)));
        // A stream opens on 0: count and back-off start over.
        r.opened();
        assert_eq!(r.after(LONG), next(1, None));
        assert_eq!(r.after(Outcome::Unreachable), next(2, None));
        assert_eq!(r.after(Outcome::Unreachable), next(0, Some(0)));
    }

    #[test]
    fn a_lease_refusal_at_the_start_moves_on_at_once() {
        let mut r = Rotation::new(2);
        let lease = Outcome::of(Code::Unavailable, None);
        assert_eq!(lease, Outcome::Unreachable);
        assert_eq!(r.after(lease), next(1, None));
        assert_eq!(r.after(lease), next(0, Some(0)));
    }

    #[test]
    fn a_short_stream_waits_the_first_step() {
        let mut r = Rotation::new(2);
        r.opened();
        let short = Outcome::Broke {
            lasted: STABLE_STREAM / 2,
        };
        assert_eq!(r.after(short), next(1, Some(0)));
        r.opened();
        assert_eq!(r.after(short), next(0, Some(0)));
    }

    #[test]
    fn the_robots_own_faults_stay_on_the_address_and_back_off() {
        for code in [
            Code::Unauthenticated,
            Code::PermissionDenied,
            Code::InvalidArgument,
            Code::Aborted,
        ] {
            assert_eq!(Outcome::of(code, None), Outcome::Refused, "{code:?}");
            assert_eq!(
                Outcome::of(code, Some(STABLE_STREAM * 60)),
                Outcome::Refused
            );
        }
        for code in [
            Code::Unavailable,
            Code::Unknown,
            Code::Internal,
            Code::Cancelled,
        ] {
            assert!(!robots_fault(code), "{code:?}");
        }
        let mut r = Rotation::new(3);
        assert_eq!(r.after(Outcome::Unreachable), next(1, None));
        assert_eq!(r.after(Outcome::Refused), next(1, Some(0)));
        assert_eq!(r.after(Outcome::Refused), next(1, Some(1)));
        assert_eq!(r.after(Outcome::Unreachable), next(2, None));
        assert_eq!(r.after(Outcome::Unreachable), next(0, Some(2)));
    }

    #[test]
    fn the_delay_doubles_up_to_the_cap_with_jitter() {
        let initial = Duration::from_millis(200);
        let mut b = Backoff::new(initial, Duration::from_secs(10), 7);
        for step in 0..40 {
            let cap = (initial * 2u32.pow(step.min(16))).min(Duration::from_secs(10));
            let d = b.delay(step);
            assert!(
                d >= cap / 2 && d <= cap,
                "step {step}: {d:?} for cap {cap:?}"
            );
        }
        let a: Vec<_> = (0..5)
            .map(|s| Backoff::new(initial, initial * 8, 3).delay(s))
            .collect();
        let b: Vec<_> = (0..5)
            .map(|s| Backoff::new(initial, initial * 8, 3).delay(s))
            .collect();
        assert_eq!(a, b, "the seed fixes the jitter");
    }
}
