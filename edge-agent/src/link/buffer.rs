//! The replay buffer: observations sent but not yet acknowledged, kept in
//! order so they can be sent again after a reconnect.
//!
//! It is bounded in bytes. When it fills, LED detections are dropped first,
//! oldest first; only then whole observations, oldest first but never the
//! newest. Odometry is cumulative, so dropping an observation loses no
//! motion: the next one carries the robot's travel since the last applied
//! one.

use std::collections::VecDeque;

use asterism_proto::v1 as pb;
use prost::Message;

/// Counts of what the bound cost.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct BufferStats {
    /// Observations whose LED detections were dropped.
    pub stripped: u64,
    /// Observations dropped whole (after their detections).
    pub thinned: u64,
}

/// Unacknowledged observations, oldest first.
#[derive(Debug)]
pub struct ReplayBuffer {
    entries: VecDeque<pb::Observation>,
    bytes: usize,
    budget_bytes: usize,
    /// Entries before this index have no detections left.
    stripped_upto: usize,
    stats: BufferStats,
}

impl ReplayBuffer {
    /// An empty buffer holding at most about `budget_bytes` of encoded
    /// observations (the newest is always kept, whatever its size).
    pub fn new(budget_bytes: usize) -> Self {
        Self {
            entries: VecDeque::new(),
            bytes: 0,
            budget_bytes,
            stripped_upto: 0,
            stats: BufferStats::default(),
        }
    }

    /// Adds an observation (sequence numbers must increase).
    pub fn push(&mut self, obs: pb::Observation) {
        self.bytes += obs.encoded_len();
        self.entries.push_back(obs);
        self.enforce_budget();
    }

    /// Drops everything up to and including `seq`.
    pub fn ack(&mut self, seq: u64) {
        while let Some(front) = self.entries.front() {
            if front.seq > seq {
                break;
            }
            self.bytes -= front.encoded_len();
            self.entries.pop_front();
            self.stripped_upto = self.stripped_upto.saturating_sub(1);
        }
    }

    /// The unacknowledged observations, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &pb::Observation> {
        self.entries.iter()
    }

    /// Number of unacknowledged observations.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether nothing is waiting.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Encoded size of what is held, bytes.
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// What the bound cost so far.
    pub fn stats(&self) -> BufferStats {
        self.stats
    }

    fn enforce_budget(&mut self) {
        let newest = self.entries.len().saturating_sub(1);
        // First the detections, oldest first (not the newest observation's).
        while self.bytes > self.budget_bytes && self.stripped_upto < newest {
            let entry = &mut self.entries[self.stripped_upto];
            self.stripped_upto += 1;
            if entry.leds.is_empty() {
                continue;
            }
            let before = entry.encoded_len();
            entry.leds.clear();
            self.bytes -= before - entry.encoded_len();
            self.stats.stripped += 1;
        }
        // Then whole observations, oldest first, never the newest.
        while self.bytes > self.budget_bytes && self.entries.len() > 1 {
            if let Some(old) = self.entries.pop_front() {
                self.bytes -= old.encoded_len();
                self.stripped_upto = self.stripped_upto.saturating_sub(1);
                self.stats.thinned += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(seq: u64, leds: usize) -> pb::Observation {
        pb::Observation {
            seq,
            capture_time: Some(prost_types::Timestamp {
                seconds: 1_800_000_000 + seq as i64,
                nanos: 0,
            }),
            wheel_odometry: Some(pb::Odometry {
                x: seq as f64,
                y: 0.0,
                theta: 0.0,
                covariance: vec![0.0; 9],
            }),
            visual_odometry: None,
            visual_odometry_stats: None,
            words: None,
            leds: (0..leds)
                .map(|_| pb::LedDetection {
                    bearing_x: 0.1,
                    bearing_y: 0.2,
                    bearing_z: 0.97,
                    colour: "red".into(),
                    area_px: 30.0,
                    sigma: 1e-3,
                })
                .collect(),
        }
    }

    fn seqs(b: &ReplayBuffer) -> Vec<u64> {
        b.iter().map(|o| o.seq).collect()
    }

    #[test]
    fn acks_trim_in_order() {
        let mut b = ReplayBuffer::new(1 << 20);
        for s in 1..=5 {
            b.push(obs(s, 2));
        }
        b.ack(3);
        assert_eq!(seqs(&b), [4, 5]);
        b.ack(2);
        assert_eq!(seqs(&b), [4, 5], "an old ack changes nothing");
        b.ack(9);
        assert!(b.is_empty());
        assert_eq!(b.bytes(), 0);
    }

    #[test]
    fn detections_go_first_oldest_first_then_whole_observations() {
        let one = obs(1, 4).encoded_len();
        let bare = obs(1, 0).encoded_len();
        // Room for two full observations and a bit.
        let mut b = ReplayBuffer::new(2 * one + bare);
        for s in 1..=3 {
            b.push(obs(s, 4));
        }
        assert_eq!(seqs(&b), [1, 2, 3], "stripping made room: nothing dropped");
        assert!(
            b.iter().next().unwrap().leds.is_empty(),
            "the oldest lost its detections"
        );
        assert_eq!(
            b.iter().last().unwrap().leds.len(),
            4,
            "the newest keeps them"
        );
        assert_eq!(
            b.stats(),
            BufferStats {
                stripped: 1,
                thinned: 0
            }
        );
        for s in 4..=20 {
            b.push(obs(s, 4));
        }
        assert!(b.bytes() <= 2 * one + bare);
        assert_eq!(*seqs(&b).last().unwrap(), 20, "the newest is always kept");
        let kept = seqs(&b);
        assert!(
            kept.windows(2).all(|w| w[0] < w[1]),
            "order is kept: {kept:?}"
        );
        assert!(b.stats().thinned > 0);
        // Odometry is cumulative: the newest kept reading still says where
        // the robot is, whatever was dropped before it.
        assert_eq!(
            b.iter().last().unwrap().wheel_odometry.as_ref().unwrap().x,
            20.0
        );
    }

    #[test]
    fn a_single_oversize_observation_is_kept() {
        let mut b = ReplayBuffer::new(10);
        b.push(obs(1, 8));
        assert_eq!(seqs(&b), [1]);
        b.push(obs(2, 8));
        assert_eq!(seqs(&b), [2]);
    }
}
