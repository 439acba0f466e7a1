//! Per-address shares of a listener: how many connections, and how many TLS handshakes, each
//! client address holds, each under a cap, so one address that floods the port (half-open
//! connections, silent TLS clients) runs out of its own share and never of the listener's file
//! descriptors or handshake slots. A slot is released when its holder drops it.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// What each client address holds of one kind (connections or handshakes), under a cap.
#[derive(Debug)]
pub(super) struct PerAddress {
    /// What is counted, for the logs (`connections`, `TLS handshakes`).
    what: &'static str,
    /// The setting the cap comes from, for the logs.
    setting: &'static str,
    cap: usize,
    held: Mutex<HashMap<IpAddr, usize>>,
    /// Refusals so far (logged at the first and every 1,024th, not one line each).
    refused: AtomicU64,
}

/// One address's hold on one of its slots; released on drop.
#[derive(Debug)]
pub(super) struct AddressSlot {
    of: Arc<PerAddress>,
    ip: IpAddr,
}

impl PerAddress {
    /// At most `cap` slots per address of `what`, set by `setting`.
    pub(super) fn new(what: &'static str, setting: &'static str, cap: usize) -> Arc<Self> {
        Arc::new(Self {
            what,
            setting,
            cap: cap.max(1),
            held: Mutex::default(),
            refused: AtomicU64::new(0),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<IpAddr, usize>> {
        self.held.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A slot for `ip` (IPv4-mapped IPv6 addresses count as their IPv4 address), or `None` when
    /// it holds its cap (the refusal is logged now and then).
    pub(super) fn try_take(self: &Arc<Self>, ip: IpAddr) -> Option<AddressSlot> {
        let ip = ip.to_canonical();
        {
            let mut held = self.lock();
            let n = held.entry(ip).or_insert(0);
            if *n < self.cap {
                *n += 1;
                return Some(AddressSlot {
                    of: self.clone(),
                    ip,
                });
            }
        }
        let refused = self.refused.fetch_add(1, Ordering::Relaxed) + 1;
        if refused == 1 || refused.is_multiple_of(1024) {
            tracing::warn!(%ip, cap = self.cap, refused, "a client address holds its share of {}; closing its newest ({})", self.what, self.setting);
        }
        None
    }

    /// How many slots `ip` holds.
    #[cfg(test)]
    fn held(&self, ip: IpAddr) -> usize {
        self.lock().get(&ip.to_canonical()).copied().unwrap_or(0)
    }
}

impl Drop for AddressSlot {
    fn drop(&mut self) {
        let mut held = self.of.lock();
        if let Some(n) = held.get_mut(&self.ip) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                held.remove(&self.ip);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_address_runs_out_of_its_share_and_others_do_not_notice() {
        let shares = PerAddress::new("connections", "limits.max_connections_per_address", 2);
        let (a, b): (IpAddr, IpAddr) = ("127.0.0.1".parse().unwrap(), "127.0.0.2".parse().unwrap());
        let first = shares.try_take(a).unwrap();
        let _second = shares.try_take(a).unwrap();
        assert!(shares.try_take(a).is_none(), "a holds its cap");
        let mapped: IpAddr = "::ffff:127.0.0.1".parse().unwrap();
        assert!(
            shares.try_take(mapped).is_none(),
            "IPv4-mapped is the same address"
        );
        let _other = shares.try_take(b).unwrap();
        drop(first);
        assert_eq!(shares.held(a), 1);
        assert!(
            shares.try_take(a).is_some(),
            "a released slot is free again"
        );
    }

    #[test]
    fn a_released_address_leaves_no_entry_behind() {
        let shares = PerAddress::new("TLS handshakes", "limits.max_handshakes_per_address", 1);
        let a: IpAddr = "10.0.0.7".parse().unwrap();
        drop(shares.try_take(a).unwrap());
        assert!(shares.lock().is_empty());
    }
}
