//! Short-lived stream tokens: a browser's `EventSource` cannot send an `Authorization` header, so
//! a page mints a token with its API key (`POST /v1/stream-tokens`, viewer keys too) and opens
//! `GET /v1/poses/stream?token=…`. A token lives [`TOKEN_TTL_S`] seconds (reusable meanwhile, so
//! `EventSource`'s own reconnections work), is kept only as a hash, and grants only the stream.
//!
//! Each key holds at most `limits.max_stream_tokens_per_key` live tokens and the server at most
//! `limits.max_stream_tokens`, so one key flooding the endpoint runs out of its own share and
//! never of the others'. A token is worth no more than its key: once the key is deleted (here or
//! on another server sharing the database) the token is refused at once and dropped.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};

use super::AppState;
use crate::error::ApiError;
use crate::keys::KeyCache;
use crate::secret;

/// How long a stream token lives, seconds.
pub const TOKEN_TTL_S: u64 = 60;

/// One live token.
#[derive(Debug)]
struct Live {
    /// The hash of the API key that minted it.
    key_hash: Arc<str>,
    /// When it expires (server clock, UNIX-epoch ns).
    expiry_ns: i64,
}

/// Why a token was not minted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MintRefused {
    /// This key holds its share of live tokens.
    KeyFull(usize),
    /// The server holds its ceiling of live tokens.
    ServerFull(usize),
}

/// The live tokens by token hash, with the caps that bound them.
#[derive(Debug)]
pub struct StreamTokens {
    by_hash: Mutex<HashMap<String, Live>>,
    keys: Arc<KeyCache>,
    max_per_key: usize,
    max_total: usize,
    /// Refusals so far (logged at the first and every 1,024th, not one line each of a flood).
    refused: std::sync::atomic::AtomicU64,
}

impl StreamTokens {
    /// Tokens of the keys in `keys`: at most `max_per_key` live tokens per key and `max_total`
    /// in all.
    pub fn new(keys: Arc<KeyCache>, max_per_key: usize, max_total: usize) -> Self {
        Self {
            by_hash: Mutex::default(),
            keys,
            max_per_key,
            max_total,
            refused: std::sync::atomic::AtomicU64::new(0),
        }
    }

    /// Counts a refusal; true when it is one to log.
    fn note_refusal(&self) -> bool {
        let n = self
            .refused
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed)
            + 1;
        n == 1 || n.is_multiple_of(1024)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Live>> {
        self.by_hash.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A new token for the key whose hash is `key_hash`, valid until `now_ns` + [`TOKEN_TTL_S`];
    /// refused when the key or the server holds its cap of live tokens. Expired tokens and those
    /// of deleted keys are dropped first.
    pub fn mint(&self, key_hash: &str, now_ns: i64) -> Result<secret::Secret, MintRefused> {
        let mut tokens = self.lock();
        tokens.retain(|_, t| t.expiry_ns > now_ns && self.keys.holds(&t.key_hash));
        let held = tokens.values().filter(|t| &*t.key_hash == key_hash).count();
        if held >= self.max_per_key {
            return Err(MintRefused::KeyFull(self.max_per_key));
        }
        if tokens.len() >= self.max_total {
            return Err(MintRefused::ServerFull(self.max_total));
        }
        let token = secret::generate("st_");
        let ttl = asterism_model::time::whole_s_to_ns(TOKEN_TTL_S);
        let live = Live {
            key_hash: key_hash.into(),
            expiry_ns: now_ns.saturating_add(ttl),
        };
        tokens.insert(secret::hash(token.expose()), live);
        Ok(token)
    }

    /// The hash of the key that minted `token`, when the token is live at `now_ns` and its key
    /// still exists; a token of a deleted key is dropped here.
    pub fn holder(&self, token: &str, now_ns: i64) -> Option<Arc<str>> {
        let hash = secret::hash(token);
        let mut tokens = self.lock();
        let live = tokens.get(&hash)?;
        if live.expiry_ns <= now_ns {
            return None;
        }
        if !self.keys.holds(&live.key_hash) {
            tokens.remove(&hash);
            return None;
        }
        Some(live.key_hash.clone())
    }
}

/// A freshly minted stream token.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub(super) struct MintedToken {
    /// The token (`st_…`), for `GET /v1/poses/stream?token=…` or `/v1/poses/ws?token=…`.
    token: String,
    /// Seconds it stays valid.
    expires_in_s: u64,
}

