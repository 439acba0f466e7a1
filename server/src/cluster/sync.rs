//! Following the database on a server that shares it: maps, robots, API keys, place models and
//! open surveys edited through other servers, the lease holders, and the poses of the robots
//! other servers serve (for REST and the live streams here). One pass every
//! `cluster.sync_interval_ms`; each step compares what the database holds with what this server
//! has loaded and changes only what differs.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;

use anyhow::Context;

use super::{Cluster, lock};
use crate::fleet::{Command, MapSnapshot};
use crate::keys::KeyCache;
use crate::places::PlaceModels;
use crate::store::ApiKeyRecord;

/// The caches of the REST side that edits on other servers make stale.
#[derive(Clone)]
pub struct Caches {
    /// API keys.
    pub keys: Arc<KeyCache>,
    /// Place models built from the places and samples.
    pub places: Arc<PlaceModels>,
}

/// What the last pass saw, so the next changes only what differs.
#[derive(Default)]
pub struct Seen {
    keys: Vec<(String, String)>,
    places: HashMap<String, [i64; 4]>,
    surveys: HashSet<(String, String)>,
    /// Surveys being solved whose frames this server has stored.
    flushed: HashSet<String>,
    /// Map versions that do not build an index here (warned of once).
    unbuildable: HashSet<(String, i64)>,
}

impl Seen {
    /// Where following starts: the API keys the cache was loaded with (so a key deleted on
    /// another server between the load and the first pass is removed here too).
    pub fn starting_from(caches: &Caches) -> Self {
        Self {
            keys: caches.keys.loaded().to_vec(),
            ..Self::default()
        }
    }
}

/// One pass.
pub async fn run(cluster: &Cluster, caches: &Caches, seen: &mut Seen) -> anyhow::Result<()> {
    let live = maps(cluster, seen).await.context("maps")?;
    robots(cluster).await.context("robots")?;
    for gone in live {
        if cluster
            .fleet
            .robots()
            .iter()
            .all(|r| r.record.map_id != gone)
        {
            tracing::info!(map = %gone, "map deleted on another server");
            cluster.fleet.remove_map(&gone);
        }
    }
    keys(cluster, caches, seen).await.context("API keys")?;
    places(cluster, caches, seen).await.context("places")?;
    surveys(cluster, seen).await.context("surveys")?;
    follow(cluster).await.context("poses")?;
    Ok(())
}

/// Loads the maps whose version differs from the loaded one; returns the loaded maps that are
/// no longer in the database (removed once no robot is on them).
async fn maps(cluster: &Cluster, seen: &mut Seen) -> anyhow::Result<Vec<String>> {
    // What is loaded is read before the database: a map created here meanwhile (stored, then
    // loaded) is then in the database's answer, never taken for one deleted elsewhere.
    let loaded: HashMap<String, i64> = cluster
        .fleet
        .map_snapshots()
        .iter()
        .map(|m| (m.id.clone(), m.version))
        .collect();
    let stored = cluster.store.map_versions().await?;
    let ids: HashSet<&str> = stored.iter().map(|(id, _)| id.as_str()).collect();
    for (id, version) in &stored {
        let current = cluster.fleet.map_snapshot(id).map(|m| m.version);
        if current.is_some_and(|v| v >= *version) {
            continue;
        }
        let Some(rec) = cluster.store.get_map(id).await? else {
            continue;
        };
        // One map this build cannot index (e.g. stored by a newer server during an upgrade) must
        // not stop the rest of the pass: keys, robots and poses still follow.
        let snapshot = match MapSnapshot::build(&rec.doc, rec.version) {
            Ok(s) => s,
            Err(e) => {
                if seen.unbuildable.insert((id.clone(), rec.version)) {
                    tracing::warn!(map = %id, version = rec.version, error = %e, "map changed on another server does not build an index here; keeping the loaded one");
                }
                continue;
            }
        };
        // Never back: an edit made here while this pass read may have loaded a newer one.
        if cluster
            .fleet
            .map_snapshot(id)
            .is_some_and(|m| m.version >= rec.version)
        {
            continue;
        }
        tracing::info!(map = %id, version = rec.version, "map changed on another server");
        cluster.fleet.set_map(snapshot);
    }
    Ok(loaded
        .into_keys()
        .filter(|id| !ids.contains(id.as_str()))
        .collect())
}

/// Starts robots registered elsewhere, restarts those whose registration changed (token, map,
/// name) and stops those deleted.
async fn robots(cluster: &Cluster) -> anyhow::Result<()> {
    // Loaded first, then stored (see `maps`): a robot registered here meanwhile is in both.
    let loaded: HashMap<String, crate::store::RobotRecord> = cluster
        .fleet
        .robots()
        .into_iter()
        .map(|l| (l.record.id.clone(), l.record))
        .collect();
    let stored = cluster.store.list_robots().await?;
    for r in &stored {
        if loaded.get(&r.id) == Some(r) {
            continue;
        }
        let pose = cluster.store.last_pose(&r.id).await?;
        match cluster.fleet.adopt_robot(r.clone(), pose) {
            Ok(Some(_)) => {
                tracing::info!(robot = %r.id, "robot registered or changed on another server")
            }
            Ok(None) => {}
            Err(e) => {
                tracing::warn!(robot = %r.id, error = %e, "robot from another server not started")
            }
        }
    }
    let ids: HashSet<&str> = stored.iter().map(|r| r.id.as_str()).collect();
    for id in loaded.keys().filter(|id| !ids.contains(id.as_str())) {
        tracing::info!(robot = %id, "robot deleted on another server");
        cluster.fleet.remove_robot(id);
    }
    Ok(())
}

