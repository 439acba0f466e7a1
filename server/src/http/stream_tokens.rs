//! Short-lived stream tokens: a browser's `EventSource` cannot send an `Authorization` header, so
//! a page mints a token with its API key (`POST /v1/stream-tokens`, viewer keys too) and opens
//! `GET /v1/poses/stream?token=…`. A token lives [`TOKEN_TTL_S`] seconds (reusable meanwhile, so
//! `EventSource`'s own reconnections work), is kept only as a hash, and grants only the stream.

use std::collections::HashMap;
use std::sync::Mutex;

use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};

use super::AppState;
use crate::secret;

/// How long a stream token lives, seconds.
pub const TOKEN_TTL_S: u64 = 60;
/// Most unexpired tokens held at once; beyond it minting is refused (409).
pub const MAX_TOKENS: usize = 10_000;

/// The live tokens: hash → expiry (server clock, UNIX-epoch ns).
#[derive(Debug, Default)]
pub struct StreamTokens {
    by_hash: Mutex<HashMap<String, i64>>,
}

impl StreamTokens {
    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, i64>> {
        self.by_hash.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A new token valid until `now_ns` + [`TOKEN_TTL_S`]; `None` when [`MAX_TOKENS`] are live.
    pub fn mint(&self, now_ns: i64) -> Option<secret::Secret> {
        let mut tokens = self.lock();
        tokens.retain(|_, expiry| *expiry > now_ns);
        if tokens.len() >= MAX_TOKENS {
            return None;
        }
        let token = secret::generate("st_");
        let ttl = asterism_model::time::whole_s_to_ns(TOKEN_TTL_S);
        tokens.insert(secret::hash(token.expose()), now_ns.saturating_add(ttl));
        Some(token)
    }

    /// Whether `token` is live at `now_ns`.
    pub fn valid(&self, token: &str, now_ns: i64) -> bool {
        self.lock()
            .get(&secret::hash(token))
            .is_some_and(|expiry| *expiry > now_ns)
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
        (status = 409, description = "Too many tokens are live", body = crate::error::ErrorBody),
    ))]
pub(super) async fn mint(
    State(state): State<AppState>,
    headers: HeaderMap,
) -> Result<(StatusCode, Json<MintedToken>), crate::error::ApiError> {
    // Minting only reads the fleet's events: any key may, viewers too.
    super::auth::require_any_key(&state, &headers)?;
    let now = state.fleet.clock().now_ns();
    let token = state.stream_tokens.mint(now).ok_or_else(|| {
        crate::error::ApiError::Conflict(format!(
            "{MAX_TOKENS} stream tokens are live; try again within {TOKEN_TTL_S} s"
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

    #[test]
    fn tokens_live_for_their_ttl_only() {
        let tokens = StreamTokens::default();
        let t = tokens.mint(0).unwrap();
        assert!(t.expose().starts_with("st_"));
        assert!(tokens.valid(t.expose(), 1));
        let ttl = asterism_model::time::whole_s_to_ns(TOKEN_TTL_S);
        assert!(!tokens.valid(t.expose(), ttl));
        assert!(!tokens.valid("st_forged", 1));
    }
}
