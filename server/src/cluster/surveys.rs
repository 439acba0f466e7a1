//! Surveys recorded by several servers. Each robot's frames are recorded by the server that
//! serves it, in batches. Solving a survey stops its recording in the database (`solving`); every
//! other server, at its next pass over the database, closes its recording of the survey, stores
//! the frames it still holds and notes that it did (`survey_flushes`). The solving server reads
//! the frames once every other live server has.

use std::collections::HashSet;
use std::time::{Duration, Instant};

use super::Cluster;
use crate::store::Engine;

/// How often the solving server looks for the other servers' notes.
const POLL: Duration = Duration::from_millis(50);

impl Cluster {
    /// Waits until every other live server has stored its frames of `survey` (stopped with
    /// `Store::stop_recording`), for at most three sync intervals and a second; returns the
    /// servers it gave up on. At once on SQLite, whose file has one server.
    pub async fn wait_for_survey_frames(&self, survey: &str) -> Result<Vec<String>, sqlx::Error> {
        if self.store.engine() != Engine::Postgres {
            return Ok(Vec::new());
        }
        let deadline = Instant::now() + self.sync_every * 3 + Duration::from_secs(1);
        loop {
            let missing = self.servers_still_recording(survey).await?;
            if missing.is_empty() || Instant::now() >= deadline {
                return Ok(missing);
            }
            tokio::time::sleep(POLL).await;
        }
    }

    /// The other live servers that have not yet noted storing their frames of `survey`.
    async fn servers_still_recording(&self, survey: &str) -> Result<Vec<String>, sqlx::Error> {
        let noted: HashSet<String> = self
            .store
            .survey_flushes(survey)
            .await?
            .into_iter()
            .collect();
        let now = self.store.clock_ns().await?;
        let mut missing = Vec::new();
        for s in self.store.servers().await? {
            if s.id != self.me.id && !noted.contains(&s.id) && !self.record_is_dead(&s, now).await?
            {
                missing.push(s.id);
            }
        }
        Ok(missing)
    }
}
