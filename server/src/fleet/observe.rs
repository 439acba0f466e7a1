//! An observation's way to its robot's actor: its visual words are scored against the map's
//! place model first (behind the fleet, so the transports only convert messages), then the actor
//! applies it.

use std::sync::Arc;

use tokio::sync::oneshot;

use super::actor::{Command, Observed};
use super::input::{ObsError, ObservationInput};
use super::{Fleet, RobotLink};
use crate::places::{PlaceEvidence, PlaceModels};
use crate::store::Store;

/// Where observations' visual words are scored: the store and the place-model cache.
#[derive(Clone)]
pub struct PlaceSource {
    /// The database (training samples, vocabularies).
    pub store: Store,
    /// Models built from it, shared with the REST API (which invalidates them on change).
    pub models: Arc<PlaceModels>,
}

impl Fleet {
    /// Applies `obs` on `robot`'s actor, as sent on the stream of `generation`; the answer says
    /// whether it was applied and what the session recorded.
    pub async fn observe(
        &self,
        robot: &RobotLink,
        mut obs: ObservationInput,
        generation: u64,
    ) -> Result<Observed, ObsError> {
        if let Some((vocabulary, counts)) = &obs.words {
            obs.place = self.place_evidence(robot, vocabulary, counts).await;
        }
        let (reply, answer) = oneshot::channel();
        let cmd = Command::Observe {
            obs: Box::new(obs),
            generation,
            reply,
        };
        robot
            .inbox
            .send(cmd)
            .await
            .map_err(|_| ObsError::unavailable())?;
        answer.await.map_err(|_| ObsError::unavailable())
    }

    /// Scores the words against the robot's map's places (leaf TF-IDF with the calibrated
    /// threshold); `None` when the map has no trained places in that vocabulary (logged at debug
    /// level; the observation is applied without).
    async fn place_evidence(
        &self,
        robot: &RobotLink,
        vocabulary: &str,
        counts: &std::collections::BTreeMap<u32, u32>,
    ) -> Option<PlaceEvidence> {
        let src = self.places.as_ref()?;
        let map_id = &robot.record.map_id;
        match src.models.get(&src.store, map_id, vocabulary).await {
            Ok(built) => Some(built.evidence(counts)),
            Err(e) => {
                tracing::debug!(robot = %robot.record.id, map = %map_id, vocabulary, error = %e, "words not scored");
                None
            }
        }
    }
}
