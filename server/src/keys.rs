//! The API keys' in-memory cache: each key's id and role by the key's hash, loaded at start and
//! kept in step with the database by the keys API (and, with several servers, by following the
//! database).

use std::collections::HashMap;
use std::sync::RwLock;

use crate::secret;
use crate::store::{ApiKeyRecord, Role};

/// Key id and role by key hash, loaded at start and kept in step with the
/// database by the keys API.
#[derive(Debug, Default)]
pub struct KeyCache {
    by_hash: RwLock<HashMap<String, (String, Role)>>,
    /// The (id, hash) pairs it was loaded with, where following the database starts from.
    loaded: Vec<(String, String)>,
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

    /// Removes the key with this id.
    pub fn remove_id(&self, id: &str) {
        self.by_hash
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .retain(|_, (kid, _)| kid != id);
    }

    /// The role of a presented key.
    pub fn role_of(&self, key: &str) -> Option<Role> {
        let hash = secret::hash(key);
        self.by_hash
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .get(&hash)
            .map(|(_, role)| *role)
    }
}
