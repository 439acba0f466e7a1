//! Per-resource write locks: edits of one map (load, change, validate, store) are serialized so
//! they cannot lose each other's changes, and a robot's registration and deletion are serialized
//! with each other, while writes to different maps and robots run in parallel.
//!
//! Lock order, to rule out deadlocks: a map's lock before a robot's lock.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, Weak};

use tokio::sync::{Mutex as AsyncMutex, OwnedMutexGuard};

/// Entries past which dead ones are swept on the next lock.
const SWEEP_AT: usize = 1024;

/// Async locks by key (`map:{id}`, `robot:{id}`), created on first use and dropped when no one
/// holds or waits for them.
#[derive(Debug, Default)]
pub struct KeyedLocks {
    locks: Mutex<HashMap<String, Weak<AsyncMutex<()>>>>,
}

impl KeyedLocks {
    /// Waits for and takes the lock of `key`.
    pub async fn lock(&self, key: String) -> OwnedMutexGuard<()> {
        let lock = {
            let mut locks = self.locks.lock().unwrap_or_else(|e| e.into_inner());
            if locks.len() >= SWEEP_AT {
                locks.retain(|_, w| w.strong_count() > 0);
            }
            match locks.get(&key).and_then(Weak::upgrade) {
                Some(l) => l,
                None => {
                    let l = Arc::new(AsyncMutex::new(()));
                    locks.insert(key, Arc::downgrade(&l));
                    l
                }
            }
        };
        lock.lock_owned().await
    }

    /// The lock of map `id`.
    pub async fn map(&self, id: &str) -> OwnedMutexGuard<()> {
        self.lock(format!("map:{id}")).await
    }

    /// The lock of robot `id`.
    pub async fn robot(&self, id: &str) -> OwnedMutexGuard<()> {
        self.lock(format!("robot:{id}")).await
    }

    /// Keys with a live lock.
    #[cfg(test)]
    fn live(&self) -> usize {
        let locks = self.locks.lock().unwrap_or_else(|e| e.into_inner());
        locks.values().filter(|w| w.strong_count() > 0).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[tokio::test]
    async fn one_key_is_exclusive_and_others_run_alongside() {
        let locks = Arc::new(KeyedLocks::default());
        let held = locks.map("a").await;
        // Another key is free.
        let other = tokio::time::timeout(Duration::from_millis(100), locks.map("b")).await;
        assert!(other.is_ok());
        drop(other);
        // The same key waits until the holder lets go.
        let l2 = locks.clone();
        let waiter = tokio::spawn(async move { l2.map("a").await });
        tokio::time::sleep(Duration::from_millis(50)).await;
        assert!(!waiter.is_finished());
        drop(held);
        let second = tokio::time::timeout(Duration::from_secs(1), waiter).await;
        let guard = second.expect("taken").expect("task ran");
        assert_eq!(locks.live(), 1);
        drop(guard);
        assert_eq!(locks.live(), 0, "a lock no one holds is dropped");
        // A map key and a robot key of the same id are different locks.
        let _m = locks.map("x").await;
        let r = tokio::time::timeout(Duration::from_millis(100), locks.robot("x")).await;
        assert!(r.is_ok());
    }
}
