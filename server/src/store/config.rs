//! `[storage]`: how long a request waits on the database before it is answered
//! `storage_unavailable` (503), so an outage costs each caller a bounded wait instead of the
//! driver's own minutes of retrying.

use std::time::Duration;

use asterism_model::SettingError;
use serde::{Deserialize, Serialize};

/// `[storage]` settings.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StorageConfig {
    /// Longest a database call waits for a connection, milliseconds (50..=60000, default 750):
    /// the pools' acquire timeout, which bounds the reconnection attempts during an outage, and
    /// the deadline of the `/readyz` probe. Writes and `/readyz` answer `storage_unavailable`
    /// within it once the database is gone; a busy database makes writes queue up to it. On
    /// SQLite it is the busy timeout as well: a write waits that long for a lock another
    /// process holds.
    pub timeout_ms: u64,
}

impl Default for StorageConfig {
    fn default() -> Self {
        Self { timeout_ms: 750 }
    }
}

impl StorageConfig {
    /// [`StorageConfig::timeout_ms`] as a duration.
    pub fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms)
    }

    /// Checks the settings; the error names the field.
    pub fn validate(&self) -> Result<(), SettingError> {
        if !(50..=60_000).contains(&self.timeout_ms) {
            return Err(SettingError::new(
                "storage.timeout_ms",
                format!(
                    "must be in 50..=60000 milliseconds (got {})",
                    self.timeout_ms
                ),
            ));
        }
        Ok(())
    }
}
