//! A robot's edge-link connection in VDA 5050's terms: `online` while its stream delivers,
//! `connection_broken` when no message came within the heartbeat timeout or the stream broke, and
//! `offline` when it closed cleanly (or never opened). The gRPC stream writes it; REST reads it.

use serde::Serialize;
use tokio::sync::watch;

/// The state of a robot's link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ConnectionState {
    /// A stream is open and delivering messages.
    Online,
    /// No stream (closed cleanly, or none since the server started).
    Offline,
    /// The stream broke, or sent nothing within the heartbeat timeout.
    ConnectionBroken,
}

impl ConnectionState {
    /// The state as the REST API spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            ConnectionState::Online => "online",
            ConnectionState::Offline => "offline",
            ConnectionState::ConnectionBroken => "connection_broken",
        }
    }
}

/// A robot's connection as REST shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct Connection {
    /// The state.
    pub state: ConnectionState,
    /// When the server last received a message from the robot, server clock, UNIX-epoch ns.
    pub last_seen_ns: Option<i64>,
    /// The edge's software version from its latest hello.
    pub edge_version: Option<String>,
    /// The edge's session id from its latest hello.
    pub session: Option<u64>,
    /// The stream generation that owns the state: a superseded stream's end changes nothing.
    generation: u64,
}

impl Default for Connection {
    fn default() -> Self {
        Self {
            state: ConnectionState::Offline,
            last_seen_ns: None,
            edge_version: None,
            session: None,
            generation: 0,
        }
    }
}

/// The writer of one robot's connection, shared by its streams; readers borrow the latest value.
pub type ConnectionCell = watch::Sender<Connection>;

/// A stream of `generation` opened with a hello from `edge_version` in `session` at `now_ns`.
pub fn opened(
    cell: &ConnectionCell,
    generation: u64,
    edge_version: &str,
    session: u64,
    now_ns: i64,
) {
    cell.send_modify(|c| {
        *c = Connection {
            state: ConnectionState::Online,
            last_seen_ns: Some(now_ns),
            edge_version: Some(edge_version.to_owned()),
            session: Some(session),
            generation,
        };
    });
}

/// The stream of `generation` delivered a message at `now_ns`; returns the state it left (for
/// the log) when the message brought a broken connection back online.
pub fn seen(cell: &ConnectionCell, generation: u64, now_ns: i64) -> Option<ConnectionState> {
    let mut was = None;
    cell.send_if_modified(|c| {
        if c.generation != generation {
            return false;
        }
        c.last_seen_ns = Some(now_ns);
        if c.state != ConnectionState::Online {
            was = Some(c.state);
            c.state = ConnectionState::Online;
            return true;
        }
        false
    });
    was
}

/// The stream of `generation` moved to `state` (closed, broke or went quiet); returns whether it
/// still owned the connection and the state changed.
pub fn set(cell: &ConnectionCell, generation: u64, state: ConnectionState) -> bool {
    cell.send_if_modified(|c| {
        if c.generation != generation || c.state == state {
            return false;
        }
        c.state = state;
        true
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn online_quiet_back_and_closed() {
        let (cell, rx) = watch::channel(Connection::default());
        assert_eq!(rx.borrow().state, ConnectionState::Offline);
        opened(&cell, 1, "0.1.0", 7, 100);
        assert_eq!(rx.borrow().state, ConnectionState::Online);
        assert_eq!(rx.borrow().session, Some(7));
        assert_eq!(seen(&cell, 1, 200), None);
        assert_eq!(rx.borrow().last_seen_ns, Some(200));
        assert!(set(&cell, 1, ConnectionState::ConnectionBroken));
        assert!(
            !set(&cell, 1, ConnectionState::ConnectionBroken),
            "no change, no event"
        );
        assert_eq!(seen(&cell, 1, 300), Some(ConnectionState::ConnectionBroken));
        assert_eq!(rx.borrow().state, ConnectionState::Online);
        assert!(set(&cell, 1, ConnectionState::Offline));
        assert_eq!(rx.borrow().state, ConnectionState::Offline);
    }

    #[test]
    fn a_superseded_stream_changes_nothing() {
        let (cell, rx) = watch::channel(Connection::default());
        opened(&cell, 1, "0.1.0", 7, 100);
        opened(&cell, 2, "0.1.0", 7, 150);
        assert!(!set(&cell, 1, ConnectionState::Offline));
        assert_eq!(seen(&cell, 1, 160), None);
        assert_eq!(rx.borrow().state, ConnectionState::Online);
        assert_eq!(rx.borrow().last_seen_ns, Some(150));
    }

    #[test]
    fn states_spell_as_serde_does() {
        for s in [
            ConnectionState::Online,
            ConnectionState::Offline,
            ConnectionState::ConnectionBroken,
        ] {
            assert_eq!(serde_json::to_value(s).unwrap(), s.as_str());
        }
    }
}