/// Adds the keys stored since the last pass and removes those deleted since (a difference of
/// the database's answers, so a key made here between the two is never dropped).
async fn keys(cluster: &Cluster, caches: &Caches, seen: &mut Seen) -> anyhow::Result<()> {
    let stored: Vec<ApiKeyRecord> = cluster.store.list_keys().await?;
    let now: Vec<(String, String)> = stored
        .iter()
        .map(|k| (k.id.clone(), k.key_hash.clone()))
        .collect();
    for k in stored
        .iter()
        .filter(|k| !seen.keys.contains(&(k.id.clone(), k.key_hash.clone())))
    {
        caches.keys.insert(k);
    }
    for (id, _) in seen.keys.iter().filter(|k| !now.contains(k)) {
        caches.keys.remove_id(id);
    }
    seen.keys = now;
    Ok(())
}

/// Drops the place models of maps whose places or samples changed (all of them when the
/// vocabularies did); they are rebuilt when next needed.
async fn places(cluster: &Cluster, caches: &Caches, seen: &mut Seen) -> anyhow::Result<()> {
    let now: HashMap<String, [i64; 4]> = cluster
        .store
        .place_fingerprints()
        .await?
        .into_iter()
        .collect();
    if seen.places.is_empty() {
        seen.places = now;
        return Ok(());
    }
    if now.get("") != seen.places.get("") {
        caches.places.invalidate_all();
    } else {
        for (map, print) in &now {
            if seen.places.get(map) != Some(print) {
                caches.places.invalidate(map);
            }
        }
    }
    seen.places = now;
    Ok(())
}

/// Opens the surveys recording in the database and closes those that stopped.
async fn surveys(cluster: &Cluster, seen: &mut Seen) -> anyhow::Result<()> {
    let now: HashSet<(String, String)> = cluster
        .store
        .recording_surveys()
        .await?
        .into_iter()
        .map(|s| (s.map_id, s.id))
        .collect();
    let recorder = cluster.fleet.surveys();
    for (map, id) in now.difference(&seen.surveys) {
        recorder.open(map, id);
    }
    for (_, id) in seen.surveys.difference(&now) {
        recorder.close(id);
    }
    seen.surveys = now;
    // A survey being solved (on any server) is recorded nowhere: once this server's frames of it
    // are stored, the solving server may read them.
    let solving: HashSet<String> = cluster.store.solving_surveys().await?.into_iter().collect();
    let mut flushed: HashSet<String> = seen.flushed.intersection(&solving).cloned().collect();
    for id in solving.difference(&seen.flushed) {
        recorder.end(id);
        if !recorder.flush().await {
            // Not noted: the solving server waits for this server's frames, the next pass retries.
            tracing::warn!(survey = %id, "survey frames not all stored yet; the next pass tries again");
            continue;
        }
        cluster
            .store
            .note_survey_flushed(id, &cluster.me.id)
            .await?;
        flushed.insert(id.clone());
    }
    seen.flushed = flushed;
    Ok(())
}

/// Reads the lease holders, and moves each robot that streams on no stream here to its stored
/// state when that is another server's newer one.
async fn follow(cluster: &Cluster) -> anyhow::Result<()> {
    let now = cluster.store.clock_ns().await?;
    let owners: HashMap<String, String> = cluster
        .store
        .leases()
        .await?
        .into_iter()
        .filter(|l| l.expires_ns > now)
        .map(|l| (l.robot_id, l.owner))
        .collect();
    let stored = cluster.store.last_poses().await?;
    {
        // The robots streaming here are this server's whatever the read said: a claim may have
        // come between it and now.
        let streams = lock(&cluster.streams);
        let mut fresh = owners.clone();
        for robot in streams.keys() {
            fresh.insert(robot.clone(), cluster.me.id.clone());
        }
        *lock(&cluster.owners) = fresh;
    }
    for pose in stored {
        let Some(link) = cluster.fleet.robot(&pose.robot_id) else {
            continue;
        };
        let served_elsewhere = owners
            .get(&pose.robot_id)
            .is_some_and(|o| *o != cluster.me.id);
        let local = link.pose.borrow().stamp_ns;
        let newer = match local {
            Some(t) if served_elsewhere => t != pose.stamp_ns,
            Some(t) => pose.stamp_ns > t,
            None => true,
        };
        if !newer {
            continue;
        }
        // Under the streams' lock: a stream claiming the robot now queues after this restore.
        let streams = lock(&cluster.streams);
        if streams.contains_key(&pose.robot_id) {
            continue;
        }
        let restore = Command::Restore {
            pose: Some(Box::new(pose)),
            reply: None,
        };
        let _ = link.inbox.try_send(restore);
    }
    Ok(())
}
