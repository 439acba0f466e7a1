//! The per-frame step of the agent: a frame and the odometry at its capture
//! time become one observation for the server — LED bearings in the base
//! frame with their colour names, and the cumulative wheel and/or visual
//! odometry.
//!
//! Two agents drive the same [`ObservationBuilder`]: [`RobotAgent`] (module
//! `robot`), a real robot's — frames from its camera (a device or a
//! recording) and odometry from its [`OdometrySource`] (module `odometry`) —
//! and [`SimAgent`] (module `simulated`), a simulated robot's — frames
//! rendered by the simulator (`crate::sim`) with its ground truth.

mod hello;
pub mod imu;
mod odometry;
mod robot;
mod simulated;

pub use hello::HelloBuilder;
pub use odometry::{
    LIVE_HISTORY, LIVE_STALE_S, LiveOdometry, OdomSample, OdometryFeed, OdometrySource,
    odometry_at, parse_odometry_line, read_odometry,
};
pub use robot::{Next, RobotAgent};
pub use simulated::{SimAgent, SimAgentError, SimFrame, calibrate_colours};

use asterism_proto::v1 as pb;
use nalgebra::Matrix3;

use crate::vision::LedBearing;
use crate::vision::odometry::{VoPose, VoStats};

/// Numbers observations and stamps them.
#[derive(Debug, Clone)]
pub struct ObservationBuilder {
    seq: u64,
    /// Palette class names, by class index.
    colours: Vec<String>,
}

impl ObservationBuilder {
    /// A builder whose colour indices name `colours` (the detector palette's
    /// class names, which must be the map palette's names).
    pub fn new(colours: Vec<String>) -> Self {
        Self { seq: 0, colours }
    }

    /// The next observation: capture time in UNIX-epoch ns, the cumulative
    /// wheel odometry (x m, y m, θ rad) with its covariance and/or the visual
    /// odometry with its step statistics, and the bearings. Bearings without a
    /// colour class (monochrome mode) are skipped: the server identifies
    /// landmarks by colour.
    pub fn build(
        &mut self,
        capture_ns: i64,
        wheels: Option<([f64; 3], &Matrix3<f64>)>,
        visual: Option<&(VoPose, VoStats)>,
        bearings: &[LedBearing],
    ) -> pb::Observation {
        self.seq += 1;
        let leds = bearings
            .iter()
            .filter_map(|b| {
                let colour = self.colours.get(usize::from(b.colour?))?.clone();
                Some(pb::LedDetection {
                    bearing_x: b.bearing.x,
                    bearing_y: b.bearing.y,
                    bearing_z: b.bearing.z,
                    colour,
                    area_px: b.area_px as f32,
                    sigma: b.sigma_rad,
                })
            })
            .collect();
        pb::Observation {
            seq: self.seq,
            capture_time: Some(asterism_proto::timestamp_from_ns(capture_ns)),
            wheel_odometry: wheels.map(|(p, c)| odometry(p, c)),
            leds,
            visual_odometry: visual
                .map(|(v, _)| odometry([v.pose.x, v.pose.y, v.pose.theta], &v.cov)),
            visual_odometry_stats: visual.map(|(_, s)| pb::VisualOdometryStats {
                tracked: u32::try_from(s.tracked).unwrap_or(u32::MAX),
                inliers: u32::try_from(s.inliers).unwrap_or(u32::MAX),
                rms_residual_m: s.rms_residual_m,
                ceiling_height_m: s.ceiling_height_m,
                degraded: s.degraded,
            }),
            words: None,
        }
    }
}

/// Word counts for the wire.
pub fn visual_words(
    vocabulary_id: &str,
    counts: &std::collections::BTreeMap<u32, u32>,
) -> pb::VisualWords {
    pb::VisualWords {
        vocabulary_id: vocabulary_id.into(),
        word: counts.keys().copied().collect(),
        count: counts.values().copied().collect(),
    }
}

/// The visual words of every `every`-th frame, for place recognition on the server, with the
/// features the vocabulary was trained for (windows or binary keypoints).
pub struct WordsSource {
    vocabulary: crate::vision::words::Vocabulary,
    extractor: crate::vision::words::WordExtractor,
    every: u32,
    frame: u32,
}