/// Mints a short-lived token for opening a live stream without a header (any key, viewers too).
#[utoipa::path(post, path = "/v1/stream-tokens", tag = "streams", operation_id = "mint_stream_token",
    responses(
        (status = 201, description = "A token valid for `expires_in_s` seconds", body = MintedToken),
        (status = 409, description = "This key, or the server, holds its cap of live tokens",
            body = crate::error::ErrorBody),
    ))]
pub(super) async fn mint(
    State(state): State<AppState>,
    headers: HeaderMap,
) -> Result<(StatusCode, Json<MintedToken>), ApiError> {
    // Minting only reads the fleet's events: any key may, viewers too.
    let (key_hash, _) = super::auth::bearer_key(&headers)
        .and_then(|k| state.keys.identify(k))
        .ok_or(ApiError::Unauthorized)?;
    let now = state.fleet.clock().now_ns();
    let token = state.stream_tokens.mint(&key_hash, now).map_err(|refused| {
        let (what, n, field) = match refused {
            MintRefused::KeyFull(n) => ("this key holds", n, "limits.max_stream_tokens_per_key"),
            MintRefused::ServerFull(n) => ("the server holds", n, "limits.max_stream_tokens"),
        };
        if state.stream_tokens.note_refusal() {
            tracing::warn!(limit = field, cap = n, "stream token refused: the cap is reached");
        }
        ApiError::Conflict(format!(
            "{what} {n} live stream tokens (`{field}`); reuse one, or try again within {TOKEN_TTL_S} s"
        ))
    })?;
    Ok((
        StatusCode::CREATED,
        Json(MintedToken {
            token: token.expose().to_owned(),
            expires_in_s: TOKEN_TTL_S,
        }),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::{ApiKeyRecord, Role};

    fn keys(ids: &[&str]) -> Arc<KeyCache> {
        let records: Vec<ApiKeyRecord> = ids
            .iter()
            .map(|id| ApiKeyRecord {
                id: (*id).into(),
                role: Role::Viewer,
                key_hash: secret::hash(&format!("ak_{id}")),
                created_ns: 0,
            })
            .collect();
        Arc::new(KeyCache::new(&records))
    }

    #[test]
    fn tokens_live_for_their_ttl_only() {
        let tokens = StreamTokens::new(keys(&["a"]), 10, 100);
        let a = secret::hash("ak_a");
        let t = tokens.mint(&a, 0).unwrap();
        assert!(t.expose().starts_with("st_"));
        assert_eq!(tokens.holder(t.expose(), 1).as_deref(), Some(a.as_str()));
        let ttl = asterism_model::time::whole_s_to_ns(TOKEN_TTL_S);
        assert!(tokens.holder(t.expose(), ttl).is_none());
        assert!(tokens.holder("st_forged", 1).is_none());
    }

    #[test]
    fn one_key_runs_out_of_its_share_not_of_the_others() {
        let tokens = StreamTokens::new(keys(&["a", "b", "c"]), 3, 5);
        let (a, b, c) = (
            secret::hash("ak_a"),
            secret::hash("ak_b"),
            secret::hash("ak_c"),
        );
        for _ in 0..3 {
            tokens.mint(&a, 0).unwrap();
        }
        assert_eq!(tokens.mint(&a, 0).unwrap_err(), MintRefused::KeyFull(3));
        tokens.mint(&b, 0).unwrap();
        tokens.mint(&b, 0).unwrap();
        assert_eq!(tokens.mint(&c, 0).unwrap_err(), MintRefused::ServerFull(5));
        // Expired tokens make room again.
        let ttl = asterism_model::time::whole_s_to_ns(TOKEN_TTL_S);
        assert!(tokens.mint(&a, ttl).is_ok());
    }

    #[test]
    fn a_deleted_key_s_tokens_are_refused_and_dropped() {
        let cache = keys(&["a", "b"]);
        let tokens = StreamTokens::new(cache.clone(), 2, 100);
        let (a, b) = (secret::hash("ak_a"), secret::hash("ak_b"));
        let ta = tokens.mint(&a, 0).unwrap();
        tokens.mint(&a, 0).unwrap();
        let tb = tokens.mint(&b, 0).unwrap();
        cache.remove_id("a");
        assert!(tokens.holder(ta.expose(), 1).is_none(), "refused at once");
        assert!(tokens.holder(tb.expose(), 1).is_some());
        tokens.mint(&b, 1).unwrap();
        assert_eq!(tokens.lock().len(), 2, "the deleted key's tokens are gone");
    }
}
