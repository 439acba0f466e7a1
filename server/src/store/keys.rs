//! REST API keys. Only SHA-256 hashes are stored.

use serde::{Deserialize, Serialize};
use sqlx::Row;

use super::{Store, StoreError, is_unique_violation};

/// What an API key may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// May read and change maps, robots, poses and keys.
    Admin,
    /// May only read.
    Viewer,
}

impl Role {
    /// The stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Admin => "admin",
            Self::Viewer => "viewer",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        match s {
            "admin" => Some(Self::Admin),
            "viewer" => Some(Self::Viewer),
            _ => None,
        }
    }
}

/// A stored API key.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiKeyRecord {
    /// Key id (shown in listings; not secret).
    pub id: String,
    /// Its role.
    pub role: Role,
    /// SHA-256 of the key, hex.
    pub key_hash: String,
    /// Creation time, UNIX-epoch nanoseconds.
    pub created_ns: i64,
}

impl Store {
    /// Every API key.
    pub async fn list_keys(&self) -> Result<Vec<ApiKeyRecord>, sqlx::Error> {
        let rows = sqlx::query("SELECT id, role, key_hash, created_ns FROM api_keys ORDER BY id")
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| {
                let role: String = r.try_get("role")?;
                Ok(ApiKeyRecord {
                    id: r.try_get("id")?,
                    role: Role::parse(&role).ok_or_else(|| {
                        sqlx::Error::Decode(format!("unknown role `{role}`").into())
                    })?,
                    key_hash: r.try_get("key_hash")?,
                    created_ns: r.try_get("created_ns")?,
                })
            })
            .collect()
    }

    /// Stores a new key; `Exists` if the id or hash is taken.
    pub async fn insert_key(&self, key: &ApiKeyRecord) -> Result<(), StoreError> {
        let res = sqlx::query(
            "INSERT INTO api_keys (id, role, key_hash, created_ns) VALUES ($1, $2, $3, $4)",
        )
        .bind(&key.id)
        .bind(key.role.as_str())
        .bind(&key.key_hash)
        .bind(key.created_ns)
        .execute(&self.writer)
        .await;
        match res {
            Err(e) if is_unique_violation(&e) => Err(StoreError::Exists),
            other => other.map(|_| ()).map_err(Into::into),
        }
    }

    /// Deletes a key; `NotFound` if unknown.
    pub async fn delete_key(&self, id: &str) -> Result<(), StoreError> {
        // One statement, so two concurrent deletes cannot remove the last
        // two admin keys.
        let done = sqlx::query(
            "DELETE FROM api_keys WHERE id = $1 AND (role <> 'admin' OR \
             (SELECT COUNT(*) FROM api_keys WHERE role = 'admin') > 1)",
        )
        .bind(id)
        .execute(&self.writer)
        .await?;
        if done.rows_affected() == 1 {
            return Ok(());
        }
        let exists: Option<String> = sqlx::query_scalar("SELECT id FROM api_keys WHERE id = $1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        match exists {
            Some(_) => Err(StoreError::InUse(
                "the last admin key cannot be deleted".into(),
            )),
            None => Err(StoreError::NotFound),
        }
    }
}
