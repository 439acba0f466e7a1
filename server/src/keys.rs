//! The API keys' in-memory cache: each key's id and role by the key's hash, loaded at start and
//! kept in step with the database by the keys API (and, with several servers, by following the
//! database). Whatever a key opened (live streams, stream tokens) watches [`KeyCache::removals`]
//! and ends once its key is gone.

use std::collections::HashMap;
use std::sync::RwLock;

use tokio::sync::watch;

use crate::secret;
use crate::store::{ApiKeyRecord, Role};

/// Key id and role by key hash, loaded at start and kept in step with the
/// database by the keys API.
#[derive(Debug)]
pub struct KeyCache {
    by_hash: RwLock<HashMap<String, (String, Role)>>,
    /// The (id, hash) pairs it was loaded with, where following the database starts from.
    loaded: Vec<(String, String)>,
    /// Counts the removals, so holders of a key's grants learn at once that one went.
    removals: watch::Sender<u64>,
}

impl Default for KeyCache {
    fn default() -> Self {
        Self {
            by_hash: RwLock::default(),
            loaded: Vec::new(),
            removals: watch::channel(0).0,
        }
    }
}

impl KeyCache {
    /// A cache holding `keys`.
    pub fn new(keys: &[ApiKeyRecord]) -> Self {
        let cache = Self {
            loaded: keys
                .iter()
                .map(|k| (k.id.clone(), k.key_hash.clone()))
                .collect(),
            ..Self::default()
        };
        for k in keys {
            cache.insert(k);
        }
        cache
    }

    /// The (id, hash) pairs of the keys it was loaded with: a key of them that is gone from the
    /// database when another server is first followed was deleted there meanwhile.
    pub fn loaded(&self) -> &[(String, String)] {
        &self.loaded
    }

    /// Adds a key.
    pub fn insert(&self, k: &ApiKeyRecord) {
        self.by_hash
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .insert(k.key_hash.clone(), (k.id.clone(), k.role));
    }

    /// Removes the key with this id, and tells [`KeyCache::removals`]'s watchers.
    pub fn remove_id(&self, id: &str) {
        let removed = {
            let mut keys = self.by_hash.write().unwrap_or_else(|e| e.into_inner());
            let before = keys.len();
            keys.retain(|_, (kid, _)| kid != id);
            before - keys.len()
        };
        if removed > 0 {
            self.removals.send_modify(|n| *n = n.wrapping_add(1));
        }
    }

    /// The role of a presented key.
    pub fn role_of(&self, key: &str) -> Option<Role> {
        self.identify(key).map(|(_, role)| role)
    }

    /// The hash and role of a presented key, when it is a live key: the hash names the key to
    /// what it grants (stream tokens, live streams) without keeping the key itself.
    pub fn identify(&self, key: &str) -> Option<(String, Role)> {
        let hash = secret::hash(key);
        let role = self
            .by_hash
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .get(&hash)
            .map(|(_, role)| *role)?;
        Some((hash, role))
    }

    /// Whether the key whose hash is `key_hash` still exists.
    pub fn holds(&self, key_hash: &str) -> bool {
        self.by_hash
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .contains_key(key_hash)
    }

    /// A receiver that changes each time a key is removed (then check [`KeyCache::holds`]).
    pub fn removals(&self) -> watch::Receiver<u64> {
        self.removals.subscribe()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn removing_a_key_tells_the_watchers_and_forgets_its_hash() {
        let record = |id: &str, key: &str| ApiKeyRecord {
            id: id.into(),
            role: Role::Viewer,
            key_hash: secret::hash(key),
            created_ns: 0,
        };
        let cache = KeyCache::new(&[record("a", "ak_a"), record("b", "ak_b")]);
        let (hash_a, _) = cache.identify("ak_a").unwrap();
        let mut removals = cache.removals();
        cache.remove_id("nobody");
        assert!(!removals.has_changed().unwrap(), "no key went");
        cache.remove_id("a");
        assert!(removals.has_changed().unwrap());
        removals.borrow_and_update();
        assert!(!cache.holds(&hash_a) && cache.identify("ak_a").is_none());
        assert!(cache.role_of("ak_b").is_some());
    }
}