impl WordsSource {
    /// Words of `width`×`height` RGB frames in `vocabulary`, every `every` frames (≥ 1).
    pub fn new(
        vocabulary: crate::vision::words::Vocabulary,
        width: usize,
        height: usize,
        every: u32,
    ) -> Result<Self, crate::vision::words::WordsError> {
        let extractor =
            crate::vision::words::WordExtractor::for_vocabulary(&vocabulary, width, height)?;
        Ok(Self {
            extractor,
            vocabulary,
            every: every.max(1),
            frame: 0,
        })
    }

    /// The words of this RGB frame when it is one to send.
    pub fn next(
        &mut self,
        rgb: &[u8],
    ) -> Result<Option<pb::VisualWords>, crate::vision::words::WordsError> {
        self.frame = self.frame.wrapping_add(1);
        if !(self.frame - 1).is_multiple_of(self.every) {
            return Ok(None);
        }
        let counts = self.extractor.word_counts(rgb, &self.vocabulary)?;
        Ok((!counts.is_empty()).then(|| visual_words(&self.vocabulary.id, &counts)))
    }
}

/// A cumulative odometry pose for the wire, its covariance symmetrized.
fn odometry(pose: [f64; 3], c: &Matrix3<f64>) -> pb::Odometry {
    pb::Odometry {
        x: pose[0],
        y: pose[1],
        theta: pose[2],
        covariance: (0..3)
            .flat_map(|i| (0..3).map(move |j| (i, j)))
            .map(|(i, j)| 0.5 * (c[(i, j)] + c[(j, i)]))
            .collect(),
    }
}

/// Which odometry a robot streams (`[odometry] mode` in `edge.toml`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum OdometryMode {
    /// The robot's wheel odometry only.
    #[default]
    Wheels,
    /// Ceiling visual odometry only (no encoders needed).
    Visual,
    /// Both: the server predicts with the wheels and fuses the visual increment.
    Both,
}

impl OdometryMode {
    /// Whether wheel odometry is streamed.
    pub fn wheels(self) -> bool {
        matches!(self, OdometryMode::Wheels | OdometryMode::Both)
    }

    /// Whether visual odometry is streamed.
    pub fn visual(self) -> bool {
        matches!(self, OdometryMode::Visual | OdometryMode::Both)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A root and two leaves: dark and bright windows.
    fn vocabulary() -> crate::vision::words::Vocabulary {
        let node = |v: f32, children: Vec<u32>, parent: Option<u32>, level: u8| serde_json::json!({"centroid": vec![v; 24], "children": children, "parent": parent, "level": level});
        let doc = serde_json::json!({
            "id": "v", "dim": 24, "branching": 2, "depth": 1,
            "nodes": [node(0.5, vec![1, 2], None, 0), node(0.1, vec![], Some(0), 1), node(0.9, vec![], Some(0), 1)],
        });
        crate::vision::words::load_vocabulary(&doc.to_string()).unwrap()
    }

    #[test]
    fn words_go_out_every_nth_frame_and_never_empty() {
        let (w, h) = (64, 48);
        let mut source = WordsSource::new(vocabulary(), w, h, 3).unwrap();
        // A bright square on a dark frame: salient windows exist.
        let mut rgb = vec![10u8; w * h * 3];
        for y in 10..30 {
            for x in 20..40 {
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].fill(240);
            }
        }
        let sent: Vec<bool> = (0..7)
            .map(|_| source.next(&rgb).unwrap().is_some())
            .collect();
        assert_eq!(sent, [true, false, false, true, false, false, true]);
        let words = source.next(&rgb).unwrap();
        assert!(words.is_none(), "frame 8 is not a multiple");
        let flat = vec![10u8; w * h * 3];
        let mut every = WordsSource::new(vocabulary(), w, h, 1).unwrap();
        assert!(
            every.next(&flat).unwrap().is_none(),
            "a flat frame has no salient window"
        );
        let w = every.next(&rgb).unwrap().expect("words");
        assert_eq!(
            (w.vocabulary_id.as_str(), w.word.len()),
            ("v", w.count.len())
        );
        assert!(
            w.word.iter().all(|x| *x == 1 || *x == 2),
            "leaf words only: {w:?}"
        );
        assert!(WordsSource::new(vocabulary(), w.word.len(), 0, 1).is_err());
    }
}
