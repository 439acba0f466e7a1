//! A server's heartbeat: it says the server lives, renews the leases of the robots streaming
//! here, releases those it holds without a stream, ends the streams of robots another server
//! took, and keeps the PostgreSQL liveness lock.

use super::{Cluster, lock};

impl Cluster {
    /// One beat, under the claims' lock (no claim or release is halfway through).
    pub(super) async fn heartbeat(&self) {
        self.keep_liveness_lock().await;
        let _claims = self.claims.lock().await;
        let beat = async {
            let now = self.store.clock_ns().await?;
            self.store
                .heartbeat(&self.me.id, now, now + self.ttl_ns)
                .await
        };
        let held = match beat.await {
            Ok(held) => held,
            Err(e) => {
                return tracing::warn!(error = %e, "heartbeat failed; leases lapse unless renewed");
            }
        };
        let (lost, idle): (Vec<String>, Vec<String>) = {
            let streams = lock(&self.streams);
            let lost = streams
                .keys()
                .filter(|r| !held.contains(r))
                .cloned()
                .collect();
            let idle = held
                .iter()
                .filter(|r| !streams.contains_key(*r))
                .cloned()
                .collect();
            (lost, idle)
        };
        // A lease renewed without a stream (its release failed): released now.
        for robot in idle {
            if let Err(e) = self.store.release_lease(&robot, &self.me.id).await {
                tracing::warn!(robot = %robot, error = %e, "idle robot lease not released");
            }
        }
        for robot in lost {
            tracing::warn!(robot = %robot, "robot lease lost to another server; its stream here ends");
            lock(&self.streams).remove(&robot);
            let Some(link) = self.fleet.robot(&robot) else {
                continue;
            };
            if let Err(e) = self.continue_from_store(&link, true).await {
                tracing::warn!(robot = %robot, error = %e, "reading the robot's state back failed");
            }
        }
    }

    /// PostgreSQL: checks the liveness lock's connection and takes the lock again on a new
    /// one when it broke (until then, other servers may count this one dead).
    async fn keep_liveness_lock(&self) {
        let Some(key) = self.me.lock_key.and_then(|k| i32::try_from(k).ok()) else {
            return;
        };
        let mut conn = self.liveness.lock().await;
        if let Some(c) = conn.as_mut()
            && sqlx::Connection::ping(c).await.is_ok()
        {
            return;
        }
        tracing::warn!("the liveness lock's connection broke; taking the lock again");
        match self.store.hold_liveness_lock(key).await {
            Ok(c) => *conn = c,
            Err(e) => {
                tracing::warn!(error = %e, "liveness lock not taken; trying again at the next heartbeat")
            }
        }
    }
}
